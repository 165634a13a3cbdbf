"""C-CLIK (thesis Sec. 4.3-4.4, App. A): round trips, joint limits, self-collision, missing key-points."""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.errors import ConfigError
from depth_mocap.core.human import BodyDimensions, HumanModel, HumanPose, forward_keypoints, forward_kinematics
from depth_mocap.core.human.clik import ClikConfig, ClikSolver, select_candidates
from depth_mocap.core.human.collision import capsule_distances, fcl_capsule_distances
from depth_mocap.core.kin.limits import limit_criterion, limit_gradient
from depth_mocap.core.keypoints import KEYPOINT_INDEX as K

FPS = 30.0


def _ramp_clip(model, start: HumanPose, end: HumanPose, seconds=1.5, hold=0.5):
    """Key-points of a joint-space ramp start -> end, then a hold (30 fps)."""
    n = int(seconds * FPS) + 1
    poses = [HumanPose(end.root_pos_m, end.root_quat_wxyz,
                       (1 - u) * start.joint_angles_rad + u * end.joint_angles_rad) for u in np.linspace(0, 1, n)]
    P = np.stack([forward_keypoints(model, p) for p in poses])
    P = np.concatenate([P, np.repeat(P[-1:], int(hold * FPS), 0)])
    return np.arange(len(P)) / FPS, P


@pytest.mark.parametrize("body,height", [("full", 1.75), ("full", 1.5), ("upper", 1.9)])
def test_fk_ik_round_trip_by_tracking(body, height):
    """From the neutral pose, track a ramp to a random in-limit pose: the final model key-points
    match the pose's own key-points within 1 mm (key-points, not angles: the model is redundant)."""
    m = HumanModel.build(BodyDimensions.from_height(height), body=body)
    rng = np.random.default_rng(7)
    errs = []
    for _ in range(4):
        true = m.random_pose(rng, margin=0.05, spread=0.6)
        ts, P = _ramp_clip(m, HumanPose(true.root_pos_m, true.root_quat_wxyz, np.zeros(19)), true)
        tr = ClikSolver(m, ClikConfig(body=body, collision=False)).track(ts, P)
        e = np.linalg.norm(tr.keypoints_m[-1] - P[-1], axis=1)[m.keypoint_active]
        errs.append(e.max())
        assert np.all(np.isfinite(tr.joint_angles_rad))
    print(f"round trip ({body}, {height} m): max final key-point error {max(errs) * 1000:.3f} mm")
    assert max(errs) < 1e-3


def test_static_solve_converges_from_a_nearby_pose():
    m = HumanModel.build()
    rng = np.random.default_rng(2)
    for _ in range(5):
        true = m.random_pose(rng, margin=0.2, spread=0.7)
        s = ClikSolver(m, ClikConfig(collision=False))
        s.reset(HumanPose(true.root_pos_m + 0.05, true.root_quat_wxyz,
                          true.joint_angles_rad + rng.uniform(-0.25, 0.25, 19)))
        s.solve(forward_keypoints(m, true), iterations=1000, tol_m=1e-8)
        assert np.abs(s.keypoints_m - forward_keypoints(m, true)).max() < 1e-3  # 1 mm


@pytest.mark.parametrize("joint_limits", [True, False])
def test_targets_beyond_limits_never_give_out_of_limit_poses(joint_limits):
    m = HumanModel.build()
    rng = np.random.default_rng(11)
    s = ClikSolver(m, ClikConfig(joint_limits=joint_limits, collision=False))
    base = forward_keypoints(m, m.neutral_pose())
    lo, hi = m.limits_rad[:, 0], m.limits_rad[:, 1]
    worst = np.inf
    for k in range(300):
        if k % 30 == 0:  # a new set of wild targets: elbows / knees bent backwards, limbs thrown about
            tgt = base + rng.normal(scale=0.4, size=base.shape)
            tgt[K["left_wrist"]] = base[K["left_elbow"]] + (base[K["left_elbow"]] - base[K["left_shoulder"]]) * 0 \
                + np.array([0.0, 0.0, 0.3])  # wrist behind the elbow: needs hyper-extension
        q = s.step(tgt, np.ones(14)).joint_angles_rad
        assert np.all(q >= lo) and np.all(q <= hi)
        worst = min(worst, float(np.min(np.minimum(q - lo, hi - q))))
    print(f"joint limits {'WLN+clamp' if joint_limits else 'clamp only'}: smallest margin {np.degrees(worst):.3f} deg")


def test_wln_gradient_matches_criterion():
    m = HumanModel.build()
    rng = np.random.default_rng(0)
    q = m.random_pose(rng, margin=0.05).joint_angles_rad
    g = limit_gradient(q, *m.limits_rad.T)
    eps = 1e-7
    fd = np.array([(limit_criterion(q + eps * e, *m.limits_rad.T) - limit_criterion(q - eps * e, *m.limits_rad.T)) / (2 * eps)
                   for e in np.eye(19)])
    assert np.allclose(g, fd, rtol=1e-5, atol=1e-5)
    mid = m.limits_rad.mean(axis=1)
    assert np.allclose(limit_gradient(mid, *m.limits_rad.T), 0)


def test_capsule_distance_matches_fcl():
    m = HumanModel.build(BodyDimensions.from_height(1.68))
    rng = np.random.default_rng(5)
    worst = 0.0
    for _ in range(30):
        st = forward_kinematics(m, m.random_pose(rng))
        ours = capsule_distances(m, st).distance_m
        ref = fcl_capsule_distances(m, st)
        sep = (ours > 1e-4) & (ref > 1e-4)
        worst = max(worst, float(np.abs(ours[sep] - ref[sep]).max()))
        assert np.all(ours[sep] <= ref[sep] + 1e-7)  # an iterative solver would converge from above
        assert np.all(((ours > 1e-3) == (ref > 1e-3)) | (np.abs(ours) < 2e-3))  # same side of contact
    print(f"capsule distance vs python-fcl: max |diff| {worst * 1e6:.2f} um over separated pairs")
    assert worst < 1e-9  # fcl's closed form for capsule pairs (not GJK): the same segment distance


def test_overlapping_capsules_match_fcl_also_for_the_head_ball():
    # the python-fcl reference reads overlapping pairs' depth too, also where one capsule is the
    # head's ball (a zero-length segment): as an fcl sphere, fcl reported -1 for any such overlap
    from depth_mocap.core.human import capsule_segments

    m = HumanModel.build(BodyDimensions.from_height(1.68))
    rng = np.random.default_rng(5)
    n_overlaps = n_ball = 0
    for _ in range(300):
        st = forward_kinematics(m, m.random_pose(rng))
        ours = capsule_distances(m, st).distance_m
        ref = fcl_capsule_distances(m, st)
        seg = capsule_segments(m, st)
        over = np.nonzero(ours < 0)[0]
        n_overlaps += over.size
        n_ball += sum(min(np.linalg.norm(seg[i][1] - seg[i][0]), np.linalg.norm(seg[j][1] - seg[j][0])) < 1e-9
                      for i, j in m.collision_pairs[over])
        assert np.allclose(ref[over], ours[over], rtol=0, atol=1e-9)
    print(f"\noverlapping capsule pairs over 300 random poses: {n_overlaps}, {n_ball} with the head's ball")
    assert n_ball >= 10  # the head's ball (a capsule of zero length) is among the pairs checked, often enough to count


def _min_fcl_distance(model, track, pair_names=None):
    out = np.inf
    for i in range(len(track)):
        d = fcl_capsule_distances(model, forward_kinematics(model, track.pose(i)))
        if pair_names is not None:
            names = [(model.capsule_names[a], model.capsule_names[b]) for a, b in model.collision_pairs]
            d = d[[k for k, n in enumerate(names) if set(n) == set(pair_names)]]
        out = min(out, float(d.min()))
    return out


def _hand_through_clips(m):
    start = m.neutral_pose()
    base = forward_keypoints(m, start)
    R = start.R_world_pelvis
    chest = start.root_pos_m + R @ np.array([0.0, 0.55 * m.dims.torso_m, 0.0])
    n = 60
    # left wrist (and elbow kept) driven into the chest and out through the back
    P1 = np.repeat(base[None], n, 0).copy()
    for i, u in enumerate(np.linspace(0, 1, n)):
        front = chest + R @ np.array([0.05, 0.0, 0.35])
        back = chest + R @ np.array([-0.05, 0.0, -0.3])
        P1[i, K["left_wrist"]] = (1 - 2 * u) * base[K["left_wrist"]] + 2 * u * front if u < 0.5 else \
            (2 - 2 * u) * front + (2 * u - 1) * back
        P1[i, K["left_elbow"]] = base[K["left_shoulder"]] + R @ np.array([0.1, -0.2, 0.15])
    # the two hands pass through each other in front of the chest
    P2 = np.repeat(base[None], n, 0).copy()
    for i, u in enumerate(np.linspace(0, 1, n)):
        x = 0.35 * (1 - 2 * u)
        P2[i, K["left_wrist"]] = chest + R @ np.array([x, 0.0, 0.35])
        P2[i, K["right_wrist"]] = chest + R @ np.array([-x, 0.0, 0.35])
        P2[i, K["left_elbow"]] = base[K["left_shoulder"]] + R @ np.array([0.05, -0.2, 0.2])
        P2[i, K["right_elbow"]] = base[K["right_shoulder"]] + R @ np.array([-0.05, -0.2, 0.2])
    ts = np.arange(n) / FPS
    return [("left_forearm", "torso", ts, P1), ("left_forearm", "right_forearm", ts, P2)]


@pytest.mark.parametrize("case", [0, 1])
def test_self_collision_avoidance_prevents_penetration(case):
    m = HumanModel.build()
    a, b, ts, P = _hand_through_clips(m)[case]
    cfg = ClikConfig()
    on = ClikSolver(m, cfg).track(ts, P)
    off = ClikSolver(m, ClikConfig(collision=False)).track(ts, P)
    d_on, d_off = _min_fcl_distance(m, on), _min_fcl_distance(m, off, (a, b))
    print(f"{a} vs {b}: min distance (fcl) with avoidance {d_on * 1000:.1f} mm, without {d_off * 1000:.1f} mm")
    assert d_off < -0.03          # the test bites: the targets do drive the limbs through each other
    assert d_on > -cfg.tolerance_m
    assert np.all(np.isfinite(on.joint_angles_rad))


def test_missing_keypoints_are_predicted_and_reacquired_without_jumps():
    m = HumanModel.build()
    rng = np.random.default_rng(3)
    start = m.neutral_pose()
    end = HumanPose(start.root_pos_m, start.root_quat_wxyz,
                    m.clamp_joints(np.where(np.arange(19) < 7, rng.uniform(0.2, 0.9, 19), 0.0)))
    ts, P = _ramp_clip(m, start, end, seconds=2.0, hold=1.0)
    vis = np.ones(P.shape[:2], bool)
    gone = slice(15, 45)  # the left arm is lost for 30 frames (1 s) while it moves
    lost = [K["left_elbow"], K["left_wrist"]]
    for k in lost:
        vis[gone, k] = False
    obs = np.where(vis[:, :, None], P, np.nan)
    tr = ClikSolver(m, ClikConfig(collision=False)).track(ts, obs, vis)
    assert np.all(np.isfinite(tr.keypoints_m)) and np.all(np.isfinite(tr.joint_angles_rad))
    err = np.linalg.norm(tr.keypoints_m - P, axis=2)[:, lost].max(axis=1)
    back = gone.stop
    recovered = np.flatnonzero(err[back:] < 0.02)
    assert recovered.size, err[back:]
    n_frames = int(recovered[0])
    jump = np.linalg.norm(np.diff(tr.keypoints_m, axis=0), axis=2).max(axis=1)
    print(f"missing arm: error at reappearance {err[back] * 100:.1f} cm, below 2 cm after {n_frames} frames, "
          f"largest model key-point motion per frame after reappearance {jump[back - 1:].max() * 100:.1f} cm")
    assert n_frames <= 12
    assert jump[back - 1:].max() < 0.1   # < 3 m/s at 30 fps
    # the observed key-points are tracked throughout
    assert np.linalg.norm(tr.keypoints_m - P, axis=2)[:, K["right_wrist"]].max() < 0.03


def test_candidate_nearest_prediction_wins():
    m = HumanModel.build()
    s = ClikSolver(m, ClikConfig(collision=False))
    pred = s.keypoints_m
    cands = [None] * 14
    true = pred[K["left_wrist"]] + np.array([0.02, 0.0, 0.0])
    cands[K["left_wrist"]] = np.stack([pred[K["right_wrist"]], true, true + 1.0])
    t, idx = select_candidates(pred, cands)
    assert idx[K["left_wrist"]] == 1 and np.allclose(t[K["left_wrist"]], true)
    assert np.all(idx[[k for k in range(14) if k != K["left_wrist"]]] == -1)
    w = np.ones(14)
    tg = pred.copy()
    tg[K["left_wrist"]] = np.nan
    w[K["left_wrist"]] = 0
    for _ in range(100):
        s.step(tg, w, candidates=cands)
    assert np.linalg.norm(s.keypoints_m[K["left_wrist"]] - true) < 0.005


def test_config_and_input_validation():
    with pytest.raises(ConfigError, match="body must be one of"):
        ClikConfig(body="torso")
    with pytest.raises(ConfigError, match="K dt"):
        ClikConfig(gain=500.0)
    with pytest.raises(ConfigError, match="rate_hz"):
        ClikConfig(rate_hz=0.0)
    with pytest.raises(ConfigError, match="built for"):
        ClikSolver(HumanModel.build(body="upper"), ClikConfig())
    s = ClikSolver(HumanModel.build())
    with pytest.raises(ConfigError, match="weights"):
        s.step(np.zeros((14, 3)), np.full(14, 2.0))
    with pytest.raises(ConfigError, match="strictly increasing"):
        s.track(np.array([0.0, 0.0]), np.zeros((2, 14, 3)))
    with pytest.raises(ConfigError, match="no key-point"):
        s.initialize(np.full((14, 3), np.nan))
