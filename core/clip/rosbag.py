"""ROS1 bags (v2.0): Intel RealSense ``.bag`` recordings and generic ROS depth bags.

Read with the ``rosbags`` library (no ROS installation). The depth stream is a
``sensor_msgs/Image`` topic with encoding ``16UC1`` / ``mono16`` (raw units) or ``32FC1``
(float metres, NaN = no measurement):

- RealSense (``realsense-viewer`` / ``rs-record``): ``/device_0/sensor_0/Depth_0/image/data``,
  intrinsics in ``.../Depth_0/info/camera_info`` (``sensor_msgs/CameraInfo``) and the depth
  unit in the ``std_msgs/Float32`` topic ``/device_0/sensor_0/option/Depth Units/value``;
- generic ROS bags: any Image topic with one of those encodings plus a CameraInfo topic of
  the same size (the one whose name shares the longest prefix with the image topic). 16-bit
  depth without a depth-unit topic is millimetres (ROS REP 118).

When several depth-encoded image topics exist, one whose name contains ``depth`` (and not
``aligned``) is taken; otherwise pass ``topic=``. Streaming: opening reads only the bag's
index (connection, time and byte position of every message) and the first message of the
topics it inspects; a frame's chunk is decompressed and its one message deserialised on
request (the last chunk is cached, so sequential reading decompresses each chunk once).
The camera intrinsics are taken from the first CameraInfo message and assumed constant;
frame times are the bag's record times of the image messages. ROS bags carry no checksums:
damaged pixel bytes cannot be detected, damaged record structure raises ClipFormatError.
"""
from __future__ import annotations

import heapq
import math
import os
import struct
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import CalibrationError, ClipFormatError
from .base import DEFAULT_FPS, DepthClip, rate_from_timestamps

__all__ = ["RosbagClip", "ROSBAG_MAGIC", "DEPTH_ENCODINGS"]

ROSBAG_MAGIC = b"#ROSBAG V2.0\n"
#: image encoding -> (numpy dtype without byte order, raw values are metres)
DEPTH_ENCODINGS = {"16UC1": ("u2", False), "mono16": ("u2", False), "32FC1": ("f4", True)}
_IMAGE, _INFO, _FLOAT32 = "sensor_msgs/msg/Image", "sensor_msgs/msg/CameraInfo", "std_msgs/msg/Float32"
_OP_MSGDATA, _OP_CONNECTION = 0x02, 0x07
_U32 = struct.Struct("<I")
_typestore = None


def _store():
    global _typestore
    if _typestore is None:
        from rosbags.typesys import Stores, get_typestore

        _typestore = get_typestore(Stores.ROS1_NOETIC)
    return _typestore


def _common_prefix(a: str, b: str) -> int:
    """Number of leading topic-name components ``a`` and ``b`` share."""
    n = 0
    for x, y in zip(a.strip("/").split("/"), b.strip("/").split("/")):
        if x != y:
            break
        n += 1
    return n


class RosbagClip(DepthClip):
    """Reader of the depth image topic of a ROS1 bag.

    ``topic``: the image topic to read; None picks it (see the module docstring). Attributes
    beyond :class:`DepthClip`: ``topic``, ``camera_info_topic``, ``encoding`` and
    ``distortion`` (``{"model": CameraInfo.distortion_model, "D": [...]}``).
    """

    def __init__(self, path: str | os.PathLike, topic: str | None = None):
        from rosbags.rosbag1 import Reader

        self.path = Path(path)
        self._chunk_pos, self._chunk = -1, b""
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except Exception as exc:  # the library raises ReaderError, struct.error, AssertionError ...
            raise ClipFormatError(
                f"{self.path}: cannot be read as a ROS1 bag v2.0 ({type(exc).__name__}: {exc}). The bag is "
                "truncated or was not closed properly (its index at the end is missing); 'rosbag reindex' can "
                "repair an interrupted recording"
            ) from None
        try:
            self._open(topic)
        except BaseException:
            self.close()
            raise

    # -- opening ------------------------------------------------------------------------
    def _open(self, topic: str | None) -> None:
        where = str(self.path)
        by_topic: dict[str, list] = {}
        for conn in self._reader.connections:
            by_topic.setdefault(conn.topic, []).append(conn)
        types = {t: conns[0].msgtype for t, conns in by_topic.items()}
        self._entries = {t: self._index(by_topic[t]) for t in types if types[t] in (_IMAGE, _INFO, _FLOAT32)}
        listing = ", ".join(f"{t} ({types[t]})" for t in sorted(types)) or "none"
        images = [t for t in sorted(types) if types[t] == _IMAGE and self._entries[t]]
        if not images:
            raise ClipFormatError(f"{where}: holds no sensor_msgs/Image messages; topics: {listing}")
        first = {t: self._message(self._entries[t][0], _IMAGE, f"{where} topic {t}") for t in images}
        depth = [t for t in images if first[t].encoding in DEPTH_ENCODINGS]
        if topic is not None:
            if topic not in first:
                raise ClipFormatError(f"{where}: no image topic {topic!r}; image topics: {', '.join(images)}")
            if topic not in depth:
                raise ClipFormatError(f"{where}: topic {topic} has encoding {first[topic].encoding!r}; depth needs "
                                      f"one of {', '.join(DEPTH_ENCODINGS)}")
        else:
            topic = self._pick_topic(depth, where, {t: first[t].encoding for t in images})
        self.topic = topic
        msg = first[topic]
        self.encoding = msg.encoding
        width, height = int(msg.width), int(msg.height)

        self.intrinsics, self.distortion, self.camera_info_topic = self._camera_info(types, width, height, where)
        notes = [f"depth topic {topic} ({self.encoding}), intrinsics from {self.camera_info_topic}"]
        if DEPTH_ENCODINGS[self.encoding][1]:
            self.depth_unit_m = 1.0
        else:
            self.depth_unit_m = self._depth_unit(types, where, notes)

        times = np.array([e[0] for e in self._entries[topic]], dtype=np.int64)
        self.timestamps_s = (times - times[0]).astype(np.float64) * 1e-9
        rate = rate_from_timestamps(self.timestamps_s)
        self.fps, self.fps_assumed = (rate, False) if rate is not None else (DEFAULT_FPS, True)
        if self.fps_assumed:
            notes.append(f"single frame: {DEFAULT_FPS:g} fps assumed")
        kind = "RealSense .bag" if topic.startswith("/device_") else "ROS1 bag"
        self.format_name = f"{kind} ({topic}, {self.encoding})"
        self.notes = tuple(notes)
        self._check_nonempty()

    def _index(self, conns) -> list[tuple[int, int, int]]:
        """(time ns, chunk position, offset in chunk) of every message of ``conns``, by time."""
        lists = [[(e.time, e.chunk_pos, e.offset) for e in self._reader.indexes.get(c.id, [])] for c in conns]
        return list(heapq.merge(*lists))

    @staticmethod
    def _pick_topic(depth: list[str], where: str, encodings: dict[str, str]) -> str:
        if len(depth) == 1:
            return depth[0]
        named = [t for t in depth if "depth" in t.lower()]
        if len(named) > 1:
            named = [t for t in named if "aligned" not in t.lower()] or named
        if len(named) == 1:
            return named[0]
        found = "; ".join(f"{t} ({e})" for t, e in encodings.items())
        if not depth:
            raise ClipFormatError(f"{where}: no depth image topic (encoding {', '.join(DEPTH_ENCODINGS)}); "
                                  f"image topics: {found}")
        raise ClipFormatError(f"{where}: several depth image topics ({', '.join(depth)}); choose one with topic=...")

    def _camera_info(self, types: dict, width: int, height: int, where: str):
        infos = [t for t in types if types[t] == _INFO and self._entries[t]]
        usable, seen = [], []
        for t in infos:
            info = self._message(self._entries[t][0], _INFO, f"{where} topic {t}")
            seen.append(f"{t} ({info.width}x{info.height})")
            if (int(info.width), int(info.height)) == (width, height):
                usable.append((_common_prefix(t, self.topic), t, info))
        if not usable:
            have = "; ".join(seen) if seen else "none"
            raise CalibrationError(
                f"{where}: no sensor_msgs/CameraInfo for the {width}x{height} depth topic {self.topic} (camera info "
                f"topics: {have}); record the camera_info topic with the depth images"
            )
        _, t, info = max(usable, key=lambda u: u[0])
        K = np.asarray(info.K, dtype=np.float64).reshape(3, 3)
        if K[0, 0] == 0 or K[1, 1] == 0:
            raise CalibrationError(f"{where}: {t} holds no calibration (K has zero focal lengths); the camera "
                                   "was not calibrated when recording")
        try:
            intr = Intrinsics(width, height, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
        except CalibrationError as exc:
            raise CalibrationError(f"{where} topic {t}: {exc}") from None
        distortion = {"model": str(info.distortion_model), "D": [float(d) for d in np.asarray(info.D).ravel()]}
        return intr, distortion, t

    def _depth_unit(self, types: dict, where: str, notes: list[str]) -> float:
        topics = [t for t in types if types[t] == _FLOAT32 and self._entries[t] and "depth units" in t.lower()]
        if not topics:
            notes.append("no 'Depth Units' option topic: 16-bit depth assumed to be millimetres (0.001 m)")
            return 0.001
        t = max(topics, key=lambda name: _common_prefix(name, self.topic))
        unit = float(self._message(self._entries[t][0], _FLOAT32, f"{where} topic {t}").data)
        if not (math.isfinite(unit) and 1e-6 <= unit <= 1.0):
            raise CalibrationError(f"{where}: {t} = {unit!r} is not a plausible depth unit (metres per raw unit)")
        notes.append(f"depth unit {unit:g} m from {t}")
        return unit

    # -- messages -----------------------------------------------------------------------
    def _raw(self, entry: tuple[int, int, int]) -> bytes:
        """Serialised bytes of the message at index ``entry`` (time, chunk position, offset)."""
        _, chunk_pos, offset = entry
        if chunk_pos != self._chunk_pos:
            # rosbags keeps each chunk's data position, size and decompressor in Reader.chunks
            chunk = self._reader.chunks[chunk_pos]
            self._reader.bio.seek(chunk.datapos)
            packed = self._reader.bio.read(chunk.datasize)
            if len(packed) != chunk.datasize:
                raise ValueError("chunk ends early (truncated bag)")
            self._chunk, self._chunk_pos = chunk.decompressor(packed), chunk_pos
        data, pos = self._chunk, offset
        while True:  # records: u32 header length, header fields 'name=value', u32 data length, data
            (hlen,) = _U32.unpack_from(data, pos)
            header, pos = data[pos + 4:pos + 4 + hlen], pos + 4 + hlen
            (dlen,) = _U32.unpack_from(data, pos)
            body, pos = data[pos + 4:pos + 4 + dlen], pos + 4 + dlen
            if len(body) != dlen:
                raise ValueError("record ends early")
            op = self._op(header)
            if op == _OP_MSGDATA:
                return body
            if op != _OP_CONNECTION:
                raise ValueError(f"expected a message record, found op {op}")

    @staticmethod
    def _op(header: bytes) -> int:
        pos = 0
        while pos + 4 <= len(header):
            (flen,) = _U32.unpack_from(header, pos)
            name, _, value = header[pos + 4:pos + 4 + flen].partition(b"=")
            if name == b"op" and len(value) == 1:
                return value[0]
            pos += 4 + flen
        raise ValueError("record header has no op field")

    def _message(self, entry, msgtype: str, where: str):
        try:
            return _store().deserialize_ros1(self._raw(entry), msgtype)
        except Exception as exc:  # corrupt bytes can make the deserialiser raise almost anything
            raise ClipFormatError(
                f"{where}: message cannot be decoded as {msgtype} ({type(exc).__name__}: {exc})"
            ) from None

    # -- frames -------------------------------------------------------------------------
    def _read_depth_m(self, index: int) -> np.ndarray:
        label = self.frame_label(index)
        msg = self._message(self._entries[self.topic][index], _IMAGE, label)
        w, h = self.intrinsics.width, self.intrinsics.height
        if msg.encoding != self.encoding:
            raise ClipFormatError(f"{label}: encoding changed from {self.encoding} to {msg.encoding}")
        if (int(msg.width), int(msg.height)) != (w, h):
            raise ClipFormatError(f"{label}: frame is {msg.width}x{msg.height}, the clip's camera is {w}x{h}")
        kind, metres = DEPTH_ENCODINGS[self.encoding]
        dtype = np.dtype((">" if msg.is_bigendian else "<") + kind)
        row = w * dtype.itemsize
        step = int(msg.step)
        data = np.asarray(msg.data, dtype=np.uint8).ravel()
        if step < row or data.size < step * (h - 1) + row:
            raise ClipFormatError(f"{label}: image data holds {data.size} bytes, too few for {w}x{h} "
                                  f"{self.encoding} with row step {step}")
        rows = np.lib.stride_tricks.as_strided(data, shape=(h, row), strides=(step, 1))
        raw = np.ascontiguousarray(rows).view(dtype).reshape(h, w)
        if metres:
            return raw.astype(np.float32)
        return raw.astype(np.float32) * np.float32(self.depth_unit_m)

    def frame_label(self, index: int) -> str:
        return f"{self.path} topic {self.topic} frame {index}"

    def close(self) -> None:
        reader, self._reader = getattr(self, "_reader", None), None
        if reader is not None and reader.bio is not None:
            reader.close()
        self._chunk = b""
