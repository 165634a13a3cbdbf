"""``detect_format`` / ``open_clip``: every format is recognised by content, wrong input says what it is."""
from __future__ import annotations

import shutil
import zipfile

import cv2
import numpy as np
import pytest
from rosbags.rosbag1 import Writer
from rosbags.typesys import Stores, get_typestore

from depth_mocap.core.camera import Intrinsics
from depth_mocap.core.clip import (
    FORMATS, CanonicalClip, MkvClip, NpzClip, RosbagClip, TumClip, detect_format, open_clip, write_canonical_clip,
)
from depth_mocap.core.errors import ClipFormatError, MocapError

INTR = Intrinsics(32, 24, 30.0, 30.0, 15.5, 11.5)


def _canonical(tmp_path):
    write_canonical_clip(tmp_path / "canon", [np.full((24, 32), 1.0, np.float32)] * 2, INTR, 30.0)
    return tmp_path / "canon"


def _tum(tmp_path):
    folder = tmp_path / "rgbd_dataset_freiburg2_xyz"
    (folder / "depth").mkdir(parents=True)
    lines = []
    for i in range(2):
        ok, enc = cv2.imencode(".png", np.full((480, 640), 5000, np.uint16))
        enc.tofile(folder / "depth" / f"{i}.png")
        lines.append(f"{100 + i / 30:.6f} depth/{i}.png")
    (folder / "depth.txt").write_text("\n".join(lines))
    return folder


def _npz(tmp_path, name="clip.npz"):
    np.savez(tmp_path / name, depth=np.ones((2, 24, 32), np.uint16), fx=30.0, fy=30.0, cx=15.5, cy=11.5)
    return tmp_path / name


def _bag(tmp_path, name="clip.bag"):
    ts = get_typestore(Stores.ROS1_NOETIC)
    T = ts.types
    header = T["std_msgs/msg/Header"](seq=0, stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), frame_id="d")
    info = T["sensor_msgs/msg/CameraInfo"](
        header=header, height=24, width=32, distortion_model="", D=np.zeros(0),
        K=np.array([30.0, 0, 15.5, 0, 30, 11.5, 0, 0, 1]), R=np.eye(3).ravel(), P=np.zeros(12),
        binning_x=0, binning_y=0,
        roi=T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
    img = T["sensor_msgs/msg/Image"](header=header, height=24, width=32, encoding="16UC1", is_bigendian=0, step=64,
                                     data=np.full(24 * 64, 3, np.uint8))
    with Writer(tmp_path / name) as writer:
        ci = writer.add_connection("/cam/camera_info", "sensor_msgs/msg/CameraInfo", typestore=ts)
        im = writer.add_connection("/cam/depth", "sensor_msgs/msg/Image", typestore=ts)
        writer.write(ci, 10**9, ts.serialize_ros1(info, "sensor_msgs/msg/CameraInfo"))
        writer.write(im, 10**9, ts.serialize_ros1(img, "sensor_msgs/msg/Image"))
    return tmp_path / name


def test_formats_table_covers_every_reader():
    assert set(FORMATS) == {"canonical", "tum", "npz", "mkv", "rosbag"}
    assert all(isinstance(v, str) and len(v) > 20 for v in FORMATS.values())


def test_folders(tmp_path):
    canon, tum = _canonical(tmp_path), _tum(tmp_path)
    assert detect_format(canon) == "canonical" and isinstance(open_clip(canon), CanonicalClip)
    assert detect_format(tum) == "tum" and isinstance(open_clip(tum), TumClip)
    # a path to the folder's index file opens the folder
    assert isinstance(open_clip(canon / "camera.json"), CanonicalClip)
    assert isinstance(open_clip(tum / "depth.txt"), TumClip)


def test_files_are_detected_by_content_not_extension(tmp_path):
    npz = _npz(tmp_path)
    bag = _bag(tmp_path)
    renamed_npz = npz.rename(tmp_path / "stack.dat")
    renamed_bag = bag.rename(tmp_path / "recording.mkv")  # a bag with the wrong extension
    assert detect_format(renamed_npz) == "npz" and isinstance(open_clip(renamed_npz), NpzClip)
    assert detect_format(renamed_bag) == "rosbag" and isinstance(open_clip(renamed_bag), RosbagClip)
    assert open_clip(renamed_bag, topic="/cam/depth").topic == "/cam/depth"


def test_mkv_by_content(tmp_path, azure_recording):
    copy = tmp_path / "take.bin"
    shutil.copyfile(azure_recording, copy)
    assert detect_format(copy) == "mkv" and isinstance(open_clip(copy), MkvClip)


@pytest.mark.parametrize("name, content, match", [
    ("garbage.bag", b"\x00\x01 definitely not a bag" * 10, r"unknown file type .*extension '.bag'"),
    ("fake.mkv", b"\x89PNG\r\n\x1a\n" + bytes(40), "single PNG is not a clip"),
    ("empty.npz", b"", "empty file"),
    ("old.bag", b"#ROSBAG V1.2\n" + bytes(100), "version 1.2; only v2.0"),
    ("array.npy", None, "bare .npy array carries no intrinsics"),
    ("other.zip", None, "zip archive without a 'depth' array"),
    ("notes.txt", b"hello world\n", "unknown file type"),
])
def test_unknown_or_mislabelled_files(tmp_path, name, content, match):
    path = tmp_path / name
    if name == "array.npy":
        np.save(path, np.zeros((2, 3, 4), np.uint16))
    elif name == "other.zip":
        with zipfile.ZipFile(path, "w") as zf:
            zf.writestr("readme.txt", "nothing")
    else:
        path.write_bytes(content)
    with pytest.raises(ClipFormatError, match=match) as info:
        open_clip(path)
    assert str(path) in str(info.value)
    if "unknown" in match:
        assert "depth_mocap.clip/1" in str(info.value)  # lists what is supported


def test_missing_path_and_unknown_folder(tmp_path):
    with pytest.raises(ClipFormatError, match="no such file or folder"):
        open_clip(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ClipFormatError, match="neither camera.json"):
        open_clip(tmp_path / "empty")


def test_every_failure_is_a_mocap_error(tmp_path):
    rng = np.random.default_rng(0)
    for i, head in enumerate([b"\x1a\x45\xdf\xa3", b"#ROSBAG V2.0\n", b"PK\x03\x04", b"\x93NUMPY", b""]):
        path = tmp_path / f"f{i}"
        path.write_bytes(head + rng.integers(0, 256, 3000, dtype=np.uint8).tobytes())
        with pytest.raises(MocapError, match=f"f{i}"):
            open_clip(path)
