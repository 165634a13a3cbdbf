"""Write F-curve arrays (:class:`core.anim.types.FCurveData`) as a new action, in bulk.

The one place that turns core's animation arrays into keyframes. Every version difference
(legacy ``Action.fcurves`` up to 4.5, slotted actions from 4.4, channelbags from 5.0) goes
through :mod:`.compat`.
"""
from __future__ import annotations

import re

import bpy
import numpy as np

from ..core.anim.types import FCurveData
from ..core.errors import ConfigError, MissingBonesError
from . import compat

__all__ = ["write_action", "bone_of_path", "read_fcurves"]

_BONE_PATH = re.compile(r'^pose\.bones\["((?:[^"\\]|\\.)*)"\]\.(\w+)$')
_UNESCAPE = re.compile(r"\\(.)")


def bone_of_path(data_path: str) -> tuple[str | None, str]:
    """``'pose.bones["a\\"b"].location'`` -> ``('a"b', 'location')``; an object path -> ``(None, path)``."""
    m = _BONE_PATH.match(data_path)
    if m is None:
        return None, data_path
    return _UNESCAPE.sub(r"\1", m.group(1)), m.group(2)


def _interpolation_value(name: str) -> int:
    items = bpy.types.Keyframe.bl_rna.properties["interpolation"].enum_items
    if name not in items:
        raise ConfigError(f"unknown interpolation {name!r}; use one of {', '.join(items.keys())}")
    return items[name].value


def _check(id_block, fcurves: list[FCurveData]) -> set[str]:
    """Validate before touching anything: bones exist, no channel twice. Returns the bone names used."""
    seen: set[tuple[str, int]] = set()
    bones: set[str] = set()
    for fc in fcurves:
        key = (fc.data_path, fc.index)
        if key in seen:
            raise ConfigError(f"F-curve {fc.data_path}[{fc.index}] given twice")
        seen.add(key)
        bone, _ = bone_of_path(fc.data_path)
        if bone is not None:
            bones.add(bone)
    if bones:
        pose = getattr(id_block, "pose", None)
        have = set() if pose is None else {pb.name for pb in pose.bones}
        missing = sorted(bones - have)
        if missing:
            raise MissingBonesError(f"{id_block.name!r} has no bones named: {', '.join(missing)}; "
                                    "check the bone map or pick the armature the animation was made for")
    return bones


def write_action(id_block, fcurves: list[FCurveData], name: str, *, interpolation: str = "LINEAR"):
    """Create a NEW action named ``name`` (Blender makes it unique) holding ``fcurves`` and assign it
    to ``id_block`` (an object). Returns the action.

    The action previously assigned to ``id_block`` is left untouched and given a fake user so it
    survives saving. Pose bones with curves get ``rotation_mode = 'QUATERNION'`` (and the object
    too when it gets ``rotation_quaternion`` curves). Keys: ``keyframe_points.add(n)`` +
    ``foreach_set('co')`` + ``foreach_set('interpolation')`` per curve, one group per bone.
    Raises MissingBonesError (nothing changed) when a curve names a bone ``id_block`` lacks.
    """
    bones = _check(id_block, fcurves)
    ipo = _interpolation_value(interpolation)
    old = id_block.animation_data.action if id_block.animation_data is not None else None
    if old is not None:
        old.use_fake_user = True
    action = bpy.data.actions.new(name)
    channels = compat.fcurves_for_new_animation(action, id_block)
    for bone in bones:
        id_block.pose.bones[bone].rotation_mode = "QUATERNION"
    if any(fc.data_path == "rotation_quaternion" for fc in fcurves):
        id_block.rotation_mode = "QUATERNION"
    for data in fcurves:
        fc = compat.new_fcurve(channels, data.data_path, data.index, data.group)
        n = data.co.shape[0]
        kp = fc.keyframe_points
        kp.add(n)
        kp.foreach_set("co", data.co.astype(np.float32).ravel())
        kp.foreach_set("interpolation", np.full(n, ipo, np.int32))
        fc.update()
    return action


def read_fcurves(id_block) -> dict[tuple[str, int], np.ndarray]:
    """The keys of the action animating ``id_block``: ``{(data_path, index): (n, 2) float32}``,
    read with ``foreach_get`` (tests and diagnostics)."""
    out = {}
    for fc in compat.action_fcurves_of(id_block):
        n = len(fc.keyframe_points)
        co = np.zeros(2 * n, np.float32)
        fc.keyframe_points.foreach_get("co", co)
        out[(fc.data_path, fc.array_index)] = co.reshape(n, 2)
    return out
