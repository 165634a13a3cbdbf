"""TUM RGB-D benchmark sequences (``rgbd_dataset_freiburg1_xyz`` ...).

Layout: a folder holding ``depth.txt`` (``timestamp filename`` per line, ``#`` starts a
comment, timestamps in seconds) and the 16-bit PNGs it names (``depth/<timestamp>.png``),
640x480, 5000 raw units per metre, 0 = no measurement.

TUM sequences ship no intrinsics file. The reader takes, in this order:

1. ``camera.json`` in the folder, if present: ``{"fx": ..., "fy": ..., "cx": ..., "cy": ...}`` in
   pixels, optionally ``"width"``, ``"height"`` (checked against the PNGs) and
   ``"depth_unit_m"`` (default 1/5000);
2. the published calibration of the Freiburg Kinect the folder name points at
   (``freiburg1`` / ``fr1`` ...), the depth images being registered to the colour camera;
3. the ROS default Kinect intrinsics (525, 525, 319.5, 239.5) otherwise.

``format_name`` and ``notes`` say which one was used. Timestamps are those of ``depth.txt``
relative to the first frame; ``fps`` is their median rate.
"""
from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import CalibrationError, ClipFormatError
from .base import DEFAULT_FPS, DepthClip, load_json_object, rate_from_timestamps
from .canonical import check_png16, read_png16

__all__ = ["TumClip", "TUM_INTRINSICS", "TUM_DEPTH_UNIT_M"]

#: metres per raw unit of TUM depth PNGs (5000 units per metre)
TUM_DEPTH_UNIT_M = 1.0 / 5000.0

#: (fx, fy, cx, cy) in pixels of the 640x480 images, per Freiburg sensor; "ros" = ROS default.
TUM_INTRINSICS: dict[str, tuple[float, float, float, float]] = {
    "freiburg1": (517.3, 516.5, 318.6, 255.3),
    "freiburg2": (520.9, 521.0, 325.1, 249.7),
    "freiburg3": (535.4, 539.2, 320.1, 247.6),
    "ros": (525.0, 525.0, 319.5, 239.5),
}
_TUM_SIZE = (640, 480)
_FREIBURG_RE = re.compile(r"(?:freiburg|(?<![a-z0-9])fr)([123])(?![0-9])", re.IGNORECASE)


def _parse_depth_txt(folder: Path) -> tuple[np.ndarray, list[Path]]:
    """Timestamps (N,) seconds and frame paths listed in ``depth.txt``."""
    list_path = folder / "depth.txt"
    try:
        text = list_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ClipFormatError(f"{list_path}: cannot read ({exc})") from None
    stamps, paths = [], []
    for lineno, line in enumerate(text.splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        parts = line.split()
        try:
            if len(parts) != 2:
                raise ValueError
            stamp = float(parts[0])
            if not math.isfinite(stamp):
                raise ValueError
        except ValueError:
            raise ClipFormatError(
                f"{list_path} line {lineno}: expected 'timestamp filename', got {line!r}"
            ) from None
        stamps.append(stamp)
        paths.append(folder / parts[1])
    if not stamps:
        raise ClipFormatError(f"{list_path}: lists no depth frames")
    ts = np.asarray(stamps, dtype=np.float64)
    bad = np.nonzero(np.diff(ts) <= 0)[0]
    if bad.size:
        raise ClipFormatError(
            f"{list_path}: timestamps must increase; line for {paths[bad[0] + 1].name} is not after the one before"
        )
    missing = [p for p in paths if not p.is_file()]
    if missing:
        raise ClipFormatError(
            f"{list_path}: lists {len(missing)} missing frame file(s), e.g. "
            + ", ".join(str(p) for p in missing[:3])
        )
    return ts, paths


def _load_override(folder: Path) -> dict | None:
    cam_path = folder / "camera.json"
    if not cam_path.exists():
        return None
    cam = load_json_object(cam_path, CalibrationError, "a JSON object with fx, fy, cx, cy")
    missing = [k for k in ("fx", "fy", "cx", "cy") if k not in cam]
    if missing:
        raise CalibrationError(f"{cam_path}: missing keys {', '.join(missing)} (pixels)")
    return cam


class TumClip(DepthClip):
    """Reader of a TUM RGB-D sequence folder (see the module docstring)."""

    def __init__(self, folder: str | os.PathLike):
        self.path = Path(folder)
        ts, self._paths = _parse_depth_txt(self.path)
        width, height = _TUM_SIZE
        cam = _load_override(self.path)
        unit = TUM_DEPTH_UNIT_M
        cam_where = str(self.path / "camera.json")
        if cam is not None:
            width, height = cam.get("width", width), cam.get("height", height)
            values = tuple(cam[k] for k in ("fx", "fy", "cx", "cy"))
            source = "camera.json"
            if "depth_unit_m" in cam:
                unit = cam["depth_unit_m"]
                if isinstance(unit, bool) or not isinstance(unit, (int, float)) or not 1e-6 <= unit <= 1.0:
                    raise CalibrationError(f"{cam_where}: depth_unit_m = {unit!r} is absurd; TUM uses 0.0002")
        else:
            match = None
            for match in _FREIBURG_RE.finditer(self.path.resolve().name):
                pass
            key = f"freiburg{match.group(1)}" if match else "ros"
            values = TUM_INTRINSICS[key]
            source = f"Freiburg {key[-1]} defaults" if match else "ROS default Kinect"
        try:
            self.intrinsics = Intrinsics(width, height, *values)
        except CalibrationError as exc:
            raise CalibrationError(f"{cam_where if cam is not None else self.path}: {exc}") from None
        size_source = cam_where if cam is not None else "the TUM layout (640x480)"
        check_png16(self._paths[0], width, height, size_source)  # header only; frames decode on request
        self._size_source = size_source
        self.depth_unit_m = float(unit)
        self.timestamps_s = ts - ts[0]
        rate = rate_from_timestamps(self.timestamps_s)
        self.fps, self.fps_assumed = (rate, False) if rate is not None else (DEFAULT_FPS, True)
        self.format_name = f"TUM RGB-D ({source} intrinsics)"
        notes = [f"intrinsics: {source} (fx={values[0]:g}, fy={values[1]:g}, cx={values[2]:g}, cy={values[3]:g})"]
        if source == "ROS default Kinect":
            notes.append("the folder name names no Freiburg sensor (freiburg1/2/3); add camera.json to set the "
                         "intrinsics")
        if self.fps_assumed:
            notes.append(f"single frame: {DEFAULT_FPS:g} fps assumed")
        self.notes = tuple(notes)
        self._check_nonempty()

    def frame_path(self, index: int) -> Path:
        return self._paths[index]

    def frame_label(self, index: int) -> str:
        return str(self._paths[index])

    def _read_depth_m(self, index: int) -> np.ndarray:
        raw = read_png16(self._paths[index], self.intrinsics.width, self.intrinsics.height, self._size_source)
        return raw.astype(np.float32) * np.float32(self.depth_unit_m)
