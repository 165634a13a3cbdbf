"""Skeletons from mocap files: the joint naming resolved to the standard joints, the rest pose
made upright, the T-pose computed (the rules in :mod:`.mocap`'s notes).

:func:`make_skeleton` builds a :class:`~.mocap.Skeleton` from a file's joint names, parents and
offsets (naming conventions tried in order, or a joint map); :func:`upright_rest` rebases a file
whose rest pose is not upright (an FBX or BVH in a lying or A-pose rest) onto an upright one;
:func:`rest_points`, :func:`rest_from_pose`, :func:`rebase_rotations` and :func:`rest_is_upright`
are its pieces.
"""
from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np

from ..errors import MotionFormatError
from ..kin.so3 import matrix_to_quat_wxyz, rotation_between_vectors
from .mocap import (R_WORLD_MOCAP, STANDARD_INDEX, NamingConvention, Skeleton, _resolve, forward_kinematics,
                    standard_positions)

__all__ = ["make_skeleton", "upright_rest", "rest_points", "rest_from_pose", "rebase_rotations", "rest_is_upright"]

#: T-pose targets: (from standard joint, to standard joint, direction in the body frame).
_TPOSE_SEGMENTS: tuple[tuple[str, str, str], ...] = (
    ("left_shoulder", "left_elbow", "left"),
    ("left_elbow", "left_wrist", "left"),
    ("left_wrist", "left_hand", "left"),
    ("right_shoulder", "right_elbow", "right"),
    ("right_elbow", "right_wrist", "right"),
    ("right_wrist", "right_hand", "right"),
    ("left_hip", "left_knee", "down"),
    ("left_knee", "left_ankle", "down"),
    ("right_hip", "right_knee", "down"),
    ("right_knee", "right_ankle", "down"),
)


def _compute_tpose(skeleton: Skeleton, where: str) -> np.ndarray:
    """Local rotations (J, 3, 3) of the T-pose of ``skeleton`` (module docstring)."""
    J = skeleton.n_joints
    L = np.broadcast_to(np.eye(3), (J, 3, 3)).copy()
    zero = np.zeros((1, 3))

    def pose() -> tuple[np.ndarray, np.ndarray]:
        W, P, E = forward_kinematics(skeleton, L[None], zero)
        return W[0], standard_positions(skeleton, P, E)[0]

    _, std = pose()
    i = STANDARD_INDEX
    left = (std[i["left_hip"]] - std[i["right_hip"]]) + (std[i["left_shoulder"]] - std[i["right_shoulder"]])
    left[2] = 0.0
    if np.linalg.norm(left) < 1e-9:
        raise MotionFormatError(
            f"{where}: the rest pose has its left and right hips and shoulders in the same place, so its "
            "left/right axis is undefined; check the skeleton's offsets"
        )
    left /= np.linalg.norm(left)
    targets = {"left": left, "right": -left, "down": np.array([0.0, 0.0, -1.0])}
    segments = []
    for a, b, direction in _TPOSE_SEGMENTS:
        kind, pivot, _ = skeleton.standard_points[i[a]]
        if kind == 0:  # the segment turns about a source joint; others keep their rest pose
            segments.append((pivot, a, b, direction))
    for pivot, a, b, direction in sorted(segments):
        W, std = pose()
        current = std[i[b]] - std[i[a]]
        if np.linalg.norm(current) < 1e-9:
            continue
        R_delta = rotation_between_vectors(current, targets[direction])
        parent = skeleton.parents[pivot]
        W_parent = skeleton.R_world_source if parent < 0 else W[parent]
        L[pivot] = W_parent.T @ R_delta @ W[pivot]
    return L


def rest_points(parents: Sequence[int], offsets: np.ndarray, end_offsets: np.ndarray,
                end_child: Sequence[int]) -> tuple[np.ndarray, np.ndarray]:
    """Joint starts and bone ends (J, 3) of the rest pose (every local rotation identity), root at
    its offset, in source axes; NaN ends where a bone has none."""
    offsets = np.asarray(offsets, dtype=np.float64)
    starts = np.empty_like(offsets)
    for j, p in enumerate(parents):
        starts[j] = offsets[j] if p < 0 else starts[p] + offsets[j]
    ends = starts + np.asarray(end_offsets, dtype=np.float64)
    for j, c in enumerate(end_child):
        if c >= 0:
            ends[j] = starts[c]
    return starts, ends


def rest_from_pose(
    parents: Sequence[int], offsets: np.ndarray, end_offsets: np.ndarray, A_local: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A new rest pose: the pose with local rotations ``A_local`` (J, 3, 3) becomes the rest.

    With ``G_j = G_parent @ A_j`` (``G_root = A_root``) the skeleton's offsets become
    ``o'_j = G_parent @ o_j`` and its end offsets ``e'_j = G_j @ e_j``; every local rotation
    ``L_j`` of a frame becomes ``G_parent @ L_j @ G_j^T`` (``L_root @ G_root^T`` for the root)
    and per-frame offsets ``t'_j = G_parent @ t_j``: forward kinematics gives the same points.
    Returns ``(offsets', end_offsets', G)``; the root's offset is kept.
    """
    A = np.asarray(A_local, dtype=np.float64)
    G = np.empty_like(A)
    off = np.array(offsets, dtype=np.float64, copy=True)
    end = np.array(end_offsets, dtype=np.float64, copy=True)
    for j, p in enumerate(parents):
        G[j] = A[j] if p < 0 else G[p] @ A[j]
        if p >= 0:
            off[j] = G[p] @ off[j]
        end[j] = G[j] @ end[j]
    return off, end, G


def rebase_rotations(parents: Sequence[int], G: np.ndarray, R_local: np.ndarray) -> np.ndarray:
    """Local rotations (N, J, 3, 3) re-expressed against the rest of :func:`rest_from_pose`."""
    out = np.empty_like(R_local)
    for j, p in enumerate(parents):
        left = R_local[:, j] if p < 0 else G[p] @ R_local[:, j]
        out[:, j] = left @ G[j].T
    return out


def rest_is_upright(starts_world: np.ndarray, parts) -> bool:
    """Whether a rest pose stands upright (z up): the pelvis -> neck (or head) direction within
    45 degrees of up and each thigh -> foot within 45 degrees of down. True when the parts
    needed are not known (nothing to judge)."""
    idx = parts.parts
    top = idx.get("neck", idx.get("head"))
    need = [idx.get(k) for k in ("pelvis", "thigh.L", "thigh.R", "foot.L", "foot.R")]
    if top is None or any(i is None for i in need):
        return True
    pelvis, tl, tr, fl, fr = need

    def cos_up(a: int, b: int) -> float:
        d = starts_world[b] - starts_world[a]
        n = float(np.linalg.norm(d))
        return 0.0 if n < 1e-12 else float(d[2]) / n

    return cos_up(pelvis, top) > 0.7 and cos_up(tl, fl) < -0.7 and cos_up(tr, fr) < -0.7


def upright_rest(
    joint_names: Sequence[str],
    parents: Sequence[int],
    offsets: np.ndarray,
    end_offsets: np.ndarray,
    end_child: Sequence[int],
    R_local: np.ndarray,
    translation: np.ndarray | None = None,
    R_world_source: np.ndarray = R_WORLD_MOCAP,
    joint_map=None,
    where: str = "skeleton",
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """A rest pose that stands: when the file's rest pose does not (:func:`rest_is_upright`; joint
    axes baked into the offsets, as Maya exports do), frame 0 becomes the rest
    (:func:`rest_from_pose`) and the motion is re-expressed against it. Returns ``(offsets,
    end_offsets, R_local, translation)``, the inputs themselves when the rest stands already.
    ``translation`` (N, J, 3): per-frame offsets (rows of the root are positions, kept)."""
    from .joint_map import detect_parts

    starts, _ = rest_points(parents, offsets, end_offsets, end_child)
    rough, _ = detect_parts(joint_names, parents, None, joint_map, where)
    if rest_is_upright(starts @ np.asarray(R_world_source).T, rough):
        return offsets, end_offsets, R_local, translation
    offsets, end_offsets, G = rest_from_pose(parents, offsets, end_offsets, R_local[0])
    R_local = rebase_rotations(parents, G, R_local)
    if translation is not None:
        translation = np.array(translation, dtype=np.float64, copy=True)
        for k, p in enumerate(parents):
            if p >= 0:
                translation[:, k] = translation[:, k] @ G[p].T
    return offsets, end_offsets, R_local, translation


def make_skeleton(
    *,
    joint_names: Sequence[str],
    parents: Sequence[int],
    offsets_m: np.ndarray,
    end_offsets_m: np.ndarray,
    end_child: Sequence[int],
    conventions: Sequence[NamingConvention],
    where: str,
    R_world_source: np.ndarray = R_WORLD_MOCAP,
    joint_map=None,
) -> tuple[Skeleton, tuple[str, ...]]:
    """Build a :class:`Skeleton` and say how it was named, then compute the T-pose.

    Without ``joint_map`` the first convention of ``conventions`` that maps all 22 standard
    joints wins; otherwise (and always with a :class:`.joint_map.JointMap`) the body parts are
    found from the names, the hierarchy and the rest geometry
    (:func:`core.body_naming.find_body_parts`, :func:`.joint_map.convention_from_parts`), the
    map's joints winning. ``where`` (the file) prefixes error messages. Returns the skeleton and
    the detection's warnings (e.g. sides swapped by the rest geometry).

    Raises :class:`MotionFormatError` naming the standard joints that could not be placed, the
    file's joints, and the way out (a joint map, ``joint_map``).
    """
    from .joint_map import convention_from_parts, detect_parts

    joint_names = tuple(joint_names)
    parents = tuple(int(p) for p in parents)
    end_offsets_m = np.asarray(end_offsets_m, dtype=np.float64)
    end_child = tuple(int(c) for c in end_child)
    has_end = [c >= 0 or bool(np.all(np.isfinite(e))) for c, e in zip(end_child, end_offsets_m)]

    def build(name: str, resolved) -> Skeleton:
        sk = Skeleton(
            joint_names=joint_names,
            parents=parents,
            offsets_m=offsets_m,
            end_offsets_m=end_offsets_m,
            end_child=end_child,
            R_world_source=R_world_source,
            convention=name,
            standard_points=tuple(resolved),
            tpose_local_quat_wxyz=np.tile([1.0, 0.0, 0.0, 0.0], (len(joint_names), 1)),
        )
        tpose = matrix_to_quat_wxyz(_compute_tpose(sk, where))
        return dataclasses.replace(sk, tpose_local_quat_wxyz=tpose)

    starts, ends = rest_points(parents, offsets_m, end_offsets_m, end_child)
    starts_w, ends_w = starts @ np.asarray(R_world_source).T, ends @ np.asarray(R_world_source).T
    found, fixed = detect_parts(joint_names, parents, starts_w, joint_map, where)
    best: tuple[NamingConvention, list[str]] | None = None
    if joint_map is None and not found.warnings:   # a table's names are trusted unless the sides are wrong
        for conv in conventions:
            resolved, missing = _resolve(conv, joint_names, parents, has_end)
            if not missing:
                return build(conv.name, resolved), ()
            if best is None or len(missing) < len(best[1]):
                best = (conv, missing)
    parts = found.parts
    conv, missing = convention_from_parts(found, parents, starts_w, ends_w, found.spine_chain, fixed)
    if conv is not None:
        resolved, unresolved = _resolve(conv, joint_names, parents, has_end)
        if not unresolved:
            name = "detected" if joint_map is None else "joint map"
            return build(name, resolved), tuple(found.warnings)
        missing = unresolved
    tried = ", ".join(c.name for c in conventions) or "none"
    detail = "" if best is None or joint_map is not None else (
        f"; the closest table, {best[0].name!r}, cannot place {best[1]}")
    found_txt = ", ".join(f"{k}={joint_names[v]}" for k, v in parts.items()) or "nothing"
    raise MotionFormatError(
        f"{where}: unknown joint naming: cannot place {missing} (found {found_txt}){detail}; tables tried: "
        f"{tried}. Joints in the file: {list(joint_names)}. Name the missing joints in a joint map "
        "(docs/formats.md) and pass it as joint_map.", setting="joint_map"
    )
