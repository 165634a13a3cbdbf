"""Depth stacks saved with ``numpy.savez`` / ``numpy.savez_compressed``.

Arrays the reader understands (the ``.npz`` member names)::

    depth          (N, H, W)  integer raw units (times depth_unit_m) or float metres; required
    fx, fy, cx, cy scalars, pixels (pixel-centre convention)   } one of the two is required
    K              (3, 3) camera matrix, pixels                }
    depth_unit_m   scalar, metres per raw unit; default 0.001 for integer depth, 1 for float
    fps            scalar, frames per second; default: median rate of timestamps_s, else 30
    timestamps_s   (N,) increasing seconds; default i / fps

Streaming: only the small arrays are loaded at open. The ``depth`` stack is never read
whole. In an uncompressed archive (``np.savez``) its bytes lie as-is in the zip file, so the
reader memory-maps them (``np.memmap`` at the member's data offset) and a frame is one
slice. In a compressed archive (``np.savez_compressed``) a frame cannot be reached without
inflating the bytes before it: the reader keeps one open decompression stream and moves it
forward, so sequential reading costs one pass over the file, but jumping *back* restarts the
stream from the first frame (slow random access, never more than one frame in memory).
Convert with ``np.savez`` when random access matters.

Integrity: frame reads check no checksum (the zip CRC-32 covers the whole array; a
compressed archive's is checked when a sequential pass reaches the end). Call
:meth:`NpzClip.verify` to check a file of unknown history in one pass.
"""
from __future__ import annotations

import math
import os
import struct
import zipfile
import zlib
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import CalibrationError, ClipFormatError
from .base import DEFAULT_FPS, DepthClip, rate_from_timestamps

__all__ = ["NpzClip", "is_depth_npz"]

#: what zipfile / zlib / numpy raise on damaged archives (NotImplementedError: unknown zip version or
#: compression; RuntimeError: encrypted member)
_ZIP_ERRORS = (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError, KeyError, struct.error,
               zlib.error, NotImplementedError, RuntimeError)
_SMALL_KEYS = ("fx", "fy", "cx", "cy", "K", "depth_unit_m", "fps", "timestamps_s")
_LOCAL_HEADER = struct.Struct("<4s22xHH")  # signature ... file-name length, extra-field length


def is_depth_npz(path: Path) -> bool:
    """True when ``path`` is a zip archive holding a ``depth.npy`` member."""
    try:
        with zipfile.ZipFile(path) as zf:
            return "depth.npy" in zf.namelist()
    except _ZIP_ERRORS:
        return False


def _scalar(value: np.ndarray, key: str, where: str, error: type = CalibrationError) -> float:
    arr = np.asarray(value)
    if arr.size != 1 or arr.dtype.kind not in "uif":
        raise error(f"{where}: '{key}' must be one real number, got an array of shape {arr.shape}, dtype {arr.dtype}")
    return float(arr.reshape(-1)[0])


class NpzClip(DepthClip):
    """Reader of a depth stack in an ``.npz`` archive (see the module docstring for the keys)."""

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        where = str(self.path)
        try:
            self._zip = zipfile.ZipFile(self.path)
        except _ZIP_ERRORS as exc:
            raise ClipFormatError(f"{where}: not a readable .npz (zip) archive ({exc})") from None
        self._memmap: np.memmap | None = None
        self._stream = None  # open decompression stream of the depth member (compressed archives)
        try:
            self._open(where)
        except BaseException:
            self.close()
            raise

    # -- opening ------------------------------------------------------------------------
    def _open(self, where: str) -> None:
        members = {n[:-4]: n for n in self._zip.namelist() if n.endswith(".npy")}
        if "depth" not in members:
            raise ClipFormatError(
                f"{where}: has no 'depth' array (holds: {', '.join(sorted(members)) or 'nothing'}); save the "
                "stack as np.savez(path, depth=frames, fx=..., fy=..., cx=..., cy=..., fps=...)"
            )
        small = self._load_small(members, where)
        self._index_depth(members["depth"], where)
        n, height, width = self._shape
        self.intrinsics = self._intrinsics(small, width, height, where)

        integer = np.issubdtype(self._dtype, np.integer)
        notes = []
        if "depth_unit_m" in small:
            unit = _scalar(small["depth_unit_m"], "depth_unit_m", where)
            if not (math.isfinite(unit) and 1e-6 <= unit <= 1.0):
                raise CalibrationError(f"{where}: depth_unit_m = {unit!r} is absurd; use metres per raw unit, "
                                       "e.g. 0.001 for millimetres")
        elif integer:
            unit = 0.001
            notes.append("no depth_unit_m in the archive: integer depth assumed to be millimetres (0.001 m)")
        else:
            unit = 1.0
        self.depth_unit_m = unit

        ts = None
        if "timestamps_s" in small:
            ts = np.asarray(small["timestamps_s"])
            if ts.shape != (n,) or ts.dtype.kind not in "uif":
                raise ClipFormatError(f"{where}: timestamps_s must hold {n} numbers, one per depth frame "
                                      f"(got shape {ts.shape}, dtype {ts.dtype})")
            ts = ts.astype(np.float64)
            if not (np.all(np.isfinite(ts)) and np.all(np.diff(ts) > 0)):
                raise ClipFormatError(f"{where}: timestamps_s must be finite and strictly increasing")
            ts = ts - ts[0] if n else ts
        if "fps" in small:
            self.fps = _scalar(small["fps"], "fps", where, ClipFormatError)
        else:
            rate = rate_from_timestamps(ts) if ts is not None else None
            if rate is None:
                self.fps, self.fps_assumed = DEFAULT_FPS, True
                notes.append(f"no fps in the archive: {DEFAULT_FPS:g} fps assumed (add fps=... to state it)")
            else:
                self.fps = rate
        if not (math.isfinite(self.fps) and 0 < self.fps <= 10000):
            raise ClipFormatError(f"{where}: fps = {self.fps!r} is absurd; expected 0-10000 frames per second")
        self.timestamps_s = ts if ts is not None else np.arange(n, dtype=np.float64) / self.fps
        kind = "memory-mapped" if self._memmap is not None else "compressed, sequential access"
        self.format_name = f"npz depth stack ({kind})"
        self.notes = tuple(notes)
        self._check_nonempty()

    def _load_small(self, members: dict[str, str], where: str) -> dict[str, np.ndarray]:
        small = {}
        for key in _SMALL_KEYS:
            if key not in members:
                continue
            try:
                with self._zip.open(members[key]) as fh:
                    small[key] = np.lib.format.read_array(fh, allow_pickle=False)
            except _ZIP_ERRORS as exc:
                raise ClipFormatError(f"{where}: array '{key}' cannot be read ({exc})") from None
        return small

    def _index_depth(self, member: str, where: str) -> None:
        """Read the depth member's .npy header and prepare a memory map or a stream; no frame is read."""
        info = self._zip.getinfo(member)
        try:
            with self._zip.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                elif version == (2, 0):
                    shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                else:
                    raise ValueError(f"unsupported .npy format version {version}")
                header_len = fh.tell()
        except _ZIP_ERRORS as exc:
            raise ClipFormatError(f"{where}: the 'depth' array is unreadable ({exc})") from None
        if len(shape) != 3:
            raise ClipFormatError(
                f"{where}: 'depth' has shape {shape}; expected (frames, height, width) (for one frame use depth[None])"
            )
        if dtype.kind not in "uif" or dtype.itemsize < 2:
            raise ClipFormatError(
                f"{where}: 'depth' has dtype {dtype}; expected 16/32-bit integer raw units or float metres "
                "(8-bit images are not depth)"
            )
        self._shape, self._dtype, self._fortran = tuple(int(s) for s in shape), dtype, bool(fortran)
        self._frame_bytes = int(np.prod(self._shape[1:])) * dtype.itemsize
        self._header_len = header_len
        if info.file_size < header_len + self._frame_bytes * self._shape[0]:
            raise ClipFormatError(f"{where}: the 'depth' array is truncated ({info.file_size} bytes for shape {shape})")
        if info.compress_type == zipfile.ZIP_STORED:
            try:
                with open(self.path, "rb") as fh:
                    fh.seek(info.header_offset)
                    sig, name_len, extra_len = _LOCAL_HEADER.unpack(fh.read(_LOCAL_HEADER.size))
                if sig != b"PK\x03\x04":
                    raise ValueError("bad local header signature")
                offset = info.header_offset + _LOCAL_HEADER.size + name_len + extra_len + header_len
                if self._frame_bytes * self._shape[0]:
                    self._memmap = np.memmap(self.path, dtype=dtype, mode="r", offset=offset, shape=self._shape,
                                             order="F" if fortran else "C")
            except _ZIP_ERRORS as exc:
                raise ClipFormatError(f"{where}: the zip entry of 'depth.npy' is damaged ({exc})") from None
        elif fortran:
            raise ClipFormatError(
                f"{where}: 'depth' is a compressed Fortran-ordered array; frames cannot be streamed. Save it "
                "with np.savez (uncompressed) or as a C-ordered array (np.ascontiguousarray)"
            )
        self._member = info

    @staticmethod
    def _intrinsics(small: dict, width: int, height: int, where: str) -> Intrinsics:
        have = [k for k in ("fx", "fy", "cx", "cy") if k in small]
        values = None
        if "K" in small:
            K = np.asarray(small["K"])
            if K.shape != (3, 3) or not np.issubdtype(K.dtype, np.number):
                raise CalibrationError(f"{where}: 'K' must be a 3x3 camera matrix, got shape {K.shape}")
            K = K.astype(np.float64)
            values = (K[0, 0], K[1, 1], K[0, 2], K[1, 2])
            if have:
                scalars = [_scalar(small[k], k, where) for k in ("fx", "fy", "cx", "cy") if k in small]
                if not np.allclose(scalars, [v for k, v in zip(("fx", "fy", "cx", "cy"), values) if k in have],
                                   rtol=1e-6, atol=1e-6):
                    raise CalibrationError(f"{where}: 'K' and the scalars {', '.join(have)} disagree; keep one of them")
        elif len(have) == 4:
            values = tuple(_scalar(small[k], k, where) for k in ("fx", "fy", "cx", "cy"))
        if values is None:
            missing = [k for k in ("fx", "fy", "cx", "cy") if k not in small]
            raise CalibrationError(
                f"{where}: no camera intrinsics; add the scalar arrays {', '.join(missing)} (pixels) or a 3x3 "
                "camera matrix K to the archive"
            )
        try:
            return Intrinsics(width, height, *values)
        except CalibrationError as exc:
            raise CalibrationError(f"{where}: {exc}") from None

    # -- frames -------------------------------------------------------------------------
    def _read_depth_m(self, index: int) -> np.ndarray:
        if self._memmap is not None:
            raw = np.array(self._memmap[index])
        else:
            raw = self._read_streamed(index)
        if np.issubdtype(raw.dtype, np.integer):
            return raw.astype(np.float32) * np.float32(self.depth_unit_m)
        if self.depth_unit_m == 1.0:
            return raw
        return raw.astype(np.float32) * np.float32(self.depth_unit_m)

    def _read_streamed(self, index: int) -> np.ndarray:
        target = self._header_len + index * self._frame_bytes
        try:
            if self._stream is None or self._stream.tell() > target:
                if self._stream is not None:
                    self._stream.close()
                self._stream = self._zip.open(self._member)
            self._stream.seek(target)  # forward: inflates and discards the frames in between
            buf = self._stream.read(self._frame_bytes)
        except _ZIP_ERRORS as exc:
            self._drop_stream()
            raise ClipFormatError(f"{self.frame_label(index)}: compressed data is corrupt ({exc})") from None
        if len(buf) != self._frame_bytes:
            self._drop_stream()
            raise ClipFormatError(f"{self.frame_label(index)}: the 'depth' array ends early (truncated archive)")
        return np.frombuffer(buf, dtype=self._dtype).reshape(self._shape[1:])

    def verify(self) -> None:
        """Check the whole depth array against the archive's CRC-32; :class:`ClipFormatError` if corrupt.

        Reads (and for compressed archives inflates) the array once, 16 MiB at a time. Frame
        reads check no checksum (a compressed archive's CRC is checked only when a sequential
        pass reaches its end), so call this to vet a file of unknown history.
        """
        try:
            with self._zip.open(self._member) as fh:
                while fh.read(16 << 20):
                    pass
        except _ZIP_ERRORS as exc:
            raise ClipFormatError(f"{self.path}: the 'depth' array is corrupt ({exc})") from None

    def _drop_stream(self) -> None:
        if self._stream is not None:
            self._stream.close()
            self._stream = None

    def close(self) -> None:
        self._drop_stream()
        self._memmap = None
        self._zip.close()
