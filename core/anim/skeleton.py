"""Forward kinematics of a :class:`~.types.Skeleton`: basis channels <-> armature-space pose matrices.

Conventions are Blender's (see :mod:`.types`): with ``L[b] = inv(rest[parent]) @ rest[b]``
(``L[b] = rest[b]`` for a root), ``pose[b] = pose[parent] @ L[b] @ basis[b]``, where ``basis[b]``
is the 4x4 of ``location`` and ``rotation_quaternion``. Everything is vectorised over frames; the
only Python loop runs over the bones (parents first, as the skeleton orders them).
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from ..kin.so3 import matrix_to_quat_wxyz, quat_wxyz_continuous, quat_wxyz_to_matrix
from .types import BoneAnimation, Skeleton

__all__ = [
    "local_rest_matrices", "basis_matrices", "pose_matrices", "pose_from_basis", "basis_from_pose",
    "rigid_inverse", "world_pose_matrices", "skeleton_from_bones", "ancestors_closure", "partial_pose_matrices",
    "bone_basis",
]


def rigid_inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of rigid 4x4 transforms ``T`` (..., 4, 4) (rotation transposed, no general inverse)."""
    T = np.asarray(T, dtype=np.float64)
    out = np.zeros_like(T)
    Rt = np.swapaxes(T[..., :3, :3], -1, -2)
    out[..., :3, :3] = Rt
    out[..., :3, 3] = -(Rt @ T[..., :3, 3, None])[..., 0]
    out[..., 3, 3] = 1.0
    return out


def local_rest_matrices(skeleton: Skeleton) -> np.ndarray:
    """(B, 4, 4) ``L[b] = inv(rest[parent]) @ rest[b]`` (``rest[b]`` for roots)."""
    rest = skeleton.rest_matrix
    par = skeleton.parents
    L = rest.copy()
    has = par >= 0
    L[has] = rigid_inverse(rest[par[has]]) @ rest[has]
    return L


def basis_matrices(quat_wxyz: np.ndarray, location_m: np.ndarray) -> np.ndarray:
    """(..., 4, 4) basis matrices of quaternions (..., 4) and locations (..., 3)."""
    q = np.asarray(quat_wxyz, dtype=np.float64)
    loc = np.asarray(location_m, dtype=np.float64)
    M = np.zeros(q.shape[:-1] + (4, 4))
    M[..., :3, :3] = quat_wxyz_to_matrix(q)
    M[..., :3, 3] = loc
    M[..., 3, 3] = 1.0
    return M


def pose_from_basis(skeleton: Skeleton, basis: np.ndarray) -> np.ndarray:
    """(N, B, 4, 4) armature-space pose matrices of basis matrices ``basis`` (N, B, 4, 4)."""
    basis = np.asarray(basis, dtype=np.float64)
    b = len(skeleton)
    if basis.ndim != 4 or basis.shape[1:] != (b, 4, 4):
        raise ConfigError(f"basis matrices must be (N, {b}, 4, 4) for this skeleton; got {basis.shape}")
    L = local_rest_matrices(skeleton)
    par = skeleton.parents
    P = np.empty_like(basis)
    for i in range(b):
        if par[i] < 0:
            P[:, i] = L[i] @ basis[:, i]
        else:
            P[:, i] = P[:, par[i]] @ (L[i] @ basis[:, i])
    return P


def pose_matrices(anim: BoneAnimation) -> np.ndarray:
    """(N, B, 4, 4) armature-space pose matrices (``PoseBone.matrix``) of every frame of ``anim``.

    Invalid frames are computed too (from whatever channels they hold); the object matrix is not
    applied (see :func:`world_pose_matrices`).
    """
    if not isinstance(anim, BoneAnimation):
        raise ConfigError(f"expected a BoneAnimation, got {type(anim).__name__}")
    q = np.where(anim.valid[:, None, None], anim.quat_wxyz, np.array([1.0, 0.0, 0.0, 0.0]))
    q = np.where(np.isfinite(q).all(-1, keepdims=True) & (np.linalg.norm(q, axis=-1, keepdims=True) > 1e-12),
                 q, np.array([1.0, 0.0, 0.0, 0.0]))
    loc = np.nan_to_num(anim.location_m)
    return pose_from_basis(anim.skeleton, basis_matrices(q, loc))


def world_pose_matrices(anim: BoneAnimation) -> np.ndarray:
    """(N, B, 4, 4) world-space pose matrices: :func:`pose_matrices` premultiplied by
    ``anim.object_matrix`` when the animation moves the object (else the object is the identity)."""
    P = pose_matrices(anim)
    if anim.object_matrix is not None:
        om = np.where(anim.valid[:, None, None], anim.object_matrix, np.eye(4))
        P = om[:, None] @ P
    return P


def basis_from_pose(skeleton: Skeleton, pose: np.ndarray, *, continuous: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Basis channels that reproduce armature-space pose matrices ``pose`` (N, B, 4, 4).

    Returns ``(quat_wxyz (N, B, 4), location_m (N, B, 3))``: ``basis[b] = inv(pose[parent] @ L[b]) @ pose[b]``
    (``inv(rest[b]) @ pose[b]`` for a root). The rotation part of ``pose`` must be orthonormal (a
    pose matrix of a rigid, unscaled armature). With ``continuous`` the quaternion signs are made
    continuous over frames (first frame w >= 0).
    """
    P = np.asarray(pose, dtype=np.float64)
    b = len(skeleton)
    if P.ndim != 4 or P.shape[1:] != (b, 4, 4):
        raise ConfigError(f"pose matrices must be (N, {b}, 4, 4) for this skeleton; got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ConfigError("pose matrices hold NaN or infinite values; fill or drop those frames first")
    L = local_rest_matrices(skeleton)
    par = skeleton.parents
    ref = np.empty_like(P)                       # pose[parent] @ L[b], or rest[b] for a root
    roots = par < 0
    ref[:, roots] = L[roots]
    kids = ~roots
    ref[:, kids] = P[:, par[kids]] @ L[kids]
    basis = rigid_inverse(ref) @ P
    q = matrix_to_quat_wxyz(basis[..., :3, :3])
    if continuous:
        q = quat_wxyz_continuous(q, axis=0)
    return q, basis[..., :3, 3].copy()


def skeleton_from_bones(names, parents, heads_m, tails_m, x_hints=None) -> Skeleton:
    """A :class:`Skeleton` from bone heads / tails (B, 3) in armature space (metres), ``parents`` (B,)
    parent indices or names (None / -1 for roots, parents first) and ``x_hints`` (B, 3): a direction
    each bone's x axis should lean to (made perpendicular to the bone; default armature +X, or +Y
    for bones along X). Rolls are what Blender's ``EditBone.matrix`` would give for those axes."""
    names = tuple(str(n) for n in names)
    H = np.asarray(heads_m, dtype=np.float64)
    T = np.asarray(tails_m, dtype=np.float64)
    b = len(names)
    if H.shape != (b, 3) or T.shape != (b, 3):
        raise ConfigError(f"heads and tails must be ({b}, 3), got {H.shape}, {T.shape}")
    par = np.array([-1 if p is None else (names.index(p) if isinstance(p, str) else int(p)) for p in parents])
    y = T - H
    length = np.linalg.norm(y, axis=1)
    if np.any(~np.isfinite(length)) or np.any(length < 1e-6):
        raise ConfigError("every bone needs a head and a tail at least 1 um apart")
    y /= length[:, None]
    if x_hints is None:
        X = np.tile([1.0, 0.0, 0.0], (b, 1))
        X[np.abs(y[:, 0]) > 0.9] = (0.0, 1.0, 0.0)
    else:
        X = np.asarray(x_hints, dtype=np.float64).reshape(b, 3)
    X = X - np.sum(X * y, axis=1, keepdims=True) * y
    nx = np.linalg.norm(X, axis=1)
    if np.any(nx < 1e-6):
        raise ConfigError("an x hint runs along its bone; give a hint across the bone")
    X /= nx[:, None]
    rest = np.zeros((b, 4, 4))
    rest[:, :3, 0], rest[:, :3, 1], rest[:, :3, 2] = X, y, np.cross(X, y)
    rest[:, :3, 3] = H
    rest[:, 3, 3] = 1.0
    return Skeleton(names, par, rest, length)


def ancestors_closure(skeleton: Skeleton, bones) -> list[int]:
    """Sorted indices of ``bones`` (indices) and all their ancestors."""
    need: set[int] = set()
    for b in bones:
        b = int(b)
        while b >= 0 and b not in need:
            need.add(b)
            b = int(skeleton.parents[b])
    return sorted(need)


def partial_pose_matrices(anim: BoneAnimation, bones, world: bool = True) -> dict[int, np.ndarray]:
    """{bone index: (N, 4, 4) pose matrix} for ``bones`` and their ancestors only (cheaper than
    :func:`pose_matrices` when a few bones are needed); world: premultiply the object matrix."""
    skel = anim.skeleton
    L = local_rest_matrices(skel)
    need = ancestors_closure(skel, bones)
    q = np.array(anim.quat_wxyz[:, need])
    q[~anim.valid] = (1.0, 0.0, 0.0, 0.0)
    bad = ~(np.isfinite(q).all(-1) & (np.linalg.norm(q, axis=-1) > 1e-12))
    q[bad] = (1.0, 0.0, 0.0, 0.0)
    B = basis_matrices(q, np.nan_to_num(anim.location_m[:, need]))
    out: dict[int, np.ndarray] = {}
    for k, i in enumerate(need):
        p = int(skel.parents[i])
        out[i] = L[i] @ B[:, k] if p < 0 else out[p] @ (L[i] @ B[:, k])
    if world and anim.object_matrix is not None:
        om = np.where(anim.valid[:, None, None], anim.object_matrix, np.eye(4))
        out = {i: om @ P for i, P in out.items()}
    return out


def bone_basis(skeleton: Skeleton, b: int, pose_b: np.ndarray, pose_parent: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
    """Basis (quat_wxyz (N, 4), location_m (N, 3)) of one bone ``b`` from its pose (N, 4, 4) and its
    parent's (None for a root), armature space; quaternion signs continuous over frames."""
    L = local_rest_matrices(skeleton)[b]
    ref = L if pose_parent is None else pose_parent @ L
    basis = rigid_inverse(ref) @ pose_b
    q = quat_wxyz_continuous(matrix_to_quat_wxyz(basis[..., :3, :3]), axis=0)
    return q, basis[..., :3, 3].copy()
