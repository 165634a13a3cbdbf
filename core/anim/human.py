"""The human rig (:mod:`depth_mocap.rigs.human_armature`) as a :class:`Skeleton`, and a solved
:class:`~depth_mocap.core.human.track.PoseTrack` (``poses.npz``) as its bone animation in Blender's
world.

Each bone is rigid on one model body (thesis Sec. 4.1 model, :mod:`depth_mocap.rigs.human`), so with
``M[b]`` the bone's frame in its body's segment frame (constant) and ``T_world_body(t)`` from the
model's forward kinematics (Eq. 4.1) mapped to the world by ``T_world_cam``:

    rest[b] = T_rest_body @ M[b]            (the model's neutral pose, facing -Y, soles at z = 0)
    pose[b](t) = T_world_body(t) @ M[b]

and the basis channels follow from :func:`.skeleton.basis_from_pose`. The armature object stays at
the identity (armature space = world); the root motion is the pelvis bone's ``location``.
"""
from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from ...rigs import human as rig
from ...rigs import human_armature as arm
from ..errors import ConfigError
from ..frames import transform_points
from ..human.model import BodyDimensions, HumanModel
from ..human.track import PoseTrack
from ..keypoints import KEYPOINT_NAMES
from ..kin.so3 import quat_wxyz_to_matrix
from .skeleton import basis_from_pose
from .types import BoneAnimation, Skeleton

__all__ = [
    "human_skeleton", "human_animation", "keypoints_world", "as_pose_track", "body_frames_world",
    "skeleton_keypoints", "R_ARMATURE_MODEL", "HUMAN_BONE_NAMES",
]

HUMAN_BONE_NAMES = arm.BONE_NAMES

#: Rest orientation of every model segment frame in armature space: model x (left) -> +X,
#: y (up) -> +Z, z (forward) -> -Y (a character faces -Y).
R_ARMATURE_MODEL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _expr(expr: tuple, dims: BodyDimensions) -> np.ndarray:
    out = np.zeros(3)
    for name, factor in expr:
        out += getattr(dims, name) * np.asarray(factor, dtype=np.float64)
    return out


def _bone_in_body(dims: BodyDimensions) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(B,) body index of each bone, (B, 4, 4) bone frame in its body's segment frame, (B,) lengths."""
    bidx = {b: i for i, b in enumerate(rig.BODY_NAMES)}
    nb = len(arm.BONES)
    body = np.empty(nb, dtype=np.int64)
    M = np.zeros((nb, 4, 4))
    length = np.empty(nb)
    for i, (name, _parent, bname, head, tail, x_axis) in enumerate(arm.BONES):
        h, t = _expr(head, dims), _expr(tail, dims)
        y = t - h
        length[i] = np.linalg.norm(y)
        y /= length[i]
        x = np.asarray(x_axis, dtype=np.float64)
        x = x - (x @ y) * y
        x /= np.linalg.norm(x)
        M[i, :3, 0], M[i, :3, 1], M[i, :3, 2] = x, y, np.cross(x, y)
        M[i, :3, 3] = h
        M[i, 3, 3] = 1.0
        body[i] = bidx[bname]
    return body, M, length


def _check_dims(dims) -> BodyDimensions:
    if not isinstance(dims, BodyDimensions):
        raise ConfigError(f"dims must be a BodyDimensions, got {type(dims).__name__}")
    return dims


def body_frames_world(model: HumanModel, root_pos_m: np.ndarray, R_world_pelvis: np.ndarray,
                      joints_rad: np.ndarray) -> np.ndarray:
    """Batched forward kinematics (Eq. 4.1) of N poses: (N, 10, 4, 4) body frames (``rigs.human.BODY_NAMES``
    order) in the frame of ``root_pos_m`` (N, 3) / ``R_world_pelvis`` (N, 3, 3); joints_rad (N, 19).
    Same result as :func:`depth_mocap.core.human.kinematics.forward_kinematics` frame by frame."""
    p = np.asarray(root_pos_m, dtype=np.float64)
    R0 = np.asarray(R_world_pelvis, dtype=np.float64)
    q = np.asarray(joints_rad, dtype=np.float64)
    n = p.shape[0]
    s, c = np.sin(q)[..., None, None], np.cos(q)[..., None, None]
    Rh = c * np.eye(3) + s * model.hinge_skew + (1.0 - c) * model.hinge_outer       # (N, 19, 3, 3)
    nb = len(model.body_parent)
    Rj = np.broadcast_to(np.eye(3), (n, nb, 3, 3)).copy()
    for h in range(len(model.hinge_body)):     # hinges of a joint compose intrinsically, in slot order
        b = model.hinge_body[h]
        Rj[:, b] = Rj[:, b] @ Rh[:, h]
    T = np.zeros((n, nb, 4, 4))
    T[:, :, 3, 3] = 1.0
    T[:, 0, :3, :3] = R0
    T[:, 0, :3, 3] = p
    for b in range(1, nb):                      # BODY_NAMES lists parents first
        pa = model.body_parent[b]
        Rp = T[:, pa, :3, :3]
        T[:, b, :3, :3] = Rp @ Rj[:, b]
        T[:, b, :3, 3] = T[:, pa, :3, 3] + Rp @ model.joint_offset_m[b]
    return T


def _rest_body_frames(model: HumanModel) -> np.ndarray:
    """(10, 4, 4) body frames of the neutral pose in armature space, soles at z = 0."""
    zeros = model.clamp_joints(np.zeros(len(rig.JOINT_DOF_NAMES)))[None]
    T = body_frames_world(model, np.zeros((1, 3)), R_ARMATURE_MODEL[None], zeros)[0]
    shin_l = rig.BODY_NAMES.index("left_shin")
    ankle_z = (T[shin_l, :3, :3] @ np.array([0.0, -model.dims.shin_m, 0.0]) + T[shin_l, :3, 3])[2]
    T[:, 2, 3] += _expr(arm.ANKLE_HEIGHT, model.dims)[1] - ankle_z
    return T


def human_skeleton(dims: BodyDimensions | HumanModel | None = None) -> Skeleton:
    """The human rig scaled to ``dims`` (default: a 1.75 m adult; a :class:`HumanModel`, e.g.
    :meth:`PoseTrack.model`, is used as it is), in its rest pose: the model's neutral pose
    (standing, arms hanging), facing -Y, soles at z = 0 (armature space, metres)."""
    if isinstance(dims, HumanModel):
        model = dims
        dims = model.dims
    else:
        dims = BodyDimensions.from_height() if dims is None else _check_dims(dims)
        model = HumanModel.build(dims)
    body, M, length = _bone_in_body(dims)
    rest = _rest_body_frames(model)[body] @ M
    names = arm.BONE_NAMES
    parents = np.array([-1 if b[1] is None else names.index(b[1]) for b in arm.BONES])
    return Skeleton(names, parents, rest, length)


def as_pose_track(poses: PoseTrack | Mapping[str, np.ndarray]) -> PoseTrack:
    """``poses`` as a :class:`PoseTrack`: a track as it is, the arrays of a ``poses.npz``
    (:meth:`PoseTrack.to_arrays`) read with :meth:`PoseTrack.from_arrays`."""
    if isinstance(poses, PoseTrack):
        return poses
    if isinstance(poses, Mapping):
        return PoseTrack.from_arrays(poses)
    raise ConfigError(f"poses must be a PoseTrack (or the arrays of a poses.npz, a mapping), got {type(poses).__name__}")


def _held_poses(track: PoseTrack):
    """Root positions (N, 3), quaternions (N, 4) and joints (N, 19) with every invalid frame holding
    the nearest valid one (so every array is finite and continuous), and the (N,) validity."""
    valid = track.pose_valid
    if not valid.any():
        raise ConfigError("no frame of the poses is valid: nothing to animate (was the subject tracked?)")
    n = len(track)
    idx = np.arange(n)
    vi = np.flatnonzero(valid)
    near = vi[np.clip(np.searchsorted(vi, idx), 0, len(vi) - 1)]
    prev = vi[np.clip(np.searchsorted(vi, idx, side="right") - 1, 0, len(vi) - 1)]
    near = np.where(np.abs(prev - idx) <= np.abs(near - idx), prev, near)
    src = np.where(valid, idx, near)
    return track.root_pos_m[src], track.root_quat_wxyz[src], track.joint_angles_rad[src], valid


def _world_body_frames(track: PoseTrack) -> tuple[np.ndarray, np.ndarray]:
    """(N, 10, 4, 4) body frames of ``track``'s model in the world (``T_world_cam``), (N,) validity."""
    p, q, j, valid = _held_poses(track)
    T_wc = track.T_world_cam
    Rw = T_wc[:3, :3] @ quat_wxyz_to_matrix(q)
    pw = transform_points(T_wc, p)
    return body_frames_world(track.model(), pw, Rw, j), valid


def human_animation(poses: PoseTrack | Mapping[str, np.ndarray], skeleton: Skeleton | None = None) -> BoneAnimation:
    """Basis channels of the human rig that reproduce the solved ``poses`` in Blender's world.

    poses: a :class:`PoseTrack` (root pose in the OpenCV camera frame, mapped to the world by its
    ``T_world_cam``), or the arrays of a ``poses.npz`` (:func:`as_pose_track`). skeleton: the rig being
    animated (default :func:`human_skeleton` of the track's model); it must carry the human rig's bone
    names and should be built from the same dimensions (else the bones follow the model's
    orientations but the key-points are not reproduced exactly).

    Returns a :class:`BoneAnimation` at the poses' fps: the pelvis bone carries the root motion
    (``location``), every bone of :data:`rigs.human_armature.ANIMATED_BONES` its rotation, the
    armature object stays at the identity (``object_matrix`` None). Invalid frames are ``valid=False``
    and hold the nearest valid pose. In 'upper' body mode the legs keep their rest pose.
    """
    track = as_pose_track(poses)
    if not (np.isfinite(track.fps) and track.fps > 0):
        raise ConfigError("the poses have no positive fps (and no increasing times_s to derive it)")
    model = track.model()
    skel = human_skeleton(model) if skeleton is None else skeleton
    if not isinstance(skel, Skeleton):
        raise ConfigError(f"skeleton must be a Skeleton, got {type(skel).__name__}")
    if tuple(skel.names) != arm.BONE_NAMES:
        raise ConfigError(f"human_animation animates the human rig (bones {', '.join(arm.BONE_NAMES)}); "
                          "retarget onto other rigs with core.anim.retarget")
    T, valid = _world_body_frames(track)
    body, M, _ = _bone_in_body(model.dims)
    pose = T[:, body] @ M
    q, loc = basis_from_pose(skel, pose)
    animated = np.array([n in arm.ANIMATED_BONES for n in skel.names])
    if model.body == "upper":
        legs = np.array([n.startswith(("thigh", "shin", "foot")) for n in skel.names])
        animated &= ~legs
    loc[:, 1:] = np.where(np.abs(loc[:, 1:]) < 1e-12, 0.0, loc[:, 1:])
    return BoneAnimation(skel, track.fps, q, loc, animated, valid)


def keypoints_world(poses: PoseTrack | Mapping[str, np.ndarray]) -> np.ndarray:
    """(N, 14, 3) the model's key-points (FK of the poses, ``KEYPOINT_NAMES`` order) in Blender's
    world (via ``T_world_cam``), metres; NaN in invalid frames and for key-points outside the body
    mode (the legs in 'upper' mode). ``poses``: as :func:`human_animation`'s."""
    track = as_pose_track(poses)
    model = track.model()
    T, valid = _world_body_frames(track)
    kb = model.keypoint_body
    Tk = T[:, kb]
    K = Tk[..., :3, 3] + (Tk[..., :3, :3] @ model.keypoint_offset_m[:, :, None])[..., 0]
    K[~valid] = np.nan
    K[:, ~model.keypoint_active] = np.nan
    return K


def skeleton_keypoints(skeleton: Skeleton, pose: np.ndarray) -> np.ndarray:
    """(N, 14, 3) key-points of the human rig from its pose matrices (N, B, 4, 4)
    (:data:`rigs.human_armature.KEYPOINT_BONES`: a point part way along a bone)."""
    P = np.asarray(pose, dtype=np.float64)
    idx = np.array([skeleton.index(arm.KEYPOINT_BONES[k][0]) for k in KEYPOINT_NAMES])
    frac = np.array([arm.KEYPOINT_BONES[k][1] for k in KEYPOINT_NAMES])
    Pk = P[:, idx]
    return Pk[..., :3, 3] + Pk[..., :3, 1] * (frac * skeleton.length_m[idx])[None, :, None]
