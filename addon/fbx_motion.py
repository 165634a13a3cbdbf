"""Motion from an FBX file, read through Blender's own FBX importer, into a :class:`core.motion.MotionClip`.

The importer (``bpy.ops.import_scene.fbx``) builds an armature with an action; every frame of the
action is evaluated and each bone's armature-space matrix read:

- source axes = the armature's space; ``R_world_source`` = the armature object's rotation, lengths
  times its (uniform) scale, so the clip is in Blender's metres like the file's own units;
- rest: bone heads (joint starts) of the armature's rest pose; a bone ends at its only child
  (FBX stores no bone ends, the importer's tails are guesses), so a head without a child bone
  gets its centre and top from the neck direction (``core.motion.joint_map``);
- local rotation of bone j at a frame: ``W_j = R_pose_j @ R_rest_j^T`` (armature space, relative
  to the rest), ``L_j = W_parent^T @ W_j``; per-frame offsets only where a non-root bone moves
  relative to its parent by more than 0.1 mm.

Then the same naming detection and upright-rest rule as the BVH reader (``core.motion.mocap``).
The imported objects, armature and action are removed again: the open file is left as it was.
"""
from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ..core.errors import MotionFormatError
from ..core.motion.bvh import BVH_CONVENTIONS
from ..core.motion.mocap import MotionClip, clip_from_rotations
from ..core.motion.skeleton_build import make_skeleton, upright_rest
from . import compat

__all__ = ["load_fbx_motion"]


def _parent_first(bones) -> list:
    order, seen = [], set()

    def visit(b):
        if b.name in seen:
            return
        if b.parent is not None:
            visit(b.parent)
        seen.add(b.name)
        order.append(b)

    for b in bones:
        visit(b)
    return order


def _import(path: Path):
    compat.ensure_bundled_addon("io_scene_fbx")
    objects, armatures, actions = set(bpy.data.objects), set(bpy.data.armatures), set(bpy.data.actions)
    meshes = set(bpy.data.meshes)
    try:
        bpy.ops.import_scene.fbx(filepath=str(path), use_anim=True, ignore_leaf_bones=False)
    except RuntimeError as exc:
        raise MotionFormatError(f"{path}: Blender's FBX importer cannot read it ({str(exc).strip()})") from None
    new = {
        "objects": [o for o in bpy.data.objects if o not in objects],
        "armatures": [a for a in bpy.data.armatures if a not in armatures],
        "actions": [a for a in bpy.data.actions if a not in actions],
        "meshes": [m for m in bpy.data.meshes if m not in meshes],
    }
    return new


def _remove(new) -> None:
    for o in new["objects"]:
        bpy.data.objects.remove(o, do_unlink=True)
    for kind in ("armatures", "actions", "meshes"):
        coll = getattr(bpy.data, kind)
        for d in new[kind]:
            if d.name in coll:
                coll.remove(d)


def load_fbx_motion(path, *, joint_map=None, scene=None) -> MotionClip:
    """Read the animated armature of an ``.fbx`` (the one with the most bones) into a MotionClip
    named after the file; ``joint_map``: a :class:`core.motion.JointMap` or its file."""
    from ..core.motion import JointMap, load_joint_map

    p = Path(path)
    if not p.is_file():
        raise MotionFormatError(f"{p}: no such FBX file; check the path")
    if joint_map is not None and not isinstance(joint_map, JointMap):
        joint_map = load_joint_map(joint_map)
    scene = bpy.context.scene if scene is None else scene
    frame_before = scene.frame_current
    new = _import(p)
    try:
        arms = [o for o in new["objects"] if o.type == "ARMATURE"]
        if not arms:
            raise MotionFormatError(f"{p}: the FBX holds no armature (skeleton), so there is no motion to read")
        arm = max(arms, key=lambda o: len(o.data.bones))
        action = arm.animation_data.action if arm.animation_data else None
        if action is None:
            raise MotionFormatError(f"{p}: the armature {arm.name!r} has no animation")
        return _read_armature(arm, action, scene, p, joint_map)
    finally:
        _remove(new)
        scene.frame_set(frame_before)


def _read_armature(arm, action, scene, p: Path, joint_map) -> MotionClip:
    bones = _parent_first(arm.data.bones)
    names = [b.name for b in bones]
    index = {n: i for i, n in enumerate(names)}
    parents = [index[b.parent.name] if b.parent is not None else -1 for b in bones]
    if parents.count(-1) != 1:
        roots = [n for n, q in zip(names, parents) if q < 0]
        raise MotionFormatError(f"{p}: the armature has {len(roots)} root bones ({roots}); one skeleton with one "
                                "root is needed")
    M_world = np.array(arm.matrix_world)
    scale = float(np.mean(np.linalg.norm(M_world[:3, :3], axis=0)))
    R_obj = M_world[:3, :3] / scale
    u, _, vt = np.linalg.svd(R_obj)
    R_obj = u @ vt
    t_obj = M_world[:3, 3]
    heads = np.array([b.head_local for b in bones]) * scale
    R_rest = np.array([np.array(b.matrix_local)[:3, :3] for b in bones])
    f0, f1 = (int(round(v)) for v in action.frame_range)
    frames = range(f0, f1 + 1)
    n, J = len(frames), len(bones)
    W = np.empty((n, J, 3, 3))
    P = np.empty((n, J, 3))
    pose = [arm.pose.bones[nm] for nm in names]
    for k, f in enumerate(frames):
        scene.frame_set(f)
        for j, pb in enumerate(pose):
            m = np.array(pb.matrix)
            W[k, j] = m[:3, :3] @ R_rest[j].T
            P[k, j] = m[:3, 3] * scale
    # rotations only: remove the scale a bone's pose matrix may carry
    uu, _, vv = np.linalg.svd(W)
    W = uu @ vv
    R_local = np.empty_like(W)
    offsets = np.empty((J, 3))
    trans = np.empty((n, J, 3))
    for j, q in enumerate(parents):
        if q < 0:
            R_local[:, j] = W[:, j]
            offsets[j] = heads[j]
            trans[:, j] = P[:, j]
        else:
            R_local[:, j] = np.swapaxes(W[:, q], -1, -2) @ W[:, j]
            offsets[j] = heads[j] - heads[q]
            trans[:, j] = np.einsum("nba,nb->na", W[:, q], P[:, j] - P[:, q])
    # FBX stores no bone ends: the importer's tails are guesses, so a bone ends at its only child
    kids = [[k for k, q in enumerate(parents) if q == j] for j in range(J)]
    end_child = [c[0] if len(c) == 1 else -1 for c in kids]
    end_offsets = np.full((J, 3), np.nan)
    moved = np.abs(trans - offsets[None]).max(axis=(0, 2)) > 1e-4
    moved[parents.index(-1)] = False
    offsets, end_offsets, R_local, trans = upright_rest(
        names, parents, offsets, end_offsets, end_child, R_local, trans, R_obj, joint_map, str(p))
    skeleton, notes = make_skeleton(
        joint_names=names, parents=parents, offsets_m=offsets, end_offsets_m=end_offsets, end_child=end_child,
        conventions=BVH_CONVENTIONS, where=str(p), R_world_source=R_obj, joint_map=joint_map)
    root = parents.index(-1)
    fps = scene.render.fps / scene.render.fps_base
    if abs(fps - round(fps)) <= 1e-4 * fps:      # FBX stores 30 Hz as 30.00003
        fps = float(round(fps))
    return clip_from_rotations(
        name=p.stem, fps=fps, skeleton=skeleton, R_local=R_local,
        root_position_source_m=trans[:, root] + R_obj.T @ t_obj,
        joint_translation_m=trans if moved.any() else None, warnings=notes)
