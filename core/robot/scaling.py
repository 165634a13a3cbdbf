"""Anthropometric scaling of a human motion to a robot (thesis Sec. 7.1, step 1-2 of Fig. 7.1).

The robot's segment lengths are measured on its zero pose through the key-point
correspondence; the root (waist) follows the human waist scaled by the ratio of leg lengths with
the ankle heights mapped onto each other; limb key-points are rebuilt segment by segment,
``r_child = r_parent + L_robot * unit(h_child - h_parent)``; key-points rigid on the robot's
trunk (hips, shoulders, head) are the robot's own zero-pose offsets turned by the human pelvis
and chest frames. The targets are then low-pass filtered (zero-phase Butterworth) and resampled
to the solver rate. :func:`scale_to_robot` returns :class:`ScaledTargets`.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..errors import ConfigError, RobotModelError
from ..keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES
from .correspondence import Correspondence
from .kinematics import RobotKinematics
from .model import RobotModel
from .source import SourceMotion

if TYPE_CHECKING:
    from .retarget import RobotRetargetConfig

__all__ = ["ScaledTargets", "scale_to_robot", "robot_reference"]

N_KP = len(KEYPOINT_NAMES)
_K = KEYPOINT_INDEX
_SIDES = ("left", "right")


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, 1e-9)


def _body_frames(left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations whose columns are forward (x), left (y), up (z) in the world."""
    y = _unit(left)
    z = _unit(up - np.sum(up * y, axis=-1, keepdims=True) * y)
    x = np.cross(y, z)
    return np.stack([x, y, z], axis=-1)


def _fill_gaps(P: np.ndarray, W: np.ndarray) -> np.ndarray:
    """Key-points with NaN / weight-0 frames filled by linear interpolation in time (held at the ends)."""
    out = P.copy()
    n = P.shape[0]
    t = np.arange(n)
    for k in range(P.shape[1]):
        ok = (W[:, k] > 0) & np.isfinite(P[:, k]).all(axis=1)
        if ok.all() or not ok.any():
            continue
        for c in range(3):
            out[:, k, c] = np.interp(t, t[ok], P[ok, k, c])
    return out


@dataclass(frozen=True, eq=False)
class ScaledTargets:
    """Robot-scaled, filtered, resampled key-point references (p_r of Sec. 7.1).

    times_s (N,); points_m (N, 14, 3) world targets; velocity_mps (N, 14, 3) their time
    derivative (feed-forward p_dot_r); weights (N, 14) in [0, 1]; R_world_root (N, 3, 3) the
    desired root orientation (human pelvis frame x the robot's own zero-pose root offset);
    stance (N, 2) bool (left, right); scale: the leg-length ratio robot / human;
    robot_lengths_m: the robot segment lengths used.
    """

    times_s: np.ndarray
    points_m: np.ndarray
    velocity_mps: np.ndarray
    weights: np.ndarray
    R_world_root: np.ndarray
    stance: np.ndarray
    scale: float
    robot_lengths_m: dict


def _lowpass(P: np.ndarray, fps: float, cutoff_hz: float) -> np.ndarray:
    if cutoff_hz <= 0 or cutoff_hz >= 0.5 * fps or P.shape[0] < 16:
        return P
    from scipy.signal import butter, filtfilt
    b, a = butter(2, cutoff_hz / (0.5 * fps))
    return filtfilt(b, a, P, axis=0, padlen=min(3 * max(len(a), len(b)), P.shape[0] - 1))


def _resample(x: np.ndarray, t_in: np.ndarray, t_out: np.ndarray) -> np.ndarray:
    """Linear interpolation of (N, ...) samples at ``t_in`` onto ``t_out`` (vectorised)."""
    i = np.clip(np.searchsorted(t_in, t_out, side="right") - 1, 0, len(t_in) - 2) if len(t_in) > 1 else \
        np.zeros(len(t_out), dtype=np.int64)
    if len(t_in) == 1:
        return np.repeat(x[:1], len(t_out), axis=0)
    u = np.clip((t_out - t_in[i]) / (t_in[i + 1] - t_in[i]), 0.0, 1.0)
    u = u.reshape((-1,) + (1,) * (x.ndim - 1))
    return (1.0 - u) * x[i] + u * x[i + 1]


def robot_reference(model: RobotModel, corr: Correspondence, kin: RobotKinematics):
    """Zero-pose robot key-points, body frame and foot sole points."""
    q0 = model.neutral_q()
    T0 = kin.fk(np.eye(4), q0)
    r0 = corr.points_world(T0[None])[0]
    left = (r0[_K["left_hip"]] - r0[_K["right_hip"]]) + (r0[_K["left_shoulder"]] - r0[_K["right_shoulder"]])
    left[2] = 0.0
    if np.linalg.norm(left) < 1e-6:
        raise RobotModelError(f"robot {model.name!r}: its left and right key-points coincide in the zero pose; "
                              "check the correspondence file")
    R_body = _body_frames(left[None], np.array([[0.0, 0.0, 1.0]]))[0]
    R_body_root = R_body.T @ T0[kin.root, :3, :3]
    soles = {}
    groups = model.rigid_groups()
    for side in _SIDES:
        ln = corr.links[_K[f"{side}_ankle"]]
        g = groups[ln]
        pts = []
        for lk_name in model.link_names:
            if groups[lk_name] != g:
                continue
            Tl = T0[model.link_index[lk_name]]
            for geo in model.link(lk_name).collisions or model.link(lk_name).visuals:
                pts.append((Tl @ geo.T_link_geom, geo.outline_points()))
        if not pts:
            raise RobotModelError(f"robot {model.name!r}: the foot link {ln!r} has no geometry, so its sole is "
                                  "unknown; give the foot a collision shape")
        W = np.vstack([v @ Tg[:3, :3].T + Tg[:3, 3] for Tg, v in pts])
        bottom = W[W[:, 2] < W[:, 2].min() + 0.01]
        pick = bottom[[np.argmin(bottom[:, 0]), np.argmax(bottom[:, 0]), np.argmin(bottom[:, 1]), np.argmax(bottom[:, 1])]]
        Ta = T0[model.link_index[ln]]
        soles[side] = (model.link_index[ln], (pick - Ta[:3, 3]) @ Ta[:3, :3])   # in the ankle link's frame
    sole_z = min(float((T0[soles[s][0], :3, :3] @ soles[s][1].T)[2].min() + T0[soles[s][0], 2, 3]) for s in _SIDES)
    return q0, T0, r0, R_body, R_body_root, soles, sole_z


def scale_to_robot(source: SourceMotion, model: RobotModel, corr: Correspondence, config: RobotRetargetConfig,
                   kin: RobotKinematics | None = None) -> ScaledTargets:
    """Sec. 7.1: scale the source to the robot, low-pass filter, resample to ``config.rate_hz``."""
    kin = RobotKinematics(model) if kin is None else kin
    q0, T0, r0, R_body0, R_body_root, soles, sole_z0 = robot_reference(model, corr, kin)
    r0 = r0 - np.array([0.0, 0.0, sole_z0])                  # zero pose standing on the floor
    H = _fill_gaps(np.asarray(source.points_m), source.weights)
    W = source.weights.copy()
    never = ~(W > 0).any(axis=0)
    if never[_K["waist"]]:
        raise ConfigError(f"{source.name}: the waist key-point is never observed, so the robot's root cannot "
                          "follow; use a source with the waist tracked")
    H = np.where(never[None, :, None], 0.0, H)
    H = _lowpass(H, source.fps, config.filter_hz)
    L = {}

    def seg(a, b, P):
        return np.linalg.norm(P[..., _K[b], :] - P[..., _K[a], :], axis=-1)

    legs_seen = not never[[_K[n] for n in ("left_hip", "left_knee", "left_ankle", "right_hip", "right_knee",
                                           "right_ankle")]].any()
    for side in _SIDES:
        for a, b in (("hip", "knee"), ("knee", "ankle"), ("shoulder", "elbow"), ("elbow", "wrist")):
            L[f"{side}_{a}_{b}"] = float(seg(f"{side}_{a}", f"{side}_{b}", r0))
    robot_leg = 0.5 * sum(L[f"{s}_hip_knee"] + L[f"{s}_knee_ankle"] for s in _SIDES)
    robot_ankle_h = 0.5 * (r0[_K["left_ankle"], 2] + r0[_K["right_ankle"], 2])
    if legs_seen:
        human_leg = float(np.median(0.5 * sum(seg(f"{s}_hip", f"{s}_knee", H) + seg(f"{s}_knee", f"{s}_ankle", H)
                                              for s in _SIDES)))
        human_ankle_h = float(np.percentile(np.minimum(H[:, _K["left_ankle"], 2], H[:, _K["right_ankle"], 2]), 5))
    else:  # upper body only: trunk height ratio (waist to shoulder centre)
        sh_h = 0.5 * (H[:, _K["left_shoulder"]] + H[:, _K["right_shoulder"]])
        human_trunk = float(np.median(np.linalg.norm(sh_h - H[:, _K["waist"]], axis=1)))
        robot_trunk = float(np.linalg.norm(0.5 * (r0[_K["left_shoulder"]] + r0[_K["right_shoulder"]]) - r0[_K["waist"]]))
        human_leg, robot_leg = human_trunk, robot_trunk
        human_ankle_h = float(np.median(H[:, _K["waist"], 2])) - robot_ankle_h * 0  # waist height maps to waist height
    s = robot_leg / max(human_leg, 1e-6)
    # trunk frames of the human: pelvis (hips) and chest (shoulders); left axis, up axis
    lh = H[:, _K["left_hip"]] - H[:, _K["right_hip"]]
    ls = H[:, _K["left_shoulder"]] - H[:, _K["right_shoulder"]]
    shc = 0.5 * (H[:, _K["left_shoulder"]] + H[:, _K["right_shoulder"]])
    up_trunk = shc - H[:, _K["waist"]]
    if not legs_seen:
        lh = ls
    pelvis_left = lh + 0.25 * ls
    pelvis_left[:, 2] = 0.0                                   # the heading: a horizontal pelvis frame ...
    R_pelvis_h = _body_frames(pelvis_left, np.broadcast_to([0.0, 0.0, 1.0], lh.shape))
    R_pelvis_tilt = _body_frames(lh, up_trunk)                 # ... and the tilted one for the hips
    R_chest = _body_frames(ls, up_trunk)
    # zero-pose trunk offsets of the robot in its own pelvis and chest frames (built like the human's)
    up0 = 0.5 * (r0[_K["left_shoulder"]] + r0[_K["right_shoulder"]]) - r0[_K["waist"]]
    R_pelvis0 = _body_frames((r0[_K["left_hip"]] - r0[_K["right_hip"]])[None], up0[None])[0]
    R_chest0 = _body_frames((r0[_K["left_shoulder"]] - r0[_K["right_shoulder"]])[None], up0[None])[0]
    off_pelvis = (r0 - r0[_K["waist"]]) @ R_pelvis0
    off_chest = (r0 - r0[_K["waist"]]) @ R_chest0
    out = np.empty_like(H)
    waist = H[:, _K["waist"]].copy()
    if legs_seen:
        waist_xy = s * waist[:, :2]
        waist_z = robot_ankle_h + s * (waist[:, 2] - human_ankle_h)
    else:
        waist_xy = waist[:, :2]
        waist_z = r0[_K["waist"], 2] + (waist[:, 2] - np.median(waist[:, 2]))
    out[:, _K["waist"]] = np.c_[waist_xy, waist_z]
    for side in _SIDES:
        out[:, _K[f"{side}_hip"]] = out[:, _K["waist"]] + np.einsum("nij,j->ni", R_pelvis_tilt, off_pelvis[_K[f"{side}_hip"]])
        out[:, _K[f"{side}_shoulder"]] = out[:, _K["waist"]] + np.einsum("nij,j->ni", R_chest,
                                                                        off_chest[_K[f"{side}_shoulder"]])
        for a, b in (("hip", "knee"), ("knee", "ankle"), ("shoulder", "elbow"), ("elbow", "wrist")):
            pa, pb = _K[f"{side}_{a}"], _K[f"{side}_{b}"]
            out[:, pb] = out[:, pa] + L[f"{side}_{a}_{b}"] * _unit(H[:, pb] - H[:, pa])
    out[:, _K["head"]] = out[:, _K["waist"]] + np.einsum("nij,j->ni", R_chest, off_chest[_K["head"]])
    if legs_seen:
        # the rebuilt legs decide the height: the lower ankle stands as high above the floor as the
        # human's (scaled), so the robot's trunk-to-hip proportions do not lift or sink the feet
        ank = [_K["left_ankle"], _K["right_ankle"]]
        want = robot_ankle_h + s * (np.min(H[:, ank, 2], axis=1) - human_ankle_h)
        out[:, :, 2] += (np.maximum(want, robot_ankle_h) - np.min(out[:, ank, 2], axis=1))[:, None]
    # resample to the solver rate (Sec. 7.1: up-sampled to 100 Hz)
    t_in = source.times_s
    n_out = int(math.floor(source.duration_s * config.rate_hz + 1e-9)) + 1
    t_out = np.arange(n_out) / config.rate_hz
    P = _resample(out, t_in, t_out)
    Wr = _resample(np.where(never[None], 0.0, np.clip(W, 0, 1)), t_in, t_out)
    Wr = np.where(never[None], 0.0, np.maximum(Wr, np.where(Wr > 0, 1e-3, 0.0)))
    V = np.gradient(P, 1.0 / config.rate_hz, axis=0) if n_out > 1 else np.zeros_like(P)
    # desired root orientation: the human's horizontal pelvis frame times the robot's own root offset
    Rq = _resample(R_pelvis_h.reshape(-1, 9), t_in, t_out).reshape(-1, 3, 3)
    u, _, vt = np.linalg.svd(Rq)
    Rr = (u @ vt) @ R_body_root
    # stance: the ankle target near its standing height and slow (Sec. 7.1 leaves feet to the robot)
    stance = np.zeros((n_out, 2), dtype=bool)
    for f, side in enumerate(_SIDES):
        k = _K[f"{side}_ankle"]
        if Wr[:, k].max() <= 0:
            stance[:, f] = True                                   # an untracked leg stands
            continue
        low = P[:, k, 2] < r0[k, 2] + config.stance_height_m
        slow = np.linalg.norm(V[:, k, :2], axis=1) < config.stance_speed_mps
        stance[:, f] = low & slow
        # drop flickers shorter than 0.1 s (both ways)
        m = max(1, int(round(0.1 * config.rate_hz)))
        for val in (True, False):
            x = stance[:, f]
            i = 0
            while i < n_out:
                j = i
                while j < n_out and x[j] == x[i]:
                    j += 1
                if x[i] == val and j - i < m and i > 0 and j < n_out:
                    x[i:j] = not val
                i = j
    if not config.feet:
        stance[:] = False
    L["leg_scale"] = s
    return ScaledTargets(t_out, P, V, Wr, Rr, stance, float(s), L)
