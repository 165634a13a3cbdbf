"""The depth-clip abstraction every reader implements.

Depth convention (one for the whole project): a frame is a ``float32`` array of shape
``(height, width)`` holding metres along the optical axis (z of the OpenCV camera frame),
with ``0.0`` meaning *no measurement*. Readers turn every other marker of invalid data
(NaN, inf, negative values, the raw value 0) into 0.0, so downstream code tests ``depth > 0``.

Clips stream: frames are decoded one at a time on request; only an index (file names,
byte offsets, timestamps) is kept in memory.
"""
from __future__ import annotations

import abc
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator

import numpy as np

from ..camera import Intrinsics
from ..errors import ClipFormatError

__all__ = ["DepthClip", "DepthFrame", "validate_depth", "rate_from_timestamps", "MAX_DEPTH_M", "DEFAULT_FPS"]

#: Largest depth any supported sensor reports; larger values are treated as corrupt.
MAX_DEPTH_M = 100.0

#: Frame rate assumed when a file states none and has fewer than two distinct timestamps.
DEFAULT_FPS = 30.0


@dataclass(frozen=True)
class DepthFrame:
    """One decoded frame: ``depth_m`` (H, W) float32 metres (0 = invalid), its index and time."""

    index: int
    time_s: float
    depth_m: np.ndarray


def load_json_object(path: Path, error: type[Exception], what: str = "a JSON object") -> dict:
    """Parse ``path`` as a JSON object, raising ``error`` naming the file for any problem."""
    try:
        doc = json.loads(path.read_bytes())
    except OSError as exc:
        raise error(f"{path}: cannot read ({exc.strerror})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise error(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise error(f"{path}: must hold {what}")
    return doc


def validate_depth(depth_m: np.ndarray, intr: Intrinsics, where: str) -> np.ndarray:
    """Check shape and values of a depth frame in metres; return it as float32 with invalid = 0.

    ``where`` names the file / frame in error messages. Raises :class:`ClipFormatError` when the
    frame has the wrong shape, or when it has no valid pixel at all because it is all NaN
    (a frame of all zeros is legal: the sensor saw nothing).
    """
    arr = np.asarray(depth_m)
    if arr.ndim != 2:
        raise ClipFormatError(f"{where}: a depth frame must be a single-channel 2-D image, got shape {arr.shape}")
    if arr.shape != (intr.height, intr.width):
        raise ClipFormatError(
            f"{where}: frame is {arr.shape[1]}x{arr.shape[0]} pixels but the clip's camera is "
            f"{intr.width}x{intr.height}; all frames of a clip must match its intrinsics"
        )
    if not np.issubdtype(arr.dtype, np.number) or np.issubdtype(arr.dtype, np.complexfloating):
        raise ClipFormatError(f"{where}: depth values must be real numbers, got dtype {arr.dtype}")
    out = arr.astype(np.float32, copy=True)
    if np.issubdtype(arr.dtype, np.floating):
        finite = np.isfinite(out)
        if not finite.any() and out.size:
            raise ClipFormatError(
                f"{where}: every depth value is NaN or infinite; the frame is corrupt (use 0 for 'no measurement')"
            )
        out[~finite] = 0.0
    out[out < 0] = 0.0
    if out.size and float(out.max()) > MAX_DEPTH_M:
        raise ClipFormatError(
            f"{where}: depth values up to {float(out.max()):g} m are absurd (over {MAX_DEPTH_M:g} m); "
            "the depth unit is probably wrong"
        )
    return out


def rate_from_timestamps(timestamps_s: np.ndarray) -> float | None:
    """Median frame rate (frames per second) of increasing timestamps (N,) in seconds.

    None when there are fewer than two distinct timestamps (the rate is then unknown).
    """
    steps = np.diff(np.asarray(timestamps_s, dtype=np.float64))
    steps = steps[steps > 0]
    return float(1.0 / np.median(steps)) if steps.size else None


class DepthClip(abc.ABC):
    """A sequence of depth frames with its camera.

    Attributes every reader sets: ``path`` (Path), ``format_name`` (str), ``intrinsics``
    (:class:`Intrinsics`), ``depth_unit_m`` (metres per raw unit of the file), ``fps`` (nominal
    frames per second) and ``timestamps_s`` ((N,) float64 seconds from the first frame).

    Optional, with class defaults: ``distortion`` (dict of lens-distortion coefficients as the
    file states them, or None when the format has none; frames are read as recorded, the
    tracking pipeline undistorts them through :func:`.undistort.undistort_clip`),
    ``fps_assumed`` (True when the file states no rate and ``fps`` is a default) and ``notes``
    (tuple of human-readable remarks: assumed values, truncation, which intrinsics were used).
    """

    path: Path
    format_name: str
    intrinsics: Intrinsics
    depth_unit_m: float
    fps: float
    timestamps_s: np.ndarray
    distortion: dict | None = None
    fps_assumed: bool = False
    notes: tuple[str, ...] = ()

    # -- what a reader implements -------------------------------------------------------
    @abc.abstractmethod
    def _read_depth_m(self, index: int) -> np.ndarray:
        """Decode frame ``index`` (already range-checked) into metres; may return any float array."""

    def close(self) -> None:  # readers holding a file handle override this
        pass

    # -- shared behaviour ---------------------------------------------------------------
    def __len__(self) -> int:
        return int(len(self.timestamps_s))

    @property
    def n_frames(self) -> int:
        return len(self)

    @property
    def duration_s(self) -> float:
        return float(self.timestamps_s[-1] - self.timestamps_s[0]) if len(self) > 1 else 0.0

    def frame_label(self, index: int) -> str:
        return f"{self.path} frame {index}"

    def depth_m(self, index: int) -> np.ndarray:
        """Frame ``index`` as validated float32 metres (H, W), 0 = no measurement."""
        n = len(self)
        if isinstance(index, bool) or not isinstance(index, (int, np.integer)):
            raise TypeError(f"frame index must be an integer, got {index!r}")
        if index < 0:
            index += n
        if not 0 <= index < n:
            raise IndexError(f"frame {index} is out of range: {self.path} has {n} frames")
        return validate_depth(self._read_depth_m(int(index)), self.intrinsics, self.frame_label(int(index)))

    def frame(self, index: int) -> DepthFrame:
        d = self.depth_m(index)
        i = index % len(self)
        return DepthFrame(i, float(self.timestamps_s[i]), d)

    def __iter__(self) -> Iterator[DepthFrame]:
        for i in range(len(self)):
            yield self.frame(i)

    def frames(self, start: int = 0, stop: int | None = None, step: int = 1) -> Iterator[DepthFrame]:
        for i in range(*slice(start, stop, step).indices(len(self))):
            yield self.frame(i)

    def depth_range_m(self, sample: int = 16) -> tuple[float, float]:
        """(min, max) of valid depth over up to ``sample`` evenly spaced frames (NaN if none valid)."""
        lo, hi = math.inf, -math.inf
        for i in np.unique(np.linspace(0, len(self) - 1, min(sample, len(self))).round().astype(int)):
            d = self.depth_m(int(i))
            v = d[d > 0]
            if v.size:
                lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
        return (lo, hi) if lo <= hi else (math.nan, math.nan)

    def describe(self) -> dict:
        """Summary used by ``depth-mocap info`` and the Blender import report."""
        lo, hi = self.depth_range_m()
        return {
            "path": str(self.path),
            "format": self.format_name,
            "frames": len(self),
            "fps": self.fps,
            "duration_s": self.duration_s,
            "depth_unit_m": self.depth_unit_m,
            "depth_range_m": [lo, hi],
            **self.intrinsics.as_dict(),
            "fps_assumed": self.fps_assumed,
            "distortion": self.distortion,
            "notes": list(self.notes),
        }

    def __enter__(self) -> "DepthClip":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _check_nonempty(self) -> None:
        if len(self) == 0:
            raise ClipFormatError(f"{self.path}: the clip holds no depth frames")
        ts = np.asarray(self.timestamps_s, dtype=np.float64)
        if not np.all(np.isfinite(ts)) or np.any(np.diff(ts) < 0):
            raise ClipFormatError(f"{self.path}: frame timestamps are not finite and increasing")
        if not (math.isfinite(self.fps) and 0 < self.fps <= 10000):
            raise ClipFormatError(f"{self.path}: frame rate {self.fps!r} fps is absurd; expected 0-10000")
