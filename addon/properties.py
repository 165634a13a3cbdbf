"""Scene settings (``scene.depth_mocap``); each property group maps to one core config."""
from __future__ import annotations

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from ..core.preview import ImportConfig, PreviewConfig

__all__ = ["DEPTHMOCAP_PG_import", "DEPTHMOCAP_PG_scene", "CLASSES"]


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


class DEPTHMOCAP_PG_scene(bpy.types.PropertyGroup):
    import_settings: PointerProperty(type=DEPTHMOCAP_PG_import)
    last_clip: StringProperty(name="Last Clip", subtype="FILE_PATH", default="")


CLASSES = (DEPTHMOCAP_PG_import, DEPTHMOCAP_PG_scene)


def register() -> None:
    bpy.types.Scene.depth_mocap = PointerProperty(type=DEPTHMOCAP_PG_scene)


def unregister() -> None:
    del bpy.types.Scene.depth_mocap
