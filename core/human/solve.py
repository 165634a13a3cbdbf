"""Key-point track -> model poses: the C-CLIK stage of ``depth-mocap track`` (thesis Fig. 4.1).

:func:`solve_keypoints` is the entry point: a generator that yields :class:`Progress` ("solve",
frames done, total) and returns a :class:`SolveResult`. Per input frame it

1. scales the model to the subject once (:func:`choose_dimensions`, 'auto'): with the
   detector's T-pose calibration (``track.diagnostics["calibration"]``, thesis Sec. 5.2) the
   limb lengths and the shoulder / hip widths come from it and the trunk lengths (waist ->
   shoulders, shoulders -> head, waist -> hips) from the observed key-points of the whole clip
   (:func:`fit_body_dimensions`, medians over frames), because the calibration's torso and head
   are silhouette measures, not distances between key-points (measured on the sample clip:
   4.1 cm median model error this way and with the key-point fit alone, 4.5 cm with the
   calibration alone); without a calibration, the key-point fit; else the anthropometric model
   at the subject's height;
2. initialises on the first frame with enough observed key-points (the waist, both shoulders
   and at least ``min_init_keypoints`` in all); a T-pose is not required: the static solve starts
   from several arm / leg configurations and keeps the one that explains the key-points best
   (the thesis initialises from a T-pose, Sec. 4.5, which is one of the starts);
3. runs the solver at ``ClikConfig.rate_hz`` between frames, the observations resampled to it
   (linear interpolation of key-points seen in both frames, their velocity as the feed-forward
   term p_dot_d of Eq. 4.2) with per-key-point gains from the detection confidence (Sec. 4.3);
   The feed-forward velocity is capped (``max_target_speed_mps``) and an observation that is
   far from the model's prediction while the key-point was also seen in the previous frame is
   down-weighted (a Cauchy weight, ``outlier_scale_m``): detection jumps are pulled in at the
   feedback speed cap instead of being followed in one frame;
4. key-points not observed: for up to ``extrapolate_s`` after they were last seen their target
   moves on with their last velocity at a fading weight; after that they are predicted by the
   model itself (Fig. 4.1 path 1: the joints that move only them keep still, and relax to the
   rest pose once they have been lost for ``ClikConfig.relax_after_s``). ``detector_predictions``
   also feeds the detector's own predictions (points with ``visible`` False) at their low
   confidence (off by default: measured worse on the walk clip, 6.2 against 5.8 cm).

Poses before the initialisation frame hold the initial pose and are flagged ``pose_valid =
False``; so are frames that come after ``max_unobserved_s`` without any observation.
"""
from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..errors import ConfigError
from ..keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES, FrameKeypoints, KeypointTrack
from ..progress import Progress
from ..kin.limits import limit_margin
from .clik import ClikConfig, ClikSolver
from .track import PoseTrack
from .model import BODY_MODES, JOINT_DOF_NAMES, N_JOINTS, BodyDimensions, HumanModel, fit_body_dimensions

__all__ = ["SolveConfig", "SolveResult", "solve_keypoints", "choose_dimensions", "dimensions_from_calibration",
           "initialise_multistart", "DIMS_SOURCES"]

N_KP = len(KEYPOINT_NAMES)
DIMS_SOURCES = ("auto", "calibration", "keypoints", "height")
_CALIBRATED = ("upper_arm_m", "forearm_m", "hand_m", "thigh_m", "shin_m", "shoulder_width_m", "hip_width_m")
_K = KEYPOINT_INDEX


@dataclass(frozen=True)
class SolveConfig:
    """Settings of :func:`solve_keypoints`.

    clik: the solver (rate, gains, limits, collision); its ``body`` is replaced by the track's
    body mode unless ``body`` is given here. dims: explicit body dimensions (then ``dims_source``
    is ignored); dims_source: 'auto' (calibration limbs + key-point trunk, else key-points, else
    height; module notes), 'calibration',
    'keypoints' or 'height'; height_m: the subject's stature for 'height' (default: the
    calibration's, else 1.75 m). extrapolate_s / extrapolate_weight: velocity extrapolation of a
    lost key-point (seconds, weight factor at the moment it is lost, fading to 0);
    max_extrapolation_speed_mps caps that velocity; max_target_speed_mps caps the feed-forward
    velocity p_dot_d of the resampled observations (a key-point that jumps between two frames is a
    detection outlier: the model follows it at the feedback speed cap, not in one frame);
    outlier_scale_m: the weight of an observation of a key-point that was also observed in the
    previous frame is divided by 1 + (d / outlier_scale_m)^2, d its distance from the model's
    prediction (a Cauchy weight against detection jumps; 0 = off; a reappearing key-point is
    expected to be far and keeps its weight). detector_predictions: also track the
    detector's predicted (not observed) points, weighted by their confidence times
    ``prediction_weight``. min_init_keypoints: observed key-points needed to initialise.
    max_unobserved_s: after this long without any observed key-point, poses are flagged invalid.
    """

    clik: ClikConfig = field(default_factory=ClikConfig)
    body: str | None = None
    dims: BodyDimensions | None = None
    dims_source: str = "auto"
    height_m: float | None = None
    extrapolate_s: float = 0.2
    extrapolate_weight: float = 0.5
    max_extrapolation_speed_mps: float = 3.0
    max_target_speed_mps: float = 3.0
    outlier_scale_m: float = 0.25
    detector_predictions: bool = False
    prediction_weight: float = 1.0
    min_init_keypoints: int = 6
    max_unobserved_s: float = 1.0

    def __post_init__(self) -> None:
        if not isinstance(self.clik, ClikConfig):
            raise ConfigError(f"SolveConfig.clik must be a ClikConfig, got {type(self.clik).__name__}")
        if self.body is not None and self.body not in BODY_MODES:
            raise ConfigError(f"SolveConfig.body must be one of {BODY_MODES} or None, got {self.body!r}")
        if self.dims is not None and not isinstance(self.dims, BodyDimensions):
            raise ConfigError(f"SolveConfig.dims must be a BodyDimensions or None, got {type(self.dims).__name__}")
        if self.dims_source not in DIMS_SOURCES:
            raise ConfigError(f"SolveConfig.dims_source must be one of {DIMS_SOURCES}, got {self.dims_source!r}")
        if self.height_m is not None and not (isinstance(self.height_m, (int, float)) and 0.8 <= self.height_m <= 2.5):
            raise ConfigError(f"SolveConfig.height_m must be a stature of 0.8-2.5 m, got {self.height_m!r}")
        for f in fields(self):
            if f.name in ("extrapolate_s", "extrapolate_weight", "max_extrapolation_speed_mps", "max_target_speed_mps",
                          "outlier_scale_m",
                          "prediction_weight",
                          "max_unobserved_s"):
                v = getattr(self, f.name)
                if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                    raise ConfigError(f"SolveConfig.{f.name} must be a non-negative number, got {v!r}")
        if not all(0.0 <= getattr(self, n) <= 1.0 for n in ("extrapolate_weight", "prediction_weight")):
            raise ConfigError("SolveConfig.extrapolate_weight and prediction_weight must lie in [0, 1]")
        if not isinstance(self.min_init_keypoints, int) or not 3 <= self.min_init_keypoints <= N_KP:
            raise ConfigError(f"SolveConfig.min_init_keypoints must be an int in 3-14, got {self.min_init_keypoints!r}")
        if not isinstance(self.detector_predictions, bool):
            raise ConfigError("SolveConfig.detector_predictions must be True or False")


@dataclass(frozen=True, eq=False)
class SolveResult:
    """Poses of a key-point track (camera frame, like the key-points).

    poses: :class:`PoseTrack` (one pose per input frame); model: the scaled :class:`HumanModel`;
    dims_source: where the segment lengths came from ('given', 'calibration+keypoints',
    'calibration', 'keypoints', 'height'); start_frame: the initialisation frame; pose_valid: (N,) bool; observed: (N, 14)
    bool and confidence: (N, 14) what the detector observed; init_residual_m: RMS key-point error
    after the initialisation; seconds: wall time of the solve (tracking_seconds: without the
    dimension fit and the initialisation); steps: solver steps run while tracking.
    """

    poses: PoseTrack
    model: HumanModel
    dims_source: str
    start_frame: int
    pose_valid: np.ndarray
    observed: np.ndarray
    confidence: np.ndarray
    init_residual_m: float
    seconds: float
    steps: int
    notes: tuple[str, ...] = ()
    tracking_seconds: float = float("nan")

    def __len__(self) -> int:
        return len(self.poses)

    @property
    def keypoints_m(self) -> np.ndarray:
        """(N, 14, 3) model key-points, NaN where the pose is not valid (or the key-point is not
        part of the body mode)."""
        k = np.array(self.poses.keypoints_m, dtype=np.float64)
        k[~self.pose_valid] = np.nan
        k[:, ~self.model.keypoint_active] = np.nan
        return k

    def model_track(self, track: KeypointTrack) -> KeypointTrack:
        """``track`` with ``points`` replaced by the model's key-points (``visible`` and
        ``confidence`` still say what the detector observed; ``source`` 'model')."""
        K = self.keypoints_m
        frames = []
        for i, f in enumerate(track.frames):
            has = np.isfinite(K[i]).all(1)
            frames.append(FrameKeypoints(f.index, f.time_s, K[i], f.visible & has, np.where(has, f.confidence, 0.0),
                                         tuple("model" if h else "none" for h in has), f.person_found, {}))
        diag = dict(track.diagnostics)
        diag["solve"] = self.summary_dict()
        return replace(track, frames=tuple(frames), diagnostics=diag)

    def summary_dict(self) -> dict:
        r = self.poses.residual_m[self.pose_valid]
        r = r[np.isfinite(r)]
        d = self.poses.min_distance_m[self.pose_valid]
        return {"dims_source": self.dims_source, "start_frame": int(self.start_frame),
                "valid_frames": int(self.pose_valid.sum()), "frames": len(self),
                "residual_median_m": float(np.median(r)) if r.size else float("nan"),
                "residual_p90_m": float(np.percentile(r, 90)) if r.size else float("nan"),
                "min_distance_m": float(d.min()) if d.size else float("inf"),
                "steps": int(self.steps), "seconds": float(self.seconds),
                "tracking_seconds": float(self.tracking_seconds), "rate_hz": self.poses.diagnostics["rate_hz"]}

    def to_track(self, method: str = "features", dense=None, undistortion_json: str = "null",
                 calibration: dict | None = None) -> PoseTrack:
        """The whole-clip :class:`PoseTrack` (what ``poses.npz`` holds): the solver's poses with the
        validity, the observations, the model key-points (NaN where there is no pose or outside the
        body mode); ``method`` that made it, the dense methods' per-frame ``dense`` diagnostics, the
        lens report (json) and the detector's measure of the subject (``calibration``, a dict)."""
        track = replace(
            self.poses, keypoints_m=self.keypoints_m, dims=self.model.dims, body=self.model.body,
            pose_valid=self.pose_valid, observed=self.observed, confidence=self.confidence, method=method,
            start_frame=self.start_frame, dims_source=self.dims_source, undistortion_json=undistortion_json,
            calibration_json=json.dumps(calibration, sort_keys=True), dense=dense)
        track.use_model(self.model)
        return track


# -- body dimensions ------------------------------------------------------------------------------
def dimensions_from_calibration(cal: dict) -> BodyDimensions:
    """Model dimensions from the detector's :class:`~depth_mocap.core.detect.BodyCalibration`
    (``as_dict()``): lengths map one to one, except torso = shoulder line -> waist less the
    shoulder drop, hip drop = waist -> hip line, head = shoulder joints -> head centre (shoulder
    drop + neck + half the head's height); radii follow the stature implied by the lengths."""
    try:
        g = {k: float(cal[k]) for k in ("upper_arm_m", "forearm_m", "hand_m", "thigh_m", "shin_m",
                                        "shoulder_width_m", "hip_width_m", "torso_height_m", "shoulder_drop_m",
                                        "waist_to_hip_m", "neck_m", "head_half_height_m")}
    except (KeyError, TypeError, ValueError) as exc:
        raise ConfigError(f"the detector's calibration lacks a usable length ({exc}); "
                          "solve with dims_source='keypoints' or 'height'") from None
    return BodyDimensions.from_lengths(
        upper_arm_m=g["upper_arm_m"], forearm_m=g["forearm_m"], hand_m=g["hand_m"], thigh_m=g["thigh_m"],
        shin_m=g["shin_m"], shoulder_width_m=g["shoulder_width_m"], hip_width_m=g["hip_width_m"],
        hip_drop_m=g["waist_to_hip_m"], torso_m=g["torso_height_m"] - g["shoulder_drop_m"],
        head_m=g["shoulder_drop_m"] + g["neck_m"] + g["head_half_height_m"])


def choose_dimensions(track: KeypointTrack, config: SolveConfig) -> tuple[BodyDimensions, str, list[str]]:
    """(dims, source, notes): see the module notes, step 1."""
    notes: list[str] = []
    if config.dims is not None:
        return config.dims, "given", notes
    cal = track.diagnostics.get("calibration") if isinstance(track.diagnostics, dict) else None
    src = config.dims_source
    has_cal = bool(cal) and cal.get("source") == "tpose"
    if src == "auto" and has_cal:
        # limbs and widths from the calibration; the trunk lengths from the key-points, since the
        # calibration's torso / head are silhouette measures, not distances between key-points
        try:
            c = dimensions_from_calibration(cal)
            try:
                fit = fit_body_dimensions(track.points(), track.visible())
            except ConfigError as exc:
                notes.append(f"trunk lengths from the calibration: {exc}")
                return c, "calibration", notes
            keep = {n: getattr(c, n) for n in _CALIBRATED}
            keep.update({n: getattr(fit, n) for n in ("torso_m", "head_m", "hip_drop_m")})
            return BodyDimensions.from_lengths(**keep), "calibration+keypoints", notes
        except ConfigError as exc:
            notes.append(f"calibration not used: {exc}")
    if src == "auto":
        try:
            return fit_body_dimensions(track.points(), track.visible()), "keypoints", notes
        except ConfigError as exc:
            notes.append(f"key-point fit not used: {exc}")
    if src == "calibration":
        if not has_cal:
            raise ConfigError("the key-point track holds no T-pose calibration (track.diagnostics['calibration']); "
                              "solve with dims_source='keypoints' or 'height'")
        return dimensions_from_calibration(cal), "calibration", notes
    if src == "keypoints":
        return fit_body_dimensions(track.points(), track.visible()), "keypoints", notes
    h = config.height_m
    if h is None and cal and cal.get("height_m"):
        h = float(cal["height_m"])
    return BodyDimensions.from_height(1.75 if h is None else h), "height", notes


# -- initialisation ------------------------------------------------------------------------------
def _init_frame(V: np.ndarray, active: np.ndarray, min_kp: int) -> int:
    need = [_K["waist"], _K["left_shoulder"], _K["right_shoulder"]]
    ok = V[:, need].all(1) & ((V & active).sum(1) >= min(min_kp, int(active.sum())))
    if not ok.any():
        ok = (V & active).sum(1) >= 3
    if not ok.any():
        raise ConfigError("no frame of the key-point track observes the waist and both shoulders (or any three "
                          "key-points); nothing to fit the model to. Check the detection (the overlays that "
                          "tracking writes into debug_dir)", setting="debug_dir")
    return int(np.argmax(ok))


def _start_configurations(model: HumanModel) -> list[np.ndarray]:
    """Joint configurations the static solve starts from: the rest pose, the T-pose (arms out),
    arms forward, and arms raised, each with legs straight (clamped to the limits)."""
    idx = {n: i for i, n in enumerate(JOINT_DOF_NAMES)}
    out = []
    for abd, flex, elbow in ((0.0, 0.0, 0.0), (90.0, 0.0, 0.0), (10.0, 80.0, 30.0), (150.0, 0.0, 20.0),
                             (20.0, 20.0, 100.0)):
        q = np.zeros(N_JOINTS)
        for s in ("left", "right"):
            q[idx[f"{s}_shoulder_abduction"]] = math.radians(abd)
            q[idx[f"{s}_shoulder_flexion"]] = math.radians(flex)
            q[idx[f"{s}_elbow_flexion"]] = math.radians(elbow)
        out.append(model.clamp_joints(q))
    return out


def initialise_multistart(solver: ClikSolver, targets: np.ndarray, weights: np.ndarray) -> float:
    """Multi-start static solve on one frame (the starts of :func:`_start_configurations`, the root
    placed on the waist / shoulders or on whatever key-points are seen); leaves the best pose in
    ``solver``; returns its RMS key-point error (m). ``weights`` (14,): > 0 where observed."""
    best = None
    vis = weights > 0
    for q0 in _start_configurations(solver.model):
        solver.initialize(np.where(vis[:, None], targets, np.nan), vis, q0)   # root from waist / shoulders
        k = solver.keypoints_m
        m = vis & solver.model.keypoint_active
        rms = float(np.sqrt(((k[m] - targets[m]) ** 2).sum(1).mean()))
        if best is None or rms < best[0] - 1e-4:
            best = (rms, solver.pose)
    solver.reset(best[1])
    return best[0]


# -- the solve ----------------------------------------------------------------------------------
def _extrapolate_lost(tgt, w, vel, act, last_p, last_v, last_t, last_w, t_now: float, cfg: "SolveConfig"):
    """Velocity extrapolation of the key-points lost for less than ``extrapolate_s``: their targets
    ``tgt`` (14, 3) and weights ``w`` (14,) set in place from the last observed position and
    velocity, the weight fading over ``extrapolate_s``; returns the target velocities (14, 3)."""
    lost = (w == 0) & act & np.isfinite(last_t) & (t_now - last_t <= cfg.extrapolate_s) & (cfg.extrapolate_s > 0)
    if not lost.any():
        return vel
    el = (t_now - last_t[lost])
    tgt[lost] = last_p[lost] + last_v[lost] * el[:, None]
    w[lost] = last_w[lost] * cfg.extrapolate_weight * (1.0 - el / cfg.extrapolate_s)
    v = vel.copy()
    v[lost] = last_v[lost]
    return v


def _observe(last_p, last_v, last_t, last_w, P_i, V_i, C_i, t: float, max_speed_mps: float) -> None:
    """The extrapolation state (last position (14, 3), velocity (14, 3), time (14,), confidence
    (14,)) updated in place with the key-points ``V_i`` observed at time ``t``: the velocity from
    the last observation if it is recent (0.5 s), capped at ``max_speed_mps``."""
    seen = V_i
    dtp = np.maximum(t - last_t[seen], 1e-6)
    vnew = np.where(np.isfinite(last_p[seen]) & (t - last_t[seen] < 0.5)[:, None],
                    (P_i[seen] - np.nan_to_num(last_p[seen])) / dtp[:, None], 0.0)
    sp = np.linalg.norm(vnew, axis=1, keepdims=True)
    vnew *= np.minimum(1.0, max_speed_mps / np.maximum(sp, 1e-12))
    last_v[seen] = vnew
    last_p[seen] = P_i[seen]
    last_t[seen] = t
    last_w[seen] = C_i[seen]


def solve_keypoints(track: KeypointTrack, config: SolveConfig | None = None):
    """Fit the human model to every frame of ``track`` (module notes). A generator: yields
    :class:`Progress` ("solve", frames done, total), returns a :class:`SolveResult`."""
    cfg = SolveConfig() if config is None else config
    if not isinstance(cfg, SolveConfig):
        raise ConfigError(f"config must be a SolveConfig, got {type(cfg).__name__}")
    if not isinstance(track, KeypointTrack):
        raise ConfigError(f"track must be a KeypointTrack, got {type(track).__name__}")
    n = len(track.frames)
    if n == 0:
        raise ConfigError("the key-point track has no frames")
    t0 = time.perf_counter()
    body = cfg.body or (track.body if track.body in BODY_MODES else "full")
    clik = cfg.clik if cfg.clik.body == body else replace(cfg.clik, body=body)
    dims, dims_source, notes = choose_dimensions(track, cfg)
    model = HumanModel.build(dims, body=body)
    solver = ClikSolver(model, clik)
    ts = np.array([f.time_s for f in track.frames], dtype=np.float64)
    if not np.all(np.isfinite(ts)) or np.any(np.diff(ts) <= 0):
        raise ConfigError("the key-point track's frame times must be finite and strictly increasing")
    P, V, C = track.points(), track.visible(), track.confidence()
    act = model.keypoint_active
    V = V & np.isfinite(P).all(2) & act
    C = np.where(V, np.clip(np.nan_to_num(C), 1e-3, 1.0), 0.0)
    if cfg.detector_predictions:    # the detector's own predictions, as weak observations
        pred = ~V & np.isfinite(P).all(2) & act
        Wd = np.where(V, C, np.where(pred, np.clip(np.nan_to_num(track.confidence()), 0, 1) * cfg.prediction_weight, 0))
    else:
        Wd = C
    T = np.where((Wd > 0)[:, :, None], P, np.nan)
    T0 = np.nan_to_num(T)                                   # the same with zeros (weights 0 there)

    start = _init_frame(V, act, cfg.min_init_keypoints)
    init_rms = initialise_multistart(solver, np.nan_to_num(T[start]), Wd[start])
    out_p, out_q, out_j = np.empty((n, 3)), np.empty((n, 4)), np.empty((n, N_JOINTS))
    out_k = np.empty((n, N_KP, 3))
    dmin, margin, resid = np.full(n, np.inf), np.empty(n), np.full(n, np.nan)
    steps = np.zeros(n, dtype=np.int64)
    valid = np.zeros(n, dtype=bool)

    def record(i: int, dm: float) -> None:
        pose = solver.pose
        out_p[i], out_q[i], out_j[i] = pose.root_pos_m, pose.root_quat_wxyz, pose.joint_angles_rad
        k = solver.keypoints_m
        out_k[i] = k
        obs = V[i]
        if obs.any():
            resid[i] = float(np.sqrt(((k[obs] - P[i, obs]) ** 2).sum(1).mean()))
        dmin[i] = dm
        margin[i] = limit_margin(pose.joint_angles_rad, *model.limits_rad.T, model.active_dof[6:])

    d0 = solver._dist.distance_m.min() if solver._dist is not None else float("inf")
    for i in range(start + 1):
        record(i, float(d0))
    valid[start] = True
    # extrapolation state per key-point: last observed position, its velocity, time
    last_p = np.where(V[start][:, None], P[start], np.nan)
    last_v = np.zeros((N_KP, 3))
    last_t = np.where(V[start], ts[start], -np.inf)
    last_w = np.where(V[start], C[start], 0.0)
    last_any = ts[start]
    w_prev = Wd[start]
    rate = clik.rate_hz
    total_steps = 0
    t_track = time.perf_counter()
    yield Progress("solve", start + 1, n)
    for i in range(start + 1, n):
        a, b = ts[i - 1], ts[i]
        gap = b - a
        m = max(1, int(round(gap * rate)))
        h = gap / m
        both = (Wd[i - 1] > 0) & (Wd[i] > 0)
        vel = np.where(both[:, None], (T0[i] - T0[i - 1]) / gap, 0.0)
        sp = np.linalg.norm(vel, axis=1, keepdims=True)   # an observation that jumps is an outlier, not a motion
        vel *= np.minimum(1.0, cfg.max_target_speed_mps / np.maximum(sp, 1e-12))
        if cfg.outlier_scale_m > 0:   # Cauchy weight of the new observations against the prediction
            d_new = np.linalg.norm(T0[i] - solver.keypoints_m, axis=1)
            w_next = np.where(Wd[i - 1] > 0, Wd[i] / (1.0 + (d_new / cfg.outlier_scale_m) ** 2), Wd[i])  # not on reappearance
        else:
            w_next = Wd[i]
        dm = float("inf")
        for j in range(1, m + 1):
            u = j / m
            t_now = a + u * gap
            last = j == m
            tgt = np.where(both[:, None], (1 - u) * T0[i - 1] + u * T0[i], 0.0)
            w = np.where(both, (1 - u) * w_prev + u * w_next, 0.0)
            if last:        # seen only now: counts from this frame on
                new = (Wd[i] > 0) & ~both
                tgt[new], w[new] = T[i, new], w_next[new]
            v = _extrapolate_lost(tgt, w, vel, act, last_p, last_v, last_t, last_w, t_now, cfg)
            solver.step(tgt, np.clip(w, 0.0, 1.0), v, dt=h)
            dm = min(dm, solver.last_step.min_distance_m)
        steps[i] = m
        total_steps += m
        if V[i].any():    # the extrapolation state takes this frame's observations
            last_any = b
            _observe(last_p, last_v, last_t, last_w, P[i], V[i], C[i], b, cfg.max_extrapolation_speed_mps)
        w_prev = w_next
        record(i, dm)
        valid[i] = b - last_any <= cfg.max_unobserved_s
        if (i + 1) % 10 == 0 or i == n - 1:
            yield Progress("solve", i + 1, n)
    poses = PoseTrack(ts, out_p, out_q, out_j, out_k, dmin, margin, steps, resid, dims, body,
                      {"rate_hz": rate, "fps": float(track.fps)})
    t_end = time.perf_counter()
    return SolveResult(poses, model, dims_source, start, valid, V, np.where(V, C, 0.0), init_rms,
                       t_end - t0, total_steps, tuple(notes), t_end - t_track)
