"""Robots: File > Import > Robot (URDF / MJCF), Bake Robot Motion (a robot_motion.npz), Retarget to Robot."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, StringProperty
from bpy_extras.io_utils import ImportHelper

from ..addon import api
from ..addon.jobs import ModalJobOperator
from ..addon.robot import is_robot, load_robot_model
from ..core.errors import ClipFormatError, ConfigError
from .base import MocapOperator

__all__ = ["MOCAP_OT_import_robot", "MOCAP_OT_bake_robot_motion", "MOCAP_OT_retarget_robot", "robot_armature"]


def robot_armature(context, required: bool = True):
    """The robot to bake onto: the Robot panel's armature, else the active object if it is a robot."""
    obj = context.scene.depth_mocap.robot_settings.robot
    if obj is None and is_robot(context.active_object):
        obj = context.active_object
    if obj is None and required:
        raise ConfigError("no robot to bake onto: import one (File > Import > Robot, or Mocap > Robot > Import Robot)")
    return obj


class MOCAP_OT_import_robot(MocapOperator, bpy.types.Operator, ImportHelper):
    """Import a robot model (URDF or MJCF) as an armature with its visual meshes attached to the bones"""

    bl_idname = "mocap.import_robot"
    bl_label = "Import Robot"
    bl_options = {"REGISTER", "UNDO"}

    filter_glob: StringProperty(default="*.urdf;*.xacro;*.xml", options={"HIDDEN"})
    meshes: BoolProperty(name="Visual Meshes", default=True, description="Import the robot's visual meshes")
    use_settings: BoolProperty(name="Use Panel Settings", default=False, options={"HIDDEN", "SKIP_SAVE"},
                               description="Import the robot the Robot panel names (no file browser)")

    def invoke(self, context, event):
        rs = context.scene.depth_mocap.robot_settings
        self.meshes = rs.meshes
        if self.use_settings and (rs.preset != "FILE" or rs.filepath):
            return self.execute(context)
        return ImportHelper.invoke(self, context, event)

    def run(self, context):
        rs = context.scene.depth_mocap.robot_settings
        spec = rs.model_spec() if self.use_settings or not self.filepath else self.filepath
        obj, result = api.import_robot(spec, context, meshes=self.meshes)
        rs.robot = obj
        return result.summary()


class MOCAP_OT_bake_robot_motion(MocapOperator, bpy.types.Operator, ImportHelper):
    """Bake a retargeted robot motion (robot_motion.npz of 'depth-mocap retarget') onto the robot as a new action"""

    bl_idname = "mocap.bake_robot_motion"
    bl_label = "Bake Robot Motion"
    bl_options = {"REGISTER", "UNDO"}

    filename_ext = ".npz"
    filter_glob: StringProperty(default="*.npz", options={"HIDDEN"})

    def run(self, context):
        if not self.filepath:
            raise ConfigError("pick a robot_motion.npz written by 'depth-mocap retarget'")
        b = context.scene.depth_mocap.bake_settings.to_config()
        report = api.bake_robot_motion(context, robot_armature(context), self.filepath, frame_start=b.frame_start,
                                       use_scene_fps=b.use_scene_fps, set_scene_range=b.set_scene_range)
        return report.summary()


class MOCAP_OT_retarget_robot(ModalJobOperator, bpy.types.Operator):
    """Retarget the tracked motion onto the robot (joint and velocity limits, self-collision avoidance) and bake
    it as a new action on the robot's armature (imported first if the Robot panel names none)"""

    bl_idname = "mocap.retarget_robot"
    bl_label = "Retarget to Robot"
    bl_options = {"REGISTER", "UNDO"}

    def make_job(self, context):
        s = context.scene.depth_mocap
        rs = s.robot_settings
        arm = robot_armature(context, required=False)
        spec = arm["depth_mocap_robot"] if arm is not None else rs.model_spec()
        self._arm_name = arm.name if arm is not None else None
        if not s.track_dir:
            raise ClipFormatError("no tracking result yet: track a clip first (Mocap > Track)")
        model = load_robot_model(spec)
        return api.retarget_robot_job(s.track_dir, model, rs.to_config(),
                                      out_dir=api.robot_motion_folder(s.track_dir, model),
                                      map_path=rs.map_path or None)

    def finish(self, context, outcome):
        s = context.scene.depth_mocap
        b = s.bake_settings.to_config()
        arm = bpy.data.objects.get(self._arm_name) if self._arm_name else None
        arm, report = api.finish_robot_retarget(context, outcome, arm, frame_start=b.frame_start,
                                                use_scene_fps=b.use_scene_fps, set_scene_range=b.set_scene_range,
                                                meshes=s.robot_settings.meshes)
        s.robot_settings.robot = arm
        self.report({"INFO"}, report.summary() + (f"; files in {outcome.folder}" if outcome.folder else ""))
        return {"FINISHED"}


CLASSES = (MOCAP_OT_import_robot, MOCAP_OT_bake_robot_motion, MOCAP_OT_retarget_robot)
