"""Close range: a person down to the sensor's minimum distance, head and shoulders only.

The scenarios ``close_range_kinect_v1`` (the body's front 0.8 -> 0.5 m from a Kinect v1, 320x240)
and ``close_range_azure_wfov`` (0.5 -> 0.25 m from an Azure Kinect WFOV, 256x256 through its
lens, undistorted as ``track_job`` does) are rendered once; the detector runs on them in upper-
and full-body mode with its template sampling seeded 0-4, and ``track_job`` with every method.

What is asserted follows from the feature: a person on every frame and the head and a shoulder
observed on every frame (the head and shoulders are in view throughout); visible key-points
found and accurate; nothing reported as observed where the truth is out of the image, and no
observed key-point on the image's border row or column; every method reports a pose on every
frame. The figures are printed (``pytest -s``).
"""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.clip import undistort_clip
from depth_mocap.core.detect import DetectConfig, KeypointDetector
from depth_mocap.core.detect.keypoint_output import BORDER_PX
from depth_mocap.core.evaluate import evaluate_keypoints
from depth_mocap.core.keypoints import KEYPOINT_INDEX as K, KEYPOINT_NAMES, UPPER_BODY_KEYPOINTS
from depth_mocap.core.sim import scenarios as S, simulate_in_memory

from cmu_data import CMU_MISSING as _CMU_MISSING, needs_cmu

SEEDS = (0, 1, 2, 3, 4)
#: scenario -> (near, far) distance of the body's front, metres
SCENARIOS = {"close_range_kinect_v1": (0.5, 0.8), "close_range_azure_wfov": (0.25, 0.5)}
#: (scenario, body) -> (median bound m, found-share bound), for every seed of SEEDS: 5 cm (the
#: detector's aim) on the Kinect, whose field keeps head and shoulders whole; through the WFOV lens at
#: 25-50 cm the body overflows the round field and the trunk is read from what is left at its edge: 7 cm
#: for the upper body, 9 cm in full-body mode, whose hips and waist are placed below the head 12-20 cm
#: off. Found: at least 70 % (72 % through the lens in upper-body mode) of the key-points in view.
BOUNDS = {("close_range_kinect_v1", "upper"): (0.05, 0.70), ("close_range_kinect_v1", "full"): (0.05, 0.70),
          ("close_range_azure_wfov", "upper"): (0.07, 0.72), ("close_range_azure_wfov", "full"): (0.09, 0.70)}


def _report(text: str) -> None:
    print("\n" + text)


@pytest.fixture(scope="module")
def rendered():
    if _CMU_MISSING:
        pytest.skip(_CMU_MISSING)
    out = {}
    for name in SCENARIOS:
        sc = S.build_scenario(name)
        clip, res = simulate_in_memory(sc.motion, sc.config)
        tracked, report = undistort_clip(clip)
        out[name] = (sc, clip, res, tracked, report)
    return out


@needs_cmu
@pytest.mark.parametrize("name", tuple(SCENARIOS))
def test_close_range_scenario_reaches_the_sensor_minimum(rendered, name):
    sc, clip, res, tracked, _ = rendered[name]
    near, far = SCENARIOS[name]
    n = len(clip)
    assert n == sc.n_frames == 90
    fronts = []
    for i in (0, n - 1):
        d = clip.depth_m(i)
        body = d[(d > 0) & (d < far + 0.6)]
        fronts.append(float(np.percentile(body, 0.5)))
    _report(f"{name}: body front {fronts[0]:.3f} m (first frame) -> {fronts[1]:.3f} m (last)")
    # the front is placed by the head and chest (3 cm: the sensor's noise and the body's curvature);
    # through the WFOV lens the hands and belly, in view there, come up to 6 cm nearer at the start
    # (8 cm allowed)
    assert -(0.03 if tracked is clip else 0.08) < fronts[0] - far < 0.03
    assert abs(fronts[1] - near) < 0.03
    # at the end the body is cut by the image: the Kinect's 57 x 43 degrees see head and shoulders
    # only (cut at the bottom and a side); the WFOV lens's round field sees the trunk down to
    # the waist (cut at the bottom of the field)
    d = tracked.depth_m(n - 1)
    m = (d > 0) & (d < near + 0.6)
    sides = int(m[:, 0].any()) + int(m[:, -1].any()) + int(m[0].any()) + int(m[-1].any())
    if tracked is not clip:  # undistorted: the edge of the lens's field is the border
        valid = tracked.undistort_map.valid
        edge = valid & ~np.pad(valid, 1)[2:, 1:-1] | valid & ~np.pad(valid, 1)[:-2, 1:-1] \
            | valid & ~np.pad(valid, 1)[1:-1, 2:] | valid & ~np.pad(valid, 1)[1:-1, :-2]
        h, w = m.shape
        sides = sum(bool((m & edge)[sl].any()) for sl in (np.s_[:, : w // 4], np.s_[:, 3 * w // 4:],
                                                          np.s_[: h // 4], np.s_[3 * h // 4:]))
    assert sides >= (1 if tracked is not clip else 2), f"{name}: the body is cut on {sides} sides only"
    # the legs are never in view, the head and both shoulders always
    gv = res.keypoints_visible
    assert gv[:, [K["head"], K["left_shoulder"], K["right_shoulder"]]].mean() > 0.95
    assert not gv[:, [K["left_ankle"], K["right_ankle"]]].any()


def _detect(tracked, body: str, seed: int):
    det = KeypointDetector(tracked.intrinsics, DetectConfig(body=body))
    det._rng = np.random.default_rng(seed)
    frames = [det.process(tracked.depth_m(i), float(tracked.timestamps_s[i]), i) for i in range(len(tracked))]
    pts = np.stack([f.points_cam_m for f in frames])
    vis = np.stack([f.visible for f in frames])
    return frames, pts, vis


@needs_cmu
@pytest.mark.parametrize("body", ("upper", "full"))
@pytest.mark.parametrize("name", tuple(SCENARIOS))
def test_detector_at_close_range(rendered, name, body):
    sc, clip, res, tracked, _ = rendered[name]
    intr = tracked.intrinsics
    gt, gv = res.keypoints_cam_m, res.keypoints_visible
    names = UPPER_BODY_KEYPOINTS if body == "upper" else KEYPOINT_NAMES
    med_bound, found_bound = BOUNDS[(name, body)]
    gu = intr.fx * gt[..., 0] / gt[..., 2] + intr.cx
    gvv = intr.fy * gt[..., 1] / gt[..., 2] + intr.cy
    gt_out = (gu < -0.5) | (gu > intr.width - 0.5) | (gvv < -0.5) | (gvv > intr.height - 0.5)
    rows = []
    for seed in SEEDS:
        frames, pts, vis = _detect(tracked, body, seed)
        e = evaluate_keypoints(pts, gt, gv, names=names, visible=vis,
                               person_found=np.array([f.person_found for f in frames]))
        u = intr.fx * pts[..., 0] / pts[..., 2] + intr.cx
        v = intr.fy * pts[..., 1] / pts[..., 2] + intr.cy
        on_border = vis & ((u < BORDER_PX - 1) | (u > intr.width - BORDER_PX) | (v < BORDER_PX - 1)
                           | (v > intr.height - BORDER_PX))
        head_and_shoulder = vis[:, K["head"]] & (vis[:, K["left_shoulder"]] | vis[:, K["right_shoulder"]])
        rows.append((seed, e.median_m, e.detection_rate, int((vis & gt_out).sum()), int(on_border.sum()),
                     float(head_and_shoulder.mean())))
        assert e.frames_without_person == 0, f"seed {seed}: frames without a person"
        assert all(f.visible.any() for f in frames), f"seed {seed}: a frame with nothing observed"
        assert head_and_shoulder.mean() >= 0.9, f"seed {seed}: head and a shoulder on {head_and_shoulder.mean():.2f}"
        assert e.median_m <= med_bound, f"seed {seed}: median {100 * e.median_m:.1f} cm"
        assert e.detection_rate >= found_bound, f"seed {seed}: found {e.detection_rate:.2f}"
        assert not on_border.any(), f"seed {seed}: {on_border.sum()} observed key-points on the image border"
        if body == "full":
            legs = [K[n] for n in ("left_knee", "right_knee", "left_ankle", "right_ankle")]
            assert not (vis[:, legs] & gt_out[:, legs]).any(), f"seed {seed}: legs out of view reported observed"
    _report(f"{name} ({body}): seed, median cm, found, observed with the truth out of the image, on the border, "
            "head+shoulder share\n" + "\n".join(f"  {s}: {100 * m:.1f} {r:.2f} {o} {b} {h:.2f}"
                                                 for s, m, r, o, b, h in rows))
    # a key-point whose truth is out of the image is seldom reported as observed: a wrong template can
    # place the waist inside the image on a few frames; at most 5 per 90-frame run (10 in the WFOV's
    # full-body mode, where the waist is read below the head from a cut trunk)
    assert max(r[3] for r in rows) <= (10 if (name, body) == ("close_range_azure_wfov", "full") else 5)


_DENSE_DIVERGES = pytest.mark.xfail(
    strict=True, reason="lpicp and icp keep a pose on every frame but diverge as the "
    "Kinect v1 subject comes closer (model head 64 cm median off; fused 1.9 cm, features 2.7 cm)")


@needs_cmu
@pytest.mark.parametrize("method", ("fused", "features", pytest.param("lpicp", marks=_DENSE_DIVERGES),
                                    pytest.param("icp", marks=_DENSE_DIVERGES)))
def test_every_method_tracks_at_close_range(rendered, tmp_path, method):
    """``track_job`` (the ``depth-mocap track`` path: undistortion, detector, dense fit) reports a
    pose on every frame with every method, and the model's head stays near the truth."""
    from depth_mocap.core.pipeline import TrackConfig, track_job

    for name in SCENARIOS:
        sc = S.build_scenario(name)
        clip_dir = tmp_path / name
        S.write_scenario(sc, clip_dir)
        res = rendered[name][2]
        job = track_job(clip_dir, TrackConfig(method=method))
        try:
            while True:
                next(job)
        except StopIteration as stop:
            out = stop.value
        a = out.arrays
        valid = np.asarray(a["pose_valid"], bool)
        kp = np.asarray(a["keypoints_m"], dtype=np.float64)
        head = np.linalg.norm(kp[:, K["head"]] - res.keypoints_cam_m[:, K["head"]], axis=1)
        _report(f"{name} {method}: pose on {valid.mean():.2f} of the frames, model head median "
                f"{100 * np.nanmedian(head):.1f} cm, 90th percentile {100 * np.nanpercentile(head, 90):.1f} cm")
        assert valid.all(), f"{name} {method}: no pose on frames {np.flatnonzero(~valid).tolist()}"
        assert np.isfinite(kp[:, K["head"]]).all()
        assert np.nanmedian(head) < 0.10
