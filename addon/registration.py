"""register() / unregister() of the whole extension. Errors here surface; nothing is swallowed."""
from __future__ import annotations

import bpy

from ..operators import bone_map, export, import_clip, rig_bake, track
from ..operators import robot as robot_ops
from . import compat, pointcloud, preferences, properties, ui

_CLASSES = (
    *properties.CLASSES,
    *preferences.CLASSES,
    *import_clip.CLASSES,
    *track.CLASSES,
    *rig_bake.CLASSES,
    *bone_map.CLASSES,
    *export.CLASSES,
    *robot_ops.CLASSES,
    *ui.CLASSES,
)
_cli_handle = None


def register() -> None:
    global _cli_handle
    for cls in _CLASSES:
        bpy.utils.register_class(cls)
    properties.register()
    bpy.types.TOPBAR_MT_file_import.append(ui.menu_import)
    pointcloud.register()
    if compat.cli_commands_supported():
        from .. import cli

        _cli_handle = bpy.utils.register_cli_command("depth_mocap", cli.blender_command)


def unregister() -> None:
    global _cli_handle
    if _cli_handle is not None:
        bpy.utils.unregister_cli_command(_cli_handle)
        _cli_handle = None
    pointcloud.unregister()
    bpy.types.TOPBAR_MT_file_import.remove(ui.menu_import)
    properties.unregister()
    for cls in reversed(_CLASSES):
        bpy.utils.unregister_class(cls)
