"""Scene settings (``scene.depth_mocap``); each property group maps to one core config."""
from __future__ import annotations

from dataclasses import dataclass

import bpy
from bpy.props import (BoolProperty, CollectionProperty, EnumProperty, FloatProperty, IntProperty, PointerProperty,
                       StringProperty)

from ..core.preview import ImportConfig, PreviewConfig

__all__ = ["DEPTHMOCAP_PG_import", "DEPTHMOCAP_PG_track", "DEPTHMOCAP_PG_cleanup", "DEPTHMOCAP_PG_retarget",
           "DEPTHMOCAP_PG_bake", "DEPTHMOCAP_PG_bone_pair", "DEPTHMOCAP_PG_bone_map", "DEPTHMOCAP_PG_robot",
           "DEPTHMOCAP_PG_scene",
           "BakeSettings", "CLASSES"]


class DEPTHMOCAP_PG_import(bpy.types.PropertyGroup):
    stride: IntProperty(name="Preview Stride", default=2, min=1, max=32,
                        description="Show every n-th pixel row and column of the depth image as a point")
    max_depth_m: FloatProperty(name="Max Depth", default=0.0, min=0.0, max=100.0, unit="LENGTH",
                               description="Hide points farther than this (0 = show all)")
    point_radius_m: FloatProperty(name="Point Radius", default=0.006, min=0.0005, max=0.5, unit="LENGTH")
    cache_dir: StringProperty(name="Cache Folder", subtype="DIR_PATH", default="",
                              description="Where clips that are not canonical folders are converted "
                                          "(empty: beside the saved .blend, else the temporary folder)")
    set_scene: BoolProperty(name="Set Scene Format", default=True,
                            description="Set the scene resolution, frame rate and frame range to the clip's")
    camera_height_m: FloatProperty(name="Camera Height", default=1.0, min=-100, max=100, unit="LENGTH")
    frame_start: IntProperty(name="Start Frame", default=1)

    def to_config(self) -> ImportConfig:
        return ImportConfig(
            preview=PreviewConfig(stride=self.stride, max_depth_m=self.max_depth_m,
                                  point_radius_m=self.point_radius_m),
            cache_dir=self.cache_dir, set_scene=self.set_scene,
            camera_height_m=self.camera_height_m, frame_start=self.frame_start,
        )

    def from_config(self, config: ImportConfig) -> None:
        self.stride = config.preview.stride
        self.max_depth_m = config.preview.max_depth_m
        self.point_radius_m = config.preview.point_radius_m
        self.cache_dir = config.cache_dir
        self.set_scene = config.set_scene
        self.camera_height_m = config.camera_height_m
        self.frame_start = config.frame_start


_METHODS = (
    ("fused", "Fused", "Bayesian fusion of key-point and ICP hypotheses (Ch. 6; the most accurate, default)"),
    ("features", "Features", "Key-points + constrained IK (about 3x faster)"),
    ("lpicp", "LP-ICP", "Fit the model's surface to all depth points, LP-labelled segments (Ch. 5)"),
    ("icp", "ICP", "Plain ICP baseline (Sec. 5.3)"),
)


class DEPTHMOCAP_PG_track(bpy.types.PropertyGroup):
    """Maps to :class:`core.pipeline.TrackConfig` (always with the model solve)."""

    method: EnumProperty(name="Method", items=_METHODS, default="fused")
    body: EnumProperty(name="Body", default="full", items=(
        ("full", "Full Body", "All 14 key-points, 25-DOF model"),
        ("upper", "Upper Body", "Head, waist, arms only (seated or cropped subjects)")))
    solver_rate_hz: FloatProperty(name="Solver Rate", default=100.0, min=10.0, max=2000.0, subtype="NONE",
                                  description="Constrained-IK steps per second of clip (Hz) between frames")
    collision: BoolProperty(name="Self-Collision", default=True,
                            description="Keep the model's limbs out of each other")
    subject: StringProperty(name="Subject", default="auto",
                            description="Whom to follow when several people are in view, chosen on the first frame "
                                        "with a person: auto, nearest (to the camera), largest, center (of the "
                                        "image) or a pixel U,V of the depth image; the same person is then followed "
                                        "through the clip")
    height_m: FloatProperty(name="Subject Height", default=0.0, min=0.0, max=2.6, unit="LENGTH",
                            description="Stature used when no T-pose or key-points give the segment lengths "
                                        "(0 = automatic)")
    overlays: BoolProperty(name="Overlays", default=False,
                           description="Also draw the detector's overlay of every frame and show it behind the "
                                       "clip's camera view (features method; not part of the track's settings)")

    def to_config(self):
        from ..core.pipeline import TrackConfig

        return TrackConfig(method=self.method, body=self.body, solve=True, solver_rate_hz=self.solver_rate_hz,
                           collision=self.collision, height_m=self.height_m if self.height_m > 0 else None,
                           subject=self.subject)

    def from_config(self, config) -> None:
        self.method, self.body = config.method, config.body
        self.solver_rate_hz, self.collision = config.solver_rate_hz, config.collision
        self.height_m = config.height_m or 0.0
        self.subject = config.subject


_HEADING_ITEMS = (
    ("keep", "Keep", "Keep the subject's heading as tracked"),
    ("face_camera", "Face Camera", "Turn the animation so the subject faces the camera on average"),
    ("face_-y", "Face -Y", "Turn the animation so the subject faces Blender's front view (-Y) on average"),
)


class DEPTHMOCAP_PG_cleanup(bpy.types.PropertyGroup):
    """Maps to :class:`core.anim.cleanup.CleanupConfig`."""

    smoothing: BoolProperty(name="Smoothing", default=True, description="Low-pass filter the curves (zero phase)")
    smoothing_amount: FloatProperty(name="Amount", default=0.5, min=0.0, max=1.0, subtype="FACTOR",
                                    description="0 = light, 1 = strong smoothing")
    foot_lock: BoolProperty(name="Foot Lock", default=True,
                            description="Hold the feet still while they touch the floor")
    heading: EnumProperty(name="Heading", items=_HEADING_ITEMS, default="keep")

    def to_config(self):
        from ..core.anim.cleanup import CleanupConfig

        return CleanupConfig(smoothing=self.smoothing, smoothing_amount=self.smoothing_amount,
                             foot_lock=self.foot_lock, heading=self.heading)

    def from_config(self, config) -> None:
        self.smoothing, self.smoothing_amount = config.smoothing, config.smoothing_amount
        self.foot_lock, self.heading = config.foot_lock, config.heading


class DEPTHMOCAP_PG_retarget(bpy.types.PropertyGroup):
    """Maps to :class:`core.anim.retarget.RetargetConfig`."""

    root_motion: EnumProperty(name="Root Motion", default="root_bone", items=(
        ("root_bone", "Root Bone", "Move the rig's root (hips) bone"),
        ("in_place", "In Place", "Keep the character in place (height and turns kept)"),
        ("object", "Object", "Move the armature object; the bones animate in place")))
    auto_scale: BoolProperty(name="Automatic Scale", default=True,
                             description="Scale the motion by the rigs' leg (or hip height) ratio")
    scale: FloatProperty(name="Scale", default=1.0, min=0.01, max=100.0,
                         description="Target size / subject size, applied to root translation")

    def to_config(self):
        from ..core.anim.retarget import RetargetConfig

        return RetargetConfig(root_motion=self.root_motion, scale=None if self.auto_scale else self.scale)

    def from_config(self, config) -> None:
        self.root_motion = config.root_motion
        self.auto_scale = config.scale is None
        if config.scale is not None:
            self.scale = config.scale


@dataclass(frozen=True)
class BakeSettings:
    """Blender-side timing of a bake: the scene frame of the clip's first frame, whether to resample
    to the scene's frame rate, and whether to set the scene's frame range to the baked range."""

    frame_start: int = 1
    use_scene_fps: bool = True
    set_scene_range: bool = True


class DEPTHMOCAP_PG_bake(bpy.types.PropertyGroup):
    """Maps to :class:`BakeSettings`."""

    frame_start: IntProperty(name="Start Frame", default=1, description="Scene frame of the clip's first frame")
    use_scene_fps: BoolProperty(name="Scene Frame Rate", default=True,
                                description="Resample to the scene's frame rate (else one key per clip frame)")
    set_scene_range: BoolProperty(name="Set Frame Range", default=True,
                                  description="Set the scene's frame range to the baked frames")

    def to_config(self) -> BakeSettings:
        return BakeSettings(self.frame_start, self.use_scene_fps, self.set_scene_range)

    def from_config(self, config: BakeSettings) -> None:
        self.frame_start, self.use_scene_fps, self.set_scene_range = (
            config.frame_start, config.use_scene_fps, config.set_scene_range)


class DEPTHMOCAP_PG_bone_pair(bpy.types.PropertyGroup):
    source: StringProperty(name="Source", description="Bone of the DepthMocap human rig")
    target: StringProperty(name="Target", description="Bone of your character's armature")


class DEPTHMOCAP_PG_bone_map(bpy.types.PropertyGroup):
    """Maps to :class:`core.anim.bonemap.BoneMap` (editable in the Retarget panel)."""

    pairs: CollectionProperty(type=DEPTHMOCAP_PG_bone_pair)
    active_index: IntProperty(name="Active Pair", default=0)
    preset: StringProperty(name="Preset", default="", description="Preset the map came from")

    def to_config(self):
        from ..core.anim.bonemap import BoneMap

        pairs = tuple((p.source, p.target) for p in self.pairs if p.source and p.target)
        return BoneMap(pairs=pairs, preset=self.preset or "custom")

    def from_config(self, bone_map) -> None:
        self.pairs.clear()
        for src, tgt in bone_map.pairs:
            item = self.pairs.add()
            item.source, item.target = src, tgt
        self.preset = bone_map.preset
        self.active_index = 0


def _poll_armature(self, obj) -> bool:
    return obj.type == "ARMATURE"


def _poll_robot(self, obj) -> bool:
    return obj.type == "ARMATURE" and "depth_mocap_robot" in obj


_ROBOT_PRESETS = (
    ("asimo_like", "ASIMO-like", "DepthMocap's own humanoid, built from primitives (always available)"),
    ("g1", "Unitree G1", "Unitree G1, 29 DOF (needs the example-robot-data package)"),
    ("talos", "Talos", "PAL Robotics Talos (needs the example-robot-data package)"),
    ("FILE", "File", "A URDF (.urdf), xacro (.xacro) or MJCF (.xml) file, as its maker ships it"),
)


class DEPTHMOCAP_PG_robot(bpy.types.PropertyGroup):
    """Robot retargeting settings: the model (``model_spec``) and :class:`core.robot.retarget.RobotRetargetConfig`."""

    preset: EnumProperty(name="Robot", items=_ROBOT_PRESETS, default="asimo_like")
    filepath: StringProperty(name="Robot File", subtype="FILE_PATH", default="",
                             description="URDF, xacro or MJCF model of the robot (Robot = File)")
    map_path: StringProperty(name="Key-point Map", subtype="FILE_PATH", default="",
                             description="Optional correspondence file (depth_mocap.robot_correspondence/1 JSON) "
                                         "placing the 14 key-points on the robot's links; empty: a preset for "
                                         "the robot, else found from its structure")
    robot: PointerProperty(name="Robot Armature", type=bpy.types.Object, poll=_poll_robot,
                           description="The imported robot to bake onto (empty: import the robot when retargeting)")
    meshes: BoolProperty(name="Visual Meshes", default=True, description="Import the robot's visual meshes")
    collision: BoolProperty(name="Self-Collision", default=True,
                            description="Keep the robot's links out of each other (thesis App. A)")
    rate_hz: FloatProperty(name="Solver Rate", default=100.0, min=10.0, max=1000.0,
                           description="Retargeting steps per second (Hz); also the motion's frame rate")

    def model_spec(self) -> str:
        """What :func:`addon.robot.load_robot_model` takes: a preset name or the file."""
        return self.filepath if self.preset == "FILE" else self.preset

    def to_config(self):
        from ..core.robot.retarget import RobotRetargetConfig

        return RobotRetargetConfig(rate_hz=self.rate_hz, collision=self.collision)

    def from_config(self, config) -> None:
        self.rate_hz, self.collision = config.rate_hz, config.collision


class DEPTHMOCAP_PG_scene(bpy.types.PropertyGroup):
    import_settings: PointerProperty(type=DEPTHMOCAP_PG_import)
    track_settings: PointerProperty(type=DEPTHMOCAP_PG_track)
    cleanup: PointerProperty(type=DEPTHMOCAP_PG_cleanup)
    retarget: PointerProperty(type=DEPTHMOCAP_PG_retarget)
    bake_settings: PointerProperty(type=DEPTHMOCAP_PG_bake)
    bone_map: PointerProperty(type=DEPTHMOCAP_PG_bone_map)
    last_clip: StringProperty(name="Last Clip", subtype="FILE_PATH", default="")
    track_dir: StringProperty(name="Track Folder", subtype="DIR_PATH", default="",
                              description="Folder holding the clip's tracking result (poses.npz ...); bakes read it")
    rig: PointerProperty(name="Rig", type=bpy.types.Object, poll=_poll_armature,
                         description="The DepthMocap human rig to bake onto")
    target_rig: PointerProperty(name="Character", type=bpy.types.Object, poll=_poll_armature,
                                description="Your character's armature to retarget onto")
    robot_settings: PointerProperty(type=DEPTHMOCAP_PG_robot)


CLASSES = (DEPTHMOCAP_PG_import, DEPTHMOCAP_PG_track, DEPTHMOCAP_PG_cleanup, DEPTHMOCAP_PG_retarget,
           DEPTHMOCAP_PG_bake, DEPTHMOCAP_PG_bone_pair, DEPTHMOCAP_PG_bone_map, DEPTHMOCAP_PG_robot,
           DEPTHMOCAP_PG_scene)


def register() -> None:
    bpy.types.Scene.depth_mocap = PointerProperty(type=DEPTHMOCAP_PG_scene)


def unregister() -> None:
    del bpy.types.Scene.depth_mocap
