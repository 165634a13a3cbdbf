"""Depth clips: one streaming reader per file format behind :func:`open_clip`.

See :mod:`.base` for the depth convention (float32 metres, 0 = no measurement).
"""
from __future__ import annotations

from .base import DepthClip, DepthFrame, rate_from_timestamps, validate_depth
from .canonical import CanonicalClip, CanonicalClipWriter, write_canonical_clip
from .detect import FORMATS, detect_format, open_clip
from .memory import MemoryClip
from .mkv import MkvClip, azure_depth_intrinsics
from .npz import NpzClip
from .rosbag import RosbagClip
from .tum import TumClip
from .undistort import UndistortedClip, UndistortReport, undistort_clip

__all__ = [
    "DepthClip",
    "DepthFrame",
    "validate_depth",
    "rate_from_timestamps",
    "CanonicalClip",
    "CanonicalClipWriter",
    "write_canonical_clip",
    "TumClip",
    "MemoryClip",
    "NpzClip",
    "MkvClip",
    "azure_depth_intrinsics",
    "RosbagClip",
    "FORMATS",
    "detect_format",
    "open_clip",
    "UndistortedClip",
    "UndistortReport",
    "undistort_clip",
]
