"""core.evaluate: key-point error statistics on synthetic arrays with known answers."""
from __future__ import annotations

import math

import numpy as np
import pytest

from depth_mocap.core.camera import Intrinsics
from depth_mocap.core.errors import ClipFormatError, ConfigError, MocapError
from depth_mocap.core.evaluate import KEYPOINT_GROUPS, evaluate_keypoints, load_ground_truth
from depth_mocap.core.keypoints import KEYPOINT_INDEX as K, KEYPOINT_NAMES, UPPER_BODY_KEYPOINTS, \
    FrameKeypoints, KeypointTrack


def _gt(n=10, seed=0):
    rng = np.random.default_rng(seed)
    gt = rng.uniform(-1, 1, (n, 14, 3)) + np.array([0, 0, 3.0])
    return gt, np.ones((n, 14), bool)


def test_groups_cover_every_keypoint_once():
    members = [n for g in KEYPOINT_GROUPS.values() for n in g]
    assert sorted(members) == sorted(KEYPOINT_NAMES)


def test_exact_prediction_has_zero_error_and_full_detection():
    gt, vis = _gt()
    e = evaluate_keypoints(gt.copy(), gt, vis)
    assert e.median_m == 0.0 and e.p90_m == 0.0 and e.detection_rate == 1.0
    assert e.overall.n_visible == 140 and e.frames_without_person == 0 and e.n_frames == 10
    assert e.overall.n_predicted == 0 and math.isnan(e.overall.predicted_median_m)


def test_known_offsets_give_known_median_p90_and_bias():
    gt, vis = _gt(n=10)
    pred = gt.copy()
    # key-point k is off by (k+1) cm along camera x in every frame
    for k in range(14):
        pred[:, k, 0] += 0.01 * (k + 1)
    e = evaluate_keypoints(pred, gt, vis)
    for k, name in enumerate(KEYPOINT_NAMES):
        s = e.keypoint(name)
        assert s.median_m == pytest.approx(0.01 * (k + 1))
        assert s.p90_m == pytest.approx(0.01 * (k + 1))
        np.testing.assert_allclose(s.bias_xyz_m, [0.01 * (k + 1), 0, 0], atol=1e-12)
        np.testing.assert_allclose(s.std_xyz_m, 0, atol=1e-12)
    errs = np.repeat(0.01 * np.arange(1, 15), 10)
    assert e.median_m == pytest.approx(np.median(errs))
    assert e.p90_m == pytest.approx(np.percentile(errs, 90))
    arms = [0.01 * (K[n] + 1) for n in KEYPOINT_GROUPS["arms"]]
    assert e.group("arms").median_m == pytest.approx(np.median(arms))
    assert e.group("arms").max_m == pytest.approx(max(arms))


def test_3d_error_is_euclidean():
    gt, vis = _gt(n=4)
    pred = gt + np.array([0.03, -0.04, 0.0])  # 5 cm
    e = evaluate_keypoints(pred, gt, vis)
    assert e.median_m == pytest.approx(0.05) and e.overall.mean_m == pytest.approx(0.05)


def test_detection_rate_counts_only_gt_visible_keypoints():
    gt, vis = _gt(n=10)
    vis[:, K["left_wrist"]] = False  # hidden in every frame
    pred = gt.copy()
    pred[:5, K["head"]] = np.nan  # head missed in half the frames
    pred[:, K["left_wrist"]] = np.nan  # nothing for the hidden wrist: no penalty
    e = evaluate_keypoints(pred, gt, vis)
    assert e.keypoint("head").detection_rate == pytest.approx(0.5)
    assert e.keypoint("head").n_visible == 10 and e.keypoint("head").n_detected == 5
    assert e.keypoint("left_wrist").n_visible == 0 and math.isnan(e.keypoint("left_wrist").detection_rate)
    assert e.overall.n_visible == 130 and e.overall.n_detected == 125
    assert e.detection_rate == pytest.approx(125 / 130)
    assert e.group("head_torso").detection_rate == pytest.approx(55 / 60)


def test_predicted_estimates_are_scored_separately():
    gt, vis = _gt(n=10)
    vis[:, K["right_elbow"]] = False
    pred = gt.copy()
    pred[:, K["right_elbow"]] += [0.0, 0.0, 0.2]  # predicted through the occlusion, 20 cm off
    pred_vis = np.ones((10, 14), bool)
    pred_vis[:, K["right_elbow"]] = False
    # the left knee is predicted (not observed) although visible: a miss, with a 10 cm prediction
    pred[:, K["left_knee"]] += [0.1, 0.0, 0.0]
    pred_vis[:, K["left_knee"]] = False
    e = evaluate_keypoints(pred, gt, vis, visible=pred_vis)
    re, lk = e.keypoint("right_elbow"), e.keypoint("left_knee")
    assert re.n_predicted == 10 and re.predicted_median_m == pytest.approx(0.2) and re.n_visible == 0
    assert lk.n_visible == 10 and lk.n_detected == 0 and lk.detection_rate == 0.0
    assert lk.predicted_median_m == pytest.approx(0.1) and math.isnan(lk.median_m)
    assert e.median_m == 0.0  # observed estimates are exact
    assert e.overall.n_predicted == 20
    assert e.overall.predicted_p90_m == pytest.approx(0.2)


def test_visible_claim_of_a_hidden_keypoint_is_counted_not_scored():
    gt, vis = _gt(n=6)
    vis[:, K["left_ankle"]] = False
    pred = gt.copy()
    pred[:, K["left_ankle"]] += 1.0  # claimed visible, far off: the truth is hidden there
    e = evaluate_keypoints(pred, gt, vis)
    assert e.keypoint("left_ankle").n_hidden_claimed == 6
    assert e.median_m == 0.0 and e.overall.max_m == 0.0


def test_frames_without_person_and_skip_frames():
    gt, vis = _gt(n=10)
    pred = gt.copy()
    pred[3] = np.nan
    pred[0] += 5.0  # a bad first frame, skipped below
    e = evaluate_keypoints(pred, gt, vis)
    assert e.frames_without_person == 1 and e.detection_rate == pytest.approx(9 / 10)
    e2 = evaluate_keypoints(pred, gt, vis, skip_frames=1)
    assert e2.n_frames == 9 and e2.frames_without_person == 1 and e2.median_m == 0.0
    assert e2.overall.n_visible == 9 * 14


def test_track_input_uses_visible_and_person_found():
    gt, vis = _gt(n=5)
    intr = Intrinsics(64, 48, 60.0, 60.0, 31.5, 23.5)
    frames = []
    for i in range(5):
        v = np.ones(14, bool)
        p = gt[i] + 0.02 * (i == 2)
        if i == 1:
            frames.append(FrameKeypoints.empty(i, i / 30))
            continue
        if i == 4:
            v[K["right_wrist"]] = False
        frames.append(FrameKeypoints(i, i / 30, p, v, np.where(v, 1.0, 0.5), ("skeleton",) * 14, True))
    track = KeypointTrack(30.0, intr, tuple(frames))
    e = evaluate_keypoints(track, gt, vis)
    assert e.frames_without_person == 1
    assert e.overall.n_visible == 70 and e.overall.n_detected == 70 - 14 - 1
    assert e.keypoint("right_wrist").n_predicted == 1
    assert e.overall.max_m == pytest.approx(0.02 * math.sqrt(3))
    with pytest.raises(ConfigError):
        evaluate_keypoints(track, gt, vis, visible=np.ones((5, 14), bool))


def test_person_not_found_frames_count_as_misses_even_with_points():
    gt, vis = _gt(n=4)
    e = evaluate_keypoints(gt.copy(), gt, vis, person_found=[True, False, True, True])
    assert e.frames_without_person == 1 and e.detection_rate == pytest.approx(0.75)


def test_names_subset_for_upper_body():
    gt, vis = _gt(n=4)
    pred = gt.copy()
    pred[:, K["left_knee"]] = np.nan  # the upper-body mode gives no legs
    e = evaluate_keypoints(pred, gt, vis, names=UPPER_BODY_KEYPOINTS)
    assert e.names == UPPER_BODY_KEYPOINTS and e.detection_rate == 1.0
    assert [g for g, _ in e.groups] == ["head_torso", "arms"]
    with pytest.raises(ConfigError):
        e.group("legs")
    with pytest.raises(ConfigError):
        e.keypoint("left_knee")


def test_table_and_dict_report_the_figures():
    gt, vis = _gt(n=10)
    pred = gt + np.array([0.0, 0.03, 0.0])
    pred[:, K["left_wrist"]] = np.nan
    e = evaluate_keypoints(pred, gt, vis)
    t = e.table("demo")
    assert t.splitlines()[0] == "demo"
    assert "left_wrist" in t and "[arms]" in t and "[overall]" in t and "3.0" in t and "0.0%" in t
    d = e.as_dict()
    assert d["per_keypoint"]["left_wrist"]["median_m"] is None
    assert d["per_keypoint"]["left_wrist"]["detection_rate"] == 0.0
    assert d["overall"]["median_m"] == pytest.approx(0.03)
    assert set(d["groups"]) == set(KEYPOINT_GROUPS)
    import json

    json.dumps(d)  # JSON-ready
    assert "median 3.0 cm" in e.summary()


@pytest.mark.parametrize("bad", [
    dict(pred=np.zeros((3, 14, 3)), gt=np.zeros((4, 14, 3)), vis=np.ones((4, 14), bool)),
    dict(pred=np.zeros((4, 13, 3)), gt=np.zeros((4, 13, 3)), vis=np.ones((4, 13), bool)),
    dict(pred=np.zeros((4, 14, 3)), gt=np.full((4, 14, 3), np.nan), vis=np.ones((4, 14), bool)),
])
def test_malformed_inputs_raise_config_error(bad):
    with pytest.raises(ConfigError):
        evaluate_keypoints(bad["pred"], bad["gt"], bad["vis"])


def test_bad_options_raise_config_error():
    gt, vis = _gt(n=3)
    with pytest.raises(ConfigError):
        evaluate_keypoints(gt, gt, vis, names=("head", "nose"))
    with pytest.raises(ConfigError):
        evaluate_keypoints(gt, gt, vis, skip_frames=-1)
    with pytest.raises(ConfigError):
        evaluate_keypoints(gt, gt, vis, visible=np.ones((3, 5), bool))
    p = gt.copy()
    p[0, 0] = np.nan
    with pytest.raises(ConfigError, match="visible"):
        evaluate_keypoints(p, gt, vis, visible=np.ones((3, 14), bool))


def test_skipping_everything_gives_nan_not_an_error():
    gt, vis = _gt(n=3)
    e = evaluate_keypoints(gt, gt, vis, skip_frames=5)
    assert e.n_frames == 0 and math.isnan(e.median_m) and math.isnan(e.detection_rate)
    assert "[overall]" in e.table()


def test_load_ground_truth_reads_a_simulated_clip(tmp_path):
    from depth_mocap.core.motion import STANDARD_JOINTS, STANDARD_PARENTS, MotionClip
    from depth_mocap.core.progress import drain
    from depth_mocap.core.sim import BodyShape, SimulationConfig, simulate_to_clip, tpose_standard_positions

    S = np.repeat(tpose_standard_positions(BodyShape.from_height(1.7))[None], 5, axis=0)
    quat = np.tile([1.0, 0.0, 0.0, 0.0], (5, 22, 1))
    motion = MotionClip(name="still", fps=30.0, joint_names=STANDARD_JOINTS, parents=STANDARD_PARENTS,
                        local_quat_wxyz=quat, root_position_m=S[:, 0], positions_m=S, standard_positions_m=S)
    out = tmp_path / "clip"
    res = drain(simulate_to_clip(motion, out,
                                 SimulationConfig(camera="sr3000", tpose_hold_s=0.0, seed=1)))
    gt = load_ground_truth(out)
    assert gt.n_frames == res.n_frames == 5 and gt.n_tpose_frames == 0 and gt.fps == 30.0
    np.testing.assert_allclose(gt.keypoints_cam_m, res.keypoints_cam_m, atol=1e-6)
    np.testing.assert_array_equal(gt.keypoints_visible, res.keypoints_visible)
    assert gt.sensor["name"] == "sr3000"
    e = evaluate_keypoints(gt.keypoints_cam_m, gt.keypoints_cam_m, gt.keypoints_visible)
    assert e.median_m == 0.0


def test_load_ground_truth_errors_are_mocap_errors(tmp_path):
    with pytest.raises(ClipFormatError, match="ground_truth.npz"):
        load_ground_truth(tmp_path)
    (tmp_path / "ground_truth.npz").write_bytes(b"not a zip")
    with pytest.raises(MocapError):
        load_ground_truth(tmp_path)
