"""Create the human rig, bake onto it, retarget onto a character, show the key-points."""
from __future__ import annotations

import bpy

from ..addon import api
from .base import MocapOperator, bake_armature, scene_outputs, target_armature

__all__ = ["MOCAP_OT_create_rig", "MOCAP_OT_bake", "MOCAP_OT_retarget", "MOCAP_OT_show_keypoints"]


class MOCAP_OT_create_rig(MocapOperator, bpy.types.Operator):
    """Create the DepthMocap human armature, scaled to the tracked subject"""

    bl_idname = "mocap.create_rig"
    bl_label = "Create Rig"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context):
        obj = api.create_human_rig(context, scene_outputs(context))
        context.scene.depth_mocap.rig = obj
        return f"Created {obj.name!r} ({len(obj.data.bones)} bones)"


class MOCAP_OT_bake(MocapOperator, bpy.types.Operator):
    """Bake the tracked motion onto the DepthMocap rig as a new action (the current action is kept)"""

    bl_idname = "mocap.bake"
    bl_label = "Bake"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context):
        s = context.scene.depth_mocap
        b = s.bake_settings.to_config()
        outputs = scene_outputs(context)
        report = api.bake(context, bake_armature(context), outputs, s.cleanup.to_config(),
                          frame_start=b.frame_start, use_scene_fps=b.use_scene_fps, set_scene_range=b.set_scene_range)
        return report.summary()


class MOCAP_OT_retarget(MocapOperator, bpy.types.Operator):
    """Retarget the tracked motion onto your character through the bone map and bake it as a new action"""

    bl_idname = "mocap.retarget"
    bl_label = "Retarget"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context):
        s = context.scene.depth_mocap
        outputs = scene_outputs(context)
        arm = target_armature(context)
        if len(s.bone_map.pairs) == 0:
            s.bone_map.from_config(api.detect_bone_map(arm).bone_map)
        b = s.bake_settings.to_config()
        report = api.retarget_bake(context, arm, outputs, s.bone_map.to_config(),
                                   s.retarget.to_config(), s.cleanup.to_config(), frame_start=b.frame_start,
                                   use_scene_fps=b.use_scene_fps, set_scene_range=b.set_scene_range)
        return report.summary()


class MOCAP_OT_show_keypoints(MocapOperator, bpy.types.Operator):
    """Show the 14 tracked key-points as animated markers"""

    bl_idname = "mocap.show_keypoints"
    bl_label = "Show Key-points"
    bl_options = {"REGISTER", "UNDO"}

    def run(self, context):
        b = context.scene.depth_mocap.bake_settings.to_config()
        coll = api.show_keypoints(context, scene_outputs(context), frame_start=b.frame_start,
                                  use_scene_fps=b.use_scene_fps)
        return f"Key-point markers in collection {coll.name!r}"


CLASSES = (MOCAP_OT_create_rig, MOCAP_OT_bake, MOCAP_OT_retarget, MOCAP_OT_show_keypoints)
