"""File > Import > Depth Clip, and the sidebar's import button."""
from __future__ import annotations

import bpy
from bpy.props import StringProperty
from bpy_extras.io_utils import ImportHelper

from ..addon import api
from ..addon.jobs import ModalJobOperator

__all__ = ["MOCAP_OT_import_clip"]


class MOCAP_OT_import_clip(ModalJobOperator, bpy.types.Operator, ImportHelper):
    """Import a depth clip (canonical folder, .npz, TUM folder, Azure Kinect .mkv, RealSense .bag)
    as a camera, an animated point cloud and a depth image sequence"""

    bl_idname = "mocap.import_clip"
    bl_label = "Import Depth Clip"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default="*.json;*.npz;*.mkv;*.bag;*.txt", options={"HIDDEN"})

    def make_job(self, context):
        self._config = context.scene.depth_mocap.import_settings.to_config()
        return api.import_clip_job(self.filepath or self.directory, self._config)

    def finish(self, context, prepared):
        result = api.create_clip_objects(context, prepared, self._config)
        context.scene.depth_mocap.last_clip = prepared.source_path
        self.report({"INFO"}, result.summary())
        return {"FINISHED"}

    def draw(self, context):
        s = context.scene.depth_mocap.import_settings
        layout = self.layout
        layout.label(text="Pick a clip file, or camera.json / depth.txt of a folder")
        for prop in ("stride", "max_depth_m", "point_radius_m", "set_scene", "camera_height_m", "frame_start", "cache_dir"):
            layout.prop(s, prop)


CLASSES = (MOCAP_OT_import_clip,)
