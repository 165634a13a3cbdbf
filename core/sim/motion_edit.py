"""Editing a mocap clip's limb: :func:`edit_limb` bends an arm or a leg so that its end reaches a
target (two-link inverse kinematics in the source skeleton, with a pole for the elbow or knee),
blended in and out by a weight per frame; the scenarios of :mod:`.scenarios` make their
situations (an arm behind the back, hands on the hips) with it.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..errors import ConfigError
from ..kin.so3 import matrix_to_quat_wxyz, quat_wxyz_continuous, quat_wxyz_slerp, quat_wxyz_to_matrix
from ..motion import STANDARD_INDEX, MotionClip, forward_kinematics, standard_positions

__all__ = ["edit_limb"]

_J = STANDARD_INDEX


def _rotations_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 3, 3) smallest rotations taking the directions of a (N, 3) to those of b (N, 3)."""
    a = a / np.linalg.norm(a, axis=1, keepdims=True)
    b = b / np.linalg.norm(b, axis=1, keepdims=True)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=1)
    K = np.zeros((len(a), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -v[:, 2], v[:, 1], -v[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = v[:, 2], -v[:, 1], v[:, 0]
    if np.any(c < -1.0 + 1e-6):
        raise ConfigError("edit_limb: a bone would have to turn by half a turn; choose a nearer target")
    return np.eye(3) + K + K @ K / (1.0 + c)[:, None, None]


def _fk(clip: MotionClip, R_local: np.ndarray):
    W, starts, ends = forward_kinematics(clip.skeleton, R_local, clip.root_position_m, clip.joint_translation_m)
    return W, starts, standard_positions(clip.skeleton, starts, ends)


def _pivot(clip: MotionClip, std_name: str) -> int:
    kind, j, _ = clip.skeleton.standard_points[_J[std_name]]
    if kind != 0:
        raise ConfigError(f"edit_limb: {std_name} is not a source joint of {clip.name!r}; cannot turn it")
    return j


def edit_limb(clip: MotionClip, limb: str, target_m: np.ndarray, pole_m: np.ndarray,
              weight: np.ndarray) -> MotionClip:
    """Move one limb's end towards per-frame targets by re-aiming its two upper joints.

    limb: ``"left_arm"``, ``"right_arm"``, ``"left_leg"`` or ``"right_leg"``. target_m (N, 3):
    wanted wrist / ankle positions (world, metres; clamped to the limb's reach); pole_m (N, 3):
    direction (world) the elbow / knee should bend towards; weight (N,) in [0, 1]: 0 keeps the
    take, 1 reaches the target, between slerps the two joints' local rotations. Two-bone IK
    (law of cosines) places the middle joint; the shoulder (hip) and then the elbow (knee) local
    rotations are turned by the smallest rotations that aim the bones there; forward kinematics
    recomputes every joint. Needs the clip's skeleton (any :func:`load_motion` clip has one).
    """
    if clip.skeleton is None:
        raise ConfigError(f"edit_limb: clip {clip.name!r} has no skeleton; load it with load_motion()")
    names = {"left_arm": ("left_shoulder", "left_elbow", "left_wrist"),
             "right_arm": ("right_shoulder", "right_elbow", "right_wrist"),
             "left_leg": ("left_hip", "left_knee", "left_ankle"),
             "right_leg": ("right_hip", "right_knee", "right_ankle")}
    if limb not in names:
        raise ConfigError(f"edit_limb: limb {limb!r} is unknown; choose one of {', '.join(names)}")
    top, mid, end = names[limb]
    n = clip.n_frames
    T = np.broadcast_to(np.asarray(target_m, dtype=np.float64), (n, 3))
    pole = np.broadcast_to(np.asarray(pole_m, dtype=np.float64), (n, 3))
    w = np.clip(np.broadcast_to(np.asarray(weight, dtype=np.float64), (n,)), 0.0, 1.0)
    parents = clip.skeleton.parents
    j_top, j_mid = _pivot(clip, top), _pivot(clip, mid)
    q0 = np.array(clip.local_quat_wxyz)
    R = quat_wxyz_to_matrix(q0)
    W, _, S = _fk(clip, R)
    A, B, C = S[:, _J[top]], S[:, _J[mid]], S[:, _J[end]]
    a = np.linalg.norm(B - A, axis=1)
    b = np.linalg.norm(C - B, axis=1)
    d = T - A
    dist = np.clip(np.linalg.norm(d, axis=1), np.abs(a - b) + 1e-3, a + b - 1e-3)
    u = d / np.maximum(np.linalg.norm(d, axis=1, keepdims=True), 1e-9)
    nrm = pole - np.sum(pole * u, axis=1, keepdims=True) * u
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-9)
    cos_al = np.clip((a * a + dist * dist - b * b) / (2 * a * dist), -1.0, 1.0)
    B_t = A + a[:, None] * (cos_al[:, None] * u + np.sqrt(1 - cos_al ** 2)[:, None] * nrm)
    C_t = A + dist[:, None] * u

    def aim(R, W, j, bone_from, bone_to_now, bone_to_target):
        Rd = _rotations_between(bone_to_now - bone_from, bone_to_target - bone_from)
        p = parents[j]
        W_p = np.broadcast_to(clip.skeleton.R_world_source, W[:, j].shape) if p < 0 else W[:, p]
        R = R.copy()
        R[:, j] = np.swapaxes(W_p, 1, 2) @ Rd @ W[:, j]
        return R

    R1 = aim(R, W, j_top, A, B, B_t)
    W1, _, S1 = _fk(clip, R1)
    R2 = aim(R1, W1, j_mid, S1[:, _J[mid]], S1[:, _J[end]], C_t)
    q_edit = matrix_to_quat_wxyz(R2)
    q = q0.copy()
    for j in (j_top, j_mid):
        q[:, j] = quat_wxyz_slerp(q0[:, j], q_edit[:, j], w)
    q = quat_wxyz_continuous(q, axis=0)
    _, starts, std = _fk(clip, quat_wxyz_to_matrix(q))
    return dataclasses.replace(clip, local_quat_wxyz=q, positions_m=starts, standard_positions_m=std)


def _ramp(n: int, fps: float, start_s: float, hold_s: float, ramp_s: float) -> np.ndarray:
    """(n,) weight: 0, smoothstep up over ramp_s from start_s, 1 for hold_s, smoothstep down."""
    t = np.arange(n) / fps
    up = np.clip((t - start_s) / ramp_s, 0, 1)
    down = np.clip((start_s + ramp_s + hold_s + ramp_s - t) / ramp_s, 0, 1)
    x = np.minimum(up, down)
    return x * x * (3 - 2 * x)
