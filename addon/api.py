"""Scriptable scene API: what the operators call, usable from any Blender Python script.

    from bl_ext.user_default.depth_mocap.addon import api   # or the dev package name
    result = api.import_clip("/path/to/clip")

All numerics come from ``core``; this module only writes the scene, in one place per task.
"""
from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import bpy
from mathutils import Matrix
import numpy as np

from ..core.clip import CanonicalClip, open_clip
from ..core.clip.convert import to_canonical
from ..core.errors import ClipFormatError
from ..core.frames import T_CAM_BCAM, default_T_world_cam
from ..core.preview import ImportConfig, blender_camera_params
from ..core.progress import Job, Progress, drain
from . import compat, pointcloud

__all__ = ["PreparedClip", "ImportResult", "import_clip_job", "create_clip_objects", "import_clip", "cache_root"]


@dataclass(frozen=True)
class PreparedClip:
    """A clip ready to show: its canonical folder (the source itself, or a converted cache)."""

    source_path: str
    canonical: CanonicalClip
    info: dict
    converted: bool


@dataclass(frozen=True)
class ImportResult:
    camera_object: str
    cloud_object: str
    image: str
    frame_start: int
    frame_end: int
    info: dict
    canonical_path: str
    converted: bool

    def summary(self) -> str:
        i = self.info
        return (
            f"Imported {Path(self.source_path_display).name}: {i['frames']} frames {i['width']}x{i['height']} "
            f"at {i['fps']:g} fps ({i['format']}), frames {self.frame_start}-{self.frame_end}"
            + (f"; converted to {self.canonical_path}" if self.converted else "")
        )

    @property
    def source_path_display(self) -> str:
        return self.info["path"]


def cache_root(config: ImportConfig) -> Path:
    """Folder where non-canonical clips are converted: the setting, else beside the .blend, else temp."""
    if config.cache_dir:
        return Path(bpy.path.abspath(config.cache_dir))
    if bpy.data.filepath:
        return Path(bpy.data.filepath).parent / "depth_mocap_cache"
    from .preferences import root_package

    addon = bpy.context.preferences.addons.get(root_package())
    if addon is not None and addon.preferences is not None and addon.preferences.default_cache_dir:
        return Path(bpy.path.abspath(addon.preferences.default_cache_dir))
    return Path(tempfile.gettempdir()) / "depth_mocap_cache"


def _cache_folder(clip, config: ImportConfig) -> Path:
    src = Path(clip.path).resolve()
    st = src.stat()
    key = hashlib.sha1(f"{src}|{st.st_size}|{st.st_mtime_ns}".encode()).hexdigest()[:10]
    return cache_root(config) / f"{src.stem}_{key}"


def _resolve_clip_path(path: str) -> Path:
    # Absolute, so the saved .blend finds its clip from any working directory.
    p = Path(bpy.path.abspath(path)).resolve()
    # Picking camera.json or depth.txt in the file browser means "this folder".
    if p.is_file() and p.name in ("camera.json", "depth.txt"):
        p = p.parent
    return p


def import_clip_job(path: str, config: ImportConfig = ImportConfig()) -> "Job[PreparedClip]":
    """Open (and if needed convert) a clip; touches nothing in ``bpy.data``. Cancellable."""
    p = _resolve_clip_path(path)
    clip = open_clip(p)
    try:
        info = clip.describe()
        yield Progress("open", 1, 1)
        if isinstance(clip, CanonicalClip):
            return PreparedClip(str(p), clip, info, False)
        folder = _cache_folder(clip, config)
        if folder.is_dir():
            try:
                cached = CanonicalClip(folder)
                if len(cached) == len(clip):
                    return PreparedClip(str(p), cached, info, True)
            except ClipFormatError:
                pass
            canon = yield from to_canonical(clip, folder, overwrite=True)
        else:
            canon = yield from to_canonical(clip, folder)
        return PreparedClip(str(p), canon, info, True)
    finally:
        clip.close()


def _set_scene_format(scene, prepared: PreparedClip, cam, frame_start: int) -> None:
    r = scene.render
    r.resolution_x, r.resolution_y = cam.resolution_x, cam.resolution_y
    r.resolution_percentage = 100
    r.pixel_aspect_x, r.pixel_aspect_y = cam.pixel_aspect_x, cam.pixel_aspect_y
    fps = prepared.canonical.fps
    base = round(fps) / fps if abs(fps - round(fps)) > 1e-6 else 1.0
    r.fps, r.fps_base = max(1, round(fps)), base
    scene.frame_start = frame_start
    scene.frame_end = frame_start + len(prepared.canonical) - 1


def create_clip_objects(context, prepared: PreparedClip, config: ImportConfig = ImportConfig()) -> ImportResult:
    """Create the camera, the animated point cloud and the depth image sequence for a clip."""
    scene = context.scene
    canon = prepared.canonical
    intr = canon.intrinsics
    name = Path(prepared.source_path).stem or "DepthClip"
    params = blender_camera_params(intr)

    cam_data = bpy.data.cameras.new(f"{name}_camera")
    cam_data.lens = params.lens_mm
    cam_data.sensor_width = params.sensor_width_mm
    cam_data.sensor_height = params.sensor_width_mm  # used when the fit is VERTICAL
    cam_data.sensor_fit = params.sensor_fit
    cam_data.shift_x, cam_data.shift_y = params.shift_x, params.shift_y
    cam_data.clip_start, cam_data.clip_end = 0.05, 100.0
    cam_obj = bpy.data.objects.new(f"{name}_camera", cam_data)
    T_world_bcam = default_T_world_cam(config.camera_height_m) @ T_CAM_BCAM
    cam_obj.matrix_world = Matrix([list(row) for row in T_world_bcam])
    scene.collection.objects.link(cam_obj)

    frame_start = config.frame_start
    img = bpy.data.images.load(str(canon.frame_path(0)), check_existing=False)
    img.name = f"{name}_depth"
    img.source = "SEQUENCE"
    compat.set_image_non_color(img)
    cam_data.show_background_images = True
    bg = cam_data.background_images.new()
    bg.image = img
    bg.alpha = 0.8
    iu = bg.image_user
    iu.frame_duration = len(canon)
    iu.frame_start = frame_start
    iu.frame_offset = -1  # files are numbered from 000000
    iu.use_auto_refresh = True

    cloud_obj = pointcloud.create_cloud_object(
        f"{name}_cloud", str(canon.path), frame_start, config.preview, parent=cam_obj
    )
    scene.collection.objects.link(cloud_obj)

    if config.set_scene:
        _set_scene_format(scene, prepared, params, frame_start)
    if scene.camera is None:
        scene.camera = cam_obj
    pointcloud.update_cloud(cloud_obj, scene.frame_current)
    return ImportResult(cam_obj.name, cloud_obj.name, img.name, frame_start,
                        frame_start + len(canon) - 1, prepared.info, str(canon.path), prepared.converted)


def import_clip(path: str, config: ImportConfig = ImportConfig(), context=None) -> ImportResult:
    """Blocking import (scripts, background mode): open/convert then create the objects."""
    prepared = drain(import_clip_job(path, config))
    return create_clip_objects(context or bpy.context, prepared, config)
