"""The project's canonical clip format ``depth_mocap.clip/1``.

A folder holding ``camera.json`` and ``frames/000000.png``, ``frames/000001.png`` ... :
16-bit single-channel PNGs whose value is ``depth / depth_unit_m`` (0 = no measurement).
``camera.json`` is::

    {"format": "depth_mocap.clip/1", "width": W, "height": H, "fx": ..., "fy": ...,
     "cx": ..., "cy": ..., "depth_unit_m": 0.001, "fps": 30.0}

Frame ``i`` is at ``i / fps`` seconds. An optional ``"distortion"`` states the lens distortion of
the frames (:meth:`core.lens.LensDistortion.as_dict`, e.g. ``{"model": "brown_conrady", "k1": ...,
"p1": ..., "k6": ..., "max_radius": 1.74}``, or a reader's dict such as an Azure Kinect MKV's);
the tracker undistorts such frames (:mod:`.undistort`).
"""
from __future__ import annotations

import json
import math
import os
import re
import struct
from pathlib import Path
from typing import Iterable

import cv2
import numpy as np

from ..camera import Intrinsics
from ..errors import CalibrationError, ClipFormatError
from .base import DepthClip, load_json_object

__all__ = [
    "CanonicalClip",
    "CanonicalClipWriter",
    "write_canonical_clip",
    "FORMAT_ID",
    "read_png_header",
    "check_png16",
    "read_png16",
]

FORMAT_ID = "depth_mocap.clip/1"
_FRAME_RE = re.compile(r"^(\d{6})\.png$")
_PNG_SIG = b"\x89PNG\r\n\x1a\n"
_COLOUR_TYPES = {0: "grayscale", 2: "RGB", 3: "palette", 4: "grayscale+alpha", 6: "RGBA"}


def read_png_header(path: Path) -> tuple[int, int, int, int]:
    """(width, height, bit_depth, colour_type) from a PNG's IHDR, without decoding it."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(33)
    except OSError as exc:
        raise ClipFormatError(f"{path}: cannot read ({exc.strerror})") from None
    if len(head) < 33 or head[:8] != _PNG_SIG or head[12:16] != b"IHDR":
        raise ClipFormatError(f"{path}: not a PNG file (bad or truncated header)")
    w, h, bit_depth, colour = struct.unpack(">IIBB", head[16:26])
    return w, h, bit_depth, colour


def check_png16(path: Path, width: int, height: int, size_source: str) -> None:
    """Raise :class:`ClipFormatError` unless ``path`` is a 16-bit grayscale PNG of ``width`` x ``height``.

    Reads only the PNG header. ``size_source`` names where the expected size comes from.
    """
    w, h, bit_depth, colour = read_png_header(path)
    if bit_depth != 16 or colour != 0:
        raise ClipFormatError(
            f"{path}: is a {bit_depth}-bit {_COLOUR_TYPES.get(colour, 'unknown')} PNG; depth frames must be "
            "16-bit single-channel (grayscale) PNGs"
        )
    if (w, h) != (width, height):
        raise ClipFormatError(f"{path}: is {w}x{h} pixels but {size_source} says {width}x{height}")


def read_png16(path: Path, width: int, height: int, size_source: str) -> np.ndarray:
    """Decode a 16-bit grayscale PNG into a (height, width) uint16 array, or :class:`ClipFormatError`."""
    check_png16(path, width, height, size_source)
    try:
        buf = np.fromfile(path, dtype=np.uint8)
    except OSError as exc:
        raise ClipFormatError(f"{path}: cannot read ({exc.strerror})") from None
    raw = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
    if raw is None or raw.dtype != np.uint16 or raw.shape != (height, width):
        raise ClipFormatError(f"{path}: the PNG is truncated or corrupt and cannot be decoded")
    return raw


def _load_camera_json(folder: Path) -> dict:
    cam_path = folder / "camera.json"
    if not cam_path.is_file():
        raise ClipFormatError(
            f"{folder}: no camera.json; a depth_mocap.clip/1 folder needs camera.json beside frames/ "
            "(see docs/formats.md, 'Canonical clip format')"
        )
    cam = load_json_object(cam_path, ClipFormatError)
    if cam.get("format") != FORMAT_ID:
        raise ClipFormatError(f"{cam_path}: 'format' must be {FORMAT_ID!r}, got {cam.get('format')!r}")
    missing = [k for k in ("width", "height", "fx", "fy", "cx", "cy", "depth_unit_m", "fps") if k not in cam]
    if missing:
        raise ClipFormatError(f"{cam_path}: missing keys {', '.join(missing)}")
    return cam


def _check_unit(unit, where) -> float:
    try:
        u = float(unit)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: depth_unit_m must be a number, got {unit!r}") from None
    if not (math.isfinite(u) and 1e-6 <= u <= 1.0):
        raise CalibrationError(f"{where}: depth_unit_m = {unit!r} is absurd; use metres per raw unit, e.g. 0.001")
    return u


class CanonicalClip(DepthClip):
    """Reader of a ``depth_mocap.clip/1`` folder."""

    format_name = "depth_mocap.clip/1"

    def __init__(self, folder: str | os.PathLike):
        self.path = Path(folder)
        cam = _load_camera_json(self.path)
        where = str(self.path / "camera.json")
        try:
            self.intrinsics = Intrinsics(cam["width"], cam["height"], cam["fx"], cam["fy"], cam["cx"], cam["cy"])
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None
        self.depth_unit_m = _check_unit(cam["depth_unit_m"], where)
        try:
            self.fps = float(cam["fps"])
        except (TypeError, ValueError):
            raise ClipFormatError(f"{where}: fps must be a number, got {cam['fps']!r}") from None
        if not (math.isfinite(self.fps) and 0 < self.fps <= 10000):
            raise ClipFormatError(f"{where}: fps = {cam['fps']!r} is absurd; expected 0-10000 frames per second")
        frames_dir = self.path / "frames"
        if not frames_dir.is_dir():
            raise ClipFormatError(f"{self.path}: no frames/ folder")
        indices = sorted(int(m.group(1)) for m in map(_FRAME_RE.match, os.listdir(frames_dir)) if m)
        if not indices:
            raise ClipFormatError(f"{frames_dir}: holds no frames (expected 000000.png, 000001.png, ...)")
        if indices[0] != 0 or indices[-1] != len(indices) - 1:
            gaps = sorted(set(range(indices[-1] + 1)) - set(indices))[:5]
            raise ClipFormatError(
                f"{frames_dir}: frame numbers must run 000000.png ... without gaps; missing "
                + ", ".join(f"{g:06d}.png" for g in gaps)
            )
        dist = cam.get("distortion")
        if dist is not None and not isinstance(dist, dict):
            raise CalibrationError(f"{where}: 'distortion' must be an object of coefficients, got {dist!r}")
        self.distortion = dist
        self._frames_dir = frames_dir
        self.timestamps_s = np.arange(len(indices), dtype=np.float64) / self.fps
        self._check_nonempty()

    def frame_path(self, index: int) -> Path:
        return self._frames_dir / f"{index:06d}.png"

    def frame_label(self, index: int) -> str:
        return str(self.frame_path(index))

    def _read_depth_m(self, index: int) -> np.ndarray:
        raw = read_png16(self.frame_path(index), self.intrinsics.width, self.intrinsics.height, "camera.json")
        return raw.astype(np.float32) * np.float32(self.depth_unit_m)


class CanonicalClipWriter:
    """Streams depth frames (metres, 0 = invalid) into a new ``depth_mocap.clip/1`` folder.

    Refuses to write into a folder that already holds files unless ``overwrite=True``.
    Depths that do not fit 16 bits at ``depth_unit_m`` are written as 0 (no measurement) and
    counted in ``n_clipped``. ``distortion``: the frames' lens distortion (a dict, written to
    camera.json as it is; None = an ideal pinhole).
    """

    def __init__(self, folder: str | os.PathLike, intrinsics: Intrinsics, fps: float,
                 depth_unit_m: float = 0.001, overwrite: bool = False, distortion: dict | None = None):
        self.path = Path(folder)
        self.intrinsics = intrinsics
        self.depth_unit_m = _check_unit(depth_unit_m, str(self.path))
        if not (math.isfinite(fps) and 0 < fps <= 10000):
            raise ClipFormatError(f"fps {fps!r} is absurd; expected 0-10000")
        self.fps = float(fps)
        if self.path.exists() and any(self.path.iterdir()) and not overwrite:
            raise ClipFormatError(
                f"{self.path} already exists and is not empty; choose a new folder or pass overwrite"
            )
        frames = self.path / "frames"
        if overwrite and frames.is_dir():
            for p in frames.glob("*.png"):
                p.unlink()
        frames.mkdir(parents=True, exist_ok=True)
        self.n_frames = 0
        self.n_clipped = 0
        cam = {"format": FORMAT_ID, **intrinsics.as_dict(), "depth_unit_m": self.depth_unit_m, "fps": self.fps}
        if distortion is not None:
            cam["distortion"] = dict(distortion)
        (self.path / "camera.json").write_text(json.dumps(cam, indent=2) + "\n", encoding="utf-8")

    def write(self, depth_m: np.ndarray) -> Path:
        d = np.asarray(depth_m, dtype=np.float32)
        if d.shape != (self.intrinsics.height, self.intrinsics.width):
            raise ClipFormatError(
                f"frame {self.n_frames} has shape {d.shape}, expected ({self.intrinsics.height}, {self.intrinsics.width})"
            )
        raw = np.nan_to_num(d, nan=0.0, posinf=0.0, neginf=0.0) / np.float32(self.depth_unit_m)
        over = raw > 65535.0
        self.n_clipped += int(np.count_nonzero(over))
        raw[over | (raw < 0)] = 0.0
        out = self.path / "frames" / f"{self.n_frames:06d}.png"
        ok, enc = cv2.imencode(".png", np.rint(raw).astype(np.uint16), [cv2.IMWRITE_PNG_COMPRESSION, 6])
        if not ok:
            raise ClipFormatError(f"{out}: PNG encoding failed")
        enc.tofile(out)
        self.n_frames += 1
        return out

    def __enter__(self) -> "CanonicalClipWriter":
        return self

    def __exit__(self, *exc) -> None:
        pass


def write_canonical_clip(folder, frames_m: Iterable[np.ndarray], intrinsics: Intrinsics, fps: float,
                         depth_unit_m: float = 0.001, overwrite: bool = False) -> CanonicalClip:
    """Write every frame of ``frames_m`` (metres) to a new canonical clip and return its reader."""
    writer = CanonicalClipWriter(folder, intrinsics, fps, depth_unit_m, overwrite)
    for d in frames_m:
        writer.write(d)
    return CanonicalClip(folder)
