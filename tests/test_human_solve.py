"""Key-point track -> model poses end to end (core.human.solve, issue 4): simulator clips with ground truth.

Every test prints its measured figures. Model key-point error = distance between the model's
key-points (forward kinematics of the returned poses) and the simulator's ground-truth
key-points, over every frame with a valid pose and every key-point of the body mode, observed or
not (the thesis's model error, Table 4.1: about 8-9 cm). The bounds: the issue's aim, a median under
5 cm with joint limits and collision avoidance on, and a p90 within a limb's length of its place (16
cm). Where the detector does not see a limb for long stretches (the walk without a T-pose: left
elbow and wrist observed in about a fifth of the frames) the model can only carry the limb on, and
the bounds allow for it (6.5 / 26 cm); with the ground-truth key-points (plus 1 cm noise) as input,
what the model and solver add on their own is bounded at 2 cm.
"""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.clip import open_clip
from depth_mocap.core.detect import DetectConfig, track_clip
from depth_mocap.core.errors import ConfigError
from depth_mocap.core.evaluate import load_ground_truth
from depth_mocap.core.human import capsule_distances, fcl_capsule_distances, forward_kinematics
from depth_mocap.core.human.clik import ClikConfig
from depth_mocap.core.human.solve import SolveConfig, SolveResult, choose_dimensions, dimensions_from_calibration, \
    solve_keypoints
from depth_mocap.core.keypoints import KEYPOINT_INDEX as K
from depth_mocap.core.keypoints import KEYPOINT_NAMES, FrameKeypoints, KeypointTrack
from depth_mocap.core.progress import Progress, collect, drain
from depth_mocap.core.sim import SimulationConfig, simulate_to_clip

pytestmark = pytest.mark.slow

from cmu_data import CMU_MISSING as _CMU_ABSENT
from depth_mocap.core.sim.scenarios import cmu_dir as _cmu_dir

#: the CMU takes beside the checkout (core.sim.scenarios.cmu_dir), as a path prefix
CMU = "" if _CMU_ABSENT else f"{_cmu_dir()}/"
GROUPS = {"head": [0], "waist": [1], "shoulders": [2, 3], "elbows": [4, 5], "wrists": [6, 7],
          "hips": [8, 9], "knees": [10, 11], "ankles": [12, 13]}


def _detect(path):
    return drain(track_clip(open_clip(path), DetectConfig()))


@pytest.fixture(scope="module")
def sample_run(sample_clip):
    return _detect(sample_clip), load_ground_truth(sample_clip)


@pytest.fixture(scope="module")
def walk_run(tmp_path_factory):
    """CMU 02_01 (walk), no T-pose: the clip starts mid-stride."""
    from depth_mocap.core.motion import load_motion

    out = tmp_path_factory.mktemp("walk") / "clip"
    drain(simulate_to_clip(load_motion(CMU + "02_01.amc"), out,
                           SimulationConfig(seed=1, camera="kinect_v1", scale=0.5, start_s=0.5, duration_s=2.3,
                                            tpose_hold_s=0.0)))
    return _detect(out), load_ground_truth(out)


def _errors(result: SolveResult, G: np.ndarray, title: str):
    act = result.model.keypoint_active
    e = np.linalg.norm(result.keypoints_m - G, axis=2)[result.pose_valid][:, act]
    names = [n for n, a in zip(KEYPOINT_NAMES, act) if a]
    line = "  ".join(f"{g} {100 * np.median(e[:, [names.index(KEYPOINT_NAMES[i]) for i in idx]]):.1f}"
                     for g, idx in GROUPS.items() if all(act[idx]))
    med, p90 = float(np.median(e)), float(np.percentile(e, 90))
    s = result.summary_dict()
    print(f"\n{title}: model key-point error median {100 * med:.2f} cm, p90 {100 * p90:.2f} cm over "
          f"{int(result.pose_valid.sum())} frames (dims from {result.dims_source}, init frame {result.start_frame}, "
          f"init residual {100 * result.init_residual_m:.1f} cm, closest segments {1000 * s['min_distance_m']:.1f} mm)"
          f"\n  median per group (cm): {line}")
    return med, p90


def _check_valid_poses(result: SolveResult, tolerance_m: float):
    """No NaN, never out of the joint limits, no penetration deeper than the tolerance."""
    m, p = result.model, result.poses
    assert np.all(np.isfinite(p.joint_angles_rad)) and np.all(np.isfinite(p.root_pos_m))
    assert np.all(np.isfinite(result.keypoints_m[result.pose_valid][:, m.keypoint_active]))
    lo, hi = m.limits_rad[:, 0], m.limits_rad[:, 1]
    assert np.all(p.joint_angles_rad >= lo) and np.all(p.joint_angles_rad <= hi)
    d = np.array([capsule_distances(m, forward_kinematics(m, p.pose(i))).distance_m.min() for i in range(len(p))])
    worst = int(np.argmin(d))
    ref = float(fcl_capsule_distances(m, forward_kinematics(m, p.pose(worst))).min())  # independent check
    print(f"  deepest penetration over the clip {-1000 * min(d.min(), 0):.1f} mm (python-fcl {-1000 * min(ref, 0):.1f} mm)"
          f", tolerance {1000 * tolerance_m:.0f} mm; smallest joint-limit margin "
          f"{np.degrees(p.limit_margin_rad.min()):.2f} deg")
    assert d.min() >= -tolerance_m - 1e-6 and ref > -tolerance_m - 1e-3   # the guarantee: never deeper than the tolerance
    return d


def _max_step_m(result: SolveResult) -> float:
    k = result.keypoints_m[:, result.model.keypoint_active]
    return float(np.nanmax(np.linalg.norm(np.diff(k, axis=0), axis=2)))


def test_sample_clip_end_to_end(sample_run):
    track, gt = sample_run
    cfg = SolveConfig()
    assert cfg.clik.joint_limits and cfg.clik.collision
    items, r = collect(solve_keypoints(track, cfg))
    assert items and all(isinstance(i, Progress) and i.stage == "solve" for i in items) and items[-1].done == len(track.frames)
    assert len(r) == len(track.frames) and r.pose_valid.all() and r.start_frame == 0
    med, p90 = _errors(r, gt.keypoints_cam_m, "sample clip (Kinect v1 half, T-pose start)")
    _check_valid_poses(r, cfg.clik.tolerance_m)
    step, gt_step = _max_step_m(r), float(np.linalg.norm(np.diff(gt.keypoints_cam_m, axis=0), axis=2).max())
    print(f"  largest model key-point motion per frame {100 * step:.1f} cm (ground truth {100 * gt_step:.1f} cm)")
    assert med < 0.05 and p90 < 0.16   # the aim; p90: within a forearm's length
    assert step < 0.2


def test_clip_without_tpose_initialises_mid_motion(walk_run):
    track, gt = walk_run
    r = drain(solve_keypoints(track, SolveConfig()))
    med, p90 = _errors(r, gt.keypoints_cam_m, "walk without T-pose (Kinect v1 half)")
    _check_valid_poses(r, ClikConfig().tolerance_m)
    # the first pose within the first frames, standing on the key-points within 4 cm; the left arm,
    # seen in about a fifth of the frames, is carried on unobserved (module notes)
    assert r.start_frame <= 2 and r.init_residual_m < 0.04
    assert med < 0.065 and p90 < 0.26


def _gt_track(gt, start=0, seed=0, noise_m=0.01, drop=None):
    """A key-point track of the ground truth plus Gaussian noise, all key-points observed except
    ``drop = (first frame, last frame + 1, key-point names)``."""
    rng = np.random.default_rng(seed)
    G = gt.keypoints_cam_m.astype(np.float64)
    P = G + rng.normal(scale=noise_m, size=G.shape)
    frames = []
    for i in range(start, len(G)):
        vis = np.ones(14, bool)
        if drop is not None and drop[0] <= i < drop[1]:
            vis[[K[n] for n in drop[2]]] = False
        pts = np.where(vis[:, None], P[i], np.nan)
        frames.append(FrameKeypoints(i, i / gt.fps, pts, vis, np.where(vis, 0.9, 0.0)))
    return KeypointTrack(float(gt.fps), None, tuple(frames))


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("which,start", [("sample", 0), ("sample", 60), ("walk", 0), ("walk", 40)])
def test_model_error_with_ground_truth_keypoints(sample_run, walk_run, which, start, seed):
    """What the model and solver add on their own: ground-truth key-points with 1 cm noise as
    input (every noise draw 0-4); start 60 / 40 initialises mid-motion (not a T-pose)."""
    _, gt = sample_run if which == "sample" else walk_run
    r = drain(solve_keypoints(_gt_track(gt, start, seed=seed), SolveConfig()))
    med, p90 = _errors(r, gt.keypoints_cam_m[start:],
                       f"ground truth + 1 cm noise (seed {seed}), {which} from frame {start}")
    _check_valid_poses(r, ClikConfig().tolerance_m)
    # with 1 cm noise on the input, the model and solver add at most another centimetre in the median
    # (2 cm) and stay within 4 cm at p90 (twice that: the joints' limits and the bones' fixed lengths)
    assert r.start_frame == 0 and r.init_residual_m < 0.02
    assert med < 0.02 and p90 < 0.04


@pytest.mark.parametrize("seed", range(5))
def test_missing_keypoints_reappear_without_jumps(sample_run, seed):
    """The left elbow and wrist vanish for 20 frames while the arm moves most, then come back (every
    noise draw 0-4 of the input)."""
    _, gt = sample_run
    G = gt.keypoints_cam_m
    n_gap = 20
    wrist = G[:, K["left_wrist"]]
    a = int(np.argmax(np.linalg.norm(wrist[n_gap:-15] - wrist[:-n_gap - 15], axis=1)))
    b = a + n_gap
    full = drain(solve_keypoints(_gt_track(gt, seed=seed), SolveConfig()))
    lost = drain(solve_keypoints(_gt_track(gt, seed=seed, drop=(a, b, ("left_elbow", "left_wrist"))), SolveConfig()))
    idx = [K["left_elbow"], K["left_wrist"]]
    e = np.linalg.norm(lost.keypoints_m - G, axis=2)[:, idx].max(axis=1)
    e_full = np.linalg.norm(full.keypoints_m - G, axis=2)[:, idx].max(axis=1)
    motion = float(np.linalg.norm(G[b, idx] - G[a, idx], axis=1).max())
    near, back = np.flatnonzero(e[b:] < 0.08), np.flatnonzero(e[b:] < 0.04)
    assert near.size and back.size
    n_near, n_back = int(near[0]), int(back[0])
    step = np.linalg.norm(np.diff(lost.keypoints_m, axis=0), axis=2)[b - 1:b + 10].max()
    print(f"\nleft arm lost in frames {a}-{b - 1} (it moves {100 * motion:.0f} cm meanwhile): error at the end of the gap "
          f"{100 * e[b - 1]:.1f} cm, at reappearance {100 * e[b]:.1f} cm, below 8 cm after {n_near} frames, below 4 cm "
          f"after {n_back} frames; "
          f"without the gap {100 * e_full[b:b + 10].max():.1f} cm; largest key-point motion per frame after "
          f"reappearance {100 * step:.1f} cm (ground truth {100 * np.linalg.norm(np.diff(G, axis=0), axis=2)[b - 1:b + 10].max():.1f})")
    assert np.all(np.isfinite(lost.keypoints_m))
    # within 8 cm by half a second (14 frames) and 4 cm by a second (30): the feedback speed cap (2.5 m/s)
    # sets the first, the shoulder's Euler singularity (the arm comes back raised forwards, flexion ~90
    # deg) slows the elbow's last centimetres
    assert n_near <= 14 and n_back <= 30
    assert step < 0.12                     # no jump: < 3.6 m/s at 30 fps (the feedback cap: 8.3 cm per frame)
    assert np.median(e[b + 30:]) < 0.03    # tracking is back to normal


def test_upper_body_mode(sample_run):
    track, gt = sample_run
    r = drain(solve_keypoints(track, SolveConfig(body="upper")))
    assert r.model.body == "upper" and r.model.n_active_dof == 14
    assert np.isnan(r.keypoints_m[:, 8:]).all() and np.isfinite(r.keypoints_m[:, :8]).all()
    med, p90 = _errors(r, gt.keypoints_cam_m, "sample clip, upper body (14 DOF)")
    _check_valid_poses(r, ClikConfig().tolerance_m)
    assert np.allclose(r.poses.joint_angles_rad[:, [i for i, a in enumerate(r.model.active_dof[6:]) if not a]], 0)
    # the aim in the median; the wrists dominate the p90 of the 8 upper-body points (20 cm: a forearm)
    assert med < 0.05 and p90 < 0.20


def test_outputs_and_model_track(sample_run):
    track, _ = sample_run
    r = drain(solve_keypoints(track, SolveConfig()))
    arr = r.to_track().to_arrays()
    n = len(track.frames)
    assert arr["joint_angles_rad"].shape == (n, 19) and arr["joint_names"].shape == (19,)
    assert arr["root_pos_m"].shape == (n, 3) and arr["root_quat_wxyz"].shape == (n, 4)
    np.testing.assert_allclose(np.linalg.norm(arr["root_quat_wxyz"], axis=1), 1.0)
    assert arr["segment_lengths_m"].shape == arr["segment_names"].shape and float(arr["fps"]) == track.fps
    assert arr["residual_m"].shape == arr["min_distance_m"].shape == (n,)
    mt = r.model_track(track)
    assert len(mt.frames) == n
    np.testing.assert_array_equal(mt.visible(), track.visible())
    np.testing.assert_allclose(mt.points(), r.keypoints_m)
    assert mt.diagnostics["solve"]["dims_source"] == r.dims_source


def test_dimension_sources(sample_run):
    track, _ = sample_run
    cal = track.diagnostics["calibration"]
    auto, src, _ = choose_dimensions(track, SolveConfig())
    fit, src_fit, _ = choose_dimensions(track, SolveConfig(dims_source="keypoints"))
    from_cal = dimensions_from_calibration(cal)
    assert src == "calibration+keypoints" and src_fit == "keypoints"
    assert auto.upper_arm_m == from_cal.upper_arm_m and auto.shin_m == from_cal.shin_m   # limbs: calibration
    assert auto.torso_m == fit.torso_m and auto.head_m == fit.head_m                     # trunk: key-points
    assert choose_dimensions(track, SolveConfig(dims_source="calibration"))[1] == "calibration"
    d, src, _ = choose_dimensions(track, SolveConfig(dims_source="height", height_m=1.6))
    assert src == "height" and abs(d.implied_height_m - 1.6) < 1e-6
    for name in ("upper_arm_m", "forearm_m", "thigh_m", "shin_m", "shoulder_width_m"):
        a, b = getattr(fit, name), getattr(from_cal, name)
        assert abs(a - b) < 0.15 * b, (name, a, b)   # the two measurements of one subject agree
    no_cal = KeypointTrack(track.fps, track.intrinsics, track.frames[:1])   # too few frames to fit, no calibration
    d, src, notes = choose_dimensions(no_cal, SolveConfig(height_m=1.8))
    assert src == "height" and notes and abs(d.implied_height_m - 1.8) < 1e-6
    with pytest.raises(ConfigError, match="calibration"):
        choose_dimensions(no_cal, SolveConfig(dims_source="calibration"))


def test_bad_input_is_reported():
    with pytest.raises(ConfigError, match="dims_source"):
        SolveConfig(dims_source="guess")
    with pytest.raises(ConfigError, match="height_m"):
        SolveConfig(height_m=5.0)
    with pytest.raises(ConfigError, match="extrapolate_weight"):
        SolveConfig(extrapolate_weight=2.0)
    with pytest.raises(ConfigError, match="no frames"):
        drain(solve_keypoints(KeypointTrack(30.0, None, ()), SolveConfig()))
    empty = tuple(FrameKeypoints.empty(i, i / 30.0) for i in range(5))
    with pytest.raises(ConfigError, match="waist and both shoulders"):
        drain(solve_keypoints(KeypointTrack(30.0, None, empty), SolveConfig(height_m=1.7)))
    with pytest.raises(ConfigError, match="KeypointTrack"):
        drain(solve_keypoints(np.zeros((3, 14, 3))))
