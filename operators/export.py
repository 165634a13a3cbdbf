"""Export the baked armature with Blender's own BVH and FBX exporters."""
from __future__ import annotations

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper

from ..addon import api
from ..core.errors import ConfigError
from .base import MocapOperator

__all__ = ["MOCAP_OT_export_bvh", "MOCAP_OT_export_fbx"]


def _export_armature(context):
    obj = context.active_object
    if obj is None or obj.type != "ARMATURE":
        obj = context.scene.depth_mocap.rig or context.scene.depth_mocap.target_rig
    if obj is None or obj.type != "ARMATURE":
        raise ConfigError("select the armature to export (or create and bake the rig first)")
    return obj


class MOCAP_OT_export_bvh(MocapOperator, bpy.types.Operator, ExportHelper):
    """Export the active (or the scene's) armature and its action as BVH"""

    bl_idname = "mocap.export_bvh"
    bl_label = "Export BVH"

    filename_ext = ".bvh"
    filter_glob: StringProperty(default="*.bvh", options={"HIDDEN"})

    def run(self, context):
        arm = _export_armature(context)
        return f"Exported {arm.name!r} to {api.export_bvh(context, arm, self.filepath)}"


class MOCAP_OT_export_fbx(MocapOperator, bpy.types.Operator, ExportHelper):
    """Export the active (or the scene's) armature and its action as FBX"""

    bl_idname = "mocap.export_fbx"
    bl_label = "Export FBX"

    filename_ext = ".fbx"
    filter_glob: StringProperty(default="*.fbx", options={"HIDDEN"})

    def run(self, context):
        arm = _export_armature(context)
        return f"Exported {arm.name!r} to {api.export_fbx(context, arm, self.filepath)}"


CLASSES = (MOCAP_OT_export_bvh, MOCAP_OT_export_fbx)
