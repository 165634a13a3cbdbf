"""Source motions for robot retargeting: mocap files and track folders -> world key-points."""
from __future__ import annotations

import json

import numpy as np
import pytest

from depth_mocap.core.errors import ConfigError, MotionFormatError
from depth_mocap.core.keypoints import KEYPOINT_INDEX as K
from depth_mocap.core.robot.source import SourceMotion, load_source

@pytest.mark.parametrize("name", ["02_01.amc", "01_01.bvh"])
def test_mocap_files_give_upright_keypoints_on_the_floor(name, cmu_takes):
    s = load_source(cmu_takes / name)
    assert s.fps == 120.0 and s.points_m.shape == (s.n_frames, 14, 3) and np.all(s.weights == 1.0)
    P = s.points_m
    assert np.all(np.isfinite(P))
    # z up: head above waist above ankles in every frame; feet on the floor (the lowest ankle
    # of the clip a few centimetres above z = 0)
    assert np.all(P[:, K["head"], 2] > P[:, K["waist"], 2]) and np.all(P[:, K["waist"], 2] > P[:, K["left_ankle"], 2])
    low = P[:, [K["left_ankle"], K["right_ankle"]], 2].min()
    print(f"{name}: {s.n_frames} frames, lowest ankle {low * 100:.1f} cm above the floor")
    assert 0.0 < low < 0.15
    w = s.window(0.5, 1.0)
    assert w.n_frames == 121 and np.array_equal(w.points_m[0], P[60])


def test_track_folder_and_keypoints_json(tmp_path, sample_clip):
    from depth_mocap.core.pipeline import track_job
    from depth_mocap.core.progress import drain
    out = drain(track_job(sample_clip))
    out.write(tmp_path / "t")
    s = load_source(tmp_path / "t")
    assert s.kind == "track" and s.fps == 30.0
    from depth_mocap.core.robot.source import source_from_pose_track
    typed = source_from_pose_track(out.track, "in memory")  # the typed track, no files: the same source
    assert np.array_equal(np.nan_to_num(typed.points_m), np.nan_to_num(s.points_m))
    assert np.array_equal(typed.weights, s.weights) and typed.diagnostics == s.diagnostics
    same = load_source(tmp_path / "t" / "keypoints.json")       # poses.npz beside it: the same source
    assert np.array_equal(np.nan_to_num(same.points_m), np.nan_to_num(s.points_m))
    P = s.points_m[s.weights[:, K["waist"]] > 0]
    # the world has z up with the floor at 0: the ankles near it, the head about 1.5-1.8 m up
    ank = np.nanmedian(P[:, [K["left_ankle"], K["right_ankle"]], 2])
    head = np.nanmedian(P[:, K["head"], 2])
    print(f"track folder: ankles {ank * 100:.1f} cm, head {head:.2f} m above the floor")
    assert -0.05 < ank < 0.2 and 1.3 < head < 1.9
    # raw detections alone (no poses.npz): placed by the default camera, ankles on the floor
    (tmp_path / "raw").mkdir()
    (tmp_path / "raw" / "detections.json").write_text((tmp_path / "t" / "detections.json").read_text())
    r = load_source(tmp_path / "raw" / "detections.json")
    assert r.kind == "keypoints" and np.nanmin(r.weights) >= 0.0
    assert np.nanmedian(r.points_m[:, K["head"], 2]) > np.nanmedian(r.points_m[:, K["waist"], 2])


def test_bad_sources(tmp_path, cmu_takes):
    with pytest.raises(MotionFormatError, match="no such file"):
        load_source(tmp_path / "missing.bvh")
    (tmp_path / "x.txt").write_text("hello")
    with pytest.raises(MotionFormatError, match="unknown source type"):
        load_source(tmp_path / "x.txt")
    with pytest.raises(MotionFormatError, match="ASF"):
        load_source(cmu_takes / "02_01.amc", asf=tmp_path / "none.asf")
    (tmp_path / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    with pytest.raises(MotionFormatError):
        load_source(tmp_path / "broken.bvh")
    (tmp_path / "k.json").write_text(json.dumps({"format": "something else"}))
    from depth_mocap.core.errors import MocapError
    with pytest.raises(MocapError, match="format"):
        load_source(tmp_path / "k.json")
    with pytest.raises(MotionFormatError, match="weights"):
        SourceMotion("x", 30.0, np.zeros((2, 14, 3)), np.full((2, 14), 2.0), "bvh")
    s = load_source(cmu_takes / "02_01.amc")
    with pytest.raises(ConfigError, match="fewer than 2 frames"):
        s.window(100.0, 1.0)


def test_a_leading_calibration_frame_is_dropped(cmu_takes):
    """CMU's BVH files start with one T-pose frame the motion then jumps away from: the robot would have to
    chase a jump no joint can follow within its velocity limits, so the source drops it (and says so)."""
    bvh = load_source(cmu_takes / "01_01.bvh")
    assert bvh.diagnostics["dropped_leading_frames"] == 1
    assert any("dropped the first 1 frame" in w for w in bvh.diagnostics["warnings"])
    speed = np.linalg.norm(np.diff(bvh.points_m[:60], axis=0), axis=2).max(axis=1) * bvh.fps
    print(f"01_01.bvh after the drop: fastest key-point over the first 0.5 s {speed.max():.2f} m/s")
    assert speed.max() < 20.0
    amc = load_source(cmu_takes / "02_01.amc")  # no calibration frame: nothing dropped
    assert "dropped_leading_frames" not in amc.diagnostics
