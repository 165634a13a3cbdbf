"""Key-point detector (core.detect) on the named scenarios of core.sim.scenarios, plus bad input.

Accuracy is measured against the simulator's ground truth with core.evaluate and printed (run
``pytest -s`` or ``-rA`` to see the tables). The issue's targets are a median 3D error under
4 cm and at least 95 % of the visible key-points found (the thesis reports ~5-6 cm, Table 3.1).
Every figure is checked by :func:`_check` against its entry in ``BOUNDS``: the target where the
detector reaches it, otherwise a bound that holds the detector at what it achieves in that situation
(the entry says why it falls short); a figure that misses its target prints a ``GAP`` line whatever
the bound, so no shortfall passes silently. Everything is seeded, so the figures are reproducible.

The first section tests the scenario builders and the simulator's second person; it needs no
detector.
"""
from __future__ import annotations

import dataclasses
import math
import time

import numpy as np
import pytest

from depth_mocap.core.clip import open_clip, write_canonical_clip
from depth_mocap.core.detect import DetectConfig, KeypointDetector, track_clip
from depth_mocap.core.errors import ConfigError, MocapError
from depth_mocap.core.evaluate import evaluate_keypoints, load_ground_truth
from depth_mocap.core.keypoints import KEYPOINT_INDEX as K, KEYPOINT_NAMES, UPPER_BODY_KEYPOINTS
from depth_mocap.core.motion import STANDARD_INDEX as J
from depth_mocap.core.progress import drain
from depth_mocap.core.sim import BodyShape, SceneConfig, SecondPerson, SimulationConfig, simulate, simulate_in_memory
from depth_mocap.core.sim import scenarios as S

from cmu_data import CMU_MISSING as _CMU_MISSING, needs_cmu

TARGET_MEDIAN_M = 0.04
TARGET_RATE = 0.95

#: asserted bounds: "*.median" = median error (m) must stay below; "*.rate" / "*.focus" = detection
#: rate must reach. The issue's target where the detector reaches it; where a situation keeps it
#: short of the target (the comment says which), the bound holds it at what it achieves there, so it
#: cannot get worse unnoticed, and the shortfall prints a GAP line when the test runs. The figures are
#: seeded and reproducible.
CM = 0.01
BOUNDS: dict[str, float] = {
    # scenario, whole clip: median / detection rate; "<name>.focus": rate of its focus key-points
    # during the situation (Scenario.event_frames)
    "crossing_legs.median": 4.8 * CM,             # gap: crossed legs hide a knee and an ankle
    "crossing_legs.rate": 0.78,                   # gap: as above
    "crossing_legs.focus": 0.51,                  # gap: knees / ankles while crossed, half of them hidden
    "arms_crossing_in_front.median": TARGET_MEDIAN_M,
    "arms_crossing_in_front.rate": 0.85,          # gap: a forearm hidden behind the other
    "arms_crossing_in_front.focus": 0.55,         # gap: elbows / wrists while crossed
    "arm_behind_back_reappears.median": TARGET_MEDIAN_M,
    "arm_behind_back_reappears.rate": 0.84,       # gap: the right arm is out of sight for a while
    "arm_behind_back_reappears.after.median": TARGET_MEDIAN_M,
    "arm_behind_back_reappears.after.rate": 0.50,  # gap: the right arm once it is back, still near the trunk
    "hands_over_head_touching.median": TARGET_MEDIAN_M,
    "hands_over_head_touching.rate": 0.87,        # gap: the arms over the head close a loop with it
    "hands_over_head_touching.focus": 0.80,       # gap: elbows / wrists over the head (core.detect.loops;
                                                  # every template seed: test_looped_arms_over_seeds)
    "second_person_behind.median": TARGET_MEDIAN_M,
    "second_person_behind.rate": 0.91,            # gap: the second person hides parts of the subject
    "cluttered_room_with_floor.median": TARGET_MEDIAN_M,
    "cluttered_room_with_floor.rate": TARGET_RATE,
    "starts_mid_motion.median": 6.4 * CM,         # gap: no T-pose, crouched throughout: the body is
                                                  # calibrated from a crouch
    "starts_mid_motion.rate": 0.83,               # gap: as above
    "deep_forward_bend.median": 8.7 * CM,         # gap: the template loses the trunk while it leans
                                                  # over 60 degrees, then stays on a wrong, well-fitting
                                                  # configuration (and the forearms joined to it)
    "deep_forward_bend.rate": 0.80,               # gap: as above
    "deep_forward_bend.focus": TARGET_RATE,       # the trunk points are reported ...
    "deep_forward_bend.focus.median": 0.40,       # ... but may be a trunk's length off while the template
                                                  # is lost (the fused tracker keeps them:
                                                  # tests/test_fit_fusion.py)
    # accuracy matrix: all 12 clips pooled, and the worst case over them
    "matrix.pooled.median": TARGET_MEDIAN_M,
    "matrix.pooled.rate": TARGET_RATE,
    "matrix.worst.median": 4.8 * CM,              # gap: the worst camera x body x motion (a tall, broad
                                                  # subject at the Kinect v2)
    "matrix.worst.rate": 0.88,                    # gap: the worst one (Kinect v1 at half size)
    # the nine one-frame clips pooled (no T-pose, no history)
    "single.median": 6.4 * CM,                    # gap: one frame, no calibration: the limbs' lengths
                                                  # are guessed from the stature
    "single.rate": 0.83,                          # gap: long limbs are extrapolated past short medial
                                                  # lines
    # upper-body mode; after a person-less gap mid-clip
    "upper.median": TARGET_MEDIAN_M,
    "upper.rate": TARGET_RATE,
    "gap.after.median": TARGET_MEDIAN_M,
    "gap.after.rate": 0.89,                       # gap: the first frames after the gap start afresh
}


def _report(text: str) -> None:
    print("\n" + text, flush=True)


def _check(key: str, value: float) -> None:
    """Assert ``value`` against ``BOUNDS[key]``; print a GAP line when it misses the target."""
    bound = BOUNDS[key]
    if key.endswith("median"):
        target, ok_target, ok = TARGET_MEDIAN_M, value < TARGET_MEDIAN_M, value < bound
        text = f"median {100 * value:.1f} cm (target < {100 * target:.0f} cm, bound < {100 * bound:.1f} cm)"
    else:
        target, ok_target, ok = TARGET_RATE, value >= TARGET_RATE, value >= bound
        text = f"found {100 * value:.1f} % (target >= {100 * target:.0f} %, bound >= {100 * bound:.0f} %)"
    if not ok_target or math.isnan(value):
        _report(f"GAP {key}: {text}")
    assert ok, f"{key}: {text}"


# ============================================================================================
# scenario builders and the second person (no detector needed)
# ============================================================================================
@needs_cmu
@pytest.mark.parametrize("name", [n for n in S.SCENARIO_NAMES if n != "single_frames"])
def test_scenario_is_deterministic_and_shows_its_situation(name):
    a, b = S.build_scenario(name), S.build_scenario(name)
    np.testing.assert_array_equal(a.motion.standard_positions_m, b.motion.standard_positions_m)
    assert a.event_frames == b.event_frames and a.source == b.source
    cfg, motion = a  # unpacks as (SimulationConfig, MotionClip)
    assert cfg is a.config and motion is a.motion and cfg.fps == motion.fps == 30.0
    e0, e1 = a.event_frames
    assert 0 <= e0 < e1 <= motion.n_frames
    assert a.n_frames == a.n_tpose_frames + motion.n_frames
    P = motion.standard_positions_m
    # edited takes keep their bone lengths (forward kinematics of the source skeleton)
    for p, c in (("left_shoulder", "left_elbow"), ("right_elbow", "right_wrist"), ("left_hip", "left_knee"),
                 ("right_knee", "right_ankle")):
        L = np.linalg.norm(P[:, J[c]] - P[:, J[p]], axis=1)
        assert np.ptp(L) < 1e-6
    if name == "starts_mid_motion":
        assert a.n_tpose_frames == 0 and S._tpose_distance_m(motion) > 0.4
    elif name.startswith("close_range_"):  # no T-pose at arm's length (tests/test_close_range.py)
        assert a.n_tpose_frames == 0
    else:
        assert a.n_tpose_frames == 30


@needs_cmu
def test_situation_tests_are_false_on_the_unedited_base_take():
    base = S._calm_base(None)
    P = base.standard_positions_m
    assert not S.feet_crossed(P).any()
    assert not S.wrists_crossed_in_front(P).any()
    assert not S.wrist_behind_torso(P, "right").any() and not S.wrist_behind_torso(P, "left").any()
    assert not S.hands_over_head_together(S.cmu_window("02_07", 0, 300).standard_positions_m).any()


@needs_cmu
def test_edit_limb_reaches_reachable_targets_and_keeps_the_rest():
    base = S._calm_base(None, 1.0)
    P = base.standard_positions_m
    left, fwd, up = S.body_axes(P)
    target = P[:, J["chest"]] + 0.3 * fwd - 0.1 * up
    m = S.edit_limb(base, "right_arm", target, np.broadcast_to(-left, P.shape[:1] + (3,)), np.ones(len(P)))
    Q = m.standard_positions_m
    assert np.max(np.linalg.norm(Q[:, J["right_wrist"]] - target, axis=1)) < 0.005
    for name in ("left_wrist", "head", "left_ankle", "right_shoulder"):
        np.testing.assert_allclose(Q[:, J[name]], P[:, J[name]], atol=1e-9)
    m0 = S.edit_limb(base, "right_arm", target, -left, 0.0)
    np.testing.assert_allclose(m0.standard_positions_m, P, atol=1e-9)
    with pytest.raises(ConfigError):
        S.edit_limb(base, "tail", target, -left, 1.0)


@needs_cmu
def test_scenario_ground_truth_sees_the_occlusions():
    """The simulator's visibility agrees with what the scenarios claim happens."""
    sc = S.arm_behind_back_reappears(noise=False)
    res = drain(simulate(sc.motion, sc.config))
    a, b = sc.clip_event_frames
    vis = res.keypoints_visible
    assert not vis[a + 3:b - 3, K["right_wrist"]].any(), "the wrist behind the back must be hidden"
    assert vis[b + 20:, K["right_wrist"]].mean() > 0.9, "the wrist must reappear"
    assert len(vis) - (b + 20) >= 30
    assert vis[:sc.n_tpose_frames, K["right_wrist"]].all()


@needs_cmu
def test_single_frames_are_one_frame_clips_of_different_poses():
    scs = S.single_frames()
    assert len(scs) == len(S.SINGLE_FRAME_POSES) >= 8
    poses = np.stack([s.motion.standard_positions_m[0] - s.motion.standard_positions_m[0, J["pelvis"]] for s in scs])
    assert all(s.motion.n_frames == 1 and s.n_tpose_frames == 0 and s.n_frames == 1 for s in scs)
    d = np.linalg.norm(poses[:, None] - poses[None], axis=-1).max(axis=-1)
    assert np.all(d[~np.eye(len(scs), dtype=bool)] > 0.1)  # no two alike


def test_unknown_scenario_and_missing_data_are_config_errors(tmp_path):
    with pytest.raises(ConfigError, match="crossing_legs"):
        S.build_scenario("moonwalk")
    with pytest.raises(ConfigError, match=S.CMU_DIR_ENV):
        S.cmu_dir(tmp_path)


@needs_cmu
def test_second_person_is_rendered_behind_and_leaves_ground_truth_alone(tmp_path):
    sc = S.second_person_behind(noise=False)
    cfg0 = sc.config.replace(second_person=None)
    res = S.write_scenario(sc, tmp_path / "with")
    res0 = drain(simulate(sc.motion, cfg0))
    np.testing.assert_allclose(res.keypoints_cam_m, res0.keypoints_cam_m)
    P2 = res.second_person_positions_world_m
    assert P2.shape == (res.n_frames, 22, 3) and res0.second_person_positions_world_m is None
    # behind: farther from the camera than the subject, by about behind_m
    cam = res.T_world_cam[:2, 3]
    d_main = np.linalg.norm(res.standard_positions_world_m[:, J["pelvis"], :2] - cam, axis=1)
    d_2 = np.linalg.norm(P2[:, J["pelvis"], :2] - cam, axis=1)
    assert np.all(d_2 > d_main + 0.5)
    # placement: its working-area centre is behind_m along the view and side_m to the camera's right
    sp = sc.config.second_person
    lo, hi = P2[..., :2].reshape(-1, 2).min(axis=0), P2[..., :2].reshape(-1, 2).max(axis=0)
    offset = 0.5 * (lo + hi) - np.asarray(res.scene.working_centre_xy_m)
    right = res.T_world_cam[:2, 0] / np.linalg.norm(res.T_world_cam[:2, 0])
    view = np.array([-right[1], right[0]])  # horizontal right -> view (z up: view = up x right)
    assert offset @ right == pytest.approx(sp.side_m, abs=0.03)
    assert offset @ view == pytest.approx(sp.behind_m, abs=0.03)
    # its own stature, on the floor
    assert res.second_person_shape.height_m == 1.80
    assert abs(float(np.percentile(P2[:, J["left_ankle"], 2], 5)) - 0.1) < 0.1
    from depth_mocap.core.sim import LABEL_NAMES, SCENE_LABELS

    assert LABEL_NAMES[SCENE_LABELS["person"]] == "person"
    gt = np.load(tmp_path / "with" / "ground_truth.npz")
    assert gt["second_person_standard_positions_world_m"].shape == P2.shape
    # it is in the image: some frame has many "person" pixels, and the subject stays as visible
    frames = [f for f in simulate(sc.motion, sc.config)]
    counts = [int(np.count_nonzero(f.label == SCENE_LABELS["person"])) for f in frames]
    assert max(counts) > 500
    assert abs(res.keypoints_visible.mean() - res0.keypoints_visible.mean()) < 0.03


@needs_cmu
def test_second_person_settings_are_checked():
    walker = S.cmu_motion("02_01")
    with pytest.raises(ConfigError):
        SecondPerson(walker, behind_m=-25.0)   # in front is negative, but within 20 m
    with pytest.raises(ConfigError):
        SecondPerson(walker, delay_s=-1.0)
    with pytest.raises(ConfigError):
        SecondPerson("walk.bvh")
    with pytest.raises(ConfigError, match="past the end"):
        SecondPerson(walker, start_s=100.0)
    sc = S.second_person_behind(behind_m=3.0)
    cfg = sc.config.replace(scene=SceneConfig(back_wall=True, wall_gap_m=0.5))
    with pytest.raises(ConfigError, match="back wall"):
        drain(simulate(sc.motion, cfg))


# ============================================================================================
# the detector on the scenarios
# ============================================================================================
#: the scenarios the detector is run on (single_frames has its own test)
DETECT_SCENARIOS = ("crossing_legs", "arms_crossing_in_front", "arm_behind_back_reappears",
                    "hands_over_head_touching", "second_person_behind", "cluttered_room_with_floor",
                    "starts_mid_motion", "deep_forward_bend")


def _evaluate_slice(track, gt, a, b, names=KEYPOINT_NAMES):
    return evaluate_keypoints(track.points()[a:b], gt.keypoints_cam_m[a:b], gt.keypoints_visible[a:b], names=names,
                              visible=track.visible()[a:b],
                              person_found=np.array([f.person_found for f in track.frames[a:b]]))


@pytest.fixture(scope="module")
def scenario_runs(tmp_path_factory):
    if _CMU_MISSING:
        pytest.skip(_CMU_MISSING)
    runs = {}
    cfg = DetectConfig(body="full")
    for name in DETECT_SCENARIOS:
        sc = S.build_scenario(name)
        runs[name] = _run(sc, tmp_path_factory.mktemp(name), cfg)
    return runs


def _run(sc, clip_dir, config):
    sim = S.write_scenario(sc, clip_dir)
    gt = load_ground_truth(clip_dir)
    t0 = time.perf_counter()
    track = drain(track_clip(open_clip(clip_dir), config))
    seconds = time.perf_counter() - t0
    names = UPPER_BODY_KEYPOINTS if config.body == "upper" else KEYPOINT_NAMES
    errors = evaluate_keypoints(track, gt.keypoints_cam_m, gt.keypoints_visible, names=names)
    a, b = sc.clip_event_frames
    event = _evaluate_slice(track, gt, a, b, sc.focus or names)
    return dict(scenario=sc, sim=sim, gt=gt, track=track, seconds=seconds, errors=errors, event=event)


@needs_cmu
@pytest.mark.parametrize("name", DETECT_SCENARIOS)
def test_detector_on_scenario(scenario_runs, name):
    r = scenario_runs[name]
    sc, e, ev = r["scenario"], r["errors"], r["event"]
    _report(e.table(f"== {name}: {sc.description} [{sc.source}], {sc.n_frames} frames, "
                    f"{r['seconds']:.1f} s to track =="))
    a, b = sc.clip_event_frames
    _report(ev.table(f"-- {name}, frames {a}-{b} ({'focus ' + ', '.join(sc.focus) if sc.focus else 'all'}) --"))
    assert len(r["track"].frames) == sc.n_frames
    assert e.frames_without_person == 0
    _check(f"{name}.median", e.median_m)
    _check(f"{name}.rate", e.detection_rate)
    if sc.focus and ev.overall.n_visible:  # (arm_behind_back: the focus is hidden then; see below)
        _check(f"{name}.focus", ev.detection_rate)
        if f"{name}.focus.median" in BOUNDS:
            _check(f"{name}.focus.median", ev.median_m)


@needs_cmu
def test_arm_reappears_after_being_behind_the_back(scenario_runs):
    r = scenario_runs["arm_behind_back_reappears"]
    sc, gt, track = r["scenario"], r["gt"], r["track"]
    a, b = sc.clip_event_frames
    after = _evaluate_slice(track, gt, b + 10, sc.n_frames, ("right_elbow", "right_wrist"))
    _report(after.table(f"-- arm_behind_back_reappears: right arm from frame {b + 10} on (after it reappeared) --"))
    assert after.overall.n_visible > 20
    _check("arm_behind_back_reappears.after.rate", after.detection_rate)
    _check("arm_behind_back_reappears.after.median", after.median_m)


@needs_cmu
def test_forearms_join_only_on_a_trusted_trunk(scenario_runs, tmp_path, monkeypatch):
    """The forearm join (limbs.BRIDGE_M) runs on every frame but those whose template fit is poor
    (``template_poor``: the trunk, and so the barrier the join crosses, is wrong)."""
    import depth_mocap.core.detect.limb_tracking as tracker

    def bridged_and_poor(track):
        poor = {f.index for f in track.frames if f.diagnostics.get("template_poor")}
        joined = {f.index for f in track.frames for v in f.diagnostics.get("limbs", {}).values()
                  if "bridged" in v.get("fit", [])}
        return joined, poor

    for name in DETECT_SCENARIOS:
        joined, poor = bridged_and_poor(scenario_runs[name]["track"])
        assert not joined & poor, name
    joined, poor = bridged_and_poor(scenario_runs["arms_crossing_in_front"]["track"])
    assert len(joined) >= 5  # the join is in use where the forearms cross
    # the deep bend has poor fits (a third of a second at least); without the gate some of them are joined
    joined, poor = bridged_and_poor(scenario_runs["deep_forward_bend"]["track"])
    assert len(poor) >= 10
    fit_limbs = tracker.fit_limbs
    monkeypatch.setattr(tracker, "fit_limbs", lambda *a, **k: fit_limbs(*a, **{**k, "bridge": True}))
    ungated = _run(S.build_scenario("deep_forward_bend"), tmp_path / "clip", DetectConfig(body="full"))
    joined_u, poor_u = bridged_and_poor(ungated["track"])
    assert joined_u & poor_u


# ============================================================================================
# accuracy matrix: camera presets x body shapes x motions
# ============================================================================================
PRESETS = (("sr3000", 1.0), ("kinect_v1", 0.5), ("kinect_v2", 1.0), ("azure_nfov", 1.0))
SHAPES = (("short_slim", BodyShape.from_height(1.55, 0.85)), ("medium", BodyShape.from_height(1.75, 1.0)),
          ("tall_broad", BodyShape.from_height(1.92, 1.3)))
#: (name, take, first frame, last frame + 1 at 120 Hz): 1 s of motion after the T-pose
MOTIONS = (("punch", "02_05", 210, 330), ("swordplay", "02_07", 180, 300))


def _matrix_cases():
    """Every preset with every shape; the motion alternates so each preset and each shape sees both."""
    return [(p, s, MOTIONS[(i + j) % len(MOTIONS)]) for i, p in enumerate(PRESETS) for j, s in enumerate(SHAPES)]


@needs_cmu
def test_accuracy_matrix_over_presets_shapes_and_motions():
    cfg = DetectConfig(body="full")
    rows, pooled = [], {}
    for (cam, scale), (shape_name, shape), (mname, take, a, b) in _matrix_cases():
        motion = S.cmu_window(take, a, b)
        sim_cfg = SimulationConfig(camera=cam, scale=scale, fps=30.0, tpose_hold_s=0.5, tpose_blend_s=0.5,
                                   subject=shape, noise=True, seed=7)
        clip, res = simulate_in_memory(motion, sim_cfg)
        t0 = time.perf_counter()
        track = drain(track_clip(clip, cfg))
        secs = time.perf_counter() - t0
        errs = evaluate_keypoints(track, res.keypoints_cam_m, res.keypoints_visible)
        rows.append(((f"{cam}" + ("" if scale == 1 else f"x{scale:g}"), shape_name, mname), errs, secs, len(clip),
                     res.intrinsics))
        for key in (cam, shape_name, mname):
            pooled.setdefault(key, []).append((track, res))
    lines = [f"{'preset':12s} {'image':8s} {'shape':11s} {'motion':10s} {'median cm':>9s} {'p90 cm':>7s} "
             f"{'found %':>8s} {'frames':>6s} {'track fps':>9s}"]
    for (cam, sh, mn), e, secs, n, intr in rows:
        lines.append(f"{cam:12s} {intr.width:3d}x{intr.height:<4d} {sh:11s} {mn:10s} {100 * e.median_m:9.1f} "
                     f"{100 * e.p90_m:7.1f} {100 * e.detection_rate:8.1f} {n:6d} {n / secs:9.1f}")
    lines.append("pooled:")
    for key, runs in pooled.items():
        pts = np.concatenate([t.points() for t, _ in runs])
        vis = np.concatenate([t.visible() for t, _ in runs])
        found = np.concatenate([[f.person_found for f in t.frames] for t, _ in runs])
        e = evaluate_keypoints(pts, np.concatenate([r.keypoints_cam_m for _, r in runs]),
                               np.concatenate([r.keypoints_visible for _, r in runs]), visible=vis, person_found=found)
        lines.append(f"  {key:12s} {e.summary()}")
    _report("== accuracy matrix (noise on; 30 T-pose frames + 30 motion frames each) ==\n" + "\n".join(lines))
    worst_med = max(r[1].median_m for r in rows)
    worst_rate = min(r[1].detection_rate for r in rows)
    assert all(r[1].frames_without_person == 0 for r in rows)
    _check("matrix.worst.median", worst_med)
    _check("matrix.worst.rate", worst_rate)
    # all 12 clips pooled: the aims of the issue (median under 4 cm, 95 % of the visible key-points)
    runs = [run for key in (p[0] for p in PRESETS) for run in pooled[key]]
    e = evaluate_keypoints(np.concatenate([t.points() for t, _ in runs]),
                           np.concatenate([r.keypoints_cam_m for _, r in runs]),
                           np.concatenate([r.keypoints_visible for _, r in runs]),
                           visible=np.concatenate([t.visible() for t, _ in runs]),
                           person_found=np.concatenate([[f.person_found for f in t.frames] for t, _ in runs]))
    _report(f"== accuracy matrix, all 12 clips: {e.summary()}")
    _check("matrix.pooled.median", e.median_m)
    _check("matrix.pooled.rate", e.detection_rate)


# ============================================================================================
# single frames, upper body, bad input
# ============================================================================================
@needs_cmu
def test_single_frames_do_not_crash_and_find_the_person(tmp_path):
    lines, found, pooled = [], 0, []
    for sc in S.single_frames():
        S.write_scenario(sc, tmp_path / sc.name)
        gt = load_ground_truth(tmp_path / sc.name)
        track = drain(track_clip(open_clip(tmp_path / sc.name), DetectConfig()))
        assert len(track.frames) == 1
        f = track.frames[0]
        found += bool(f.person_found)
        pooled.append((track, gt))
        e = evaluate_keypoints(track, gt.keypoints_cam_m, gt.keypoints_visible)
        med = "-" if math.isnan(e.median_m) else f"{100 * e.median_m:.1f}"
        lines.append(f"{sc.name:24s} {sc.description:62s} person {f.person_found!s:5s} "
                     f"found {100 * (0 if math.isnan(e.detection_rate) else e.detection_rate):5.1f} % median {med} cm")
    e = evaluate_keypoints(np.concatenate([t.points() for t, _ in pooled]),
                           np.concatenate([g.keypoints_cam_m for _, g in pooled]),
                           np.concatenate([g.keypoints_visible for _, g in pooled]),
                           visible=np.concatenate([t.visible() for t, _ in pooled]),
                           person_found=np.array([t.frames[0].person_found for t, _ in pooled]))
    _report("== single frames (no T-pose, no history) ==\n" + "\n".join(lines) + f"\npooled: {e.summary()}")
    assert found == len(S.single_frames()), "a person must be segmented in every single frame"
    _check("single.median", e.median_m)
    _check("single.rate", e.detection_rate)


@needs_cmu
def test_upper_body_mode_reports_no_legs(tmp_path):
    sc = S.cluttered_room_with_floor()
    sc = dataclasses.replace(sc, motion=sc.motion.slice(0, 45), event_frames=(0, 45))  # 30 + 45 frames
    r = _run(sc, tmp_path / "upper", DetectConfig(body="upper"))
    e = r["errors"]
    _report(e.table(f"== upper-body mode, {sc.name} =="))
    pts = r["track"].points()
    legs = [K[n] for n in KEYPOINT_NAMES if n not in UPPER_BODY_KEYPOINTS]
    assert np.all(np.isnan(pts[:, legs]))
    _check("upper.median", e.median_m)
    _check("upper.rate", e.detection_rate)


def _bad_frames(intr):
    h, w = intr.height, intr.width
    rng = np.random.default_rng(0)
    speckle = np.full((h, w), 2.5, np.float32)
    speckle[rng.random((h, w)) < 0.3] = np.nan
    return {
        "zeros": np.zeros((h, w), np.float32),
        "all_nan": np.full((h, w), np.nan, np.float32),
        "all_inf": np.full((h, w), np.inf, np.float32),
        "negative": np.full((h, w), -1.0, np.float32),
        "nan_speckled_wall": speckle,
        "far_beyond_range": np.full((h, w), 60.0, np.float32),
        "one_pixel": np.where(np.arange(h * w).reshape(h, w) == h * w // 2, 2.0, 0.0).astype(np.float32),
    }


def test_bad_frames_do_not_crash_the_detector():
    from depth_mocap.core.camera import camera_preset

    intr = camera_preset("kinect_v1").scaled(0.5)
    det = KeypointDetector(intr, DetectConfig())
    outcome = {}
    for i, (name, depth) in enumerate(_bad_frames(intr).items()):
        try:
            fk = det.process(depth, i / 30.0, i)
        except MocapError as exc:  # a reported error is no crash; anything else is a bug
            outcome[name] = f"MocapError: {exc}"
            continue
        assert not fk.person_found, name
        assert not fk.visible.any(), name
        outcome[name] = "no person"
    for shape in ((0, 0), (intr.height, intr.width + 1), (3, intr.height, intr.width)):
        with pytest.raises(MocapError):
            det.process(np.zeros(shape, np.float32), 1.0, 99)
        outcome[f"shape {shape}"] = "MocapError"
    _report("== bad frames ==\n" + "\n".join(f"{k:20s} {v}" for k, v in outcome.items()))


@needs_cmu
def test_frames_without_person_mid_clip_are_reported_and_tracking_resumes(tmp_path):
    """Two frames of the empty room, then a blank frame, in the middle of a clip."""
    from depth_mocap.core.sim import DepthRenderer, frame_rng

    motion = S.cmu_window("02_05", 210, 450)
    cfg = SimulationConfig(camera="kinect_v1", scale=0.5, fps=30.0, tpose_hold_s=0.5, tpose_blend_s=0.5, seed=3)
    clip, res = simulate_in_memory(motion, cfg)
    frames = [clip.depth_m(i) for i in range(len(clip))]
    intr = res.intrinsics
    T_cam_world = np.linalg.inv(res.T_world_cam)
    room = DepthRenderer(intr).render([g.transformed(T_cam_world) for g in res.scene.groups], None,
                                      with_labels=True)
    sensor = cfg.sensor_model
    k = 60
    gaps = {k: sensor.apply(room.depth_m, frame_rng(9, k), room.label),
            k + 1: sensor.apply(room.depth_m, frame_rng(9, k + 1), room.label),
            k + 2: np.zeros_like(room.depth_m)}
    for i, d in gaps.items():
        frames[i] = d
    out = tmp_path / "gap"
    write_canonical_clip(out, frames, intr, fps=res.fps)
    track = drain(track_clip(open_clip(out), DetectConfig()))
    found = np.array([f.person_found for f in track.frames])
    assert not found[k:k + 3].any(), "frames without a person must say so"
    assert found[:k].all()
    resumed = k + 3 + int(np.argmax(found[k + 3:]))
    gt_vis = res.keypoints_visible.copy()
    gt_vis[k:k + 3] = False
    after = evaluate_keypoints(track.points()[resumed:], res.keypoints_cam_m[resumed:], gt_vis[resumed:],
                               visible=track.visible()[resumed:], person_found=found[resumed:])
    before = evaluate_keypoints(track.points()[:k], res.keypoints_cam_m[:k], gt_vis[:k],
                                visible=track.visible()[:k], person_found=found[:k])
    _report(f"== person gone at frames {k}-{k + 2}: found again at frame {resumed} "
            f"({resumed - k - 3} frames later) ==\n  before: {before.summary()}\n  after:  {after.summary()}")
    assert resumed - (k + 3) <= 3, "tracking must resume within 3 frames of the person's return"
    assert found[resumed:].all()
    _check("gap.after.median", after.median_m)
    _check("gap.after.rate", after.detection_rate)


# ============================================================================================
# looped arms (core.detect.loops) over the detector's template seeds
# ============================================================================================
#: seeds of the detector's template sampling the looped-arm scenarios are checked over
LOOP_SEEDS = (0, 1, 2, 3, 4)


@needs_cmu
def test_looped_arms_over_seeds():
    """Hands touching over the head and hands on the hips close loops (thesis Sec. 3.2.7, Fig. 3.6):
    the looped arms' elbows and wrists are found while the loop lasts (the event frames), on every
    template seed 0-4. Without the loops the head template would catch on the forearms over the
    head, and a hand on the hip would be left to the Bayesian labelling. Bounds, every seed: hands
    over the head 85 % found (the issue's 95 % is a GAP line) within the 4 cm median; hands on the
    hips (one arm closing on the body each side, beside the trunk) the issue's 95 % within 4 cm."""
    from depth_mocap.core.evaluate_people import render_people_scenario, run_people_scenario

    lines = [f"{'scenario':26s} {'seed':>4s} {'event':>7s} {'found %':>8s} {'median cm':>9s} "
             f"{'clip found %':>12s} {'clip median cm':>14s}"]
    got = {}
    for build in (S.hands_over_head_touching, S.hands_on_hips):
        pc = render_people_scenario(build())
        sc = pc.scenario
        a, b = sc.clip_event_frames
        for seed in LOOP_SEEDS:
            r = run_people_scenario(pc, DetectConfig(body="full"), seed)
            ev = r.event_errors
            got.setdefault(sc.name, []).append((ev.detection_rate, ev.median_m, ev.overall.n_visible, r.errors))
            lines.append(f"{sc.name:26s} {seed:4d} {a:3d}-{b:<3d} {100 * ev.detection_rate:8.1f} {100 * ev.median_m:9.1f} "
                         f"{100 * r.errors.detection_rate:12.1f} {100 * r.errors.median_m:14.1f}")
    _report("== looped arms: focus key-points (elbows, wrists) during the loop, template seeds 0-4 ==\n"
            + "\n".join(lines))
    hips = got["hands_on_hips"]
    head = got["hands_over_head_touching"]
    for name, runs, rate in (("hands_over_head_touching", head, 0.85), ("hands_on_hips", hips, TARGET_RATE)):
        for seed, (found, med, _, _) in zip(LOOP_SEEDS, runs):
            if found < TARGET_RATE or not med < TARGET_MEDIAN_M:
                _report(f"GAP {name} seed {seed}: focus found {100 * found:.1f} % (target >= 95 %), "
                        f"median {100 * med:.1f} cm (target < 4 cm)")
            assert found >= rate, (name, seed, found)
            assert med < TARGET_MEDIAN_M, (name, seed, med)
    # the rest of the body is not paid for it: the whole clip's median stays under 4 cm
    assert all(e.median_m < TARGET_MEDIAN_M for _, _, _, e in hips + head)
