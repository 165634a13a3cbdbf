"""The 14 key-points of the thesis (Table 6.1) and their names in files.

Names are in the order used by every ``points`` array (``depth_mocap.keypoints/1``):
"left" is the subject's left.
"""
from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .camera import Intrinsics
from .errors import ClipFormatError

__all__ = [
    "KEYPOINT_NAMES", "KEYPOINT_INDEX", "UPPER_BODY_KEYPOINTS", "KEYPOINTS_FORMAT_ID", "KEYPOINT_SOURCES",
    "FrameKeypoints", "KeypointTrack", "read_keypoints_json",
]

KEYPOINTS_FORMAT_ID = "depth_mocap.keypoints/1"

#: Table 6.1: hd, ws, ls, rs, le, re, lh (left wrist), rh, lp (left pelvis = hip), rp, lk, rk, la, ra.
KEYPOINT_NAMES: tuple[str, ...] = (
    "head", "waist",
    "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow",
    "left_wrist", "right_wrist",
    "left_hip", "right_hip",
    "left_knee", "right_knee",
    "left_ankle", "right_ankle",
)
KEYPOINT_INDEX: dict[str, int] = {n: i for i, n in enumerate(KEYPOINT_NAMES)}

#: Upper-body mode (thesis Ch. 7): head, waist, shoulders, elbows, wrists.
UPPER_BODY_KEYPOINTS: tuple[str, ...] = KEYPOINT_NAMES[:8]



# -- per-frame key-points and whole tracks (``depth_mocap.keypoints/1``) -----------------------

#: How a key-point estimate was obtained (``FrameKeypoints.source``).
KEYPOINT_SOURCES = ("none", "tpose", "skeleton", "slice", "fit", "predicted", "model")


@dataclass(frozen=True)
class FrameKeypoints:
    """Key-points of one frame, OpenCV camera frame, metres, in :data:`KEYPOINT_NAMES` order.

    points_cam_m: (14, 3) float64, NaN rows where there is no estimate.
    visible: (14,) bool, observed in this frame (False for predicted or missing points).
    confidence: (14,) float64 in [0, 1] (0 where there is no estimate).
    source: per key-point one of :data:`KEYPOINT_SOURCES`.
    person_found: whether a person was segmented in the frame.
    diagnostics: free-form per-frame facts (configuration, timings, ...), JSON-serialisable.
    """

    index: int
    time_s: float
    points_cam_m: np.ndarray
    visible: np.ndarray
    confidence: np.ndarray
    source: tuple[str, ...] = ("none",) * 14
    person_found: bool = True
    diagnostics: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        p = np.asarray(self.points_cam_m, dtype=np.float64).reshape(len(KEYPOINT_NAMES), 3)
        v = np.asarray(self.visible, dtype=bool).reshape(len(KEYPOINT_NAMES))
        c = np.asarray(self.confidence, dtype=np.float64).reshape(len(KEYPOINT_NAMES))
        if np.any(np.isinf(p)) or not np.all(np.isfinite(c)) or np.any((c < 0) | (c > 1)):
            raise ValueError("key-points must be finite or NaN, confidences in [0, 1]")
        if np.any(v & np.isnan(p).any(axis=1)):
            raise ValueError("a visible key-point needs a position")
        if len(self.source) != len(KEYPOINT_NAMES) or any(s not in KEYPOINT_SOURCES for s in self.source):
            raise ValueError(f"source must name one of {KEYPOINT_SOURCES} per key-point")
        for name, arr in (("points_cam_m", p), ("visible", v), ("confidence", c)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @classmethod
    def empty(cls, index: int, time_s: float, person_found: bool = False, **diagnostics) -> "FrameKeypoints":
        n = len(KEYPOINT_NAMES)
        return cls(index, time_s, np.full((n, 3), np.nan), np.zeros(n, bool), np.zeros(n), ("none",) * n,
                   person_found, dict(diagnostics))

    def to_json(self) -> dict:
        pts = [None if np.isnan(row).any() else [round(float(x), 5) for x in row] for row in self.points_cam_m]
        return {"index": int(self.index), "time_s": round(float(self.time_s), 6), "points": pts,
                "visible": [bool(x) for x in self.visible],
                "confidence": [round(float(x), 4) for x in self.confidence]}


@dataclass(frozen=True)
class KeypointTrack:
    """Key-points of a whole clip (the result of ``depth-mocap track``'s detection step)."""

    fps: float
    intrinsics: Intrinsics
    frames: tuple[FrameKeypoints, ...]
    body: str = "full"
    names: tuple[str, ...] = KEYPOINT_NAMES
    diagnostics: dict = field(default_factory=dict)

    def points(self) -> np.ndarray:
        """(N, 14, 3) positions (NaN where none)."""
        return np.stack([f.points_cam_m for f in self.frames]) if self.frames else np.zeros((0, 14, 3))

    def visible(self) -> np.ndarray:
        return np.stack([f.visible for f in self.frames]) if self.frames else np.zeros((0, 14), bool)

    def confidence(self) -> np.ndarray:
        return np.stack([f.confidence for f in self.frames]) if self.frames else np.zeros((0, 14))

    def to_json(self) -> dict:
        i = self.intrinsics
        return {"format": KEYPOINTS_FORMAT_ID, "fps": self.fps,
                "camera": {"width": i.width, "height": i.height, "fx": i.fx, "fy": i.fy, "cx": i.cx, "cy": i.cy},
                "names": list(self.names), "frames": [f.to_json() for f in self.frames],
                **({"undistortion": self.diagnostics["undistortion"]} if "undistortion" in self.diagnostics else {})}

    def write(self, path: str | os.PathLike) -> Path:
        p = Path(path)
        p.write_text(json.dumps(self.to_json(), separators=(",", ":")) + "\n", encoding="utf-8")
        return p


def read_keypoints_json(path: str | os.PathLike) -> KeypointTrack:
    """Read a ``depth_mocap.keypoints/1`` file (ours, the simulator's ground truth, or another tool's)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ClipFormatError(f"{p}: not a readable key-point JSON file ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != KEYPOINTS_FORMAT_ID:
        raise ClipFormatError(f"{p}: 'format' must be {KEYPOINTS_FORMAT_ID!r}")
    try:
        names = tuple(doc["names"])
        if names != KEYPOINT_NAMES:
            raise ClipFormatError(f"{p}: key-point names must be {list(KEYPOINT_NAMES)} in this order")
        cam = doc["camera"]
        intr = Intrinsics(cam["width"], cam["height"], cam["fx"], cam["fy"], cam["cx"], cam["cy"])
        fps = float(doc["fps"])
        if not (math.isfinite(fps) and fps > 0):
            raise ClipFormatError(f"{p}: fps must be positive, got {doc['fps']!r}")
        frames = []
        for k, fr in enumerate(doc["frames"]):
            pts = np.array([[np.nan] * 3 if q is None else q for q in fr["points"]], dtype=np.float64)
            frames.append(FrameKeypoints(int(fr["index"]), float(fr["time_s"]), pts, fr["visible"],
                                         fr["confidence"],
                                         tuple("none" if q is None else "model" for q in fr["points"]),
                                         any(q is not None for q in fr["points"])))
    except ClipFormatError:
        raise
    except (KeyError, TypeError, ValueError) as exc:
        raise ClipFormatError(f"{p}: malformed key-point file ({type(exc).__name__}: {exc})") from None
    return KeypointTrack(fps, intr, tuple(frames))
