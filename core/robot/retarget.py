"""Collision-free retargeting of human key-point motion onto a humanoid robot (thesis Sec. 7.1, App. A).

Pipeline (Fig. 7.1); this module holds the settings, the job and its result, the stages live in
:mod:`.scaling` (steps 1-2), :mod:`.solver` (steps 3-5, on the kernel :mod:`depth_mocap.core.kin`),
:mod:`.kinematics` (the fast FK and Jacobians) and :mod:`.limbs` (the limb-direction figure):

1. *Anthropometric scaling* (Sec. 7.1, "normalized ... to our humanoid robot model"): the robot's
   segment lengths are measured on its zero pose through the key-point correspondence. The
   root (waist) follows the human waist scaled by the ratio of leg lengths (ankle-to-hip) with
   the ankle heights mapped onto each other. Limb key-points are rebuilt segment by segment:
   ``r_child = r_parent + L_robot * unit(h_child - h_parent)`` (knee, ankle, elbow, wrist).
   Key-points rigid on the robot's trunk (hips, shoulders, head) are the robot's own zero-pose
   offsets turned by the human pelvis frame (hips) and chest frame (shoulders, head): a human
   unit direction times a robot length there would ask the rigid robot trunk for a shape it
   cannot take.
2. *Low-pass filter* (zero-phase 2nd-order Butterworth, ``filter_hz``) and *resampling* to the
   solver rate ``rate_hz`` (Sec. 7.1: 100 Hz); the output has one frame per solver step.
3. *Task-space closed-loop IK with a floating base* (Eq. 4.2-4.3): x_dot = [v_root, w_root,
   q_dot] from the weighted damped least squares (J^T W J + lambda^2 W_1)^-1 J^T W (p_dot_r + K e)
   over the 14 key-point tasks, the root orientation task (heading = the human pelvis yaw;
   roll / pitch weakly) and, in stance, the sole points pinned to the floor. W_1 carries the
   weighted-least-norm joint-limit weights (Eq. 4.6-4.7).
4. *Self-collision avoidance* (App. A) between the checked non-adjacent link pairs of
   :class:`RobotCollision` (python-fcl, signed distances, nearest points p_a, p_b, normal n
   from a to b): for every pair within the influence distance d_c the relative normal velocity
   d_dot = n^T (J_b(p_b) - J_a(p_a)) x_dot has its approaching part removed with the blend b(d)
   (Eq. A.2, A.6-A.7) and, as a velocity damper, is kept at or above
   -damper_gain * (d - safety_distance): approach stops at the safety distance and a pair
   inside it is pushed apart. The joint velocities are corrected at the least cost to the
   weighted tasks (the KKT step of the constrained least squares: A.3 with the orthogonal
   complement in the tasks' metric in place of the selection matrix).
5. *Hard guarantees per step*: joint velocities clipped to the model's limits (times
   ``velocity_scale``) -> |q[i+1] - q[i]| <= v_max / rate_hz; positions clamped into the limits;
   soles lifted to z >= 0 (the root is raised when a sole point dips below the floor); a step
   that leaves a checked pair deeper than ``-tolerance_m`` (and deeper than before) is halved up
   to 4 times, then refused (the robot holds its pose for that tick).

Frames: Blender world (z up, metres, floor z = 0). Robots face +x with +y left in their zero
pose (URDF / MJCF convention); the facing is measured from the correspondence, not assumed.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, fields

import numpy as np

from ..errors import ConfigError, RobotModelError
from ..keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES
from ..kin.so3 import matrix_to_quat_wxyz
from ..progress import Job, Progress, drain
from .correspondence import Correspondence, load_correspondence
from .kinematics import RobotKinematics, base_matrices
from .limbs import LIMBS, limb_direction_errors_deg
from .model import RobotModel
from .scaling import robot_reference, scale_to_robot
from .solver import RetargetSolver
from .source import SourceMotion

__all__ = ["RobotRetargetConfig", "RobotRetargetResult", "retarget_job", "retarget"]

N_KP = len(KEYPOINT_NAMES)
_K = KEYPOINT_INDEX


@dataclass(frozen=True)
class RobotRetargetConfig:
    """Settings of :func:`retarget_job` (units in the names).

    rate_hz: solver and output rate (Sec. 7.1: 100 Hz); filter_hz: low-pass cut-off of the source
    key-points (0 = off); gain: feedback K (1/s, Eq. 4.2; K / rate_hz <= 1); damping: lambda
    (Eq. 4.3, metres); max_feedback_speed_mps: cap of |K e| per task point; keypoint_weights:
    14 task weights (KEYPOINT_NAMES order); orientation_weight / heading_weight: root roll-pitch
    and yaw task weights (per radian, as metres); foot_weight: stance sole pins; joint_limits:
    WLN limit avoidance (the clamp always applies); velocity_limits / velocity_scale: clip joint
    velocities to scale * the model's limits; collision: App. A avoidance; influence_distance_m:
    d_c; safety_distance_m: where the damper stops approach; damper_gain (1/s); blend_alpha,
    blend_delta: Eq. A.7; tolerance_m: deepest penetration a step may leave; limb_direction_weight:
    weight of the limbs' directions beside the key-points (per unit vector, as metres); feet: stance pins
    and the floor; stance_height_m / stance_speed_mps: a foot whose scaled ankle target is this
    close to its standing height and this slow is in stance; init_iterations: solver steps to
    converge on the first frame; init_starts: starting poses tried for it (the zero pose, the collision
    model's rest pose, seeded perturbations; the best fit is kept); measure_distances: also measure link distances when avoidance
    is off (for the report).
    """

    rate_hz: float = 100.0
    filter_hz: float = 6.0
    gain: float = 30.0
    damping: float = 0.03
    max_feedback_speed_mps: float = 2.0
    keypoint_weights: tuple = (0.3, 1.0, 0.6, 0.6, 0.6, 0.6, 1.0, 1.0, 0.6, 0.6, 0.6, 0.6, 1.0, 1.0)
    orientation_weight: float = 0.1
    heading_weight: float = 0.5
    foot_weight: float = 2.0
    joint_limits: bool = True
    velocity_limits: bool = True
    velocity_scale: float = 1.0
    collision: bool = True
    influence_distance_m: float = 0.03
    safety_distance_m: float = 0.005
    damper_gain: float = 20.0
    blend_alpha: float = 15.0
    blend_delta: float = 0.5
    collision_damping: float = 0.02
    tolerance_m: float = 0.005
    feet: bool = True
    stance_height_m: float = 0.04
    stance_speed_mps: float = 0.3
    root_weight: float = 1.0
    limb_direction_weight: float = 0.01
    init_iterations: int = 300
    init_starts: int = 4
    measure_distances: bool = True

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type in ("float", float):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"RobotRetargetConfig.{f.name} must be a finite number, got {v!r}")
                if v < 0:
                    raise ConfigError(f"RobotRetargetConfig.{f.name} must not be negative, got {v!r}")
                object.__setattr__(self, f.name, float(v))
            if f.type in ("bool", bool) and not isinstance(v, bool):
                raise ConfigError(f"RobotRetargetConfig.{f.name} must be True or False, got {v!r}")
        if not 10.0 <= self.rate_hz <= 1000.0:
            raise ConfigError(f"RobotRetargetConfig.rate_hz must lie in 10-1000 Hz, got {self.rate_hz:g}")
        if not 0.0 < self.gain <= self.rate_hz:
            raise ConfigError(f"RobotRetargetConfig.gain must be positive and at most rate_hz ({self.rate_hz:g}) "
                              f"so that K dt <= 1 (Sec. 4.3); got {self.gain:g}")
        if self.filter_hz and not self.filter_hz < 0.5 * self.rate_hz:
            raise ConfigError(f"RobotRetargetConfig.filter_hz must be below half the solver rate, got {self.filter_hz:g}")
        w = tuple(float(x) for x in self.keypoint_weights)
        if len(w) != N_KP or any(not math.isfinite(x) or x < 0 for x in w):
            raise ConfigError(f"RobotRetargetConfig.keypoint_weights must be {N_KP} non-negative numbers "
                              f"({', '.join(KEYPOINT_NAMES)})")
        object.__setattr__(self, "keypoint_weights", w)
        if not 0.0 < self.velocity_scale <= 1.0:
            raise ConfigError(f"RobotRetargetConfig.velocity_scale must lie in (0, 1], got {self.velocity_scale:g}")
        if self.damping <= 0 or self.root_weight <= 0 or self.influence_distance_m <= 0:
            raise ConfigError("RobotRetargetConfig.damping, root_weight and influence_distance_m must be positive")
        if self.safety_distance_m >= self.influence_distance_m:
            raise ConfigError("RobotRetargetConfig.safety_distance_m must be below influence_distance_m")
        if not isinstance(self.init_iterations, int) or isinstance(self.init_iterations, bool) \
                or self.init_iterations < 1:
            raise ConfigError(f"RobotRetargetConfig.init_iterations must be a positive int, got {self.init_iterations!r}")
        if not isinstance(self.init_starts, int) or isinstance(self.init_starts, bool) or not 1 <= self.init_starts <= 32:
            raise ConfigError(f"RobotRetargetConfig.init_starts must be an int from 1 to 32, got {self.init_starts!r}")


# ---------------------------------------------------------------------------------------------
# the result
# ---------------------------------------------------------------------------------------------

@dataclass(frozen=True, eq=False)
class RobotRetargetResult:
    """The retargeted motion, one frame per solver step (``fps`` = the solver rate).

    q: (N, J) joint positions (rad / m) in ``joint_names`` (the model's) order; root_pos (N, 3)
    and root_quat_wxyz (N, 4): the root link's world pose; link_names / link_pos (N, L, 3) world
    link origins; targets_m / keypoints_m (N, 14, 3): scaled references and the robot's key-points;
    target_weights (N, 14); tracking_error_m (N,): weighted RMS key-point error per frame (m);
    keypoint_error_m (N, 14); min_link_distance_m (N,): smallest distance of any checked link
    pair (m; NaN when not measured); limit_margin (N,): smallest distance of a joint to a limit
    (rad / m); velocity_use (N,): largest |q_dot| / v_max per frame; stance (N, 2); sole_min_z_m
    (N,); diagnostics: counters, timings and the settings that matter.
    """

    robot: str
    fps: float
    joint_names: tuple
    q: np.ndarray
    root_pos: np.ndarray
    root_quat_wxyz: np.ndarray
    link_names: tuple
    link_pos: np.ndarray
    targets_m: np.ndarray
    keypoints_m: np.ndarray
    target_weights: np.ndarray
    tracking_error_m: np.ndarray
    keypoint_error_m: np.ndarray
    min_link_distance_m: np.ndarray
    limit_margin: np.ndarray
    velocity_use: np.ndarray
    stance: np.ndarray
    sole_min_z_m: np.ndarray
    config: RobotRetargetConfig
    diagnostics: dict = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        return int(self.q.shape[0])

    @property
    def times_s(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.fps

    def limb_direction_error_deg(self) -> dict:
        """Median angle (degrees) per limb between the robot's and the human's limb directions,
        each in its own torso frame (:func:`limb_direction_errors_deg`); None where never seen."""
        err = limb_direction_errors_deg(self.keypoints_m, self.targets_m, self.target_weights)
        return {n: (float(np.nanmedian(err[:, i])) if np.isfinite(err[:, i]).any() else None)
                for i, n in enumerate(LIMBS)}

    def report(self) -> dict:
        """Per-clip figures (for ``report.json``): distances, limit margins, tracking error, velocity use,
        limb directions."""
        e = self.tracking_error_m[np.isfinite(self.tracking_error_m)]
        d = self.min_link_distance_m[np.isfinite(self.min_link_distance_m)]
        used = float(self.velocity_use[1:].max()) if self.n_frames > 1 else 0.0
        dg = self.diagnostics
        return {
            "robot": self.robot, "frames": self.n_frames, "fps": self.fps,
            "duration_s": (self.n_frames - 1) / self.fps,
            "collision_avoidance": self.config.collision,
            "penetration_tolerance_m": self.config.tolerance_m,
            "min_link_distance_m": float(d.min()) if d.size else None,
            "min_link_distance_pair": dg.get("min_distance_pair"),
            "frames_in_collision": int(np.sum(d < 0)) if d.size else None,
            "largest_limit_range_used": float(self.diagnostics.get("limit_range_use_max", float("nan"))),
            "smallest_limit_margin_rad": float(self.limit_margin.min()) if self.n_frames else None,
            "joint_at_limit_fraction": float(np.mean(self.limit_margin <= 1e-6)),
            "tracking_error_median_m": float(np.median(e)) if e.size else None,
            "tracking_error_p90_m": float(np.percentile(e, 90)) if e.size else None,
            "keypoint_error_median_m": {n: float(np.nanmedian(self.keypoint_error_m[:, k]))
                                        if np.isfinite(self.keypoint_error_m[:, k]).any() else None
                                        for k, n in enumerate(KEYPOINT_NAMES)},
            "correspondence": dg.get("correspondence"),
            "correspondence_notes": list(dg.get("correspondence_notes", ())),
            "limb_direction_error_deg": self.limb_direction_error_deg(),
            "velocity_limit_use_max": used,
            "velocity_limit_use_p99": float(np.percentile(self.velocity_use[1:], 99)) if self.n_frames > 1 else 0.0,
            "sole_min_height_m": float(self.sole_min_z_m.min()),
            "stance_fraction": [float(x) for x in self.stance.mean(axis=0)],
            "solver": {k: dg[k] for k in ("steps", "init_steps", "backtracks", "refused_steps", "active_pair_steps",
                                          "frames_per_second", "init_seconds", "leg_scale", "checked_pairs",
                                          "init_residual_m")
                       if k in dg},
        }

    def summary(self) -> str:
        r = self.report()
        dist = "not measured" if r["min_link_distance_m"] is None else f"{r['min_link_distance_m'] * 1000:.1f} mm"
        return (f"{self.robot}: {self.n_frames} frames at {self.fps:g} Hz; tracking error median "
                f"{(r['tracking_error_median_m'] or 0) * 100:.1f} cm, p90 {(r['tracking_error_p90_m'] or 0) * 100:.1f} cm; "
                f"closest links {dist} (avoidance {'on' if self.config.collision else 'off'}, tolerance "
                f"{self.config.tolerance_m * 1000:.0f} mm); smallest limit margin {r['smallest_limit_margin_rad']:.3f}; "
                f"velocity limit use {100 * r['velocity_limit_use_max']:.0f} %; "
                f"{self.diagnostics.get('frames_per_second', 0):.0f} frames/s")


def retarget_job(model: RobotModel, source: SourceMotion, config: RobotRetargetConfig | None = None,
                 correspondence: Correspondence | None = None, collision=None) -> "Job[RobotRetargetResult]":
    """Retarget ``source`` onto ``model``: yields :class:`Progress` ('scale', 'retarget', 'measure'),
    returns :class:`RobotRetargetResult`.

    correspondence: default :func:`load_correspondence` (preset or automatic); collision: a
    :class:`RobotCollision` of the model (built when None and avoidance or measuring is on; building
    one for a mesh robot takes seconds).
    """
    cfg = RobotRetargetConfig() if config is None else config
    if not isinstance(model, RobotModel):
        raise ConfigError(f"model must be a RobotModel, got {type(model).__name__}")
    if not isinstance(source, SourceMotion):
        raise ConfigError(f"source must be a SourceMotion (core.robot.source.load_source), got {type(source).__name__}")
    if not model.floating_base:
        raise RobotModelError(f"robot {model.name!r} is bolted to the world (no floating base); retargeting a "
                              "walking human needs a free-floating humanoid model")
    corr = load_correspondence(model) if correspondence is None else correspondence
    need_coll = cfg.collision or cfg.measure_distances
    if collision is None and need_coll:
        from .collision import RobotCollision
        yield Progress("collision model", 0, 1)
        collision = RobotCollision(model)
    if collision is not None and collision.model is not model:
        raise ConfigError("the RobotCollision was built for another model; build it from the same RobotModel")
    kin = RobotKinematics(model)
    yield Progress("scale", 0, 1)
    tg = scale_to_robot(source, model, corr, cfg, kin)
    q0, T0, r0, R_body0, R_body_root, soles, sole_z0 = robot_reference(model, corr, kin)
    solver = RetargetSolver(model, corr, cfg, collision if cfg.collision else None, kin)
    solver.soles = [soles["left"], soles["right"]]
    N = len(tg.times_s)
    J, Lk = model.n_joints, model.n_links
    out_q, out_p, out_quat = np.empty((N, J)), np.empty((N, 3)), np.empty((N, 4))
    out_links, out_kp = np.empty((N, Lk, 3)), np.empty((N, N_KP, 3))
    dmin = np.full(N, np.nan)
    sole_z = np.empty(N)
    yield Progress("retarget", 0, N)
    t_init = time.perf_counter()
    init_res = solver.initialise(tg, q0, T0[kin.root], r0, getattr(collision, "rest_q", None))
    steps_init = solver.stats["steps"]
    t_start = time.perf_counter()                        # frames per second: the frames after the first
    init_seconds = t_start - t_init
    dt = 1.0 / cfg.rate_hz
    vel_use = np.zeros(N)
    report_every = max(1, N // 50)
    for i in range(N):
        if i > 0:
            q_prev = solver.q.copy()
            solver.step(tg.points_m[i], tg.velocity_mps[i], tg.weights[i], tg.stance[i], tg.R_world_root[i], dt)
            with np.errstate(divide="ignore", invalid="ignore"):
                u = np.abs(solver.q - q_prev) / dt / np.asarray(model.velocity_limit)
            vel_use[i] = float(np.nanmax(np.where(np.isfinite(u), u, 0.0))) if J else 0.0
        T = solver.T
        out_q[i], out_p[i], out_quat[i] = solver.q, solver.p, matrix_to_quat_wxyz(solver.R)
        out_links[i] = T[:, :3, 3]
        out_kp[i] = solver.keypoints()
        sole_z[i] = min(float(solver.soles_world(T, f)[:, 2].min()) for f in (0, 1))
        if solver.dres is not None:
            dmin[i] = float(solver.dres.distances_m[0].min()) if solver.dres.distances_m.shape[1] else np.inf
        if i % report_every == 0:
            yield Progress("retarget", i + 1, N)
    elapsed = time.perf_counter() - t_start
    yield Progress("retarget", N, N)
    pair = None
    if collision is not None and not cfg.collision and cfg.measure_distances:
        yield Progress("measure", 0, N)
        Tall = model.fk(out_q, base_matrices(out_p, out_quat))
        rep = collision.query(Tall, cutoff_m=cfg.influence_distance_m)
        dmin = rep.min_distance_m
        k = np.unravel_index(int(np.argmin(rep.distances_m)), rep.distances_m.shape) if rep.distances_m.size else None
        pair = list(collision.pairs[k[1]]) if k is not None else None
        yield Progress("measure", N, N)
    err_k, track, margin, range_use = _clip_figures(model, cfg, tg, out_q, out_kp)
    st = solver.stats
    diag = {
        "steps": st["steps"], "init_steps": steps_init, "backtracks": st["backtracks"],
        "refused_steps": st["refused_steps"], "active_pair_steps": st["active_pair_steps"],
        "floor_lifts": st["floor_lifts"], "seconds": elapsed, "init_seconds": init_seconds,
        "limit_range_use_max": range_use,
        "frames_per_second": (N - 1) / elapsed if elapsed > 0 and N > 1 else 0.0,
        "leg_scale": tg.scale, "init_residual_m": init_res,
        "checked_pairs": collision.n_pairs if collision is not None else 0,
        "min_distance_pair": pair, "correspondence": corr.source, "correspondence_notes": list(corr.notes),
        "source": source.name,
        "robot_lengths_m": tg.robot_lengths_m,
    }
    return RobotRetargetResult(model.name, cfg.rate_hz, tuple(model.joint_names), out_q, out_p, out_quat,
                               tuple(model.link_names), out_links, tg.points_m, out_kp, tg.weights, track, err_k,
                               dmin, margin, vel_use, tg.stance, sole_z, cfg, diag)


def _clip_figures(model: RobotModel, cfg: RobotRetargetConfig, tg, out_q: np.ndarray, out_kp: np.ndarray):
    """Per-frame key-point errors (N, 14) (NaN where unweighted), the weighted RMS tracking error
    (N,), the smallest joint-limit margin (N,) and the largest share of a joint's half range used."""
    J = model.n_joints
    N = len(out_q)
    err = np.linalg.norm(out_kp - tg.points_m, axis=2)
    w = tg.weights * (np.asarray(cfg.keypoint_weights) > 0)
    err_k = np.where(w > 0, err, np.nan)
    with np.errstate(invalid="ignore"):
        track = np.sqrt(np.nansum(w * err ** 2, axis=1) / np.maximum(w.sum(axis=1), 1e-12))
    track = np.where(w.sum(axis=1) > 0, track, np.nan)
    lo, hi = np.asarray(model.lower), np.asarray(model.upper)
    margin = np.minimum(out_q - lo, hi - out_q)
    margin = np.where(np.isfinite(margin), margin, np.inf).min(axis=1) if J else np.full(N, np.inf)
    fin = np.isfinite(lo) & np.isfinite(hi) & (hi > lo)
    # share of each joint's half range used away from its middle (1 = at a limit), largest over the clip
    range_use = float((np.abs(out_q[:, fin] - 0.5 * (lo + hi)[fin]) / (0.5 * (hi - lo)[fin])).max()) if fin.any() else 0.0
    return err_k, track, margin, range_use


def retarget(model: RobotModel, source: SourceMotion, config: RobotRetargetConfig | None = None,
             correspondence: Correspondence | None = None, collision=None) -> RobotRetargetResult:
    """:func:`retarget_job` run to the end."""
    return drain(retarget_job(model, source, config, correspondence, collision))
