"""core.pipeline: the tracking job shared by the command line and Blender, its files, the camera pose."""
from __future__ import annotations

import math

import numpy as np
import pytest

from depth_mocap.core.errors import ClipFormatError, ConfigError, MocapError
from depth_mocap.core.frames import T_world_cam_from_floor, default_T_world_cam
from depth_mocap.core.pipeline import (DEFAULT_METHOD, TRACK_OUTPUTS, TrackConfig, estimate_T_world_cam, load_outputs,
                                     track_job)
from depth_mocap.core.progress import drain


@pytest.fixture(scope="module")
def sample_outputs(sample_clip):
    stages = set()
    out = drain(track_job(sample_clip, TrackConfig(method="features")), lambda p: stages.add(p.stage))
    assert stages == {"detect", "solve"}
    return out


def test_the_default_method_is_fused_and_detection_only_is_the_detector():
    assert TrackConfig().method == DEFAULT_METHOD == "fused"
    assert TrackConfig(solve=False).method == "features"


def _up_and_height_error(T, T_true):
    """Angle (deg) between the world up axes, expressed in the camera frame, and camera-height error (m)."""
    up, up_true = T[2, :3], T_true[2, :3]
    ang = math.degrees(math.acos(np.clip(up @ up_true / np.linalg.norm(up) / np.linalg.norm(up_true), -1, 1)))
    return ang, abs(T[2, 3] - T_true[2, 3])


def test_camera_pose_from_the_fitted_floor_matches_the_simulators(sample_outputs, sample_clip):
    with np.load(sample_clip / "ground_truth.npz") as z:
        T_true = z["T_world_cam"]
    a = sample_outputs.arrays
    assert str(a["T_world_cam_source"]) == "floor"
    ang, dh = _up_and_height_error(a["T_world_cam"], T_true)
    print(f"camera pose from the floor: up axis {ang:.2f} deg off, height {100 * dh:.1f} cm off")
    assert ang < 1.0 and dh < 0.03
    # without the floor, from the subject (pelvis axis, lowest ankles): coarser but usable
    # (the height error there is mostly the tilt error times the subject's distance); what a user sees
    # is where the subject stands: the waist's height in the estimated world against the true one
    T_s, src = estimate_T_world_cam(None, sample_outputs.track)
    ang_s, dh_s = _up_and_height_error(T_s, T_true)
    with np.load(sample_clip / "ground_truth.npz") as z:
        waist_true = z["keypoints_world_m"][:, 1, 2]
    waist_est = a["keypoints_m"][:, 1] @ T_s[2, :3] + T_s[2, 3]
    dw = float(np.median(np.abs(waist_est - waist_true)))
    print(f"camera pose from the subject: up axis {ang_s:.2f} deg off, camera height {100 * dh_s:.1f} cm off, "
          f"waist height {100 * dw:.1f} cm off (median)")
    assert src == "subject" and ang_s < 5.0 and dw < 0.05
    # the world from the estimate puts the solved ankles near the floor
    K = a["keypoints_m"]
    ank = K[:, [12, 13]].reshape(-1, 3) @ a["T_world_cam"][:3, :3].T + a["T_world_cam"][:3, 3]
    assert 0.0 < np.percentile(ank[:, 2], 5) < 0.12


def test_floor_pose_is_a_rigid_transform_and_the_default_for_a_level_camera():
    np.testing.assert_allclose(T_world_cam_from_floor(np.array([0.0, -1.0, 0.0]), 1.0), default_T_world_cam(1.0),
                               atol=1e-12)
    rng = np.random.default_rng(3)
    for _ in range(20):
        up = rng.normal(size=3) + np.array([0.0, -3.0, 0.0])
        T = T_world_cam_from_floor(up, 1.4)
        R = T[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) > 0
        np.testing.assert_allclose(R @ (up / np.linalg.norm(up)), [0, 0, 1], atol=1e-12)
        assert R[1] @ [0, 0, 1] > 0  # the camera looks along world +y
    with pytest.raises(ValueError):
        T_world_cam_from_floor(np.zeros(3), 1.0)


def test_outputs_round_trip_through_their_files(sample_outputs, tmp_path):
    written = sample_outputs.write(tmp_path / "t")
    assert sorted(p.name for p in written) == sorted(TRACK_OUTPUTS)
    assert not list((tmp_path / "t").glob("*.part"))
    with pytest.raises(MocapError, match="exists"):
        sample_outputs.write(tmp_path / "t")
    back = load_outputs(tmp_path / "t")
    for k, v in sample_outputs.arrays.items():
        np.testing.assert_array_equal(back.arrays[k], v, err_msg=k)
    assert back.config.method == "features" and back.fps == sample_outputs.fps
    # keypoints.json stores 10 micrometre steps
    np.testing.assert_allclose(back.keypoints.points(), sample_outputs.keypoints.points(), atol=6e-6)
    assert back.model.dims == sample_outputs.model.dims
    assert back.track.method == "features" and back.track.T_world_cam_source == sample_outputs.track.T_world_cam_source


def test_outputs_without_the_model_bvh(sample_outputs, tmp_path):
    """convert writes the track files without core's BVH (it exports the baked rig's instead)."""
    written = sample_outputs.write(tmp_path / "t", bvh=False)
    assert sorted(p.name for p in written) == sorted(n for n in TRACK_OUTPUTS if n != "animation.bvh")
    assert not (tmp_path / "t" / "animation.bvh").exists()
    assert load_outputs(tmp_path / "t").track.valid_frames == sample_outputs.track.valid_frames


def test_bad_folders_and_settings_are_refused(tmp_path, sample_outputs):
    with pytest.raises(ClipFormatError, match="no tracking result"):
        load_outputs(tmp_path)
    d = tmp_path / "broken"
    sample_outputs.write(d)
    raw = (d / "poses.npz").read_bytes()
    (d / "poses.npz").write_bytes(raw[: len(raw) // 3])  # truncated
    with pytest.raises(ClipFormatError, match="track the clip again"):
        load_outputs(d)
    np.savez(d / "poses.npz", format=np.array("something/else"))
    with pytest.raises(ClipFormatError, match="not a DepthMocap poses file"):
        load_outputs(d)
    for bad in (dict(method="magic"), dict(body="legs"), dict(solver_rate_hz=0.0), dict(height_m=4.0),
                dict(method="fused", solve=False)):
        with pytest.raises(ConfigError):
            TrackConfig(**bad)


def test_a_clip_without_a_person_is_reported_not_written(tiny_clip, tmp_path):
    with pytest.raises(MocapError):
        drain(track_job(tiny_clip, TrackConfig()))
    out = drain(track_job(tiny_clip, TrackConfig(solve=False)))
    assert out.arrays is None and len(out.detections.frames) == 6
    assert [p.name for p in out.write(tmp_path / "d")] == ["keypoints.json"]


def test_a_real_recording_without_a_person_is_reported(shared_data):
    """The Azure Kinect recording in ../shared shows a desk and a mug at 0.2-3.7 m: the slanted desk and
    wall behind it span 1.5 m in depth, no person does, so no frame has a person and the job says so."""
    clip = shared_data / "sensors" / "azure_kinect" / "recording.mkv"
    out = drain(track_job(clip, TrackConfig(solve=False)))
    assert out.detections.diagnostics["frames_without_person"] == list(range(len(out.detections.frames)))
    with pytest.raises(MocapError, match="no person found in any of the 1 frames"):
        drain(track_job(clip, TrackConfig()))
