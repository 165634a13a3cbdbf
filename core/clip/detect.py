"""Format detection and the single entry point :func:`open_clip`."""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import ClipFormatError
from .base import DepthClip

__all__ = ["FORMATS", "detect_format", "open_clip"]

#: format key -> human description (README's table of supported formats)
FORMATS = {
    "canonical": "depth_mocap.clip/1 folder (camera.json + frames/*.png, 16-bit)",
}


def detect_format(path: str | os.PathLike) -> str:
    """Key of :data:`FORMATS` for ``path``, decided from its content, or :class:`ClipFormatError`."""
    p = Path(path)
    if not p.exists():
        raise ClipFormatError(f"{p}: no such file or folder")
    if p.is_dir() and (p / "camera.json").exists():
        return "canonical"
    raise ClipFormatError(
        f"{p}: not a depth clip of a known format; supported: " + "; ".join(FORMATS.values())
    )


def open_clip(path: str | os.PathLike) -> DepthClip:
    """Open any supported depth clip for streaming."""
    fmt = detect_format(path)
    if fmt == "canonical":
        from .canonical import CanonicalClip

        return CanonicalClip(path)
    raise AssertionError(fmt)
