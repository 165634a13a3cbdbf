"""Azure Kinect / Orbbec MKV: the real recording, the Azure intrinsics transform, synthetic files, damage."""
from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.clip import MkvClip, azure_depth_intrinsics, open_clip
from depth_mocap.core.errors import CalibrationError, ClipFormatError



# -- a small Matroska writer (test-only) --------------------------------------------------
def _size(n: int) -> bytes:
    """EBML variable-size integer: the shortest length whose all-ones value (unknown size) is not n."""
    for length in range(1, 9):
        if n < (1 << (7 * length)) - 1:
            return (n | (1 << (7 * length))).to_bytes(length, "big")
    raise ValueError(n)


UNKNOWN = b"\x01\xff\xff\xff\xff\xff\xff\xff"


def el(eid: int, payload: bytes = b"", unknown: bool = False) -> bytes:
    return eid.to_bytes((eid.bit_length() + 7) // 8, "big") + (UNKNOWN if unknown else _size(len(payload))) + payload


def uint(eid: int, value: int) -> bytes:
    return el(eid, value.to_bytes(max(1, (value.bit_length() + 7) // 8), "big"))


def text(eid: int, value: str) -> bytes:
    return el(eid, value.encode())


def bitmapinfo(w: int, h: int, fourcc: bytes) -> bytes:
    return struct.pack("<IiiHH4sIiiII", 40, w, h, 1, 16, fourcc, w * h * 2, 0, 0, 0, 0)


def track(number: int, name: str, w: int, h: int, fourcc: bytes = b"b16g", default_duration: int | None = None):
    body = uint(0xD7, number) + uint(0x83, 1) + text(0x86, "V_MS/VFW/FOURCC") + text(0x536E, name)
    body += el(0x63A2, bitmapinfo(w, h, fourcc))
    if default_duration:
        body += uint(0x23E383, default_duration)
    body += el(0xE0, uint(0xB0, w) + uint(0xBA, h))
    return el(0xAE, body)


def block(track_no: int, rel: int, payload: bytes, group: bool = False) -> bytes:
    body = _size(track_no) + struct.pack(">hB", rel, 0x80) + payload
    return el(0xA0, el(0xA1, body)) if group else el(0xA3, body)


def calibration(cx=0.5122697949409485, cy=0.49451231956481934, fx=0.4921168386936188, fy=0.4921667277812958,
                sensor=(1024, 1024)) -> dict:
    params = [cx, cy, fx, fy, 0.5, -0.02, -0.003, 0.9, 0.09, -0.01, 0.0, 0.0, -7e-5, 2e-5]
    return {"CalibrationInformation": {"Cameras": [
        {"Location": "CALIBRATION_CameraLocationPV0", "Intrinsics": {"ModelParameters": [0.5] * 14},
         "SensorWidth": 4096, "SensorHeight": 3072},
        {"Location": "CALIBRATION_CameraLocationD0", "MetricRadius": 1.74, "SensorWidth": sensor[0],
         "SensorHeight": sensor[1], "Intrinsics": {"ModelType": "CALIBRATION_LensDistortionModelBrownConrady",
                                                   "ModelParameterCount": 14, "ModelParameters": params}},
    ]}}


def make_mkv(path, frames, ticks, *, size=(320, 288), calib="default", tags=None, unknown=False, group=False,
             depth_name="DEPTH", default_duration=None, ir=True, per_cluster=2):
    """Write a k4arecord-like file: DEPTH (+ IR decoy) b16g tracks, frames as big-endian uint16 mm.

    ``ticks``: frame times in units of TICK_NS (the file's TimecodeScale).
    """
    w, h = size
    head = el(0x1A45DFA3, text(0x4282, "matroska") + uint(0x4287, 4))
    seg = el(0x1549A966, uint(0x2AD7B1, TICK_NS))
    tracks = track(1, depth_name, w, h, default_duration=default_duration)
    if ir:
        tracks += track(2, "IR", w, h, default_duration=default_duration)
    seg += el(0x1654AE6B, tracks)
    if calib is not None:
        blob = json.dumps(calibration() if calib == "default" else calib).encode() if not isinstance(calib, bytes) \
            else calib
        seg += el(0x1941A469, el(0x61A7, text(0x466E, "calibration.json") + text(0x4660, "application/octet-stream")
                                 + el(0x465C, blob)))
    if tags:
        simple = b"".join(el(0x67C8, text(0x45A3, k) + text(0x4487, v)) for k, v in tags.items())
        seg += el(0x1254C367, el(0x7373, el(0x63C0, b"") + simple))
    for start in range(0, len(frames), per_cluster):
        tc = ticks[start]
        body = uint(0xE7, tc)
        for f, t in zip(frames[start:start + per_cluster], ticks[start:start + per_cluster]):
            payload = np.asarray(f, dtype=">u2").tobytes()
            body += block(1, t - tc, payload, group)
            if ir:
                body += block(2, t - tc, bytes(len(payload)), group)
        seg += el(0x1F43B675, body, unknown)
    seg += el(0x1C53BB6B, b"")  # empty Cues
    Path(path).write_bytes(head + el(0x18538067, seg, unknown))
    return Path(path)


def _frames(n, size=(320, 288)):
    w, h = size
    yy, xx = np.mgrid[:h, :w]
    out = [(800 + 2 * xx + yy + 50 * i).astype(np.uint16) for i in range(n)]
    for f in out:
        f[:4, :4] = 0
    return out


TICK_NS = 100_000  # 0.1 ms, so that a cluster of three 30 fps frames fits the int16 block timecode
TIMES = [10, 343, 677, 1010, 1343, 1677]


# -- the real recording -------------------------------------------------------------------
def test_real_recording(azure_recording):
    with open_clip(azure_recording) as clip:
        assert isinstance(clip, MkvClip) and clip.depth_mode == "NFOV_UNBINNED" and not clip.truncated
        assert len(clip) == 1 and clip.timestamps_s.tolist() == [0.0]
        assert clip.fps == 5.0 and not clip.fps_assumed  # DefaultDuration 200 ms (k4arecorder at 5 fps)
        i = clip.intrinsics
        assert (i.width, i.height) == (640, 576)
        # normalised (0.49278, 0.49290) * 1024 and (0.51297 * 1024 - 192 - 0.5, 0.51692 * 1024 - 180 - 0.5)
        assert i.fx == pytest.approx(504.6076, abs=1e-3) and i.fy == pytest.approx(504.7325, abs=1e-3)
        assert i.cx == pytest.approx(332.7811, abs=1e-3) and i.cy == pytest.approx(348.8297, abs=1e-3)
        # pinhole field of view; the nominal 75 x 65 deg of NFOV includes the strong barrel distortion
        assert 60 < i.fov_deg[0] < 70 and 55 < i.fov_deg[1] < 65
        assert clip.distortion["model"] == "BrownConrady"
        assert clip.distortion["k1"] == pytest.approx(0.54793977737426758)
        assert clip.distortion["p1"] == pytest.approx(2.0557534298859537e-05)  # stored after p2
        assert clip.distortion["metric_radius"] == pytest.approx(1.74, abs=1e-4)
        calibration = azure_recording.parent / "calibration.json"
        if calibration.is_file():
            assert clip.calibration == json.loads(calibration.read_text())
        d = clip.depth_m(0)
        valid = d[d > 0]
        assert d.shape == (576, 640) and d.dtype == np.float32
        assert valid.size > 0.5 * d.size  # NFOV: octagonal field of view, corners invalid
        lo, med, hi = np.percentile(valid, [1, 50, 99])
        print(f"\nreal recording depth: 1% {lo:.3f} m, median {med:.3f} m, 99% {hi:.3f} m, "
              f"valid {valid.size / d.size:.1%}")
        assert 0.1 < lo < med < hi < 4.0 and 0.8 < med < 2.5  # a desk scene within NFOV range


def test_truncated_real_recording(tmp_path, azure_recording):
    data = azure_recording.read_bytes()
    full = MkvClip(azure_recording).depth_m(0)
    # cut inside the IR block that follows the depth block of the one capture
    cut = tmp_path / "cut_after_depth.mkv"
    cut.write_bytes(data[:1_300_000])
    clip = MkvClip(cut)
    assert clip.truncated and len(clip) == 1
    assert any("truncated" in n and "1300000" in n for n in clip.notes)
    np.testing.assert_array_equal(clip.depth_m(0), full)
    # cut inside the depth block itself: no complete frame
    cut2 = tmp_path / "cut_in_depth.mkv"
    cut2.write_bytes(data[:600_000])
    with pytest.raises(ClipFormatError, match="cut_in_depth.mkv: the depth track holds no complete frame.*truncated"):
        MkvClip(cut2)
    # cut in the header
    cut3 = tmp_path / "cut_in_header.mkv"
    cut3.write_bytes(data[:1400])
    with pytest.raises(ClipFormatError, match="cut_in_header.mkv"):
        MkvClip(cut3)


def test_garbage_after_a_real_header(tmp_path, azure_recording):
    data = azure_recording.read_bytes()
    rng = np.random.default_rng(3)
    bad = tmp_path / "garbage_tail.mkv"
    bad.write_bytes(data[:7481] + rng.integers(0, 256, 200_000, dtype=np.uint8).tobytes())
    with pytest.raises(ClipFormatError, match="garbage_tail.mkv"):
        MkvClip(bad)


def test_garbage_bytes(tmp_path):
    rng = np.random.default_rng(0)
    bad = tmp_path / "noise.mkv"
    bad.write_bytes(rng.integers(0, 256, 100_000, dtype=np.uint8).tobytes())
    with pytest.raises(ClipFormatError, match="noise.mkv: not a Matroska"):
        MkvClip(bad)
    webm_like = tmp_path / "other.mkv"
    webm_like.write_bytes(el(0x1A45DFA3, text(0x4282, "notmatroska")) + bytes(100))
    with pytest.raises(ClipFormatError, match="DocType 'notmatroska'"):
        MkvClip(webm_like)
    empty = tmp_path / "ebml_only.mkv"
    empty.write_bytes(b"\x1a\x45\xdf\xa3")
    with pytest.raises(ClipFormatError, match="ebml_only.mkv"):
        MkvClip(empty)


# -- the intrinsics transform -------------------------------------------------------------
def test_azure_transform_matches_sdk_output_of_another_device():
    # Normalised calibration and the Azure Kinect SDK's NFOV-unbinned pixel intrinsics printed for the
    # same device (a published calibration dump): cx 332.064270, cy 325.880615, fx 503.927643, fy 503.978729.
    intr, dist = azure_depth_intrinsics(calibration(), "NFOV_UNBINNED")
    assert (intr.width, intr.height) == (640, 576)
    assert intr.cx == pytest.approx(332.064270, abs=2e-4) and intr.cy == pytest.approx(325.880615, abs=2e-4)
    assert intr.fx == pytest.approx(503.927643, abs=2e-4) and intr.fy == pytest.approx(503.978729, abs=2e-4)
    assert set(dist) == {"model", "k1", "k2", "k3", "k4", "k5", "k6", "codx", "cody", "p1", "p2", "metric_radius"}
    assert dist["p2"] == -7e-5 and dist["p1"] == 2e-5


@pytest.mark.parametrize("mode, size, scale, offset", [
    ("NFOV_2X2BINNED", (320, 288), 512, (96, 90)),
    ("WFOV_2X2BINNED", (512, 512), 512, (0, 0)),
    ("WFOV_UNBINNED", (1024, 1024), 1024, (0, 0)),
])
def test_azure_transform_other_modes(mode, size, scale, offset):
    c = calibration()["CalibrationInformation"]["Cameras"][1]["Intrinsics"]["ModelParameters"]
    intr, _ = azure_depth_intrinsics(calibration(), mode)
    assert (intr.width, intr.height) == size
    assert intr.fx == pytest.approx(c[2] * scale) and intr.fy == pytest.approx(c[3] * scale)
    assert intr.cx == pytest.approx(c[0] * scale - offset[0] - 0.5)
    assert intr.cy == pytest.approx(c[1] * scale - offset[1] - 0.5)


def test_binned_and_unbinned_nfov_see_the_same_rays():
    # a pixel centre of the binned image covers a 2x2 block of the unbinned one: same ray
    full, _ = azure_depth_intrinsics(calibration(), "NFOV_UNBINNED")
    half, _ = azure_depth_intrinsics(calibration(), "NFOV_2X2BINNED")
    u, v = 100.0, 200.0  # binned pixel centre -> unbinned coordinates 2u + 0.5
    assert (u - half.cx) / half.fx == pytest.approx((2 * u + 0.5 - full.cx) / full.fx)
    assert (v - half.cy) / half.fy == pytest.approx((2 * v + 0.5 - full.cy) / full.fy)


@pytest.mark.parametrize("calib, match", [
    ({}, "not an Azure Kinect calibration"),
    ({"CalibrationInformation": {"Cameras": []}}, "CameraLocationD0"),
    (calibration(sensor=(640, 576)), "depth sensor is 640x576"),
    (calibration(fx=0.001), "absurd"),
    ({"CalibrationInformation": {"Cameras": [{"Location": "CALIBRATION_CameraLocationD0",
                                              "Intrinsics": {"ModelParameters": [0.5] * 4}}]}}, "not an Azure|14"),
])
def test_bad_calibration(calib, match):
    with pytest.raises(CalibrationError, match=match):
        azure_depth_intrinsics(calib, "NFOV_UNBINNED")
    with pytest.raises(CalibrationError, match="PASSIVE_IR"):
        azure_depth_intrinsics(calibration(), "PASSIVE_IR")


# -- synthetic recordings -----------------------------------------------------------------
@pytest.mark.parametrize("unknown, group", [(False, False), (True, False), (False, True), (True, True)])
def test_synthetic_multi_frame(tmp_path, unknown, group):
    frames = _frames(6)
    path = make_mkv(tmp_path / "r.mkv", frames, TIMES, unknown=unknown, group=group)
    with MkvClip(path) as clip:
        assert len(clip) == 6 and not clip.truncated and clip.depth_mode == "NFOV_2X2BINNED"
        np.testing.assert_allclose(clip.timestamps_s, (np.array(TIMES) - TIMES[0]) * TICK_NS * 1e-9)
        assert clip.fps == pytest.approx(30.0, rel=1e-2) and not clip.fps_assumed  # from timestamps
        for k in (5, 0, 3):
            np.testing.assert_allclose(clip.depth_m(k), frames[k] * np.float32(0.001), rtol=1e-6)


def test_default_duration_sets_fps_and_single_frame_without_it_assumes_30(tmp_path):
    clip = MkvClip(make_mkv(tmp_path / "a.mkv", _frames(2), TIMES[:2], default_duration=66_666_667))
    assert clip.fps == pytest.approx(15.0, rel=1e-6)
    clip = MkvClip(make_mkv(tmp_path / "b.mkv", _frames(1), TIMES[:1]))
    assert clip.fps == 30.0 and clip.fps_assumed


def test_unnamed_single_b16g_track_is_accepted(tmp_path):
    clip = MkvClip(make_mkv(tmp_path / "r.mkv", _frames(2), TIMES[:2], depth_name="", ir=False))
    assert len(clip) == 2


def test_no_depth_track_lists_the_tracks(tmp_path):
    with pytest.raises(ClipFormatError, match=r"no depth track found.*'IR'"):
        MkvClip(make_mkv(tmp_path / "r.mkv", _frames(1), TIMES[:1], depth_name="IR", ir=False))


def test_missing_or_bad_calibration_attachment(tmp_path):
    with pytest.raises(CalibrationError, match="no attached calibration.json"):
        MkvClip(make_mkv(tmp_path / "a.mkv", _frames(1), TIMES[:1], calib=None))
    with pytest.raises(CalibrationError, match="not valid JSON"):
        MkvClip(make_mkv(tmp_path / "b.mkv", _frames(1), TIMES[:1], calib=b"{broken"))
    with pytest.raises(CalibrationError, match="b2.mkv.*CameraLocationD0"):
        MkvClip(make_mkv(tmp_path / "b2.mkv", _frames(1), TIMES[:1], calib={"CalibrationInformation": {"Cameras": []}}))


def test_depth_mode_tag_must_match_the_frames(tmp_path):
    clip = MkvClip(make_mkv(tmp_path / "a.mkv", _frames(1), TIMES[:1], tags={"K4A_DEPTH_MODE": "NFOV_2X2BINNED"}))
    assert clip.tags["K4A_DEPTH_MODE"] == "NFOV_2X2BINNED"
    with pytest.raises(ClipFormatError, match="depth track is 320x288 but depth mode NFOV_UNBINNED"):
        MkvClip(make_mkv(tmp_path / "b.mkv", _frames(1), TIMES[:1], tags={"K4A_DEPTH_MODE": "NFOV_UNBINNED"}))
    with pytest.raises(ClipFormatError, match="PASSIVE_IR"):
        MkvClip(make_mkv(tmp_path / "c.mkv", _frames(1), TIMES[:1], tags={"K4A_DEPTH_MODE": "PASSIVE_IR"}))
    with pytest.raises(ClipFormatError, match="300x200 match no Azure Kinect depth mode"):
        MkvClip(make_mkv(tmp_path / "d.mkv", _frames(1, (300, 200)), TIMES[:1], size=(300, 200)))


def test_wrong_block_size_fails_on_that_frame_only(tmp_path):
    frames = _frames(3)
    frames[2] = frames[2][:-1]  # one row short: the block is smaller than 320x288x2 bytes
    clip = MkvClip(make_mkv(tmp_path / "r.mkv", frames, TIMES[:3]))
    assert len(clip) == 3
    clip.depth_m(0), clip.depth_m(1)
    with pytest.raises(ClipFormatError, match="frame 2: block holds 183680 bytes"):
        clip.depth_m(2)


@pytest.mark.parametrize("unknown", [False, True])
def test_truncated_synthetic_keeps_the_complete_frames(tmp_path, unknown):
    frames = _frames(6)
    path = make_mkv(tmp_path / "r.mkv", frames, TIMES, unknown=unknown, per_cluster=3)
    data = path.read_bytes()
    full = MkvClip(path)
    cut_at = int(full._offsets[4]) + 1000  # inside the 5th depth frame, in the middle of the 2nd cluster
    cut = tmp_path / "cut.mkv"
    cut.write_bytes(data[:cut_at])
    clip = MkvClip(cut)
    assert clip.truncated and len(clip) == 4
    assert any(f"ends at byte {cut_at}" in n for n in clip.describe()["notes"])
    for k in range(4):
        np.testing.assert_array_equal(clip.depth_m(k), full.depth_m(k))


def test_open_reads_no_frame_payload(tmp_path, monkeypatch):
    path = make_mkv(tmp_path / "r.mkv", _frames(6), TIMES)
    reads = []
    real = MkvClip._read
    monkeypatch.setattr(MkvClip, "_read", lambda self, pos, n: reads.append(n) or real(self, pos, n))
    clip = MkvClip(path)
    assert max(reads) < 5000 and sum(reads) < 20_000  # headers and metadata only (a frame is 184 kB)
    reads.clear()
    clip.depth_m(3)
    assert reads == [320 * 288 * 2]
