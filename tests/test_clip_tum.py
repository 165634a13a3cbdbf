"""TUM RGB-D sequence folders: depth.txt, Freiburg intrinsics by folder name, camera.json override, bad input."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from depth_mocap.core.clip import TumClip, open_clip
from depth_mocap.core.clip.tum import TUM_INTRINSICS
from depth_mocap.core.errors import CalibrationError, ClipFormatError

STAMPS = [1305031102.175304, 1305031102.211214, 1305031102.243211, 1305031102.275326, 1305031102.311267]


def _png(path, img):
    ok, enc = cv2.imencode(".png", img)
    assert ok
    enc.tofile(path)


def _raw(i, size=(640, 480)):
    w, h = size
    yy, xx = np.mgrid[:h, :w]
    raw = (5000 + 10 * xx + 3 * yy + 100 * i).astype(np.uint16)  # 1.0 .. 1.6 m at 5000 per metre
    raw[:10, :10] = 0
    return raw


def _tum(tmp_path, name="rgbd_dataset_freiburg1_xyz", stamps=STAMPS, size=(640, 480)):
    folder = tmp_path / name
    (folder / "depth").mkdir(parents=True)
    lines = ["# depth maps", "# file: 'rgbd_dataset_freiburg1_xyz.bag'", "# timestamp filename"]
    for i, t in enumerate(stamps):
        _png(folder / "depth" / f"{t:.6f}.png", _raw(i, size))
        lines.append(f"{t:.6f} depth/{t:.6f}.png")
    (folder / "depth.txt").write_text("\n".join(lines) + "\n")
    return folder


def test_freiburg1_sequence(tmp_path):
    clip = open_clip(_tum(tmp_path))
    assert isinstance(clip, TumClip) and len(clip) == 5
    i = clip.intrinsics
    assert (i.width, i.height, i.fx, i.fy, i.cx, i.cy) == (640, 480, 517.3, 516.5, 318.6, 255.3)
    assert "Freiburg 1" in clip.format_name and "Freiburg 1" in clip.describe()["notes"][0]
    assert clip.depth_unit_m == pytest.approx(0.0002)
    np.testing.assert_allclose(clip.timestamps_s, np.array(STAMPS) - STAMPS[0], atol=1e-6)
    assert clip.fps == pytest.approx(1 / np.median(np.diff(STAMPS)), rel=1e-3)
    assert clip.distortion is None and not clip.fps_assumed
    for k in range(5):
        np.testing.assert_allclose(clip.depth_m(k), _raw(k) / 5000.0, atol=1e-6)


@pytest.mark.parametrize("name, key, label", [
    ("rgbd_dataset_freiburg2_desk", "freiburg2", "Freiburg 2"),
    ("rgbd_dataset_freiburg3_long_office_household", "freiburg3", "Freiburg 3"),
    ("fr3_walking", "freiburg3", "Freiburg 3"),
    ("my_kinect_take", "ros", "ROS default"),
])
def test_intrinsics_follow_the_folder_name(tmp_path, name, key, label):
    clip = TumClip(_tum(tmp_path, name))
    i = clip.intrinsics
    assert (i.fx, i.fy, i.cx, i.cy) == TUM_INTRINSICS[key]
    assert label in clip.format_name
    if key == "ros":
        assert any("camera.json" in n for n in clip.notes)


def test_camera_json_overrides_intrinsics_and_unit(tmp_path):
    folder = _tum(tmp_path, size=(320, 240))
    (folder / "camera.json").write_text(json.dumps(
        {"fx": 260.0, "fy": 259.0, "cx": 159.5, "cy": 119.5, "width": 320, "height": 240, "depth_unit_m": 0.001}))
    clip = open_clip(folder)
    assert isinstance(clip, TumClip) and "camera.json" in clip.format_name
    assert (clip.intrinsics.width, clip.intrinsics.fx, clip.depth_unit_m) == (320, 260.0, 0.001)
    np.testing.assert_allclose(clip.depth_m(0), _raw(0, (320, 240)) * np.float32(0.001), rtol=1e-6)


@pytest.mark.parametrize("text, error, match", [
    ("{oops", CalibrationError, "not valid JSON"),
    ('"fx"', CalibrationError, "JSON object"),
    (json.dumps({"fx": 500, "fy": 500, "cx": 320}), CalibrationError, "missing keys cy"),
    (json.dumps({"fx": 5, "fy": 5, "cx": 320, "cy": 240}), CalibrationError, "absurd"),
    (json.dumps({"fx": 525, "fy": 525, "cx": 320, "cy": 240, "depth_unit_m": 2}), CalibrationError, "depth_unit_m"),
    (json.dumps({"fx": 525, "fy": 525, "cx": 160, "cy": 120, "width": 320, "height": 240}), ClipFormatError,
     "640x480 pixels but .*camera.json says 320x240"),
])
def test_bad_camera_json(tmp_path, text, error, match):
    folder = _tum(tmp_path)
    (folder / "camera.json").write_text(text)
    with pytest.raises(error, match=match):
        TumClip(folder)


def test_depth_txt_errors(tmp_path):
    folder = _tum(tmp_path)
    listing = folder / "depth.txt"
    original = listing.read_text()

    listing.write_text(original + "1305031102.4 depth/missing.png\n")
    with pytest.raises(ClipFormatError, match="missing frame file.*missing.png"):
        TumClip(folder)

    listing.write_text(original + "1305031102.4\n")
    with pytest.raises(ClipFormatError, match="line 9: expected 'timestamp filename'"):
        TumClip(folder)

    listing.write_text(original + "nan depth/x.png\n")
    with pytest.raises(ClipFormatError, match="line 9"):
        TumClip(folder)

    lines = original.splitlines()
    lines[4], lines[5] = lines[5], lines[4]
    listing.write_text("\n".join(lines))
    with pytest.raises(ClipFormatError, match="timestamps must increase"):
        TumClip(folder)

    listing.write_text("# only comments\n\n")
    with pytest.raises(ClipFormatError, match="lists no depth frames"):
        TumClip(folder)

    listing.write_bytes(b"\xff\xfe\xfa garbage")
    with pytest.raises(ClipFormatError, match="depth.txt"):
        TumClip(folder)


def test_single_frame_assumes_30_fps(tmp_path):
    clip = TumClip(_tum(tmp_path, stamps=STAMPS[:1]))
    assert clip.fps == 30.0 and clip.fps_assumed and len(clip) == 1


@pytest.mark.parametrize("img, match", [
    (np.zeros((480, 640), np.uint8), "8-bit grayscale"),
    (np.zeros((480, 640, 3), np.uint8), "8-bit RGB"),
    (np.zeros((240, 320), np.uint16), "320x240 pixels but the TUM layout"),
])
def test_bad_frames_fail_on_their_frame(tmp_path, img, match):
    folder = _tum(tmp_path)
    _png(folder / "depth" / f"{STAMPS[2]:.6f}.png", img)
    clip = TumClip(folder)
    clip.depth_m(1)
    with pytest.raises(ClipFormatError, match=match) as info:
        clip.depth_m(2)
    assert f"{STAMPS[2]:.6f}.png" in str(info.value)


def test_bad_first_frame_fails_at_open(tmp_path):
    folder = _tum(tmp_path)
    _png(folder / "depth" / f"{STAMPS[0]:.6f}.png", np.zeros((480, 640, 3), np.uint8))
    with pytest.raises(ClipFormatError, match="8-bit RGB"):
        TumClip(folder)


def test_truncated_png_in_the_middle(tmp_path):
    folder = _tum(tmp_path)
    path = folder / "depth" / f"{STAMPS[3]:.6f}.png"
    path.write_bytes(path.read_bytes()[:500])
    clip = TumClip(folder)
    for k in (0, 1, 2, 4):
        clip.depth_m(k)
    with pytest.raises(ClipFormatError, match="truncated or corrupt"):
        clip.depth_m(3)
