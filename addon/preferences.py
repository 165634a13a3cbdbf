"""Extension preferences."""
from __future__ import annotations

import bpy
from bpy.props import StringProperty

__all__ = ["DEPTHMOCAP_AP_preferences", "root_package", "CLASSES"]


def root_package() -> str:
    """The extension's package name (``bl_ext.<repo>.depth_mocap``, or ``depth_mocap`` in development)."""
    return __package__.rpartition(".")[0]


class DEPTHMOCAP_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = root_package()

    default_cache_dir: StringProperty(
        name="Default Cache Folder", subtype="DIR_PATH", default="",
        description="Used when a scene's cache folder is empty and the .blend is not saved yet")

    def draw(self, context):
        self.layout.prop(self, "default_cache_dir")


CLASSES = (DEPTHMOCAP_AP_preferences,)
