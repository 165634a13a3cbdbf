"""Accuracy of the three tracking methods on simulator clips (noise on): features (Ch. 3 + 4),
LP-ICP (Ch. 5) and the fusion (Ch. 6), model key-points against the ground truth. The thesis:
~9 cm for features, ~5 cm for LP-ICP, 7-8 cm fused; the issue aims at a fused median under 3 cm.
Figures are printed (``pytest -s``). The bounds: that aim pooled, a tenth more per clip, and a p90
within a limb's thickness (10 cm: a key-point that far off is still on its body part)."""
from __future__ import annotations

import numpy as np
import pytest

from depth_mocap.core.fit import DenseConfig, dense_track_clip
from depth_mocap.core.progress import drain
from depth_mocap.core.sim import BodyShape, SimulationConfig, simulate_in_memory
from depth_mocap.core.sim import scenarios as S

from cmu_data import CMU_MISSING as _CMU_MISSING

#: (name, camera, scale, body, take, first, last frame at 120 Hz): 2 s of motion after 1 s of T-pose
CASES = (
    ("swordplay medium kinect_v1/2", "kinect_v1", 0.5, BodyShape.from_height(1.75, 1.0), "02_07", 180, 420),
    ("punch short_slim kinect_v2", "kinect_v2", 1.0, BodyShape.from_height(1.55, 0.85), "02_05", 210, 450),
    ("swordplay tall_broad sr3000", "sr3000", 1.0, BodyShape.from_height(1.92, 1.3), "02_07", 300, 540),
)


@pytest.fixture(scope="module")
def results():
    if _CMU_MISSING:
        pytest.skip(_CMU_MISSING)
    from depth_mocap.core.detect import DetectConfig, track_clip
    from depth_mocap.core.human.solve import solve_keypoints

    out = {}
    for name, cam, scale, body, take, a, b in CASES:
        motion = S.cmu_window(take, a, b)
        cfg = SimulationConfig(camera=cam, scale=scale, subject=body, fps=30.0, tpose_hold_s=0.5, tpose_blend_s=0.5,
                               seed=1)
        clip, res = simulate_in_memory(motion, cfg)
        gt = res.keypoints_cam_m
        errs = {}
        track = drain(track_clip(clip, DetectConfig()))
        errs["features"] = drain(solve_keypoints(track)).keypoints_m - gt
        for method in ("lpicp", "fused"):
            errs[method] = drain(dense_track_clip(clip, DenseConfig(method=method))).solve.keypoints_m - gt
        out[name] = {m: np.linalg.norm(e, axis=2) for m, e in errs.items()}
    return out


def test_dense_methods_against_features_on_simulated_clips(results):
    lines = [f"{'clip':30s} " + " ".join(f"{m + ' med/p90 cm':>20s}" for m in ("features", "lpicp", "fused"))]
    for name, errs in results.items():
        cells = []
        for m in ("features", "lpicp", "fused"):
            e = errs[m]
            cells.append(f"{100 * np.nanmedian(e):9.1f} / {100 * np.nanpercentile(e, 90):5.1f}")
        lines.append(f"{name:30s} " + " ".join(f"{c:>20s}" for c in cells))
    print("\n" + "\n".join(lines))
    fused = np.concatenate([r["fused"].ravel() for r in results.values()])
    feats = np.concatenate([r["features"].ravel() for r in results.values()])
    # every method gives a pose in every frame after the first
    for r in results.values():
        assert np.isfinite(r["fused"][1:]).all() and np.isfinite(r["lpicp"][1:]).all()
    print(f"pooled: features {100 * np.nanmedian(feats):.2f} cm, fused {100 * np.nanmedian(fused):.2f} cm")
    # the fused median within the aim pooled, a tenth more on any one clip, and better than the
    # features alone (the fusion's reason to be); its p90 within a limb's thickness on every clip
    assert np.nanmedian(fused) < 0.03  # the aim
    assert np.nanmedian(fused) < np.nanmedian(feats)
    for name, r in results.items():
        assert np.nanmedian(r["fused"]) < 0.033, name
        assert np.nanpercentile(r["fused"], 90) < 0.10, name


PRESETS = (("sr3000", 1.0), ("kinect_v1", 0.5), ("kinect_v2", 1.0), ("azure_nfov", 1.0))
SHAPES = (("short_slim", 1.55, 0.85), ("medium", 1.75, 1.0), ("tall_broad", 1.92, 1.3))
MOTIONS = (("punch", "02_05", 210, 330), ("swordplay", "02_07", 180, 300))


def test_fused_over_the_camera_presets_and_body_shapes():
    """The default method on every camera preset with every body shape (1 s of motion after the
    T-pose; the motion alternates). Bounds: pooled median 2.5 cm, within the issue's aim of 3 cm, and
    no clip over 4 cm (the worst preset and body together, still within a limb's radius)."""
    if _CMU_MISSING:
        pytest.skip(_CMU_MISSING)
    rows, pooled = [], []
    for i, (cam, scale) in enumerate(PRESETS):
        for j, (shape, height, girth) in enumerate(SHAPES):
            motion_name, take, a, b = MOTIONS[(i + j) % len(MOTIONS)]
            cfg = SimulationConfig(camera=cam, scale=scale, subject=BodyShape.from_height(height, girth), fps=30.0,
                                   tpose_hold_s=0.5, tpose_blend_s=0.5, seed=0)
            clip, res = simulate_in_memory(S.cmu_window(take, a, b), cfg)
            r = drain(dense_track_clip(clip, DenseConfig(method="fused")))
            e = np.linalg.norm(r.solve.keypoints_m - res.keypoints_cam_m, axis=2)
            assert np.isfinite(e[1:]).all()
            rows.append((cam, shape, motion_name, float(np.median(e)), float(np.percentile(e, 90))))
            pooled.append(e.ravel())
    print("\n" + "\n".join(f"{c:10s} {s:10s} {m:9s} fused median {100 * md:.1f} cm, p90 {100 * p9:.1f} cm"
                           for c, s, m, md, p9 in rows))
    allp = np.concatenate(pooled)
    print(f"pooled: median {100 * np.median(allp):.2f} cm, p90 {100 * np.percentile(allp, 90):.2f} cm")
    assert np.median(allp) < 0.025
    assert max(r[3] for r in rows) < 0.04
