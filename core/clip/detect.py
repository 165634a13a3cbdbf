"""Format detection and the single entry point :func:`open_clip`.

Detection looks at content (magic bytes, the files a folder holds), never at the extension
alone, so a renamed file still opens and a mislabelled one fails with a clear message.
"""
from __future__ import annotations

import os
from pathlib import Path

from ..errors import ClipFormatError
from .base import DepthClip

__all__ = ["FORMATS", "detect_format", "open_clip"]

#: format key -> human description (docs/formats.md's table of depth clips)
FORMATS = {
    "canonical": "depth_mocap.clip/1 folder: camera.json + frames/000000.png ... (16-bit PNG, depth_unit_m)",
    "tum": "TUM RGB-D sequence folder: depth.txt + depth/*.png (16-bit, 5000 per metre); Freiburg 1/2/3 "
           "intrinsics from the folder name, or camera.json",
    "npz": ".npz archive (numpy.savez): depth (N, H, W) raw units or metres + fx, fy, cx, cy or K; "
           "optional fps, timestamps_s, depth_unit_m",
    "mkv": "Azure Kinect / Orbbec .mkv (k4arecorder): b16g depth track, factory calibration attached",
    "rosbag": "ROS1 .bag v2.0 (Intel RealSense or generic): sensor_msgs/Image 16UC1/mono16/32FC1 + CameraInfo",
}

_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
_NPY_MAGIC = b"\x93NUMPY"


def _unknown(p: Path, what: str) -> ClipFormatError:
    return ClipFormatError(f"{p}: {what}; supported depth clips: " + "; ".join(FORMATS.values()))


def detect_format(path: str | os.PathLike) -> str:
    """Key of :data:`FORMATS` for ``path``, decided from its content, or :class:`ClipFormatError`.

    A folder is ``tum`` when it holds ``depth.txt`` and ``canonical`` when it holds
    ``camera.json`` or ``frames/``. A file is recognised by its first bytes.
    """
    p = Path(path)
    if not p.exists():
        raise ClipFormatError(f"{p}: no such file or folder")
    if p.is_dir():
        if (p / "depth.txt").is_file():
            return "tum"
        if (p / "camera.json").exists() or (p / "frames").is_dir():
            return "canonical"
        raise _unknown(p, "folder holds neither camera.json + frames/ (canonical) nor depth.txt (TUM)")
    try:
        with open(p, "rb") as fh:
            head = fh.read(64)
    except OSError as exc:
        raise ClipFormatError(f"{p}: cannot read ({exc.strerror})") from None
    from .mkv import EBML_MAGIC
    from .rosbag import ROSBAG_MAGIC

    if head.startswith(EBML_MAGIC):
        return "mkv"
    if head.startswith(ROSBAG_MAGIC):
        return "rosbag"
    if head.startswith(b"#ROSBAG V"):
        version = head[len(b"#ROSBAG V"):].split(b"\n")[0].decode("latin-1")
        raise ClipFormatError(f"{p}: ROS bag version {version}; only v2.0 is supported (convert with 'rosbag fix')")
    if head.startswith(b"PK\x03\x04") or head.startswith(b"PK\x05\x06"):
        from .npz import is_depth_npz

        if is_depth_npz(p):
            return "npz"
        raise _unknown(p, "zip archive without a 'depth' array")
    if head.startswith(_NPY_MAGIC):
        raise _unknown(p, "a bare .npy array carries no intrinsics; save it with np.savez(..., depth=..., fx=...)")
    if head.startswith(_PNG_MAGIC):
        raise _unknown(p, "a single PNG is not a clip; open the folder that holds the frames")
    if not head:
        raise _unknown(p, "empty file")
    raise _unknown(p, f"unknown file type (content does not match any format; extension {p.suffix or 'none'!r})")


def open_clip(path: str | os.PathLike, **options) -> DepthClip:
    """Open any supported depth clip for streaming.

    ``options`` go to the reader; only :class:`~.rosbag.RosbagClip` takes one (``topic``).
    A path to a canonical clip's ``camera.json`` or a TUM ``depth.txt`` opens its folder.
    """
    p = Path(path)
    if p.is_file() and p.name in ("camera.json", "depth.txt"):
        p = p.parent
    fmt = detect_format(p)
    if fmt == "canonical":
        from .canonical import CanonicalClip as reader
    elif fmt == "tum":
        from .tum import TumClip as reader
    elif fmt == "npz":
        from .npz import NpzClip as reader
    elif fmt == "mkv":
        from .mkv import MkvClip as reader
    elif fmt == "rosbag":
        from .rosbag import RosbagClip as reader
    else:  # pragma: no cover - FORMATS and this table are kept together
        raise AssertionError(fmt)
    return reader(p, **options)
