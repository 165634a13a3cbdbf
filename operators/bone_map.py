"""Bone map: detect from the character's bone names, load / save as JSON, edit the list."""
from __future__ import annotations

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ExportHelper, ImportHelper

from ..addon import api
from .base import MocapOperator, target_armature

__all__ = ["MOCAP_OT_bone_map_detect", "MOCAP_OT_bone_map_load", "MOCAP_OT_bone_map_save",
           "MOCAP_OT_bone_map_add", "MOCAP_OT_bone_map_remove"]


class MOCAP_OT_bone_map_detect(MocapOperator, bpy.types.Operator):
    """Find the bone map for your character from its bone names (Rigify, Mixamo, Auto-Rig Pro, generic)"""

    bl_idname = "mocap.bone_map_detect"
    bl_label = "Detect Bone Map"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context):
        arm = target_armature(context)
        match = api.detect_bone_map(arm)
        context.scene.depth_mocap.bone_map.from_config(match.bone_map)
        context.scene.depth_mocap.bone_map.preset = match.preset or ""
        missing = f"; unmapped: {', '.join(match.missing)}" if match.missing else ""
        return f"{arm.name}: {match.preset} bone names, {len(match.bone_map.pairs)} bones mapped{missing}"


class MOCAP_OT_bone_map_load(MocapOperator, bpy.types.Operator, ImportHelper):
    """Load a bone map (.json)"""

    bl_idname = "mocap.bone_map_load"
    bl_label = "Load Bone Map"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def run(self, context):
        from ..core.anim.bonemap import load_bone_map

        bone_map = load_bone_map(self.filepath)
        context.scene.depth_mocap.bone_map.from_config(bone_map)
        return f"Loaded {len(bone_map.pairs)} bone pairs from {self.filepath}"


class MOCAP_OT_bone_map_save(MocapOperator, bpy.types.Operator, ExportHelper):
    """Save the bone map (.json)"""

    bl_idname = "mocap.bone_map_save"
    bl_label = "Save Bone Map"

    filename_ext = ".json"
    filter_glob: StringProperty(default="*.json", options={"HIDDEN"})

    def run(self, context):
        from ..core.anim.bonemap import save_bone_map

        bone_map = context.scene.depth_mocap.bone_map.to_config()
        save_bone_map(bone_map, bpy.path.abspath(self.filepath))
        return f"Saved {len(bone_map.pairs)} bone pairs to {self.filepath}"


class MOCAP_OT_bone_map_add(bpy.types.Operator):
    """Add a row to the bone map"""

    bl_idname = "mocap.bone_map_add"
    bl_label = "Add Bone Pair"
    bl_options = {"REGISTER", "UNDO", "INTERNAL"}

    def execute(self, context):
        bm = context.scene.depth_mocap.bone_map
        bm.pairs.add()
        bm.active_index = len(bm.pairs) - 1
        return {"FINISHED"}


class MOCAP_OT_bone_map_remove(bpy.types.Operator):
    """Remove the selected row of the bone map"""

    bl_idname = "mocap.bone_map_remove"
    bl_label = "Remove Bone Pair"
    bl_options = {"REGISTER", "UNDO", "INTERNAL"}

    @classmethod
    def poll(cls, context):
        return len(context.scene.depth_mocap.bone_map.pairs) > 0

    def execute(self, context):
        bm = context.scene.depth_mocap.bone_map
        bm.pairs.remove(bm.active_index)
        bm.active_index = max(0, min(bm.active_index, len(bm.pairs) - 1))
        return {"FINISHED"}


CLASSES = (MOCAP_OT_bone_map_detect, MOCAP_OT_bone_map_load, MOCAP_OT_bone_map_save, MOCAP_OT_bone_map_add,
           MOCAP_OT_bone_map_remove)
