"""Track: detection and model solve as one job (progress bar, Esc cancels), results saved to disk."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty

from ..addon import api
from ..addon.jobs import ModalJobOperator
from ..core.errors import ClipFormatError

__all__ = ["MOCAP_OT_track"]


class MOCAP_OT_track(ModalJobOperator, bpy.types.Operator):
    """Track the subject in the clip (key-points + 25-DOF model) and save the result in the cache folder"""

    bl_idname = "mocap.track"
    bl_label = "Track"
    bl_options = {"REGISTER", "UNDO"}

    filepath: StringProperty(name="Clip", subtype="FILE_PATH", default="",
                             description="Clip to track (empty: the last imported clip)")
    out_dir: StringProperty(name="Output Folder", subtype="DIR_PATH", default="",
                            description="Where the track files go (empty: a folder per clip in the cache folder)")
    align_camera: BoolProperty(name="Align Camera", default=True,
                               description="Move the clip's imported camera to where the track found it "
                                           "(floor at z = 0), so the point cloud lines up with the rig")
    overlays: BoolProperty(name="Overlays", default=False,
                           description="Also draw the detector's overlay of every frame (templates and limbs "
                                       "coloured by label) and show it behind the clip's camera view (features method)")

    def make_job(self, context):
        s = context.scene.depth_mocap
        clip = self.filepath or s.last_clip
        if not clip:
            raise ClipFormatError("no clip to track: import a clip first (Mocap > Import Depth Clip)")
        config = s.track_settings.to_config()
        out = self.out_dir or str(api.track_folder(clip, s.import_settings.to_config()))
        self._clip = clip
        self._overlays = self.overlays or s.track_settings.overlays
        return api.track_job(clip, config, out, overlays=self._overlays)

    def finish(self, context, outputs):
        context.scene.depth_mocap.track_dir = outputs.folder
        moved = api.align_clip_camera(context, outputs, self._clip) if self.align_camera else []
        shown = None
        if self._overlays:
            shown = api.show_overlays(context, outputs, api.clip_cameras(self._clip),
                                      context.scene.depth_mocap.import_settings.frame_start)
        self.report({"INFO"}, outputs.summary() + (f"; camera {', '.join(moved)} placed" if moved else "")
                    + (f"; overlays {shown} behind the camera view" if shown else ""))
        return {"FINISHED"}


CLASSES = (MOCAP_OT_track,)
