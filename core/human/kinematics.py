"""Forward kinematics and analytic (geometric) Jacobians of the human model (thesis Eq. 4.1).

Jacobian columns follow the tangent space of :mod:`.model`: root linear velocity (3), root
angular velocity in the observation frame (3), then the 19 hinge rates. For a point ``p`` moved
by hinge ``k`` (world axis ``a_k`` through origin ``o_k``) the column is ``a_k x (p - o_k)``; for the
root rotation it is ``omega x (p - p_root)``; DOF locked by the body mode get zero columns.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..vecmath import cross
from .model import N_DOF, HumanModel, HumanPose

__all__ = [
    "KinematicState", "forward_kinematics", "forward_keypoints", "keypoint_jacobian", "point_jacobian",
    "capsule_segments", "hinge_rotations",
]


def hinge_rotations(model: HumanModel, angles_rad: np.ndarray) -> np.ndarray:
    """(19, 3, 3) rotation of each hinge about its axis (Rodrigues, vectorised)."""
    s, c = np.sin(angles_rad)[:, None, None], np.cos(angles_rad)[:, None, None]
    return c * _EYE + s * model.hinge_skew + (1.0 - c) * model.hinge_outer


_EYE = np.eye(3)


@dataclass(frozen=True, eq=False)
class KinematicState:
    """Frames of one pose, observation frame, metres.

    R: (10, 3, 3) body orientations (``rigs.human.BODY_NAMES`` order, 0 = pelvis); origin_m: (10, 3)
    body origins (joint centres); axis_world: (19, 3) hinge axes; hinge_origin_m: (19, 3);
    keypoints_m: (14, 3).
    """

    R: np.ndarray
    origin_m: np.ndarray
    axis_world: np.ndarray
    hinge_origin_m: np.ndarray
    keypoints_m: np.ndarray


def forward_kinematics(model: HumanModel, pose: HumanPose) -> KinematicState:
    """All body frames, hinge axes and the 14 key-points of ``pose`` (batched by tree depth)."""
    return _fk(model, pose.root_pos_m, pose.R_world_pelvis, pose.joint_angles_rad)


def _fk(model: HumanModel, root_pos_m: np.ndarray, R_world_pelvis: np.ndarray, joints_rad: np.ndarray) -> KinematicState:
    g = _gather(model)
    nb = len(model.body_parent)
    Rh = np.empty((len(joints_rad) + 1, 3, 3))
    Rh[:-1] = hinge_rotations(model, joints_rad)
    Rh[-1] = _EYE                                                   # padding for 1-hinge joints
    # joint transforms (parent body -> child body), homogeneous
    T = np.empty((nb, 4, 4))
    T[0] = _EYE4
    T[0, :3, :3] = R_world_pelvis
    T[0, :3, 3] = root_pos_m
    Tj = g["Tj"].copy()
    Tj[:, :3, :3] = Rh[g["j0"]] @ Rh[g["j1"]] @ Rh[g["j2"]]
    par = model.body_parent
    for lev, jl in g["levels"]:
        T[lev] = T[par[lev]] @ Tj[jl]
    # hinge axes: in the frame left by the previous hinges of the joint, then in the world
    v = model.hinge_axis.copy()
    s1, s2 = g["slot1"], g["slot2"]
    v[s1] = (Rh[s1 - 1] @ v[s1, :, None])[:, :, 0]
    v[s2] = (Rh[s2 - 2] @ v[s2, :, None])[:, :, 0]
    R = T[:, :3, :3]
    o = T[:, :3, 3]
    hb = model.hinge_body
    axis_world = (R[g["hinge_parent_body"]] @ v[:, :, None])[:, :, 0]
    kb = model.keypoint_body
    kp = o[kb] + (R[kb] @ model.keypoint_offset_m[:, :, None])[:, :, 0]
    return KinematicState(R, o, axis_world, o[hb], kp)


_EYE4 = np.eye(4)
_GATHER: dict[int, dict] = {}


def _gather(model: HumanModel) -> dict:
    """Index arrays for the batched FK of ``model`` (cached per model object)."""
    g = _GATHER.get(id(model))
    if g is not None and g["model"] is model:
        return g
    nb, nh = len(model.body_parent), len(model.hinge_body)
    j = np.full((nb - 1, 3), nh, dtype=np.int64)                   # hinge per slot, nh = identity
    for h in range(nh):
        j[model.hinge_body[h] - 1, model.hinge_slot[h]] = h
    Tj = np.broadcast_to(_EYE4, (nb - 1, 4, 4)).copy()
    Tj[:, :3, 3] = model.joint_offset_m[1:]
    g = {"model": model, "j0": j[:, 0], "j1": j[:, 1], "j2": j[:, 2], "Tj": Tj,
         "levels": [(lev, lev - 1) for lev in model.body_levels],
         "slot1": np.flatnonzero(model.hinge_slot >= 1), "slot2": np.flatnonzero(model.hinge_slot == 2),
         "hinge_parent_body": model.body_parent[model.hinge_body]}
    if len(_GATHER) > 64:
        _GATHER.clear()
    _GATHER[id(model)] = g
    return g


def forward_keypoints(model: HumanModel, pose: HumanPose) -> np.ndarray:
    """(14, 3) model key-points, observation frame, metres, in ``KEYPOINT_NAMES`` order."""
    return forward_kinematics(model, pose).keypoints_m


def point_jacobian(model: HumanModel, state: KinematicState, bodies: np.ndarray, points_m: np.ndarray) -> np.ndarray:
    """(M, 3, 25) Jacobians of points ``points_m`` (M, 3, observation frame) rigidly attached to
    bodies ``bodies`` (M,) (Eq. 4.1: p_dot = J q_dot)."""
    frames = np.asarray(bodies, dtype=np.int64)
    p = np.asarray(points_m, dtype=np.float64)
    m = len(frames)
    J = np.zeros((m, 3, N_DOF))
    J[:, 0, 0] = J[:, 1, 1] = J[:, 2, 2] = 1.0
    r = p - state.origin_m[0]
    # omega x r = -[r]x omega
    J[:, 0, 4], J[:, 0, 5] = r[:, 2], -r[:, 1]
    J[:, 1, 3], J[:, 1, 5] = -r[:, 2], r[:, 0]
    J[:, 2, 3], J[:, 2, 4] = r[:, 1], -r[:, 0]
    d = p[:, None, :] - state.hinge_origin_m[None, :, :]                   # (M, 19, 3)
    cols = cross(state.axis_world[None, :, :], d)                         # (M, 19, 3)
    mask = model.body_dof_mask[frames][:, 6:]                               # (M, 19)
    J[:, :, 6:] = np.swapaxes(cols * mask[:, :, None], 1, 2)
    J *= model.active_dof
    return J


def keypoint_jacobian(model: HumanModel, pose_or_state: HumanPose | KinematicState) -> np.ndarray:
    """(42, 25) stacked key-point Jacobian (Eq. 4.5), rows x, y, z of each key-point in order."""
    st = pose_or_state if isinstance(pose_or_state, KinematicState) else forward_kinematics(model, pose_or_state)
    return point_jacobian(model, st, model.keypoint_body, st.keypoints_m).reshape(-1, N_DOF)


def capsule_segments(model: HumanModel, state: KinematicState) -> np.ndarray:
    """(C, 2, 3) capsule axis end points in the observation frame."""
    f = model.capsule_body
    return state.origin_m[f][:, None, :] + np.einsum("cij,cej->cei", state.R[f], model.capsule_ends_m)
