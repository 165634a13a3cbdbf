"""depth-mocap track: the keypoints.json interface other tools rely on, exactly, and the model
outputs beside it (detections.json, poses.npz, animation.bvh)."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from depth_mocap.core.keypoints import KEYPOINT_NAMES, read_keypoints_json
from depth_mocap.core.motion.bvh import load_bvh

#: documented keys of poses.npz (docs/formats.md)
POSES_KEYS = {"format", "fps", "time_s", "body", "joint_names", "joint_angles_rad", "joint_limits_rad", "root_pos_m",
              "root_quat_wxyz", "frame", "segment_names", "segment_lengths_m", "dims_source", "keypoint_names",
              "keypoints_m", "observed", "confidence", "pose_valid", "start_frame", "residual_m", "min_distance_m",
              "limit_margin_rad", "solver_steps", "rate_hz", "method", "T_world_cam", "T_world_cam_source",
              "undistortion_json", "calibration_json"}

BIN = Path(sys.executable).parent / "depth-mocap"


def _track(clip, out, *extra):
    return subprocess.run([str(BIN), "track", str(clip), "--out", str(out), *extra], capture_output=True, text=True,
                          timeout=600)


def test_track_writes_the_keypoints_file(sample_clip, tmp_path):
    out = tmp_path / "full"
    r = _track(sample_clip, out, "--method", "features")
    assert r.returncode == 0, r.stderr
    doc = json.loads((out / "keypoints.json").read_text())
    assert doc["format"] == "depth_mocap.keypoints/1"
    assert doc["names"] == list(KEYPOINT_NAMES)
    cam = json.loads((sample_clip / "camera.json").read_text())
    assert doc["fps"] == cam["fps"]
    assert {k: doc["camera"][k] for k in ("width", "height", "fx", "fy", "cx", "cy")} == \
        {k: cam[k] for k in ("width", "height", "fx", "fy", "cx", "cy")}
    n = len(list((sample_clip / "frames").glob("*.png")))
    assert len(doc["frames"]) == n
    for i, fr in enumerate(doc["frames"]):
        assert fr["index"] == i and abs(fr["time_s"] - i / cam["fps"]) < 1e-6
        assert len(fr["points"]) == len(fr["visible"]) == len(fr["confidence"]) == 14
        for p, v in zip(fr["points"], fr["visible"]):
            assert p is None or (len(p) == 3 and p[2] > 0)  # OpenCV camera frame: in front of the camera
            assert not (v and p is None)
    track = read_keypoints_json(out / "keypoints.json")
    # the T-pose hold at the start is found: every key-point observed in frame 0
    assert track.frames[0].visible.all()
    # progress went to the terminal (stderr), the summary to stdout
    assert "track" in r.stderr or "detect" in r.stderr
    assert "wrote" in r.stdout and "solve" in r.stderr
    # the raw detections, same format; keypoints.json holds the model's points, detections' visibility
    det = read_keypoints_json(out / "detections.json")
    assert len(det.frames) == n
    np.testing.assert_array_equal(det.visible(), track.visible())
    np.testing.assert_array_equal(det.confidence(), track.confidence())
    assert np.isfinite(track.points()).all()           # a model pose for every frame
    obs = det.visible()
    gap = np.linalg.norm(track.points() - det.points(), axis=2)[obs]
    assert 0 < np.median(gap) < 0.05                   # model points, close to what was observed
    # poses.npz: the documented keys and shapes
    with np.load(out / "poses.npz", allow_pickle=False) as z:
        assert set(z.files) == POSES_KEYS
        assert str(z["format"]) == "depth_mocap.poses/1" and float(z["fps"]) == cam["fps"]
        assert z["joint_angles_rad"].shape == (n, 19) and len(z["joint_names"]) == 19
        assert z["root_pos_m"].shape == (n, 3) and z["root_quat_wxyz"].shape == (n, 4)
        assert z["segment_lengths_m"].shape == z["segment_names"].shape
        lim = z["joint_limits_rad"]
        assert np.all(z["joint_angles_rad"] >= lim[:, 0]) and np.all(z["joint_angles_rad"] <= lim[:, 1])
        assert z["residual_m"].shape == z["min_distance_m"].shape == (n,) and z["pose_valid"].all()
        np.testing.assert_allclose(z["keypoints_m"], track.points(), atol=2e-5)   # json rounds to 10 um
        # the subject as measured: the sample starts in a T-pose, so its stature and arms are measured
        cal = json.loads(str(z["calibration_json"]))
        assert cal["source"] == "tpose" and {"height_m", "upper_arm_m", "torso_width_m"} <= set(cal["measured"])
        assert "shoulder_width_m" not in cal["measured"] and 1.4 < cal["height_m"] < 2.0
    # animation.bvh: the repo's reader loads it, one frame per clip frame, at the clip's rate
    bvh = load_bvh(out / "animation.bvh", scale_m_per_unit=1.0)
    assert bvh.n_frames == n and bvh.fps == cam["fps"]
    assert not list(out.glob("*.part"))


def test_track_upper_body_mode_has_no_legs(sample_clip, tmp_path):
    r = _track(sample_clip, tmp_path / "upper", "--body", "upper")
    assert r.returncode == 0, r.stderr
    track = read_keypoints_json(tmp_path / "upper" / "keypoints.json")
    pts = track.points()
    legs = [KEYPOINT_NAMES.index(n) for n in KEYPOINT_NAMES[8:]]
    assert np.isnan(pts[:, legs]).all() and not track.visible()[:, legs].any()
    assert np.isfinite(pts[0, :8]).all()


def test_track_refuses_to_overwrite_and_reports_bad_clips(sample_clip, tmp_path):
    out = tmp_path / "o"
    out.mkdir()
    (out / "keypoints.json").write_text("mine")
    r = _track(sample_clip, out)
    assert r.returncode == 2 and "--overwrite" in r.stderr
    assert (out / "keypoints.json").read_text() == "mine"
    r = _track(tmp_path / "missing", tmp_path / "o2")
    assert r.returncode == 2 and r.stderr.startswith("error: ")


def test_track_no_solve_writes_the_detections_only(sample_clip, tmp_path):
    out = tmp_path / "det"
    r = _track(sample_clip, out, "--no-solve", "--body", "upper")
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in out.iterdir()) == ["keypoints.json"]
    assert "solve" not in r.stderr


def test_track_failure_leaves_nothing_half_written(tiny_clip, tmp_path):
    """A clip without a person: detection runs, the model fit has nothing to fit, no file appears."""
    out = tmp_path / "none"
    r = _track(tiny_clip, out)
    assert r.returncode == 2 and r.stderr.splitlines()[-1].startswith("error: "), r.stderr
    assert "no person found" in r.stderr
    assert not out.exists() or list(out.iterdir()) == []
    r = _track(tiny_clip, out, "--solver-rate", "0")
    assert r.returncode == 2 and "solver rate must be" in r.stderr


def test_track_dense_method_writes_the_same_files_plus_its_diagnostics(sample_clip, tmp_path):
    out = tmp_path / "lpicp"
    r = _track(sample_clip, out, "--method", "lpicp")
    assert r.returncode == 0, r.stderr
    assert "lpicp fitted" in r.stdout and "LP integral" in r.stdout
    with np.load(out / "poses.npz") as z:
        assert POSES_KEYS <= set(z.files)
        assert {"method", "fit_residual_m", "fit_iterations", "lp_integral", "n_hypotheses", "pose_source"} <= set(z.files)
        assert str(z["method"]) == "lpicp"
        n = len(z["time_s"])
        assert z["lp_integral"].shape == (n,) and z["pose_valid"].all()
        lo, hi = z["joint_limits_rad"][:, 0], z["joint_limits_rad"][:, 1]
        assert np.all(z["joint_angles_rad"] >= lo - 1e-9) and np.all(z["joint_angles_rad"] <= hi + 1e-9)
    track = read_keypoints_json(out / "keypoints.json")
    assert len(track.frames) == n and np.isfinite(track.points()).all()
    assert load_bvh(out / "animation.bvh", scale_m_per_unit=1.0).n_frames == n
    # options that only the features method has are refused with a message
    r = _track(sample_clip, tmp_path / "x", "--method", "fused", "--no-solve")
    assert r.returncode == 2 and "--no-solve" in r.stderr


def test_track_defaults_to_the_fused_method_with_debug_overlays(sample_clip, tmp_path):
    out = tmp_path / "d"
    r = _track(sample_clip, out, "--debug")
    assert r.returncode == 0, r.stderr
    assert "fused fitted" in r.stdout
    with np.load(out / "poses.npz") as z:
        assert str(z["method"]) == "fused" and z["pose_valid"].all()
        n = len(z["time_s"])
        sources = {"init", "features", "no_elbows", "rest", "temporal", "mode", "sample"}
        assert set(np.unique(z["pose_source"])) <= sources
    # the detector's overlays of the dense method, one per frame
    pngs = sorted((out / "debug").glob("*.png"))
    assert len(pngs) == n and pngs[0].name == "000000.png"
    # the model's key-points against the sample's ground truth: the fused median under the issue's
    # aim for the dense methods (3 cm) with room to spare on this clip (2.2 cm), the p90 within the
    # detector's aim (4.5 cm)
    gt = np.load(sample_clip / "ground_truth.npz")
    e = np.linalg.norm(read_keypoints_json(out / "keypoints.json").points() - gt["keypoints_cam_m"], axis=2)
    print(f"\nfused on the sample clip: median {100 * np.median(e):.2f} cm, p90 {100 * np.percentile(e, 90):.2f} cm")
    assert np.median(e) < 0.022 and np.percentile(e, 90) < 0.045
    # --no-solve alone is detection only (the features detector), whatever the default method
    r = _track(sample_clip, tmp_path / "n", "--no-solve")
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "n" / "poses.npz").exists() and (tmp_path / "n" / "keypoints.json").exists()
