"""The canonical ``depth_mocap.clip/1`` folder: writer -> reader round trip, camera.json, streaming, bad input."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from depth_mocap.core.camera import Intrinsics
from depth_mocap.core.clip import CanonicalClip, CanonicalClipWriter, open_clip, write_canonical_clip
from depth_mocap.core.clip import canonical as canonical_module
from depth_mocap.core.errors import CalibrationError, ClipFormatError, MocapError

INTR = Intrinsics(64, 48, 60.0, 61.0, 31.5, 23.5)
CAMERA_KEYS = {"format", "width", "height", "fx", "fy", "cx", "cy", "depth_unit_m", "fps"}


def _frames(n=4, seed=0):
    rng = np.random.default_rng(seed)
    frames = rng.uniform(0.4, 4.0, size=(n, INTR.height, INTR.width)).astype(np.float32)
    frames[:, :5, :7] = 0.0  # a block without measurement
    return frames


def _clip(tmp_path, n=4, unit=0.001, fps=30.0):
    return write_canonical_clip(tmp_path / "clip", _frames(n), INTR, fps, depth_unit_m=unit)


def _write_png(path, img):
    ok, enc = cv2.imencode(".png", img)
    assert ok
    enc.tofile(path)


def _camera(tmp_path):
    return json.loads((tmp_path / "clip" / "camera.json").read_text())


def _set_camera(tmp_path, **changes):
    cam = _camera(tmp_path)
    cam.update(changes)
    for key, value in changes.items():
        if value is None:
            del cam[key]
    (tmp_path / "clip" / "camera.json").write_text(json.dumps(cam))


# -- round trip ---------------------------------------------------------------------------
@pytest.mark.parametrize("unit", [0.001, 0.0002, 0.0001])
def test_round_trip_within_half_a_unit(tmp_path, unit):
    frames = _frames()
    clip = write_canonical_clip(tmp_path / "clip", frames, INTR, 25.0, depth_unit_m=unit)
    assert isinstance(clip, CanonicalClip) and len(clip) == len(frames)
    assert clip.intrinsics == INTR and clip.depth_unit_m == unit and clip.fps == 25.0
    np.testing.assert_allclose(clip.timestamps_s, np.arange(len(frames)) / 25.0)
    for i, frame in enumerate(clip):
        assert frame.index == i and frame.depth_m.dtype == np.float32 and frame.depth_m.shape == (48, 64)
        err = np.abs(frame.depth_m - frames[i])
        assert err.max() <= unit / 2 + 1e-6, err.max()
        assert np.array_equal(frame.depth_m == 0, frames[i] == 0)


def test_camera_json_has_exactly_the_documented_keys(tmp_path):
    _clip(tmp_path, unit=0.0005, fps=15.0)
    cam = _camera(tmp_path)
    assert set(cam) == CAMERA_KEYS
    assert cam["format"] == "depth_mocap.clip/1"
    assert (cam["width"], cam["height"], cam["fx"], cam["fy"], cam["cx"], cam["cy"]) == (64, 48, 60.0, 61.0, 31.5, 23.5)
    assert cam["depth_unit_m"] == 0.0005 and cam["fps"] == 15.0
    names = sorted(p.name for p in (tmp_path / "clip" / "frames").iterdir())
    assert names == ["000000.png", "000001.png", "000002.png", "000003.png"]


def test_writer_turns_nan_and_out_of_range_depth_into_no_measurement(tmp_path):
    d = np.full((48, 64), 1.5, np.float32)
    d[0, 0], d[0, 1], d[0, 2], d[0, 3] = np.nan, np.inf, -1.0, 70.0  # 70 m does not fit 16 bits of mm
    with CanonicalClipWriter(tmp_path / "clip", INTR, 30.0) as writer:
        writer.write(d)
    assert writer.n_clipped == 1  # 70 m (NaN, inf and negatives are "no measurement", not clipped)
    back = CanonicalClip(tmp_path / "clip").depth_m(0)
    assert np.all(back[0, :4] == 0) and np.allclose(back[1:], 1.5)


def test_writer_refuses_to_overwrite_a_non_empty_folder(tmp_path):
    _clip(tmp_path)
    with pytest.raises(ClipFormatError, match="not empty"):
        CanonicalClipWriter(tmp_path / "clip", INTR, 30.0)
    (tmp_path / "empty").mkdir()
    CanonicalClipWriter(tmp_path / "empty", INTR, 30.0).write(_frames(1)[0])  # an empty folder is fine
    clip = write_canonical_clip(tmp_path / "clip", _frames(2), INTR, 30.0, overwrite=True)
    assert len(clip) == 2  # the old frames were removed


def test_writer_rejects_wrong_frame_shape_and_bad_settings(tmp_path):
    writer = CanonicalClipWriter(tmp_path / "clip", INTR, 30.0)
    with pytest.raises(ClipFormatError, match="shape"):
        writer.write(np.zeros((48, 65), np.float32))
    with pytest.raises(ClipFormatError, match="fps"):
        CanonicalClipWriter(tmp_path / "c2", INTR, 0.0)
    with pytest.raises(CalibrationError, match="depth_unit_m"):
        CanonicalClipWriter(tmp_path / "c3", INTR, 30.0, depth_unit_m=5.0)


# -- streaming ----------------------------------------------------------------------------
def test_open_decodes_no_frame(tmp_path, monkeypatch):
    _clip(tmp_path, n=6)
    calls = []
    real = canonical_module.cv2.imdecode
    monkeypatch.setattr(canonical_module.cv2, "imdecode", lambda *a: calls.append(1) or real(*a))
    clip = CanonicalClip(tmp_path / "clip")
    assert len(clip) == 6 and calls == []
    clip.depth_m(3)
    assert len(calls) == 1


def test_corrupt_last_frame_opens_and_fails_only_on_that_frame(tmp_path):
    _clip(tmp_path, n=5)
    last = tmp_path / "clip" / "frames" / "000004.png"
    last.write_bytes(last.read_bytes()[: len(last.read_bytes()) // 2])
    clip = open_clip(tmp_path / "clip")
    assert len(clip) == 5
    for i in range(4):
        clip.depth_m(i)
    with pytest.raises(ClipFormatError, match="000004.png.*truncated or corrupt"):
        clip.depth_m(4)
    with pytest.raises(ClipFormatError):
        list(clip)


def test_index_range_and_negative_indices(tmp_path):
    clip = _clip(tmp_path, n=3)
    assert np.array_equal(clip.depth_m(-1), clip.depth_m(2))
    assert clip.frame(-1).index == 2
    with pytest.raises(IndexError, match="3 frames"):
        clip.depth_m(3)
    assert [f.index for f in clip.frames(0, None, 2)] == [0, 2]
    info = clip.describe()
    assert info["frames"] == 3 and info["format"] == "depth_mocap.clip/1" and info["distortion"] is None
    lo, hi = info["depth_range_m"]
    assert 0.39 < lo < hi < 4.01


# -- broken input -------------------------------------------------------------------------
def test_missing_camera_json(tmp_path):
    _clip(tmp_path)
    (tmp_path / "clip" / "camera.json").unlink()
    with pytest.raises(ClipFormatError, match="no camera.json"):
        CanonicalClip(tmp_path / "clip")


@pytest.mark.parametrize("text, match", [
    ("{not json", "not valid JSON"),
    (b"\xff\xfe\x00garbage", "not valid JSON"),
    ("[1, 2]", "JSON object"),
    (json.dumps({"format": "depth_mocap.clip/2"}), "'format' must be"),
])
def test_bad_camera_json(tmp_path, text, match):
    _clip(tmp_path)
    path = tmp_path / "clip" / "camera.json"
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    with pytest.raises(ClipFormatError, match=match) as info:
        CanonicalClip(tmp_path / "clip")
    assert "camera.json" in str(info.value)


def test_camera_json_missing_keys_are_named(tmp_path):
    _clip(tmp_path)
    _set_camera(tmp_path, fx=None, fps=None)
    with pytest.raises(ClipFormatError, match="missing keys fx, fps"):
        CanonicalClip(tmp_path / "clip")


@pytest.mark.parametrize("changes, error, match", [
    ({"fx": 0.5}, CalibrationError, "absurd"),
    ({"fy": 1e6}, CalibrationError, "absurd"),
    ({"fx": "sixty"}, CalibrationError, "must be a number"),
    ({"width": 64.5}, CalibrationError, "whole number"),
    ({"cx": 1e4}, CalibrationError, "principal point"),
    ({"depth_unit_m": 0}, CalibrationError, "depth_unit_m"),
    ({"fps": 0}, ClipFormatError, "fps"),
    ({"fps": "fast"}, ClipFormatError, "fps"),
])
def test_absurd_camera_values(tmp_path, changes, error, match):
    _clip(tmp_path)
    _set_camera(tmp_path, **changes)
    with pytest.raises(error, match=match) as info:
        CanonicalClip(tmp_path / "clip")
    assert str(tmp_path / "clip") in str(info.value)


def test_zero_frames(tmp_path):
    _clip(tmp_path)
    for p in (tmp_path / "clip" / "frames").iterdir():
        p.unlink()
    with pytest.raises(ClipFormatError, match="holds no frames"):
        CanonicalClip(tmp_path / "clip")
    (tmp_path / "clip" / "frames").rmdir()
    with pytest.raises(ClipFormatError, match="no frames/ folder"):
        CanonicalClip(tmp_path / "clip")


def test_gap_in_frame_numbering_is_named(tmp_path):
    _clip(tmp_path, n=4)
    (tmp_path / "clip" / "frames" / "000001.png").unlink()
    with pytest.raises(ClipFormatError, match="missing 000001.png"):
        CanonicalClip(tmp_path / "clip")
    (tmp_path / "clip" / "frames" / "000000.png").rename(tmp_path / "clip" / "frames" / "000001.png")
    with pytest.raises(ClipFormatError, match="missing 000000.png"):
        CanonicalClip(tmp_path / "clip")


@pytest.mark.parametrize("img, match", [
    (np.zeros((48, 64), np.uint8), "8-bit grayscale"),
    (np.zeros((48, 64, 3), np.uint16), "16-bit RGB"),
    (np.zeros((48, 64, 4), np.uint8), "8-bit RGBA"),
    (np.zeros((48, 65), np.uint16), "65x48 pixels but camera.json says 64x48"),
])
def test_wrong_png_kind_or_size(tmp_path, img, match):
    _clip(tmp_path, n=3)
    _write_png(tmp_path / "clip" / "frames" / "000001.png", img)
    clip = CanonicalClip(tmp_path / "clip")
    clip.depth_m(0)
    with pytest.raises(ClipFormatError, match=match) as info:
        clip.depth_m(1)
    assert "000001.png" in str(info.value)


def test_non_png_bytes_named_png(tmp_path):
    _clip(tmp_path, n=2)
    (tmp_path / "clip" / "frames" / "000001.png").write_bytes(b"GIF89a not a png at all, sorry" * 3)
    with pytest.raises(ClipFormatError, match="not a PNG"):
        CanonicalClip(tmp_path / "clip").depth_m(1)


def test_corrupt_png_body(tmp_path):
    _clip(tmp_path, n=2)
    path = tmp_path / "clip" / "frames" / "000000.png"
    data = bytearray(path.read_bytes())
    data[60:100] = bytes(40)  # inside the compressed image data
    path.write_bytes(bytes(data))
    with pytest.raises(MocapError, match="000000.png"):
        CanonicalClip(tmp_path / "clip").depth_m(0)
