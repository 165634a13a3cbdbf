"""Undistorted depth clips: a clip whose lens distortion is removed as its frames are read.

:func:`undistort_clip` is what the tracking pipeline (:func:`core.pipeline.track_job`: ``depth-mocap
track`` / ``convert`` and Blender's Track) runs on every clip it opens: for a clip that states lens
distortion (Azure Kinect / Orbbec MKV, RealSense and ROS bags, canonical clips with a
``"distortion"`` in camera.json) it returns an :class:`UndistortedClip` whose frames are those of an
ideal pinhole camera (:func:`core.lens.ideal_intrinsics`), so every pinhole back-projection
downstream (the detector's work grid, the dense fit's point clouds) is exact. The table is built
once per (camera, lens) (:func:`core.lens.undistort_map`); a frame costs one ``cv2.remap`` with
nearest-pixel sampling (0.5 ms for 640x576). Unknown models warn (:class:`~core.lens.DistortionWarning`)
and run on the pinhole model; NaN or absurd coefficients are a :class:`CalibrationError`.
"""
from __future__ import annotations

import json
from dataclasses import dataclass

import numpy as np

from ..camera import Intrinsics
from ..errors import CalibrationError
from ..lens import UndistortMap, UnsupportedDistortionError, lens_distortion, undistort_map, warn_unsupported
from .base import DepthClip

__all__ = ["UndistortedClip", "UndistortReport", "undistort_clip"]


@dataclass(frozen=True)
class UndistortReport:
    """What :func:`undistort_clip` did: ``applied``; ``model`` (the lens model, or the clip's stated
    name when not supported; None without distortion); ``reason`` (one line for reports);
    ``source`` / ``ideal``: the clip's camera and the pinhole it was undistorted into (None when not
    applied)."""

    applied: bool
    model: str | None
    reason: str
    source: Intrinsics | None = None
    ideal: Intrinsics | None = None

    def as_dict(self) -> dict:
        return {"applied": self.applied, "model": self.model, "reason": self.reason,
                "source_camera": None if self.source is None else self.source.as_dict(),
                "ideal_camera": None if self.ideal is None else self.ideal.as_dict()}

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), sort_keys=True)


class UndistortedClip(DepthClip):
    """``clip`` seen through an :class:`~core.lens.UndistortMap`: same frames, times and path;
    ``intrinsics`` = the ideal pinhole, ``distortion`` = None (none is left), ``source_clip`` /
    ``undistort_map`` say where it came from. Closing it closes ``clip``."""

    def __init__(self, clip: DepthClip, umap: UndistortMap):
        self.source_clip = clip
        self.undistort_map = umap
        self.path = clip.path
        self.format_name = f"{clip.format_name}, undistorted"
        self.intrinsics = umap.ideal
        self.depth_unit_m = clip.depth_unit_m
        self.fps = clip.fps
        self.timestamps_s = np.asarray(clip.timestamps_s)
        self.fps_assumed = clip.fps_assumed
        self.notes = tuple(clip.notes) + (umap.summary(),)
        self.distortion = None

    def _read_depth_m(self, index: int) -> np.ndarray:
        return self.undistort_map.apply(self.source_clip.depth_m(index))

    def frame_label(self, index: int) -> str:
        return self.source_clip.frame_label(index)

    def close(self) -> None:
        self.source_clip.close()


def undistort_clip(clip: DepthClip, enabled: bool = True) -> tuple[DepthClip, UndistortReport]:
    """``(clip to track, report)``: an :class:`UndistortedClip` when ``clip`` states a supported,
    nonzero lens distortion and ``enabled``; otherwise ``clip`` itself and why not. A model this
    package does not implement warns (:class:`~core.lens.DistortionWarning`, naming it) and is
    not applied; NaN / absurd coefficients raise :class:`CalibrationError`, unless ``enabled`` is
    False (the frames are left as they are then, so a clip with a corrupt calibration still tracks)."""
    if clip.distortion is None:
        return clip, UndistortReport(False, None, "the clip states no lens distortion")
    try:
        lens = lens_distortion(clip.distortion, str(clip.path))
    except UnsupportedDistortionError as exc:
        warn_unsupported(exc)
        return clip, UndistortReport(False, exc.model, f"distortion model {exc.model!r} is not supported: "
                                                       "tracked on the pinhole model")
    except CalibrationError:
        if enabled:
            raise
        return clip, UndistortReport(False, str(clip.distortion.get("model")), "undistortion turned off (the "
                                     "stated coefficients are unusable): tracked on the pinhole model")
    if lens is None:
        return clip, UndistortReport(False, str(clip.distortion.get("model")),
                                     "the stated distortion coefficients are all zero: nothing to undo")
    if not enabled:
        return clip, UndistortReport(False, lens.model, "undistortion turned off: tracked on the pinhole "
                                                        "model")
    umap = undistort_map(clip.intrinsics, lens)
    return UndistortedClip(clip, umap), UndistortReport(True, lens.model, umap.summary(), clip.intrinsics,
                                                        umap.ideal)
