"""Azure Kinect (and Orbbec K4A-wrapper) recordings: Matroska ``.mkv`` files from ``k4arecorder``.

The depth track is a ``V_MS/VFW/FOURCC`` video track whose BITMAPINFOHEADER (CodecPrivate)
has the fourcc ``b16g``: every frame is one uncompressed (H, W) image of big-endian uint16
millimetres, 0 = no measurement. The IR track uses the same codec, so the track *named*
``DEPTH`` wins; a lone unnamed ``b16g`` track is accepted too. The factory calibration is
the attached file ``calibration.json``.

The reader has its own small EBML parser. At open it walks element headers only: it reads
Info, Tracks, Tags and Attachments (all small) and, inside each Cluster, the few header
bytes of every SimpleBlock / BlockGroup-Block to index the depth frames (byte offset, size,
time = (cluster Timecode + block relative timecode) * TimecodeScale). Block payloads are
read one at a time on request. Elements of unknown size (live recordings that were never
finalised) end where the next top-level element begins. A file cut short (e.g. a recording
that crashed) keeps the frames that are complete before the cut: ``truncated`` is True and
``notes`` says where the file ends.

Intrinsics (:func:`azure_depth_intrinsics`): the calibration stores the depth camera for the
full 1024x1024 sensor, normalised (``cx/W, cy/H, fx/W, fy/H``) with the origin at the
*corner* of the top-left pixel. Each depth mode is a binning and a crop of that image; as in
the Azure Kinect SDK the pixel intrinsics are ``f = f_norm * binned size``, ``c = c_norm *
binned size - crop offset - 0.5`` (the 0.5 moves the origin to the pixel *centre*, the
convention of :mod:`core.camera`). NFOV unbinned is the 1024x1024 image cropped to 640x576
at offset (192, 180): horizontally centred, vertically *not* ((1024 - 576) / 2 would be 224).
"""
from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from ..camera import Intrinsics
from ..errors import CalibrationError, ClipFormatError
from .base import DEFAULT_FPS, DepthClip, rate_from_timestamps

__all__ = ["MkvClip", "azure_depth_intrinsics", "AZURE_DEPTH_MODES", "EBML_MAGIC"]

EBML_MAGIC = b"\x1a\x45\xdf\xa3"

# Element ids (Matroska specification) -------------------------------------------------
_EBML, _DOCTYPE, _SEGMENT = 0x1A45DFA3, 0x4282, 0x18538067
_SEEKHEAD, _INFO, _TRACKS, _CLUSTER, _CUES = 0x114D9B74, 0x1549A966, 0x1654AE6B, 0x1F43B675, 0x1C53BB6B
_ATTACHMENTS, _CHAPTERS, _TAGS = 0x1941A469, 0x1043A770, 0x1254C367
_TIMECODESCALE = 0x2AD7B1
_TRACKENTRY, _TRACKNUMBER, _TRACKTYPE, _CODECID, _CODECPRIVATE = 0xAE, 0xD7, 0x83, 0x86, 0x63A2
_NAME, _DEFAULTDURATION, _VIDEO, _PIXELWIDTH, _PIXELHEIGHT = 0x536E, 0x23E383, 0xE0, 0xB0, 0xBA
_TIMECODE, _SIMPLEBLOCK, _BLOCKGROUP, _BLOCK = 0xE7, 0xA3, 0xA0, 0xA1
_ATTACHEDFILE, _FILENAME, _FILEDATA = 0x61A7, 0x466E, 0x465C
_TAG, _SIMPLETAG, _TAGNAME, _TAGSTRING = 0x7373, 0x67C8, 0x45A3, 0x4487
#: elements that can follow a Cluster inside a Segment: they end an unknown-size Cluster
_SEGMENT_CHILDREN = {_SEEKHEAD, _INFO, _TRACKS, _CLUSTER, _CUES, _ATTACHMENTS, _CHAPTERS, _TAGS, _EBML, _SEGMENT}
_MAX_META_BYTES = 16 << 20  # no metadata element of a sane file is larger

#: Azure depth mode -> (binned calibration size, crop offset in that size, output size), pixels.
#: Values of the Azure Kinect SDK's mode-specific calibration (depth sensor 1024x1024).
AZURE_DEPTH_MODES: dict[str, tuple[tuple[int, int], tuple[int, int], tuple[int, int]]] = {
    "NFOV_2X2BINNED": ((512, 512), (96, 90), (320, 288)),
    "NFOV_UNBINNED": ((1024, 1024), (192, 180), (640, 576)),
    "WFOV_2X2BINNED": ((512, 512), (0, 0), (512, 512)),
    "WFOV_UNBINNED": ((1024, 1024), (0, 0), (1024, 1024)),
}
_AZURE_SENSOR_SIZE = (1024, 1024)
# Azure ModelParameters order after cx, cy, fx, fy (indices 4..13).
_AZURE_DISTORTION_NAMES = ("k1", "k2", "k3", "k4", "k5", "k6", "codx", "cody", "p2", "p1")


class _Truncated(Exception):
    """The file ends inside an element (``args[0]``: byte position, ``args[1]``: what was cut)."""


class _Corrupt(Exception):
    """Bytes that are not a valid element (``args[0]``: byte position, ``args[1]``: reason)."""


def azure_depth_intrinsics(calibration: dict, depth_mode: str,
                           where: str = "calibration.json") -> tuple[Intrinsics, dict]:
    """Pixel intrinsics and distortion of the depth camera for ``depth_mode`` (a key of AZURE_DEPTH_MODES).

    ``calibration``: the parsed Azure Kinect calibration JSON (``CalibrationInformation.Cameras[]``).
    Returns the :class:`Intrinsics` of the mode's output image (pixel-centre origin) and a dict
    of the dimensionless distortion coefficients (Brown-Conrady / rational: k1..k6, p1, p2,
    codx, cody, metric_radius), which the binning and crop leave unchanged.
    """
    if depth_mode not in AZURE_DEPTH_MODES:
        raise CalibrationError(
            f"{where}: depth mode {depth_mode!r} has no depth image; supported: {', '.join(AZURE_DEPTH_MODES)}"
        )
    try:
        cameras = calibration["CalibrationInformation"]["Cameras"]
        depth_cams = [c for c in cameras if c.get("Location") == "CALIBRATION_CameraLocationD0"]
        if not depth_cams:
            raise CalibrationError(f"{where}: no camera with Location CALIBRATION_CameraLocationD0 (the depth camera)")
        cam = depth_cams[0]
        params = [float(v) for v in cam["Intrinsics"]["ModelParameters"]]
        sensor = (int(cam["SensorWidth"]), int(cam["SensorHeight"]))
        model = str(cam["Intrinsics"].get("ModelType", "unknown"))
        metric_radius = float(cam.get("MetricRadius", 0.0))
    except CalibrationError:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        raise CalibrationError(f"{where}: not an Azure Kinect calibration ({type(exc).__name__}: {exc})") from None
    if len(params) < 14 or not all(math.isfinite(v) for v in params):
        raise CalibrationError(f"{where}: the depth camera needs 14 finite ModelParameters, got {len(params)}")
    if sensor != _AZURE_SENSOR_SIZE:
        raise CalibrationError(
            f"{where}: depth sensor is {sensor[0]}x{sensor[1]}, but the depth modes are defined for a "
            f"{_AZURE_SENSOR_SIZE[0]}x{_AZURE_SENSOR_SIZE[1]} sensor"
        )
    (bw, bh), (ox, oy), (w, h) = AZURE_DEPTH_MODES[depth_mode]
    cx_n, cy_n, fx_n, fy_n = params[:4]
    try:
        intr = Intrinsics(w, h, fx_n * bw, fy_n * bh, cx_n * bw - ox - 0.5, cy_n * bh - oy - 0.5)
    except CalibrationError as exc:
        raise CalibrationError(f"{where}: depth camera for {depth_mode}: {exc}") from None
    model_name = model.removeprefix("CALIBRATION_LensDistortionModel")
    distortion = {"model": model_name, **dict(zip(_AZURE_DISTORTION_NAMES, params[4:14])),
                  "metric_radius": metric_radius}
    return intr, distortion


class _Track:
    def __init__(self) -> None:
        self.number = 0
        self.type = 0
        self.codec = ""
        self.private = b""
        self.name = ""
        self.default_duration_ns = 0
        self.width = 0
        self.height = 0

    @property
    def fourcc(self) -> bytes:
        return self.private[16:20] if self.codec == "V_MS/VFW/FOURCC" and len(self.private) >= 20 else b""

    def __repr__(self) -> str:
        return f"track {self.number} {self.name!r} ({self.codec} {self.fourcc.decode('latin-1')!r})"


class MkvClip(DepthClip):
    """Reader of the depth track of an Azure Kinect / Orbbec Matroska recording.

    Attributes beyond :class:`DepthClip`: ``depth_mode`` (e.g. ``"NFOV_UNBINNED"``),
    ``distortion`` (dict, see :func:`azure_depth_intrinsics`), ``calibration`` (the parsed
    attached calibration JSON), ``tags`` (Matroska simple tags, name -> string), ``truncated``.
    """

    depth_unit_m = 0.001

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        try:
            self._fh = open(self.path, "rb")
        except OSError as exc:
            raise ClipFormatError(f"{self.path}: cannot open ({exc.strerror})") from None
        try:
            self._open()
        except BaseException:
            self._fh.close()
            raise

    # -- low-level EBML -----------------------------------------------------------------
    def _read(self, pos: int, n: int) -> bytes:
        self._fh.seek(pos)
        return self._fh.read(n)

    def _header(self, pos: int) -> tuple[int, int, int | None]:
        """(id, data position, data size or None when unknown) of the element starting at ``pos``."""
        head = self._read(pos, 12)
        if not head:
            raise _Truncated(pos, "an element header")
        id_len = 9 - head[0].bit_length()
        if id_len > 4:
            raise _Corrupt(pos, f"byte 0x{head[0]:02x} cannot start an element id")
        if len(head) <= id_len:
            raise _Truncated(pos, "an element header")
        size_len = 9 - head[id_len].bit_length()
        if size_len > 8:
            raise _Corrupt(pos, "invalid element size")
        if len(head) < id_len + size_len:
            raise _Truncated(pos, "an element header")
        eid = int.from_bytes(head[:id_len], "big")
        all_ones = (1 << (7 * size_len)) - 1
        size = int.from_bytes(head[id_len:id_len + size_len], "big") & all_ones
        return eid, pos + id_len + size_len, (None if size == all_ones else size)

    def _children(self, start: int, end: int):
        """(id, position, data position, data size) of the known-size children in [start, end)."""
        pos = start
        while pos < end:
            eid, data, size = self._header(pos)
            if size is None:
                raise _Corrupt(pos, f"element 0x{eid:x} has an unknown size where only Segment/Cluster may")
            if data + size > self._size:
                raise _Truncated(pos, f"element 0x{eid:x}")
            if data + size > end:
                raise _Corrupt(pos, f"element 0x{eid:x} overruns its parent")
            yield eid, pos, data, size
            pos = data + size

    def _meta(self, data: int, size: int) -> bytes:
        if size > _MAX_META_BYTES:
            raise _Corrupt(data, f"a {size}-byte metadata element is implausible")
        return self._read(data, size)

    def _uint(self, data: int, size: int) -> int:
        if size > 8:
            raise _Corrupt(data, "integer element longer than 8 bytes")
        return int.from_bytes(self._read(data, size), "big")

    def _text(self, data: int, size: int) -> str:
        return self._meta(data, size).rstrip(b"\0").decode("utf-8", errors="replace")

    # -- scanning -----------------------------------------------------------------------
    def _open(self) -> None:
        where = str(self.path)
        self._size = os.fstat(self._fh.fileno()).st_size
        if self._read(0, 4) != EBML_MAGIC:
            raise ClipFormatError(f"{where}: not a Matroska (.mkv) file: it does not start with an EBML header")
        self._timecode_scale = 1_000_000
        self._tracks: list[_Track] = []
        self.tags: dict[str, str] = {}
        self._attachments: dict[str, tuple[int, int]] = {}
        self._blocks: dict[int, list[tuple[int, int, int, int]]] = {}  # track -> (ticks, payload pos, size, flags)
        self.truncated = False
        notes: list[str] = []
        try:
            self._scan_file()
        except _Truncated as exc:
            self.truncated = True
            notes.append(f"file is truncated: it ends at byte {self._size} inside {exc.args[1]} (at byte "
                         f"{exc.args[0]}); only the complete frames before the cut are indexed")
        except _Corrupt as exc:
            self.truncated = True
            notes.append(f"corrupt data at byte {exc.args[0]} ({exc.args[1]}); only the frames before it are indexed")
        if not self._tracks:
            reason = notes[-1] if notes else "it has no Tracks element"
            raise ClipFormatError(f"{where}: not a readable Matroska recording: {reason}")
        track = self._depth_track(where)
        self.track_number = track.number
        blocks = sorted(self._blocks.get(track.number, []))
        if not blocks:
            cut = f" ({notes[-1]})" if notes else ""
            raise ClipFormatError(f"{where}: the depth track holds no complete frame{cut}")
        if any(flags & 0x06 for _, _, _, flags in blocks):
            raise ClipFormatError(f"{where}: depth blocks use Matroska lacing, which k4arecord never writes")
        ticks = np.array([b[0] for b in blocks], dtype=np.int64)
        self._offsets = np.array([b[1] for b in blocks], dtype=np.int64)
        self._sizes = np.array([b[2] for b in blocks], dtype=np.int64)
        self.timestamps_s = (ticks - ticks[0]).astype(np.float64) * (self._timecode_scale * 1e-9)

        self.depth_mode = self._depth_mode(track, where)
        self.calibration = self._calibration(where)
        self.intrinsics, self.distortion = azure_depth_intrinsics(
            self.calibration, self.depth_mode, f"{where} (attached {self._calibration_name})")
        if (self.intrinsics.width, self.intrinsics.height) != (track.width, track.height):
            raise ClipFormatError(f"{where}: depth track is {track.width}x{track.height} but depth mode "
                                  f"{self.depth_mode} produces {self.intrinsics.width}x{self.intrinsics.height}")
        if track.default_duration_ns > 0:
            self.fps = 1e9 / track.default_duration_ns
        else:
            rate = rate_from_timestamps(self.timestamps_s)
            self.fps, self.fps_assumed = (rate, False) if rate is not None else (DEFAULT_FPS, True)
            if self.fps_assumed:
                notes.append(f"single frame and no DefaultDuration: {DEFAULT_FPS:g} fps assumed")
        self.format_name = f"Azure Kinect MKV ({self.depth_mode}, factory calibration)"
        self.notes = tuple(notes)
        self._check_nonempty()

    def _scan_file(self) -> None:
        eid, data, size = self._header(0)
        if size is None:
            raise _Corrupt(0, "EBML header of unknown size")
        doctype = ""
        for cid, _, cdata, csize in self._children(data, data + size):
            if cid == _DOCTYPE:
                doctype = self._text(cdata, csize)
        if doctype not in ("matroska", "webm"):
            raise ClipFormatError(f"{self.path}: EBML file of DocType {doctype!r}, not a Matroska recording")
        pos = data + size
        eid, seg_data, seg_size = self._header(pos)
        if eid != _SEGMENT:
            raise _Corrupt(pos, "no Segment after the EBML header")
        seg_end = self._size if seg_size is None else seg_data + seg_size
        pos = seg_data
        while pos < min(seg_end, self._size):
            eid, data, size = self._header(pos)
            if eid == _CLUSTER:
                pos = self._scan_cluster(data, size, seg_end)
                continue
            if eid in (_EBML, _SEGMENT):
                return  # a second, chained segment: not supported, stop at the first one
            if size is None:
                raise _Corrupt(pos, f"top-level element 0x{eid:x} has an unknown size")
            if data + size > self._size:
                raise _Truncated(pos, f"top-level element 0x{eid:x}")
            if eid == _INFO:
                for cid, _, cdata, csize in self._children(data, data + size):
                    if cid == _TIMECODESCALE:
                        self._timecode_scale = self._uint(cdata, csize) or 1_000_000
            elif eid == _TRACKS:
                self._scan_tracks(data, data + size)
            elif eid == _ATTACHMENTS:
                self._scan_attachments(data, data + size)
            elif eid == _TAGS:
                self._scan_tags(data, data + size)
            pos = data + size
        if seg_size is not None and seg_end > self._size:
            raise _Truncated(self._size, "the Segment")

    def _scan_cluster(self, data: int, size: int | None, seg_end: int) -> int:
        """Index the blocks of one Cluster; return the position after it."""
        end = seg_end if size is None else data + size
        pos, timecode = data, None
        while pos < end:
            if pos >= self._size:
                raise _Truncated(pos, "a Cluster")
            eid, cdata, csize = self._header(pos)
            if size is None and eid in _SEGMENT_CHILDREN:
                return pos  # an unknown-size Cluster ends where the next top-level element starts
            if csize is None:
                raise _Corrupt(pos, f"element 0x{eid:x} inside a Cluster has an unknown size")
            if cdata + csize > self._size:
                raise _Truncated(pos, "a block of a Cluster" if eid in (_SIMPLEBLOCK, _BLOCKGROUP) else "a Cluster")
            if cdata + csize > end:
                raise _Corrupt(pos, "a Cluster child overruns the Cluster")
            if eid == _TIMECODE:
                timecode = self._uint(cdata, csize)
            elif eid == _SIMPLEBLOCK:
                self._add_block(cdata, csize, timecode)
            elif eid == _BLOCKGROUP:
                for bid, _, bdata, bsize in self._children(cdata, cdata + csize):
                    if bid == _BLOCK:
                        self._add_block(bdata, bsize, timecode)
            pos = cdata + csize
        return end

    def _add_block(self, data: int, size: int, timecode: int | None) -> None:
        if timecode is None:
            raise _Corrupt(data, "a block precedes its Cluster's Timecode")
        head = self._read(data, min(size, 11))
        track_len = 9 - head[0].bit_length() if head else 9
        if track_len > 8 or len(head) < track_len + 3:
            raise _Corrupt(data, "block header too short")
        track = int.from_bytes(head[:track_len], "big") & ((1 << (7 * track_len)) - 1)
        rel = int.from_bytes(head[track_len:track_len + 2], "big", signed=True)
        flags = head[track_len + 2]
        start = data + track_len + 3
        self._blocks.setdefault(track, []).append((timecode + rel, start, data + size - start, flags))

    def _scan_tracks(self, start: int, end: int) -> None:
        for eid, _, data, size in self._children(start, end):
            if eid != _TRACKENTRY:
                continue
            t = _Track()
            for cid, _, cdata, csize in self._children(data, data + size):
                if cid == _TRACKNUMBER:
                    t.number = self._uint(cdata, csize)
                elif cid == _TRACKTYPE:
                    t.type = self._uint(cdata, csize)
                elif cid == _CODECID:
                    t.codec = self._text(cdata, csize)
                elif cid == _CODECPRIVATE:
                    t.private = self._meta(cdata, csize)
                elif cid == _NAME:
                    t.name = self._text(cdata, csize)
                elif cid == _DEFAULTDURATION:
                    t.default_duration_ns = self._uint(cdata, csize)
                elif cid == _VIDEO:
                    for vid, _, vdata, vsize in self._children(cdata, cdata + csize):
                        if vid == _PIXELWIDTH:
                            t.width = self._uint(vdata, vsize)
                        elif vid == _PIXELHEIGHT:
                            t.height = self._uint(vdata, vsize)
            self._tracks.append(t)

    def _scan_attachments(self, start: int, end: int) -> None:
        for eid, _, data, size in self._children(start, end):
            if eid != _ATTACHEDFILE:
                continue
            name, blob = None, None
            for cid, _, cdata, csize in self._children(data, data + size):
                if cid == _FILENAME:
                    name = self._text(cdata, csize)
                elif cid == _FILEDATA:
                    blob = (cdata, csize)
            if name and blob:
                self._attachments[name] = blob

    def _scan_tags(self, start: int, end: int) -> None:
        def simple_tag(data: int, size: int) -> None:
            name = value = None
            for cid, _, cdata, csize in self._children(data, data + size):
                if cid == _TAGNAME:
                    name = self._text(cdata, csize)
                elif cid == _TAGSTRING:
                    value = self._text(cdata, csize)
                elif cid == _SIMPLETAG:
                    simple_tag(cdata, csize)
            if name and value is not None:
                self.tags.setdefault(name, value)

        for eid, _, data, size in self._children(start, end):
            if eid == _TAG:
                for cid, _, cdata, csize in self._children(data, data + size):
                    if cid == _SIMPLETAG:
                        simple_tag(cdata, csize)

    # -- interpretation -----------------------------------------------------------------
    def _depth_track(self, where: str) -> _Track:
        video16 = [t for t in self._tracks if t.fourcc == b"b16g"]
        named = [t for t in self._tracks if t.name.upper() == "DEPTH"]
        if named:
            track = named[0]
            if track.fourcc != b"b16g":
                raise ClipFormatError(f"{where}: the DEPTH {track} is not uncompressed 16-bit (fourcc b16g)")
        else:
            unnamed = [t for t in video16 if t.name.upper() != "IR"]
            if len(unnamed) != 1:
                raise ClipFormatError(
                    f"{where}: no depth track found (need a track named DEPTH or a single b16g video track); "
                    "tracks: " + ("; ".join(map(repr, self._tracks)) or "none")
                )
            track = unnamed[0]
        if track.width <= 0 or track.height <= 0:
            raise ClipFormatError(f"{where}: the depth {track} states no PixelWidth/PixelHeight")
        return track

    def _depth_mode(self, track: _Track, where: str) -> str:
        by_size = {out: mode for mode, (_, _, out) in AZURE_DEPTH_MODES.items()}
        tagged = self.tags.get("K4A_DEPTH_MODE")
        if tagged is not None:
            if tagged not in AZURE_DEPTH_MODES:
                raise ClipFormatError(f"{where}: K4A_DEPTH_MODE tag {tagged!r} has no depth image "
                                      f"(supported: {', '.join(AZURE_DEPTH_MODES)})")
            return tagged
        mode = by_size.get((track.width, track.height))
        if mode is None:
            raise ClipFormatError(f"{where}: depth frames of {track.width}x{track.height} match no Azure Kinect "
                                  "depth mode and the file has no K4A_DEPTH_MODE tag")
        return mode

    def _calibration(self, where: str) -> dict:
        name = self.tags.get("K4A_CALIBRATION_FILE", "calibration.json")
        self._calibration_name = name
        if name not in self._attachments:
            raise CalibrationError(
                f"{where}: no attached {name}; the depth intrinsics come from the factory calibration that "
                "k4arecorder attaches. Re-record with k4arecorder or convert the clip to a depth_mocap.clip/1 "
                "folder with the device's intrinsics"
            )
        data, size = self._attachments[name]
        try:
            calib = json.loads(self._meta(data, size).rstrip(b"\0"))
        except (_Corrupt, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise CalibrationError(f"{where}: attached {name} is not valid JSON ({exc})") from None
        if not isinstance(calib, dict):
            raise CalibrationError(f"{where}: attached {name} is not a JSON object")
        return calib

    # -- frames -------------------------------------------------------------------------
    def _read_depth_m(self, index: int) -> np.ndarray:
        w, h = self.intrinsics.width, self.intrinsics.height
        size = int(self._sizes[index])
        if size != w * h * 2:
            raise ClipFormatError(f"{self.frame_label(index)}: block holds {size} bytes, a {w}x{h} b16g frame "
                                  f"needs {w * h * 2}")
        try:
            buf = self._read(int(self._offsets[index]), size)
        except OSError as exc:
            raise ClipFormatError(f"{self.frame_label(index)}: cannot read ({exc.strerror})") from None
        if len(buf) != size:
            raise ClipFormatError(f"{self.frame_label(index)}: the file ends inside this frame (truncated)")
        raw = np.frombuffer(buf, dtype=">u2").reshape(h, w)
        return raw.astype(np.float32) * np.float32(self.depth_unit_m)

    def close(self) -> None:
        self._fh.close()
