"""Sidebar panel (3D viewport > Mocap) and the File > Import menu entry."""
from __future__ import annotations

import bpy

__all__ = ["DEPTHMOCAP_PT_main", "menu_import", "CLASSES"]


class DEPTHMOCAP_PT_main(bpy.types.Panel):
    bl_label = "DepthMocap"
    bl_idname = "DEPTHMOCAP_PT_main"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Mocap"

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


def menu_import(self, context):
    self.layout.operator("mocap.import_clip", text="Depth Clip (DepthMocap)")


CLASSES = (DEPTHMOCAP_PT_main,)
