"""Recovery from tracking failure (thesis Sec. 5.3 / Ch. 6), measured on one simulated clip for
plain ICP, LP-ICP and the Bayesian fusion: the depth stream breaks down for 3 s (a burst of
corrupt frames: every pixel invalid) while the subject keeps moving, so when it comes back the
subject's pose is far from the last one tracked. Plain ICP restarts from that stale pose and stays
in a wrong local minimum for over a second; the fusion's
key-point IK hypotheses (Table 6.2) re-acquire the subject within a few frames (figures printed
with ``pytest -s``)."""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.errors import ConfigError
from depth_mocap.core.fit import DenseConfig, DenseTracker
from depth_mocap.core.sim import SimulationConfig, simulate_in_memory
from depth_mocap.core.sim import scenarios as S

from cmu_data import CMU_MISSING as _CMU_MISSING

BURST = (40, 130)          # frames [40, 130) are corrupt: 3 s at 30 fps


@pytest.fixture(scope="module")
def swordplay_with_burst():
    """CMU 02_07 (swordplay) from frame 180, 6 s after a 0.5 s T-pose hold + 0.5 s blend, at the
    SR3000's 176x144 with its noise model and a floor, seeded; frames BURST replaced by all-invalid
    depth."""
    if _CMU_MISSING:
        pytest.skip(_CMU_MISSING)
    motion = S.cmu_window("02_07", 180, 180 + 720)
    cfg = SimulationConfig(camera="sr3000", fps=30.0, tpose_hold_s=0.5, tpose_blend_s=0.5, seed=0)
    clip, res = simulate_in_memory(motion, cfg, lambda i, d: np.zeros_like(d) if BURST[0] <= i < BURST[1] else d)
    return [(i, float(clip.timestamps_s[i]), clip.depth_m(i)) for i in range(len(clip))], res


def _run(frames, res, method):
    tr = DenseTracker(res.intrinsics, DenseConfig(method=method))
    med = np.full(len(frames), np.nan)
    for index, time_s, depth in frames:
        f = tr.process(depth, time_s, index)
        if BURST[0] <= index < BURST[1]:
            assert not f.detection.person_found        # reported as frames without a person
        if f.pose is not None and not BURST[0] <= index < BURST[1]:
            assert np.all(np.isfinite(f.keypoints_m))
            med[index] = np.median(np.linalg.norm(f.keypoints_m - res.keypoints_cam_m[index], axis=1))
    return med


def test_fused_recovers_after_a_burst_of_corrupt_frames_sooner_than_icp_and_lpicp(swordplay_with_burst):
    frames, res = swordplay_with_burst
    a, b = BURST
    out = {m: _run(frames, res, m) for m in ("icp", "lpicp", "fused")}
    for m, e in out.items():
        after = e[b:]
        back = np.flatnonzero(after < 0.05)
        print(f"\n{m:6s} per-frame median error: before the burst {100 * np.nanmedian(e[:a]):.1f} cm; after it: "
              f"first 3 frames {np.round(100 * after[:3], 1).tolist()} cm, last 20 frames "
              f"{100 * np.nanmedian(after[-20:]):.1f} cm, frames over 10 cm {int(np.sum(after > 0.10))}/{len(after)}, "
              f"first frame under 5 cm: {int(back[0]) if back.size else None}")
    # before the burst every method tracks (median under 4 cm); after it the fusion is back within
    # 5 cm (the detector's aim) within 10 frames (a third of a second) and stays there, while plain
    # ICP, restarted from the stale pose, takes longer and is off by over a limb's thickness (10 cm)
    # in far more frames
    for m in ("icp", "lpicp", "fused"):
        assert np.nanmedian(out[m][:a]) < 0.04, f"{m} does not even track before the burst"
    fused = out["fused"][b:]
    # plain ICP does not find the subject again within the 10 frames fused needs at most, and it
    # is off by over 10 cm in far more frames (the test bites); LP-ICP, whose labeling also takes
    # the detected limbs, may or may not come back within the clip (it hangs on the detector's
    # limbs): reported, not asserted
    assert not np.any(out["icp"][b:b + 10] < 0.05), "plain ICP recovered as fast as fused"
    assert np.sum(out["icp"][b:] > 0.10) >= 4 * max(1, int(np.sum(fused > 0.10)))
    assert np.nanmedian(fused[-20:]) < 0.05
    assert np.flatnonzero(fused < 0.05)[0] <= 10             # back on track within 10 frames
    assert np.nanmedian(fused[10:]) < 0.05


def test_fused_with_two_posterior_modes_carries_them_and_recovers(swordplay_with_burst):
    """DenseConfig(modes=2): the posterior keeps a second, distinct mode in the frames where tracking
    is not steady (right after the burst), with normalised weights and the MAP first and heaviest,
    and the tracker still re-acquires the subject."""
    frames, res = swordplay_with_burst
    a, b = BURST
    cfg = DenseConfig(method="fused", modes=2)
    tr = DenseTracker(res.intrinsics, cfg)
    from depth_mocap.core.human.kinematics import forward_kinematics

    two, med = 0, []
    for index, time_s, depth in frames[: b + 40]:
        f = tr.process(depth, time_s, index)
        post = tr.posterior
        if f.pose is None:
            continue
        assert 1 <= len(post) <= 2 and post[0][0] is tr.pose
        w = np.array([p[1] for p in post])
        assert abs(w.sum() - 1.0) < 1e-12 and w[0] == w.max()
        if len(post) == 2:
            two += 1
            k0, k1 = (forward_kinematics(tr.model, p[0]).keypoints_m for p in post)
            assert np.sqrt(np.mean(np.sum((k0 - k1) ** 2, axis=1))) > cfg.mode_separation_m
        if index >= b:
            med.append(np.median(np.linalg.norm(f.keypoints_m - res.keypoints_cam_m[index], axis=1)))
    print(f"\nmodes=2: {two} frames with two modes; after the burst, last 20 frames "
          f"{100 * np.median(med[-20:]):.1f} cm")
    assert two > 0
    assert np.median(med[-20:]) < 0.05
    with pytest.raises(ConfigError):
        DenseConfig(modes=0)


def _trunk_errors(clip, res, trusted: bool):
    """(frames, 4) fused errors of head, waist and shoulders, and the detector's template_poor flags;
    ``trusted``: the detection labels the points even when its template fit poorly (the contrast case)."""
    tr = DenseTracker(clip.intrinsics, DenseConfig(method="fused"))
    if trusted:
        process = tr.detector.process

        def always_trusted(*args):
            f = process(*args)
            f.diagnostics.pop("template_poor", None)
            return f

        tr.detector.process = always_trusted
    err, poor = [], []
    for i in range(len(clip)):
        f = tr.process(clip.depth_m(i), float(clip.timestamps_s[i]), i)
        assert f.pose is not None and np.all(np.isfinite(f.keypoints_m))
        err.append(np.linalg.norm(f.keypoints_m[:4] - res.keypoints_cam_m[i, :4], axis=1))
        poor.append(bool(f.detection.diagnostics.get("template_poor", False)))
    return np.array(err), np.array(poor)


@pytest.mark.skipif(_CMU_MISSING is not None, reason=str(_CMU_MISSING))
def test_fused_keeps_the_trunk_through_a_deep_forward_bend():
    """The named scenario deep_forward_bend (02_10, the trunk leaning up to 101 degrees towards the
    camera, kinect_v1 at 320x240): the detector's head-neck-trunk template loses the trunk and says
    so (``template_poor``); the dense tracker then labels the points without the detection and the
    fusion keeps head, waist and shoulders. With the detection trusted regardless, its wrong trunk
    takes the labels and every hypothesis with them."""
    sc = S.build_scenario("deep_forward_bend")
    clip, res = simulate_in_memory(sc.motion, sc.config)
    a, b = sc.clip_event_frames
    new, poor = _trunk_errors(clip, res, trusted=False)
    old, _ = _trunk_errors(clip, res, trusted=True)
    ev_new, ev_old = new[a:b], old[a:b]
    print(f"\ndeep_forward_bend, frames {a}-{b} (lean over 60 degrees), head / waist / shoulders: fused median "
          f"{100 * np.median(ev_new):.1f} cm, p90 {100 * np.percentile(ev_new, 90):.1f} cm; with the detection "
          f"trusted {100 * np.median(ev_old):.1f} / {100 * np.percentile(ev_old, 90):.1f} cm; template poor on "
          f"{int(poor[a:b].sum())} of {b - a} frames")
    # the detector flags most of the bend (over half its frames) and none of the upright part; the
    # fusion keeps the trunk within 4 cm in the median and about a limb's thickness (12 cm) at p90,
    # while the trusted detection is off by a trunk's width (20 cm): the test bites
    assert poor[a:b].mean() > 0.5
    assert not poor[: a - 20].any()          # upright before the bend: never
    assert np.median(ev_new) < 0.04
    assert np.percentile(ev_new, 90) < 0.12
    assert np.median(ev_old) > 0.2


@pytest.mark.skipif(_CMU_MISSING is not None, reason=str(_CMU_MISSING))
def test_fused_goes_on_through_frames_where_the_detector_sees_no_keypoint():
    """CMU 02_06 (striking low) at the Kinect v2, with the detector's template sampling seeded 1:
    in frame 58 the detector finds the person but loses the trunk and observes no key-point. The
    rest-pose hypothesis (Table 6.2 q^2) needs one to stand on: it waits for a frame with one
    instead of ending the run; every frame gets a finite pose."""
    clip, res = simulate_in_memory(S.cmu_motion("02_06"), SimulationConfig(camera="kinect_v2", start_s=0.5,
                                                                          duration_s=2.6, seed=2, noise=True))
    tr = DenseTracker(clip.intrinsics, DenseConfig(method="fused"))
    tr.detector._rng = np.random.default_rng(1)
    blind = 0
    for i in range(len(clip)):
        f = tr.process(clip.depth_m(i), float(clip.timestamps_s[i]), i)
        blind += bool(f.detection.person_found and not f.detection.visible.any())
        assert f.pose is not None and np.all(np.isfinite(f.keypoints_m))
    print(f"\n02_06: {blind} frames with the person found and no key-point observed")
    assert blind >= 1  # the case is met
