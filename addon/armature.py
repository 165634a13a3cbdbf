"""Armatures <-> :class:`core.anim.types.Skeleton`: read a rig's rest pose in bulk, build a rig from one.

Both directions use the contract of ``core/anim/types.py``: armature space, ``Bone.matrix_local``
as the rest matrix (columns = bone x, y, z axes; translation = head), parents before children.
"""
from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix

from ..core.anim.types import Skeleton
from ..core.errors import ConfigError

__all__ = ["RIG_PROPERTY", "skeleton_from_armature", "create_armature", "is_our_rig", "check_unscaled"]

#: Custom property marking armature objects built by :func:`create_armature`.
RIG_PROPERTY = "depth_mocap_rig"
_SCALE_TOL = 1e-4


def is_our_rig(obj) -> bool:
    return obj is not None and obj.type == "ARMATURE" and RIG_PROPERTY in obj


def check_unscaled(obj) -> None:
    """Refuse an object whose world matrix scales, shears or mirrors (ConfigError saying what to do)."""
    M = np.array(obj.matrix_world, dtype=np.float64)[:3, :3]
    gram = M.T @ M
    if np.abs(gram - np.eye(3)).max() > _SCALE_TOL or np.linalg.det(M) < 0:
        scale = np.sqrt(np.diag(gram))
        raise ConfigError(
            f"armature {obj.name!r} is scaled, sheared or mirrored (axis scales {np.round(scale, 4).tolist()}); "
            "apply its scale first (Object > Apply > Scale, or Ctrl+A > Scale, on it and on its parents)")


def _parents_first(parent_idx: list[int]) -> list[int]:
    """An order of bones with every parent before its children (stable within siblings)."""
    children: dict[int, list[int]] = {}
    for i, p in enumerate(parent_idx):
        children.setdefault(p, []).append(i)
    order: list[int] = []
    stack = list(reversed(children.get(-1, [])))
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children.get(i, [])))
    return order


def skeleton_from_armature(obj) -> Skeleton:
    """The rest pose of armature object ``obj`` as a Skeleton (armature space, metres).

    Matrices and lengths are read in bulk with ``foreach_get``; bones are reordered parents-first.
    Raises ConfigError for a non-armature, an empty armature or a scaled/sheared object.
    """
    if obj is None or obj.type != "ARMATURE":
        raise ConfigError(f"{getattr(obj, 'name', obj)!r} is not an armature object; pick an armature")
    check_unscaled(obj)
    bones = obj.data.bones
    b = len(bones)
    if b == 0:
        raise ConfigError(f"armature {obj.name!r} has no bones")
    flat = np.zeros(16 * b, np.float32)
    bones.foreach_get("matrix_local", flat)
    # foreach_get gives each matrix column-major (Blender's storage): transpose to rows.
    rest = flat.reshape(b, 4, 4).transpose(0, 2, 1).astype(np.float64)
    length = np.zeros(b, np.float32)
    bones.foreach_get("length", length)
    names = [bone.name for bone in bones]
    index = {n: i for i, n in enumerate(names)}
    parent_idx = [index[bone.parent.name] if bone.parent is not None else -1 for bone in bones]
    order = _parents_first(parent_idx)
    new_of_old = np.empty(b, np.int64)
    new_of_old[order] = np.arange(b)
    parents = np.array([new_of_old[parent_idx[i]] if parent_idx[i] >= 0 else -1 for i in order], np.int64)
    # Re-orthonormalise the float32 rotations (exact to ~1e-7 already) so Skeleton's check holds.
    R = rest[:, :3, :3]
    u, _, vt = np.linalg.svd(R)
    rest[:, :3, :3] = u @ vt
    if np.any(length <= 0):
        bad = [names[i] for i in np.flatnonzero(length <= 0)]
        raise ConfigError(f"armature {obj.name!r} has zero-length bones: {', '.join(bad)}")
    return Skeleton(tuple(names[i] for i in order), parents, rest[order], length[order].astype(np.float64))


def _ensure_object_mode(context) -> None:
    if context.mode != "OBJECT" and context.view_layer.objects.active is not None:
        bpy.ops.object.mode_set(mode="OBJECT")


def create_armature(context, skeleton: Skeleton, name: str = "MocapRig", *, collection=None):
    """Create an armature object with ``skeleton``'s rest pose and link it into ``collection``
    (default: the active collection). Marks it as ours (``obj["depth_mocap_rig"]``), makes it the
    active object and returns it in object mode.

    Edit bones are placed through ``EditBone.matrix`` (head, direction and roll at once) and
    ``EditBone.length``; a child whose head is on its parent's tail is connected.
    """
    _ensure_object_mode(context)
    arm = bpy.data.armatures.new(name)
    obj = bpy.data.objects.new(name, arm)
    (collection or context.collection).objects.link(obj)
    obj[RIG_PROPERTY] = 1
    vl = context.view_layer
    for o in context.selected_objects:
        o.select_set(False)
    vl.objects.active = obj
    obj.select_set(True)
    rest = skeleton.rest_matrix
    tails = skeleton.tails_m
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        ebs = []
        for i, bone_name in enumerate(skeleton.names):
            eb = arm.edit_bones.new(bone_name)
            eb.tail = (0.0, 1.0, 0.0)  # a new bone has zero length, and matrix keeps the length
            eb.matrix = Matrix([list(r) for r in rest[i]])
            eb.length = float(skeleton.length_m[i])
            p = int(skeleton.parents[i])
            if p >= 0:
                eb.parent = ebs[p]
                eb.use_connect = bool(np.linalg.norm(tails[p] - rest[i, :3, 3]) < 1e-6)
            ebs.append(eb)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    return obj
