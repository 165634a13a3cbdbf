"""``.npz`` depth stacks: keys, defaults, memory-mapped and compressed streaming, bad input."""
from __future__ import annotations

import zipfile

import numpy as np
import pytest

from depth_mocap.core.clip import NpzClip, open_clip
from depth_mocap.core.errors import CalibrationError, ClipFormatError

H, W = 24, 32
CAM = dict(fx=30.0, fy=31.0, cx=15.5, cy=11.5)


def _raw(n=5, seed=0):
    rng = np.random.default_rng(seed)
    raw = rng.integers(300, 5000, size=(n, H, W)).astype(np.uint16)
    raw[:, 0, :] = 0
    return raw


def _save(path, compressed=False, **arrays):
    (np.savez_compressed if compressed else np.savez)(path, **arrays)
    return path


@pytest.mark.parametrize("compressed", [False, True])
def test_uint16_stack_with_unit_fps_and_intrinsics(tmp_path, compressed):
    raw = _raw()
    path = _save(tmp_path / "s.npz", compressed, depth=raw, depth_unit_m=0.0005, fps=15.0, **CAM)
    with NpzClip(path) as clip:
        assert len(clip) == 5 and clip.fps == 15.0 and not clip.fps_assumed and clip.notes == ()
        assert (clip.intrinsics.width, clip.intrinsics.height) == (W, H)
        assert (clip.intrinsics.fx, clip.intrinsics.fy, clip.intrinsics.cx, clip.intrinsics.cy) == (30, 31, 15.5, 11.5)
        np.testing.assert_allclose(clip.timestamps_s, np.arange(5) / 15.0)
        for i in range(5):
            np.testing.assert_allclose(clip.depth_m(i), raw[i] * np.float32(0.0005), rtol=1e-6)
        assert ("memory-mapped" in clip.format_name) != compressed


def test_uncompressed_depth_is_memory_mapped_not_loaded(tmp_path):
    raw = _raw(8)
    path = _save(tmp_path / "s.npz", depth=raw, **CAM)
    clip = NpzClip(path)
    assert isinstance(clip._memmap, np.memmap) and clip._memmap.shape == (8, H, W)
    assert clip._memmap.filename is not None and clip._stream is None
    np.testing.assert_array_equal(clip.depth_m(7), raw[7] * np.float32(0.001))
    clip.close()


def test_compressed_stack_random_access_order(tmp_path):
    raw = _raw(6)
    path = _save(tmp_path / "s.npz", True, depth=raw, **CAM)
    clip = NpzClip(path)
    assert clip._memmap is None
    for i in (3, 4, 1, 5, 0, 0, 2):  # backward jumps restart the stream
        np.testing.assert_array_equal(clip.depth_m(i), raw[i] * np.float32(0.001))
    clip.close()


def test_fortran_ordered_uncompressed_stack(tmp_path):
    raw = np.asfortranarray(_raw(3))
    path = _save(tmp_path / "s.npz", depth=raw, **CAM)
    clip = NpzClip(path)
    np.testing.assert_array_equal(clip.depth_m(2), raw[2] * np.float32(0.001))
    with pytest.raises(ClipFormatError, match="Fortran"):
        NpzClip(_save(tmp_path / "c.npz", True, depth=raw, **CAM))


def test_camera_matrix_k_and_float_metres(tmp_path):
    K = np.array([[30.0, 0, 15.5], [0, 31.0, 11.5], [0, 0, 1]])
    depth = np.full((2, H, W), 1.25, np.float32)
    clip = NpzClip(_save(tmp_path / "s.npz", depth=depth, K=K, fps=np.float64(30)))
    assert clip.depth_unit_m == 1.0 and clip.intrinsics.fy == 31.0
    np.testing.assert_array_equal(clip.depth_m(1), depth[1])


def test_k_and_scalars_must_agree(tmp_path):
    K = np.array([[30.0, 0, 15.5], [0, 31.0, 11.5], [0, 0, 1]])
    NpzClip(_save(tmp_path / "ok.npz", depth=_raw(1), K=K, fx=30.0))
    with pytest.raises(CalibrationError, match="disagree"):
        NpzClip(_save(tmp_path / "bad.npz", depth=_raw(1), K=K, fx=40.0))
    with pytest.raises(CalibrationError, match="3x3"):
        NpzClip(_save(tmp_path / "k.npz", depth=_raw(1), K=np.eye(4)))


def test_missing_intrinsics_say_which_keys_to_add(tmp_path):
    with pytest.raises(CalibrationError, match=r"add the scalar arrays fx, fy, cx, cy .* or a 3x3 camera matrix K"):
        NpzClip(_save(tmp_path / "s.npz", depth=_raw(1)))
    with pytest.raises(CalibrationError, match="add the scalar arrays cx, cy") as info:
        NpzClip(_save(tmp_path / "t.npz", depth=_raw(1), fx=30.0, fy=30.0))
    assert "t.npz" in str(info.value)


@pytest.mark.parametrize("bad, match", [
    (dict(fx=0.1), "absurd"),
    (dict(fx=np.array([30.0, 31.0])), "one real number"),
    (dict(fx=np.array("thirty")), "one real number"),
    (dict(depth_unit_m=5.0), "depth_unit_m"),
])
def test_absurd_intrinsics_or_unit(tmp_path, bad, match):
    arrays = dict(depth=_raw(1), **CAM)
    arrays.update(bad)
    with pytest.raises(CalibrationError, match=match):
        NpzClip(_save(tmp_path / "s.npz", **arrays))


def test_fps_from_timestamps_or_assumed(tmp_path):
    ts = 100.0 + np.array([0.0, 0.1, 0.2, 0.35, 0.45])
    clip = NpzClip(_save(tmp_path / "a.npz", depth=_raw(), timestamps_s=ts, **CAM))
    assert clip.fps == pytest.approx(10.0) and not clip.fps_assumed
    np.testing.assert_allclose(clip.timestamps_s, ts - 100.0)

    clip = NpzClip(_save(tmp_path / "b.npz", depth=_raw(), **CAM))
    assert clip.fps == 30.0 and clip.fps_assumed
    assert any("30 fps assumed" in n for n in clip.notes)
    assert any("millimetres" in n for n in clip.notes)  # no depth_unit_m for integer depth
    assert clip.describe()["fps_assumed"] is True


@pytest.mark.parametrize("ts, match", [
    (np.arange(4.0), "must hold 5 numbers"),
    (np.array([0.0, 0.1, 0.1, 0.2, 0.3]), "strictly increasing"),
    (np.array([0.0, 0.1, np.nan, 0.2, 0.3]), "finite"),
])
def test_bad_timestamps(tmp_path, ts, match):
    with pytest.raises(ClipFormatError, match=match):
        NpzClip(_save(tmp_path / "s.npz", depth=_raw(), timestamps_s=ts, **CAM))


def test_zero_frames_with_timestamps(tmp_path):
    with pytest.raises(ClipFormatError, match="no depth frames"):
        NpzClip(_save(tmp_path / "s.npz", depth=np.zeros((0, H, W), np.uint16), timestamps_s=np.zeros(0), **CAM))


def test_bad_fps(tmp_path):
    with pytest.raises(ClipFormatError, match="fps"):
        NpzClip(_save(tmp_path / "s.npz", depth=_raw(), fps=-3.0, **CAM))


def test_nan_pixels_become_zero_and_all_nan_frame_is_an_error(tmp_path):
    depth = np.full((3, H, W), 2.0, np.float32)
    depth[0, :3, :3] = np.nan
    depth[1] = np.nan
    clip = NpzClip(_save(tmp_path / "s.npz", depth=depth, **CAM))
    d0 = clip.depth_m(0)
    assert np.all(d0[:3, :3] == 0) and np.all(d0[3:] == 2.0)
    with pytest.raises(ClipFormatError, match="frame 1.*NaN"):
        clip.depth_m(1)
    np.testing.assert_array_equal(clip.depth_m(2), depth[2])


@pytest.mark.parametrize("depth, match", [
    (np.zeros((H, W), np.uint16), r"expected \(frames, height, width\)"),
    (np.zeros((2, H, W), np.uint8), "8-bit"),
    (np.zeros((2, H, W), bool), "dtype bool"),
    (np.zeros((0, H, W), np.uint16), "no depth frames"),
])
def test_bad_depth_arrays(tmp_path, depth, match):
    with pytest.raises(ClipFormatError, match=match):
        NpzClip(_save(tmp_path / "s.npz", depth=depth, **CAM))


def test_object_depth_array_is_refused_without_unpickling(tmp_path):
    path = tmp_path / "s.npz"
    np.savez(path, depth=np.full((1, 2, 2), None, dtype=object), **CAM)
    with pytest.raises(ClipFormatError, match="dtype object"):
        NpzClip(path)


def test_no_depth_key_lists_what_is_there(tmp_path):
    with pytest.raises(ClipFormatError, match=r"no 'depth' array \(holds: cx, cy, frames, fx, fy\)"):
        NpzClip(_save(tmp_path / "s.npz", frames=_raw(1), **CAM))


def test_garbage_and_truncated_archives(tmp_path):
    (tmp_path / "g.npz").write_bytes(b"this is not a zip archive" * 10)
    with pytest.raises(ClipFormatError, match="g.npz: not a readable .npz"):
        NpzClip(tmp_path / "g.npz")
    good = _save(tmp_path / "s.npz", depth=_raw(), **CAM).read_bytes()
    (tmp_path / "t.npz").write_bytes(good[: len(good) // 2])
    with pytest.raises(ClipFormatError, match="t.npz"):
        NpzClip(tmp_path / "t.npz")


def _corrupt_depth_member(path, fraction=0.7):
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("depth.npy")
    data = bytearray(path.read_bytes())
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    mid = start + int(info.compress_size * fraction)
    data[mid:mid + 64] = bytes(b ^ 0x5A for b in data[mid:mid + 64])
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("compressed", [False, True])
def test_corrupt_depth_bytes_are_caught_by_verify_and_by_a_full_read(tmp_path, compressed):
    rng = np.random.default_rng(1)
    raw = rng.integers(0, 65535, size=(6, H, W)).astype(np.uint16)  # incompressible: stored deflate blocks
    path = _save(tmp_path / "s.npz", compressed, depth=raw, **CAM)
    NpzClip(path).verify()  # intact
    _corrupt_depth_member(path)
    clip = NpzClip(path)  # the index is intact: open succeeds
    np.testing.assert_array_equal(clip.depth_m(0), raw[0] * np.float32(0.001))  # before the damage
    with pytest.raises(ClipFormatError, match="s.npz.*corrupt"):
        clip.verify()
    if compressed:  # a sequential pass ends with the zip CRC check
        with pytest.raises(ClipFormatError, match="s.npz"):
            for i in range(6):
                clip.depth_m(i)


def test_corrupt_deflate_stream_fails_on_the_frame(tmp_path):
    yy, xx = np.mgrid[:H, :W]
    raw = np.stack([(1000 + 3 * xx + 2 * yy + 5 * i).astype(np.uint16) for i in range(40)])  # compressible
    path = _save(tmp_path / "s.npz", True, depth=raw, **CAM)
    _corrupt_depth_member(path, 0.5)
    clip = NpzClip(path)
    with pytest.raises(ClipFormatError, match="s.npz"):
        for i in range(40):
            clip.depth_m(i)


def test_open_clip_detects_npz(tmp_path):
    path = _save(tmp_path / "s.npz", depth=_raw(2), **CAM)
    assert isinstance(open_clip(path), NpzClip)


def test_memory_clip_validates_frames_and_times():
    from depth_mocap.core.camera import Intrinsics
    from depth_mocap.core.clip import MemoryClip

    intr = Intrinsics(width=4, height=3, fx=3.0, fy=3.0, cx=1.5, cy=1.0)
    part_nan = np.full((3, 4), 2.0, np.float32)
    part_nan[0] = np.nan
    frames = [np.full((3, 4), 2.0, np.float32), part_nan, np.full((3, 4), np.nan, np.float32)]
    clip = MemoryClip(frames, intr, fps=10.0)
    assert len(clip) == 3 and np.allclose(clip.timestamps_s, [0.0, 0.1, 0.2])
    assert np.all(clip.depth_m(1)[0] == 0.0) and np.all(clip.depth_m(1)[1:] == 2.0)  # NaN = no measurement
    with pytest.raises(ClipFormatError, match="corrupt"):
        clip.depth_m(2)                                         # an all-NaN frame is corrupt, as in every reader
    with pytest.raises(ClipFormatError):
        MemoryClip([], intr)
    with pytest.raises(ClipFormatError):
        MemoryClip(frames, intr, timestamps_s=[0.0, 0.0, 0.1])
    with pytest.raises(ClipFormatError):
        MemoryClip([np.zeros((2, 2))], intr).depth_m(0)
