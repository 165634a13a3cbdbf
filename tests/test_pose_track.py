"""core.human.track.PoseTrack: the typed pose track, its poses.npz round trip, old files, malformed files."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from depth_mocap.core.anim.bake import fcurve_data
from depth_mocap.core.anim.human import human_animation, keypoints_world
from depth_mocap.core.errors import ClipFormatError
from depth_mocap.core.human.model import BodyDimensions, HumanModel
from depth_mocap.core.human.track import POSES_FORMAT, DenseDiagnostics, PoseTrack

DATA = Path(__file__).resolve().parent / "data"
#: poses.npz files of format 1 (the sample clip's first 10 frames, features and fused), and the
#: stored reference of what the bake makes of their arrays (the F-curves, the world key-points, the
#: camera estimated from the subject), which reading them through the typed track must reproduce
OLD = {m: DATA / f"poses_v1_{m}.npz" for m in ("features", "fused")}
BAKE_REFERENCE = DATA / "bake_v1_reference.npz"


def _raw(path) -> dict:
    with np.load(path) as z:
        return {k: z[k] for k in z.files}


def _synthetic(n: int = 7, seed: int = 0) -> PoseTrack:
    """A track with every field set to something other than its default."""
    rng = np.random.default_rng(seed)
    model = HumanModel.build(BodyDimensions.from_height(1.62), body="upper")
    poses = [model.random_pose(rng) for _ in range(n)]
    valid = np.ones(n, bool)
    valid[[0, 4]] = False
    T = np.eye(4)
    T[:3, 3] = (0.1, -0.2, 1.3)
    dense = DenseDiagnostics(rng.uniform(0, 0.02, n), rng.integers(1, 9, n), rng.integers(-1, 2, n),
                             rng.integers(0, 4, n), tuple(rng.choice(["init", "fit", "none"], n)))
    return PoseTrack(
        times_s=np.arange(n) / 15.0, root_pos_m=np.array([p.root_pos_m for p in poses]),
        root_quat_wxyz=np.array([p.root_quat_wxyz for p in poses]),
        joint_angles_rad=np.array([p.joint_angles_rad for p in poses]), keypoints_m=rng.normal(size=(n, 14, 3)),
        min_distance_m=rng.normal(size=n), limit_margin_rad=rng.normal(size=n), solver_steps=rng.integers(0, 9, n),
        residual_m=rng.uniform(0, 0.1, n), dims=model.dims, body="upper", pose_valid=valid,
        observed=rng.random((n, 14)) > 0.5, confidence=rng.random((n, 14)), fps=15.0, rate_hz=250.0, method="fused",
        start_frame=1, dims_source="calibration", calibration_json='{"height_m": 1.62}',
        undistortion_json='{"applied": false}', T_world_cam=T, T_world_cam_source="floor", dense=dense)


def _assert_same(a: PoseTrack, b: PoseTrack) -> None:
    for f in dataclasses.fields(PoseTrack):
        if f.name == "diagnostics":
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype, f.name
            np.testing.assert_array_equal(x, y, err_msg=f.name)
        elif isinstance(x, DenseDiagnostics):
            for k in DenseDiagnostics.KEYS:
                np.testing.assert_array_equal(np.asarray(getattr(x, k)), np.asarray(getattr(y, k)), err_msg=k)
        elif isinstance(x, float) and np.isnan(x):
            assert np.isnan(y), f.name
        else:
            assert x == y, f.name


def test_round_trip_keeps_every_field(tmp_path):
    t = _synthetic()
    t.to_npz(tmp_path / "poses.npz")
    back = PoseTrack.from_npz(tmp_path / "poses.npz")
    _assert_same(t, back)
    # and a file name without the .npz ending is written as given (numpy would append one)
    t.to_npz(tmp_path / "poses.npz.part")
    assert (tmp_path / "poses.npz.part").is_file() and not (tmp_path / "poses.npz.part.npz").exists()
    _assert_same(t, PoseTrack.from_npz(tmp_path / "poses.npz.part"))


def test_the_model_is_built_once_from_the_tracks_dims():
    t = _synthetic()
    m = t.model()
    assert m is t.model() and m.dims == t.dims and m.body == "upper"


@pytest.mark.parametrize("method", ["features", "fused"])
def test_files_written_before_load_and_write_back_identically(method, tmp_path):
    raw = _raw(OLD[method])
    assert str(raw["format"]) == POSES_FORMAT
    t = PoseTrack.from_npz(OLD[method])
    assert len(t) == 10 and t.method == method and (t.dense is not None) == (method == "fused")
    assert t.T_world_cam_source == str(raw["T_world_cam_source"])
    again = t.to_arrays()
    assert list(again) == list(raw)               # the same keys in the same order
    for k, v in raw.items():
        assert again[k].dtype == v.dtype, k
        np.testing.assert_array_equal(again[k], v, err_msg=k)
    t.to_npz(tmp_path / "p.npz")
    _assert_same(t, PoseTrack.from_npz(tmp_path / "p.npz"))


def test_older_files_without_format_camera_or_method_load(tmp_path):
    """Files without the format key, the camera pose and the method: read as format 1,
    the camera estimated from the subject (as the track folder reader did), method 'features'."""
    raw = _raw(OLD["features"])
    for k in ("format", "T_world_cam", "T_world_cam_source", "method", "calibration_json", "undistortion_json"):
        del raw[k]
    np.savez(tmp_path / "old.npz", **raw)
    t = PoseTrack.from_npz(tmp_path / "old.npz")
    assert t.method == "features" and t.calibration_json == "null" and t.T_world_cam_source == "subject"
    # the camera estimated from the subject as in the stored reference for such a file
    np.testing.assert_allclose(t.T_world_cam, _raw(BAKE_REFERENCE)["features|T_world_cam_subject"], atol=1e-12)


def _expect(tmp_path, arrays: dict, match: str) -> str:
    path = tmp_path / "poses.npz"
    np.savez(path, **arrays)
    with pytest.raises(ClipFormatError, match=match) as e:
        PoseTrack.from_npz(path)
    msg = str(e.value)
    assert str(path) in msg and "depth-mocap track" in msg, msg
    return msg


def test_malformed_files_say_which_file_what_is_wrong_and_what_to_do(tmp_path):
    raw = _raw(OLD["features"])
    print(_expect(tmp_path, {k: v for k, v in raw.items() if k != "root_quat_wxyz"}, "missing root_quat_wxyz"))
    print(_expect(tmp_path, dict(raw, joint_angles_rad=raw["joint_angles_rad"][:, :18]),
                  r"joint_angles_rad \(10, 18\) \(want \(10, 19\)\)"))
    nan = dict(raw, root_pos_m=raw["root_pos_m"].copy())
    nan["root_pos_m"][3] = np.nan
    print(_expect(tmp_path, nan, r"root_pos_m holds NaN .* marked valid \(first \[3\]\)"))
    print(_expect(tmp_path, dict(raw, format=np.array("depth_mocap.poses/9")), "known version.*update DepthMocap"))
    print(_expect(tmp_path, dict(raw, format=np.array("something/else")), "not a DepthMocap poses file"))
    print(_expect(tmp_path, dict(raw, keypoint_names=raw["keypoint_names"][::-1]), "keypoint_names"))
    # an invalid frame may hold NaN
    ok = dict(nan, pose_valid=np.array([i != 3 for i in range(10)]))
    np.savez(tmp_path / "ok.npz", **ok)
    assert PoseTrack.from_npz(tmp_path / "ok.npz").valid_frames == 9
    # truncated and missing files
    data = OLD["features"].read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 3])
    with pytest.raises(ClipFormatError, match="damaged or truncated.*depth-mocap track") as e:
        PoseTrack.from_npz(tmp_path / "cut.npz")
    assert "cut.npz" in str(e.value)
    with pytest.raises(ClipFormatError, match="no such file.*depth-mocap track"):
        PoseTrack.from_npz(tmp_path / "nothing.npz")


def test_in_memory_values_are_checked():
    t = _synthetic()
    with pytest.raises(ClipFormatError, match=r"keypoints_m \(7, 13, 3\)"):
        dataclasses.replace(t, keypoints_m=t.keypoints_m[:, :13])
    with pytest.raises(ClipFormatError, match="body must be"):
        dataclasses.replace(t, body="legs")
    with pytest.raises(ClipFormatError, match="rigid"):
        dataclasses.replace(t, T_world_cam=np.diag([2.0, 1, 1, 1]))
    with pytest.raises(ClipFormatError, match="dense diagnostics hold 3 frames"):
        dataclasses.replace(t, dense=DenseDiagnostics(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3), ("a",) * 3))
    q = t.root_quat_wxyz.copy()
    q[2] = 0.0
    with pytest.raises(ClipFormatError, match="root_quat_wxyz"):
        dataclasses.replace(t, root_quat_wxyz=q)


@pytest.mark.parametrize("method", ["features", "fused"])
def test_the_bake_from_a_typed_track_gives_the_keys_of_the_dictionary_bake(method):
    """The F-curve keys (and world key-points) from the typed track equal what the bake made of the
    same poses.npz arrays read as plain arrays (stored reference)."""
    ref = _raw(BAKE_REFERENCE)
    track = PoseTrack.from_npz(OLD[method])
    curves = {f"{method}|{f.data_path}|{f.index}": f.co for f in fcurve_data(human_animation(track), 1, 24.0)}
    want = {k: v for k, v in ref.items() if k.startswith(f"{method}|pose.bones")}
    assert sorted(curves) == sorted(want)
    worst = max(float(np.abs(curves[k] - want[k]).max()) for k in want)
    kw = keypoints_world(track)
    kw_err = float(np.nanmax(np.abs(kw - ref[f"{method}|keypoints_world"])))
    print(f"{method}: {len(want)} curves, largest key difference {worst:.1e}, key-points {kw_err:.1e} m")
    assert worst < 1e-12 and kw_err < 1e-12
    np.testing.assert_array_equal(np.isnan(kw), np.isnan(ref[f"{method}|keypoints_world"]))
