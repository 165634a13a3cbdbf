"""Constrained closed-loop inverse kinematics, C-CLIK (thesis Sec. 4.3-4.4, App. A, Fig. 4.1).

One solver step (rate ``ClikConfig.rate_hz``, 100 Hz by default, Sec. 4.1):

1. Fig. 4.1 path 1: key-points with weight 0 (not observed) are *predicted* by the model's own
   forward kinematics: their error is zero and their rows get the weight ``missing_weight``
   (default 0: no row, so the damping keeps the joints that move only them still and the limb
   is carried along by the body; a positive weight would hold the key-point still in the
   observation frame, which makes a lost arm counter-rotate while the trunk turns). Joints that
   move only key-points lost for longer than ``relax_after_s`` relax towards the rest pose with
   the time constant ``relax_s`` (a prior: an unseen arm most likely hangs). Path 2: among several candidates for a
   key-point, the one nearest the prediction wins (:func:`select_candidates`).
2. Feature augmentation (Eq. 4.4-4.5): the 14 key-point tasks stacked into a 42 x 25 Jacobian;
   desired velocities p_dot_d + K e (Eq. 4.2) with per-feature gains K = gain * confidence (the
   confidence encoding of Sec. 4.3), each feedback term capped at ``max_feedback_speed_mps``.
3. Weighted damped pseudo-inverse (Eq. 4.3), computed in its equivalent n x n form
   (J^T J + lambda^2 W_1)^-1 J^T, with W_1 = base DOF weights * W_JL, the weighted-least-norm
   joint-limit weights (Eq. 4.6-4.7).
4. Self-collision avoidance (App. A): for every non-adjacent capsule pair within reach of the
   critical distance d_c, the collision points p_a, p_b and the normal n_a (Eq. A.1); the
   approaching component of their relative velocity is removed, so the points slide along the
   tangent plane (Eq. A.2), blended in with b(d) (Eq. A.7) so that the redirection starts smoothly
   (Eq. A.6); features carried by the moving body get the adaptive gain
   K' = K (1 - (1 - collision_gain_floor) b) (Eq. A.5). Implementation choices, where the
   appendix leaves room or would misbehave: (a) the redirection is applied to the *relative*
   velocity of the pair along n (one row per pair, the Jacobian n^T (J_b - J_a)), which removes the
   motion both bodies share (the root, the waist) from the constraint; (b) separating
   velocities are left alone (Eq. A.2 as written also cancels them and would glue bodies inside
   the critical zone); (c) the joint velocities are corrected minimally, q_dot' = q_dot +
   W^-1 J_d^T (J_d W^-1 J_d^T + lambda_c^2)^-1 (d_dot' - J_d q_dot), i.e. A.3 with the true
   orthogonal complement (I - J_d^* J_d) in place of the selection matrix S, which keeps tracking
   the features in the null space of the constraint; (d) a pair already overlapping is pushed
   apart at ``separation_gain`` * depth.
5. Integration (explicit Euler on the configuration manifold), then the hard guarantees: joints
   are clamped into their limits; a step that would leave a pair penetrating deeper than
   ``tolerance_m`` (and deeper than before) is halved up to 4 times, then refused.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields
from typing import Sequence

import numpy as np

from ..errors import ConfigError, SolverError
from ..keypoints import KEYPOINT_NAMES
from .collision import capsule_distances
from .kinematics import KinematicState, _fk, point_jacobian
from ..kin.collision import approach_removed, blend, least_change_correction, normal_rate_rows
from ..kin.dls import capped_feedback, damped_solve, normal_equations
from ..kin.limits import clamp_to_limits, limit_gradient, limit_margin, wln_weights
from ..kin.so3 import exp_so3, matrix_to_quat_wxyz, orthonormalize
from .model import (BODY_MODES, N_DOF, N_JOINTS, R_CAM_BODY_FACING, BodyDimensions, HumanModel, HumanPose,
                    fit_body_dimensions)
from .track import PoseTrack

__all__ = ["ClikConfig", "ClikSolver", "PoseTrack", "StepInfo", "select_candidates"]

N_KP = len(KEYPOINT_NAMES)


@dataclass(frozen=True)
class ClikConfig:
    """Settings of :class:`ClikSolver` (units in the names; defaults follow the thesis where it
    gives a value: 100 Hz, alpha = 15, delta in {0.5, 1})."""

    rate_hz: float = 100.0               # solver rate between input frames (Sec. 4.1)
    gain: float = 40.0                   # K of a fully confident feature, 1/s (Eq. 4.2); K dt < 1
    damping: float = 0.02                # lambda of Eq. 4.3, metres
    missing_weight: float = 0.0          # row weight of a predicted (unobserved) key-point (0: joints freeze)
    relax_s: float = 1.0                 # joints moving only long-lost key-points relax to rest (time constant, 0 = off)
    relax_after_s: float = 0.4           # ... once all those key-points have been lost this long
    feedforward: bool = True             # use p_dot_d from the resampled observations (Eq. 4.2)
    max_feedback_speed_mps: float = 2.5  # cap of |K e| per feature
    reacquire_s: float = 0.2             # gain ramp after a key-point reappears (no jumps)
    joint_limits: bool = True            # WLN avoidance (Eq. 4.6-4.7); the clamp is always applied
    collision: bool = True               # self-collision avoidance (App. A)
    critical_distance_m: float = 0.04    # d_c (Eq. A.1)
    blend_alpha: float = 15.0            # alpha of Eq. A.7
    blend_delta: float = 0.5             # delta of Eq. A.7
    collision_gain_floor: float = 0.5    # K'/K at d = 0 (Eq. A.5)
    collision_damping: float = 0.01      # lambda_c of the redirection solve, metres
    separation_gain: float = 20.0        # 1/s, pushes overlapping capsules apart
    tolerance_m: float = 0.01            # deepest penetration a returned pose may have
    root_weight: float = 1.0             # W_1 entries of the 6 root DOF (joints: 1)
    candidate_gate_m: float = 0.35       # a candidate farther than this from the prediction is ignored
    init_iterations: int = 400           # solver steps to converge on the first frame
    body: str = "full"                   # 'full' (25 DOF) or 'upper' (14 DOF)

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.type in ("float", float):
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                    raise ConfigError(f"ClikConfig.{f.name} must be a finite number, got {v!r}")
                object.__setattr__(self, f.name, float(v))
        if self.body not in BODY_MODES:
            raise ConfigError(f"ClikConfig.body must be one of {BODY_MODES}, got {self.body!r}")
        if not 1.0 <= self.rate_hz <= 10000.0:
            raise ConfigError(f"ClikConfig.rate_hz must lie in 1-10000 Hz, got {self.rate_hz:g}")
        if not 0.0 < self.gain / self.rate_hz <= 1.0:
            raise ConfigError(f"ClikConfig.gain must be positive and at most rate_hz ({self.rate_hz:g}) so that "
                              f"K dt <= 1 (discrete-time stability, Sec. 4.3); got {self.gain:g}")
        for name in ("damping", "missing_weight", "relax_s", "relax_after_s", "max_feedback_speed_mps", "reacquire_s",
                     "critical_distance_m",
                     "blend_alpha", "collision_damping", "separation_gain", "tolerance_m", "root_weight",
                     "candidate_gate_m"):
            if getattr(self, name) < 0:
                raise ConfigError(f"ClikConfig.{name} must not be negative, got {getattr(self, name):g}")
        if self.critical_distance_m <= 0 or self.root_weight <= 0 or self.max_feedback_speed_mps <= 0:
            raise ConfigError("ClikConfig.critical_distance_m, root_weight and max_feedback_speed_mps must be positive")
        if not 0.0 <= self.collision_gain_floor <= 1.0:
            raise ConfigError(f"ClikConfig.collision_gain_floor must lie in [0, 1], got {self.collision_gain_floor:g}")
        if not isinstance(self.init_iterations, int) or self.init_iterations < 0:
            raise ConfigError(f"ClikConfig.init_iterations must be a non-negative int, got {self.init_iterations!r}")
        for name in ("feedforward", "joint_limits", "collision"):
            if not isinstance(getattr(self, name), bool):
                raise ConfigError(f"ClikConfig.{name} must be True or False")


def select_candidates(predicted_m: np.ndarray, candidates: Sequence, gate_m: float = np.inf):
    """Fig. 4.1 feedback path 2: per key-point, the candidate nearest the model's prediction.

    predicted_m: (14, 3); candidates: 14 entries, each None (no candidates) or (m, 3) positions.
    Returns (targets (14, 3) NaN where none chosen, chosen (14,) int index or -1)."""
    if len(candidates) != N_KP:
        raise ConfigError(f"candidates must have one entry per key-point ({N_KP}), got {len(candidates)}")
    out = np.full((N_KP, 3), np.nan)
    chosen = np.full(N_KP, -1)
    for k, c in enumerate(candidates):
        if c is None:
            continue
        c = np.asarray(c, dtype=np.float64).reshape(-1, 3)
        c = c[np.isfinite(c).all(axis=1)]
        if len(c) == 0:
            continue
        d = np.linalg.norm(c - predicted_m[k], axis=1)
        i = int(np.argmin(d))
        if d[i] <= gate_m:
            out[k], chosen[k] = c[i], i
    return out, chosen


@dataclass(frozen=True)
class StepInfo:
    """Diagnostics of one solver step: residual_m (RMS error of the observed key-points before the
    step), min_distance_m (closest collision pair after it; inf without pairs), limit_margin_rad
    (after it), active_pairs (pairs in the critical zone), backtracks (step halvings)."""

    residual_m: float
    min_distance_m: float
    limit_margin_rad: float
    active_pairs: int
    backtracks: int


class ClikSolver:
    """C-CLIK on one :class:`HumanModel` (see the module notes for the step).

    ``solver.reset(pose)`` sets the state (default: neutral, facing the camera 3 m away);
    ``solver.step(targets, weights)`` advances one tick of 1 / rate_hz seconds;
    ``solver.solve(targets, weights)`` iterates to convergence on a static target;
    ``solver.track(times_s, targets, visible, confidence)`` runs a whole clip.
    """

    def __init__(self, model: HumanModel, config: ClikConfig | None = None) -> None:
        config = ClikConfig(body=model.body) if config is None else config
        if not isinstance(model, HumanModel):
            raise ConfigError(f"model must be a HumanModel, got {type(model).__name__}")
        if config.body != model.body:
            raise ConfigError(f"ClikConfig.body is {config.body!r} but the model was built for {model.body!r}; "
                              "build the model with HumanModel.build(dims, body=config.body)")
        self.model, self.config = model, config
        self.dt = 1.0 / config.rate_hz
        self._act = np.flatnonzero(model.active_dof)
        self._act_j = np.flatnonzero(model.active_dof[6:])
        base = np.ones(N_DOF)
        base[:6] = config.root_weight
        self._base_w = base
        kp_rows = np.repeat(model.keypoint_active, 3)
        self._kp_rows = kp_rows
        self._rest = model.clamp_joints(np.zeros(N_JOINTS))
        # features carried by each capsule's body (for the adaptive gain, Eq. A.5)
        self._pairs = model.collision_pairs
        ba, bb = model.capsule_body[self._pairs[:, 0]], model.capsule_body[self._pairs[:, 1]]
        anc = model.body_dof_mask  # body i moves with the DOF of its ancestors
        # the distal body of a pair: the one that is not an ancestor of the other (both if neither)
        def is_anc(x, y):  # x ancestor of y (or equal)
            return np.all(anc[y] >= anc[x], axis=-1)
        dist_a, dist_b = ~is_anc(ba, bb), ~is_anc(bb, ba)
        kb = model.keypoint_body
        self._pair_kp = ((kb[None, :] == ba[:, None]) & dist_a[:, None]) | ((kb[None, :] == bb[:, None]) & dist_b[:, None])
        self.reset()

    # -- state ------------------------------------------------------------------------------
    def reset(self, pose: HumanPose | None = None) -> None:
        pose = self.model.neutral_pose() if pose is None else pose
        self._p = np.array(pose.root_pos_m, dtype=np.float64)
        self._R = np.array(pose.R_world_pelvis, dtype=np.float64)
        self._q = self.model.clamp_joints(pose.joint_angles_rad)
        self._missing_for = np.zeros(N_KP)       # seconds each key-point has been unobserved
        self._seen_for = np.full(N_KP, np.inf)   # seconds since it reappeared
        self._state = _fk(self.model, self._p, self._R, self._q)
        self._dist = self._distances(self._state)
        self.last_step: StepInfo | None = None   # diagnostics of the latest :meth:`step`

    @property
    def pose(self) -> HumanPose:
        return HumanPose(self._p, matrix_to_quat_wxyz(self._R), self._q)

    @property
    def keypoints_m(self) -> np.ndarray:
        """(14, 3) model key-points of the current pose (the prediction of Fig. 4.1)."""
        return self._state.keypoints_m.copy()

    def _distances(self, state: KinematicState):
        if len(self._pairs) == 0:
            return None
        return capsule_distances(self.model, state)

    # -- one step -----------------------------------------------------------------------------
    def step(self, targets_m: np.ndarray, weights: np.ndarray, target_velocity_mps: np.ndarray | None = None,
             candidates: Sequence | None = None, dt: float | None = None) -> HumanPose:
        """Advance one solver tick towards ``targets_m`` (14, 3); ``weights`` (14,) in [0, 1] are the
        detection confidences, 0 = not observed (predicted, Fig. 4.1 path 1). Optional
        ``target_velocity_mps`` (14, 3) is p_dot_d; ``candidates`` (14 entries of None or (m, 3))
        replaces the targets by the candidate nearest the prediction (path 2). Returns the pose."""
        t, w, v = self._check(targets_m, weights, target_velocity_mps)
        if candidates is not None:
            chosen, idx = select_candidates(self._state.keypoints_m, candidates, self.config.candidate_gate_m)
            has = idx >= 0
            t = np.where(has[:, None], chosen, t)
            w = np.where(has, np.where(w > 0, w, 1.0), np.where(np.isfinite(t).all(1), w, 0.0))
        self.last_step = self._advance(t, w, v, self.dt if dt is None else float(dt))
        return self.pose

    def _check(self, targets_m, weights, vel):
        t = np.asarray(targets_m, dtype=np.float64).reshape(N_KP, 3)
        w = np.asarray(weights, dtype=np.float64).reshape(N_KP)
        if not np.all(np.isfinite(w)) or np.any((w < 0) | (w > 1)):
            raise ConfigError("weights must be (14,) confidences in [0, 1] (0 = not observed)")
        w = np.where(np.isfinite(t).all(axis=1), w, 0.0)
        v = np.zeros((N_KP, 3)) if vel is None else np.asarray(vel, dtype=np.float64).reshape(N_KP, 3)
        v = np.where(np.isfinite(v), v, 0.0)
        return t, w, v

    def _advance(self, t: np.ndarray, w: np.ndarray, v: np.ndarray, dt: float) -> StepInfo:
        cfg, model = self.config, self.model
        st = self._state
        p = st.keypoints_m
        obs = (w > 0) & model.keypoint_active
        # reacquisition bookkeeping (no jumps when a key-point reappears)
        reappear = obs & (self._missing_for > 0)
        self._seen_for = np.where(reappear, 0.0, np.where(obs, self._seen_for + dt, self._seen_for))
        self._missing_for = np.where(obs, 0.0, self._missing_for + dt)
        ramp = np.ones(N_KP) if cfg.reacquire_s <= 0 else np.clip(self._seen_for / cfg.reacquire_s, 0.0, 1.0)
        # Fig. 4.1 path 1: unobserved features predicted by FK -> zero error, held with a low weight
        e = np.where(obs[:, None], np.nan_to_num(t - p), 0.0)
        residual = float(np.sqrt((e[obs] ** 2).sum(1).mean())) if obs.any() else float("nan")
        K = cfg.gain * w * ramp                                               # Eq. 4.2, confidence in K

        # collision pairs near the critical zone (App. A)
        dres = self._dist
        active = np.zeros(0, dtype=np.int64)
        b = np.zeros(0)
        if cfg.collision and dres is not None:
            b_all = blend(dres.distance_m, cfg.critical_distance_m, cfg.blend_alpha, cfg.blend_delta)
            active = np.flatnonzero((b_all > 1e-4) | (dres.distance_m < 0))
            b = b_all[active]
            if active.size:                                                   # Eq. A.5: adaptive gain K'
                scale = 1.0 - (1.0 - cfg.collision_gain_floor) * b[:, None] * self._pair_kp[active]
                K = K * scale.min(axis=0)
        fb = capped_feedback(e, K, cfg.max_feedback_speed_mps)
        vd = fb + (v * (w * ramp)[:, None] if cfg.feedforward else 0.0)      # p_dot_d + K e
        vd = np.where(obs[:, None], vd, 0.0)
        row_w = np.where(obs, 1.0, cfg.missing_weight) * model.keypoint_active

        # Eq. 4.4-4.5: augmented Jacobian; Eq. 4.6-4.7: WLN weights
        J = point_jacobian(model, st, model.keypoint_body, p)                 # (14, 3, 25)
        Wdiag = self._base_w.copy()
        a = self._act
        JtJ, rhs = normal_equations(J[:, :, a].reshape(-1, a.size), np.repeat(row_w, 3), vd.reshape(-1))
        qd = np.zeros(N_DOF)
        qd[a] = damped_solve(JtJ, rhs, cfg.damping, Wdiag[a])                # Eq. 4.3 (n x n form)
        if cfg.joint_limits:                                                  # Eq. 4.6-4.7 (WLN)
            g = limit_gradient(self._q, *model.limits_rad.T)
            Wdiag[6:] *= wln_weights(g, qd[6:])      # direction predicted from the unweighted solution
            qd[a] = damped_solve(JtJ, rhs, cfg.damping, Wdiag[a])

        if active.size:                                                       # App. A redirection
            qd = self._redirect(st, dres, active, b, qd, Wdiag, dt)

        if cfg.relax_s > 0:                                                   # long-lost limbs relax to rest
            lost = ~obs & model.keypoint_active & (self._missing_for > cfg.relax_after_s)
            if lost.any():
                kd = model.keypoint_dof_mask[:, 6:]
                free = ~np.any(kd[obs], axis=0) & np.any(kd[lost], axis=0) & model.active_dof[6:]
                if free.any():
                    qd[6:][free] = (self._rest[free] - self._q[free]) / cfg.relax_s

        if not np.all(np.isfinite(qd)):
            raise SolverError("C-CLIK produced non-finite joint velocities; check the targets and the "
                              "ClikConfig (gain, damping)")
        backtracks = self._integrate(qd, dt)
        dmin = float(self._dist.distance_m.min()) if self._dist is not None else float("inf")
        return StepInfo(residual, dmin, limit_margin(self._q, *model.limits_rad.T, model.active_dof[6:]),
                        int(active.size), backtracks)

    def _redirect(self, st, dres, active, b, qd, Wdiag, dt):
        """Eq. A.2-A.6 on the relative normal velocity of each active pair (module notes a-d)."""
        cfg, model = self.config, self.model
        ia, ib = self._pairs[active, 0], self._pairs[active, 1]
        Ja = point_jacobian(model, st, model.capsule_body[ia], dres.point_a_m[active])
        Jb = point_jacobian(model, st, model.capsule_body[ib], dres.point_b_m[active])
        Jd = normal_rate_rows(dres.normal[active], Ja, Jb)                    # d_dot = n^T (p_dot_b - p_dot_a)
        dd = Jd @ qd
        d = dres.distance_m[active]
        # Eq. A.2 + A.6: the approaching part of d_dot scaled by (1 - b); overlap pushed apart
        delta = approach_removed(dd, b) + cfg.separation_gain * np.maximum(-d, 0.0) - dd
        if not np.any(np.abs(delta) > 1e-12):
            return qd
        return qd + least_change_correction(Jd, delta, dof_weights=Wdiag, damping=cfg.collision_damping)

    def _integrate(self, qd: np.ndarray, dt: float) -> int:
        cfg, model = self.config, self.model
        old_d = self._dist.distance_m if self._dist is not None else None
        h = dt
        for k in range(5):
            p = self._p + qd[:3] * h
            R = exp_so3(qd[3:6] * h) @ self._R
            q = model.clamp_joints(clamp_to_limits(self._q + qd[6:] * h, *model.limits_rad.T))
            st = _fk(model, p, R, q)
            dres = self._distances(st)
            if dres is None or not cfg.collision:
                break
            bad = (dres.distance_m < -cfg.tolerance_m) & (dres.distance_m < old_d - 1e-9)
            if not bad.any():
                break
            h *= 0.5
        else:
            return 5  # refused: keep the current pose
        self._p, self._R, self._q, self._state, self._dist = p, orthonormalize(R), q, st, dres
        return k

    # -- static solve and whole clips ---------------------------------------------------------
    def solve(self, targets_m: np.ndarray, weights: np.ndarray | None = None, iterations: int | None = None,
              tol_m: float = 1e-5) -> StepInfo:
        """Iterate solver steps on a static target until the pose stops moving (largest key-point
        motion below ``tol_m`` per step) or ``iterations`` (default ``init_iterations``) are spent."""
        t = np.asarray(targets_m, dtype=np.float64).reshape(N_KP, 3)
        w = np.isfinite(t).all(1).astype(float) if weights is None else weights
        t, w, v = self._check(t, w, None)
        info = None
        for _ in range(self.config.init_iterations if iterations is None else int(iterations)):
            before = self._state.keypoints_m
            info = self._advance(t, w, v, self.dt)
            if np.abs(self._state.keypoints_m - before).max() < tol_m:
                break
        return info if info is not None else StepInfo(float("nan"), float("inf"), float("inf"), 0, 0)

    def initialize(self, targets_m: np.ndarray, visible: np.ndarray | None = None,
                   joint_angles_rad: np.ndarray | None = None) -> HumanPose:
        """Place the model on one frame's key-points: root at the waist, facing from the shoulders /
        hips, joints at ``joint_angles_rad`` (19,) (default 0), then :meth:`solve` (the thesis
        initialises from a T-pose held 1-2 s, Sec. 4.5)."""
        t = np.asarray(targets_m, dtype=np.float64).reshape(N_KP, 3)
        vis = np.isfinite(t).all(1) if visible is None else (np.asarray(visible, bool) & np.isfinite(t).all(1))
        if not vis.any():
            raise ConfigError("cannot initialise the pose: no key-point is observed in the first frame")
        from ..keypoints import KEYPOINT_INDEX as K
        root = t[K["waist"]] if vis[K["waist"]] else t[vis].mean(axis=0)
        R = R_CAM_BODY_FACING.copy()
        left = None
        for a, b2 in (("left_shoulder", "right_shoulder"), ("left_hip", "right_hip")):
            if vis[K[a]] and vis[K[b2]]:
                left = t[K[a]] - t[K[b2]]
                break
        up = None
        if vis[K["waist"]]:
            tops = [K[n] for n in ("left_shoulder", "right_shoulder", "head") if vis[K[n]]]
            if tops:
                up = t[tops].mean(axis=0) - t[K["waist"]]
        if left is not None and up is not None and np.linalg.norm(np.cross(left, up)) > 1e-6:
            x = left / np.linalg.norm(left)
            y = up - (up @ x) * x
            y /= np.linalg.norm(y)
            R = np.stack([x, y, np.cross(x, y)], axis=1)
        q0 = np.zeros(N_JOINTS) if joint_angles_rad is None else np.asarray(joint_angles_rad, float)
        self.reset(HumanPose(root, matrix_to_quat_wxyz(R), q0))
        self.solve(t, vis.astype(float))
        return self.pose

    def track(self, times_s: np.ndarray, targets_m: np.ndarray, visible: np.ndarray | None = None,
              confidence: np.ndarray | None = None, candidates: Sequence | None = None,
              initialize: bool = True) -> PoseTrack:
        """Run C-CLIK over a clip: observations (N, 14, 3) at ``times_s`` (N,) are resampled linearly
        to the solver rate (a key-point seen in both neighbouring frames is interpolated; one seen
        only in the later frame counts from that frame on; one seen only in the earlier frame is
        predicted in between); ``visible`` (N, 14) bool, ``confidence`` (N, 14) in [0, 1];
        ``candidates``: optional per frame None or 14 entries of None / (m, 3) (Fig. 4.1 path 2).
        The first frame initialises the pose (:meth:`initialize`) unless ``initialize`` is False."""
        ts = np.asarray(times_s, dtype=np.float64).reshape(-1)
        P = np.asarray(targets_m, dtype=np.float64)
        n = len(ts)
        if P.shape != (n, N_KP, 3):
            raise ConfigError(f"targets must be (N, 14, 3) with N = len(times_s) = {n}, got {P.shape}")
        if n == 0:
            raise ConfigError("track needs at least one frame")
        if not np.all(np.isfinite(ts)) or np.any(np.diff(ts) <= 0):
            raise ConfigError("times_s must be finite and strictly increasing")
        V = np.isfinite(P).all(2) if visible is None else (np.asarray(visible, bool).reshape(n, N_KP)
                                                           & np.isfinite(P).all(2))
        C = np.ones((n, N_KP)) if confidence is None else np.clip(np.asarray(confidence, float).reshape(n, N_KP), 0, 1)
        C = np.where(np.isfinite(C), C, 0.0)
        if candidates is not None and len(candidates) != n:
            raise ConfigError(f"candidates must have one entry per frame ({n}), got {len(candidates)}")
        P = np.where(V[:, :, None], P, np.nan)
        out_p, out_q, out_j, out_k = (np.empty((n, 3)), np.empty((n, 4)), np.empty((n, N_JOINTS)),
                                      np.empty((n, N_KP, 3)))
        dmin, margin, steps, resid = np.empty(n), np.empty(n), np.zeros(n, dtype=np.int64), np.empty(n)

        def resolve(i: int):
            if candidates is None or candidates[i] is None:
                return P[i], V[i], C[i]
            chosen, idx = select_candidates(self._state.keypoints_m, candidates[i], self.config.candidate_gate_m)
            has = idx >= 0
            pts = np.where(has[:, None], chosen, P[i])
            vis = has | V[i]
            conf = np.where(has & ~V[i], 1.0, C[i])
            return pts, vis, conf

        p_prev, v_prev, c_prev = resolve(0)
        if initialize:
            self.initialize(p_prev, v_prev)
            steps[0] = 0

        def record(i: int, pts, vis, dm):
            st = self._state
            out_p[i], out_q[i], out_j[i] = self._p, matrix_to_quat_wxyz(self._R), self._q
            out_k[i] = st.keypoints_m
            obs = vis & self.model.keypoint_active
            resid[i] = (float(np.sqrt(((st.keypoints_m[obs] - pts[obs]) ** 2).sum(1).mean())) if obs.any()
                        else float("nan"))
            dmin[i] = dm
            margin[i] = limit_margin(self._q, *self.model.limits_rad.T, self.model.active_dof[6:])

        record(0, p_prev, v_prev, float(self._dist.distance_m.min()) if self._dist is not None else float("inf"))
        for i in range(1, n):
            p_next, v_next, c_next = resolve(i)
            gap = ts[i] - ts[i - 1]
            m = max(1, int(round(gap * self.config.rate_hz)))
            h = gap / m
            both = v_prev & v_next
            vel = np.where(both[:, None], (p_next - p_prev) / gap, 0.0)
            dm = float("inf")
            for j in range(1, m + 1):
                u = j / m
                last = j == m
                tgt = np.where(both[:, None], (1 - u) * p_prev + u * p_next, p_next if last else np.nan)
                vis = both | (v_next if last else False)
                w = np.where(vis, np.where(both, (1 - u) * c_prev + u * c_next, c_next), 0.0)
                w = np.where(vis, np.maximum(w, 1e-3), 0.0)
                info = self._advance(np.where(vis[:, None], tgt, 0.0), w, np.where(both[:, None], vel, 0.0), h)
                dm = min(dm, info.min_distance_m)
            steps[i] = m
            record(i, p_next, v_next, dm)
            p_prev, v_prev, c_prev = p_next, v_next, c_next
        return PoseTrack(ts, out_p, out_q, out_j, out_k, dmin, margin, steps, resid, self.model.dims,
                         self.model.body, {"rate_hz": self.config.rate_hz})

    @classmethod
    def from_keypoints(cls, targets_m: np.ndarray, visible: np.ndarray | None = None,
                       config: ClikConfig | None = None, fit_frames: int = 30,
                       dims: BodyDimensions | None = None) -> "ClikSolver":
        """A solver whose model is scaled to the subject: segment lengths fitted on the first
        ``fit_frames`` frames (e.g. the T-pose, :func:`fit_body_dimensions`) unless ``dims`` is given."""
        config = ClikConfig() if config is None else config
        if dims is None:
            P = np.asarray(targets_m, dtype=np.float64)[:fit_frames]
            V = None if visible is None else np.asarray(visible, bool)[:fit_frames]
            dims = fit_body_dimensions(P, V)
        return cls(HumanModel.build(dims, body=config.body), config)
