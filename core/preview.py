"""Point-cloud preview of depth frames and the camera model Blender needs (pure numerics)."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .camera import Intrinsics, backproject
from .errors import ConfigError
from .frames import T_BCAM_CAM, transform_points

__all__ = ["ImportConfig", "PreviewConfig", "preview_points_bcam", "BlenderCameraParams", "blender_camera_params"]


@dataclass(frozen=True)
class PreviewConfig:
    """How the import builds its animated point cloud.

    stride: keep every ``stride``-th pixel row and column (1 = every pixel).
    max_depth_m: drop points farther than this (0 = keep all).
    point_radius_m: display radius of a point.
    """

    stride: int = 2
    max_depth_m: float = 0.0
    point_radius_m: float = 0.006

    def __post_init__(self) -> None:
        if isinstance(self.stride, bool) or not isinstance(self.stride, int) or not 1 <= self.stride <= 32:
            raise ConfigError(f"preview stride must be a whole number from 1 to 32, got {self.stride!r}")
        if not (math.isfinite(self.max_depth_m) and 0 <= self.max_depth_m <= 100):
            raise ConfigError(f"preview max depth must be 0 (off) to 100 m, got {self.max_depth_m!r}")
        if not (math.isfinite(self.point_radius_m) and 0 < self.point_radius_m <= 0.5):
            raise ConfigError(f"point radius must be in (0, 0.5] m, got {self.point_radius_m!r}")


def preview_points_bcam(depth_m: np.ndarray, intr: Intrinsics, config: PreviewConfig) -> np.ndarray:
    """(N, 3) float32 points of a depth frame in the *Blender camera* frame (y up, -z forward)."""
    pts = backproject(depth_m, intr, config.stride)
    if config.max_depth_m > 0:
        pts = pts[pts[:, 2] <= config.max_depth_m]
    return transform_points(T_BCAM_CAM, pts)


@dataclass(frozen=True)
class BlenderCameraParams:
    """A Blender camera equivalent to pinhole intrinsics.

    Blender measures the focal length and shifts against the sensor's fitted dimension
    (``sensor_fit``; the fitted dimension gets ``sensor_width_mm`` whichever it is); non-square
    pixels become the scene's pixel aspect.
    """

    lens_mm: float
    sensor_width_mm: float
    sensor_fit: str
    shift_x: float
    shift_y: float
    resolution_x: int
    resolution_y: int
    pixel_aspect_x: float
    pixel_aspect_y: float


def blender_camera_params(intr: Intrinsics, sensor_width_mm: float = 36.0) -> BlenderCameraParams:
    """Blender camera settings reproducing ``intr`` (pixel-centre principal point convention).

    The fitted dimension is the larger one. With fx != fy, Blender's pixel aspect carries the
    ratio: Blender's focal length matches fx horizontally and pixels are ``fx/fy`` times as tall.
    """
    w, h = intr.width, intr.height
    # Blender's pixel aspect: a pixel is pixel_aspect_x wide and pixel_aspect_y tall, so the
    # focal lengths in pixels relate as fy / fx = pixel_aspect_x / pixel_aspect_y.
    if intr.fy >= intr.fx:
        pax, pay = intr.fy / intr.fx, 1.0
    else:
        pax, pay = 1.0, intr.fx / intr.fy
    ycor = pay / pax  # Blender's name for the y correction of the view plane
    fit = "HORIZONTAL" if w * pax >= h * pay else "VERTICAL"
    # Blender measures view-plane extents and shifts in x-pixel units against `viewfac`, the
    # fitted dimension (W, or ycor * H); the continuous principal point is c + 0.5.
    if fit == "HORIZONTAL":
        lens = intr.fx * sensor_width_mm / w
        viewfac = float(w)
    else:
        lens = intr.fy * sensor_width_mm / h
        viewfac = ycor * h
    shift_x = (w / 2.0 - (intr.cx + 0.5)) / viewfac
    shift_y = ((intr.cy + 0.5) - h / 2.0) * ycor / viewfac
    return BlenderCameraParams(lens, sensor_width_mm, fit, shift_x, shift_y, w, h, pax, pay)


@dataclass(frozen=True)
class ImportConfig:
    """Settings of "Import Depth Clip" (one Blender property group maps to it).

    cache_dir: where clips that are not already canonical folders are converted to one
    (the image sequence and the preview read it); "" = automatic (beside the saved .blend,
    else the system temporary folder).
    set_scene: set the scene's resolution, pixel aspect, frame rate and frame range to the clip's.
    camera_height_m: height of the imported camera above the world origin (extrinsics are
    unknown at import; the camera looks along world +Y).
    """

    preview: PreviewConfig = PreviewConfig()
    cache_dir: str = ""
    set_scene: bool = True
    camera_height_m: float = 1.0
    frame_start: int = 1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.camera_height_m) and -100 <= self.camera_height_m <= 100):
            raise ConfigError(f"camera height must be within +-100 m, got {self.camera_height_m!r}")
        if isinstance(self.frame_start, bool) or not isinstance(self.frame_start, int) or abs(self.frame_start) > 1_000_000:
            raise ConfigError(f"start frame must be a whole number within +-1e6, got {self.frame_start!r}")
