"""Convert any supported clip into the canonical ``depth_mocap.clip/1`` format."""
from __future__ import annotations

import os
import shutil
from pathlib import Path

from ..progress import Job, Progress
from .base import DepthClip
from .canonical import CanonicalClip, CanonicalClipWriter

__all__ = ["to_canonical"]


def to_canonical(clip: DepthClip, folder: str | os.PathLike, overwrite: bool = False,
                 depth_unit_m: float = 0.001) -> "Job[CanonicalClip]":
    """Stream ``clip`` into a new canonical folder; yields progress, returns the new clip.

    If the job is closed early (cancelled) or fails, the partly written folder is removed, so a
    cancelled conversion leaves nothing behind.
    """
    out = Path(folder)
    existed = out.exists()
    writer = CanonicalClipWriter(out, clip.intrinsics, clip.fps, depth_unit_m, overwrite=overwrite,
                                 distortion=clip.distortion)  # the frames stay as recorded, so does their lens
    n = len(clip)
    finished = False
    try:
        for i in range(n):
            writer.write(clip.depth_m(i))
            yield Progress("convert", i + 1, n)
        finished = True
    finally:
        if not finished and not existed:
            shutil.rmtree(out, ignore_errors=True)
    return CanonicalClip(out)
