"""Sidebar panel (3D viewport > Mocap: Clip / Track / Rig & Bake / Retarget / Robot / Export) and the
File > Import menu entries (Depth Clip, Robot)."""
from __future__ import annotations

import bpy

__all__ = ["DEPTHMOCAP_PT_main", "DEPTHMOCAP_PT_track", "DEPTHMOCAP_PT_bake", "DEPTHMOCAP_PT_retarget",
           "DEPTHMOCAP_PT_robot", "DEPTHMOCAP_PT_export", "DEPTHMOCAP_UL_bone_map", "menu_import", "CLASSES"]


class _Panel:
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mocap"


class DEPTHMOCAP_PT_main(_Panel, bpy.types.Panel):
    """The Clip section (the parent panel)."""

    bl_label = "DepthMocap: Clip"
    bl_idname = "DEPTHMOCAP_PT_main"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.depth_mocap.import_settings
        layout.operator("mocap.import_clip", icon="IMPORT")
        col = layout.column(align=True)
        for prop in ("stride", "max_depth_m", "point_radius_m", "set_scene", "camera_height_m", "frame_start"):
            col.prop(settings, prop)
        layout.prop(settings, "cache_dir")
        if context.scene.depth_mocap.last_clip:
            layout.label(text=f"Last: {bpy.path.basename(context.scene.depth_mocap.last_clip.rstrip('/'))}")


class DEPTHMOCAP_PT_track(_Panel, bpy.types.Panel):
    bl_label = "Track"
    bl_idname = "DEPTHMOCAP_PT_track"
    bl_parent_id = "DEPTHMOCAP_PT_main"

    def draw(self, context):
        s = context.scene.depth_mocap
        t = s.track_settings
        layout = self.layout
        col = layout.column(align=True)
        for prop in ("method", "body", "subject", "solver_rate_hz", "collision", "height_m", "overlays"):
            col.prop(t, prop)
        row = layout.row()
        row.enabled = bool(s.last_clip)
        row.operator("mocap.track", icon="ARMATURE_DATA")
        layout.prop(s, "track_dir")


class DEPTHMOCAP_PT_bake(_Panel, bpy.types.Panel):
    bl_label = "Rig & Bake"
    bl_idname = "DEPTHMOCAP_PT_bake"
    bl_parent_id = "DEPTHMOCAP_PT_main"

    def draw(self, context):
        s = context.scene.depth_mocap
        layout = self.layout
        has_track = bool(s.track_dir)
        row = layout.row(align=True)
        row.enabled = has_track
        row.operator("mocap.create_rig", icon="OUTLINER_OB_ARMATURE")
        row.operator("mocap.show_keypoints", icon="EMPTY_DATA")
        layout.prop(s, "rig")
        c = s.cleanup
        box = layout.box()
        box.label(text="Clean-up")
        row = box.row(align=True)
        row.prop(c, "smoothing")
        sub = row.row()
        sub.enabled = c.smoothing
        sub.prop(c, "smoothing_amount")
        box.prop(c, "foot_lock")
        box.prop(c, "heading")
        b = s.bake_settings
        col = layout.column(align=True)
        for prop in ("frame_start", "use_scene_fps", "set_scene_range"):
            col.prop(b, prop)
        row = layout.row()
        row.enabled = has_track
        row.operator("mocap.bake", icon="ACTION")


class DEPTHMOCAP_UL_bone_map(bpy.types.UIList):
    """One row per mapped bone: the human rig's bone -> a bone of the character (searchable)."""

    def draw_item(self, context, layout, data, item, icon, active_data, active_propname, index=0):
        row = layout.row(align=True)
        row.prop(item, "source", text="", emboss=False)
        row.label(text="", icon="FORWARD")
        rig = context.scene.depth_mocap.target_rig
        if rig is not None and rig.type == "ARMATURE":
            row.prop_search(item, "target", rig.data, "bones", text="")
        else:
            row.prop(item, "target", text="")


class DEPTHMOCAP_PT_retarget(_Panel, bpy.types.Panel):
    bl_label = "Retarget"
    bl_idname = "DEPTHMOCAP_PT_retarget"
    bl_parent_id = "DEPTHMOCAP_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s = context.scene.depth_mocap
        layout = self.layout
        layout.prop(s, "target_rig")
        row = layout.row(align=True)
        row.operator("mocap.bone_map_detect", icon="VIEWZOOM")
        row.operator("mocap.bone_map_load", text="", icon="FILEBROWSER")
        row.operator("mocap.bone_map_save", text="", icon="FILE_TICK")
        if s.bone_map.preset:
            layout.label(text=f"Preset: {s.bone_map.preset}")
        row = layout.row()
        row.template_list("DEPTHMOCAP_UL_bone_map", "", s.bone_map, "pairs", s.bone_map, "active_index", rows=6)
        col = row.column(align=True)
        col.operator("mocap.bone_map_add", text="", icon="ADD")
        col.operator("mocap.bone_map_remove", text="", icon="REMOVE")
        r = s.retarget
        layout.prop(r, "root_motion")
        row = layout.row(align=True)
        row.prop(r, "auto_scale")
        sub = row.row()
        sub.enabled = not r.auto_scale
        sub.prop(r, "scale")
        row = layout.row()
        row.enabled = bool(s.track_dir) and s.target_rig is not None
        row.operator("mocap.retarget", icon="MOD_ARMATURE")


class DEPTHMOCAP_PT_robot(_Panel, bpy.types.Panel):
    """Robots (issue 7): import a URDF / MJCF robot, retarget the track onto it, bake a robot motion file."""

    bl_label = "Robot"
    bl_idname = "DEPTHMOCAP_PT_robot"
    bl_parent_id = "DEPTHMOCAP_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        s = context.scene.depth_mocap
        r = s.robot_settings
        layout = self.layout
        layout.prop(r, "preset")
        if r.preset == "FILE":
            layout.prop(r, "filepath")
        row = layout.row(align=True)
        row.operator("mocap.import_robot", icon="IMPORT").use_settings = True
        row.prop(r, "meshes", text="", icon="MESH_DATA")
        layout.prop(r, "robot")
        layout.prop(r, "map_path")
        col = layout.column(align=True)
        col.prop(r, "collision")
        col.prop(r, "rate_hz")
        row = layout.row()
        row.enabled = bool(s.track_dir)
        row.operator("mocap.retarget_robot", icon="MOD_ARMATURE")
        layout.operator("mocap.bake_robot_motion", icon="ACTION")


class DEPTHMOCAP_PT_export(_Panel, bpy.types.Panel):
    bl_label = "Export"
    bl_idname = "DEPTHMOCAP_PT_export"
    bl_parent_id = "DEPTHMOCAP_PT_main"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        row = self.layout.row(align=True)
        row.operator("mocap.export_bvh", icon="EXPORT")
        row.operator("mocap.export_fbx", icon="EXPORT")


def menu_import(self, context):
    self.layout.operator("mocap.import_clip", text="Depth Clip (DepthMocap)")
    self.layout.operator("mocap.import_robot", text="Robot (URDF/MJCF)")


CLASSES = (DEPTHMOCAP_PT_main, DEPTHMOCAP_PT_track, DEPTHMOCAP_PT_bake, DEPTHMOCAP_UL_bone_map,
           DEPTHMOCAP_PT_retarget, DEPTHMOCAP_PT_robot, DEPTHMOCAP_PT_export)
