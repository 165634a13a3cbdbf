"""A depth clip held in memory: frames given as arrays (simulations, tests, scripts)."""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from ..camera import Intrinsics
from ..errors import ClipFormatError
from .base import DepthClip

__all__ = ["MemoryClip"]


class MemoryClip(DepthClip):
    """``frames``: a sequence of (H, W) depth arrays in metres (0 / NaN = no measurement) for the
    camera ``intrinsics``; ``timestamps_s`` (N,) increasing seconds, default ``i / fps``. Frames are
    validated (shape, finiteness) when read, like every other reader's. ``distortion``: the
    frames' lens distortion (a dict as the readers state it, e.g. :meth:`core.lens.LensDistortion.as_dict`)."""

    format_name = "memory"

    def __init__(self, frames: Sequence[np.ndarray], intrinsics: Intrinsics, fps: float = 30.0,
                 timestamps_s: np.ndarray | None = None, name: str = "memory",
                 distortion: dict | None = None) -> None:
        if not isinstance(intrinsics, Intrinsics):
            raise ClipFormatError(f"intrinsics must be a core.camera.Intrinsics, got {type(intrinsics).__name__}")
        if not (isinstance(fps, (int, float)) and np.isfinite(fps) and fps > 0):
            raise ClipFormatError(f"fps must be a positive number, got {fps!r}")
        self._frames = list(frames)
        if not self._frames:
            raise ClipFormatError("a memory clip needs at least one frame")
        n = len(self._frames)
        ts = np.arange(n) / float(fps) if timestamps_s is None else np.asarray(timestamps_s, dtype=np.float64)
        if ts.shape != (n,) or not np.all(np.isfinite(ts)) or np.any(np.diff(ts) <= 0):
            raise ClipFormatError(f"timestamps_s must be {n} finite, strictly increasing seconds")
        self.path = Path(f"<{name}>")
        self.intrinsics = intrinsics
        self.depth_unit_m = 0.001
        self.fps = float(fps)
        self.timestamps_s = ts - ts[0]
        self.distortion = distortion

    def _read_depth_m(self, index: int) -> np.ndarray:
        return self._frames[index]
