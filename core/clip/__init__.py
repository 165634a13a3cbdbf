"""Depth clips: one streaming reader per file format behind :func:`open_clip`.

See :mod:`.base` for the depth convention (float32 metres, 0 = no measurement).
"""
from __future__ import annotations

from .base import DepthClip, DepthFrame, validate_depth
from .canonical import CanonicalClip, CanonicalClipWriter, write_canonical_clip
from .detect import FORMATS, detect_format, open_clip

__all__ = [
    "DepthClip",
    "DepthFrame",
    "validate_depth",
    "CanonicalClip",
    "CanonicalClipWriter",
    "write_canonical_clip",
    "FORMATS",
    "detect_format",
    "open_clip",
]
