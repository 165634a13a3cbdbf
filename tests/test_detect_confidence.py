"""Observed key-point confidences that track the 3D error (core.detect.keypoint_output.evidence_factor).

The detector's confidence of an observed key-point is its source's confidence (how it was found,
``SOURCE_CONFIDENCE``) times this frame's evidence: segment-length consistency with the body
calibration and free space (a joint centre never floats in front of the measured surface). The
clip test ranks observed key-points by confidence and by 3D error (Spearman's rho; the more
negative, the better the confidence predicts the error) with and without the evidence (the
source-only confidence is rebuilt from the track's sources and template diagnostics) and checks
that the evidence ranks better; the bounds are stated beside each check.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.stats import spearmanr

from depth_mocap.core.clip import open_clip
from depth_mocap.core.evaluate import load_ground_truth
from depth_mocap.core.progress import drain
from depth_mocap.core.detect import DetectConfig, track_clip
from depth_mocap.core.detect.keypoint_output import SEGMENT_PARENT, SOURCE_CONFIDENCE, evidence_factor
from depth_mocap.core.sim import scenarios as S

SAMPLE = Path(__file__).resolve().parent.parent / "sample_depth" / "clip"
ARMS = [4, 5, 6, 7]      # elbows, wrists
LEGS = [10, 11, 12, 13]  # knees, ankles

from cmu_data import CMU_MISSING as _CMU_MISSING


def _standing_points():
    """(14, 3) a plausible front-facing pose 2.5 m away (camera metres) and its segment lengths."""
    P = np.array([[0, -0.7, 2.5], [0, 0, 2.5], [0.18, -0.45, 2.5], [-0.18, -0.45, 2.5],
                  [0.2, -0.17, 2.5], [-0.2, -0.17, 2.5], [0.21, 0.07, 2.5], [-0.21, 0.07, 2.5],
                  [0.1, 0.1, 2.5], [-0.1, 0.1, 2.5], [0.1, 0.5, 2.5], [-0.1, 0.5, 2.5],
                  [0.1, 0.9, 2.5], [-0.1, 0.9, 2.5]], dtype=np.float64)
    L = np.full(14, np.nan)
    has = SEGMENT_PARENT >= 0
    L[has] = np.linalg.norm(P[has] - P[SEGMENT_PARENT[has]], axis=1)
    return P, L


def _camera():
    fx = fy = 100.0
    return 160, 120, fx, fy, 80.0, 60.0


def _project_depth(P, surface_offset_m=0.05):
    """A depth image holding a surface disc 5 cm in front of every key-point (the body's skin)."""
    w, h, fx, fy, cx, cy = _camera()
    d = np.zeros((h, w), np.float32)
    u = np.rint(fx * P[:, 0] / P[:, 2] + cx).astype(int)
    v = np.rint(fy * P[:, 1] / P[:, 2] + cy).astype(int)
    for a, b, z in zip(u, v, P[:, 2]):
        d[max(0, b - 3):b + 4, max(0, a - 3):a + 4] = z - surface_offset_m
    return d


def test_consistent_pose_keeps_full_confidence():
    P, L = _standing_points()
    d = _project_depth(P)
    w, h, fx, fy, cx, cy = _camera()
    f = evidence_factor(P, np.ones(14, bool), L, d, fx, fy, cx, cy)
    assert f.shape == (14,)
    np.testing.assert_allclose(f, 1.0)


def test_point_in_free_space_and_wrong_length_lose_confidence():
    P, L = _standing_points()
    d = _project_depth(P)
    w, h, fx, fy, cx, cy = _camera()
    Q = P.copy()
    Q[6, 2] -= 0.4          # left wrist 40 cm in front of its surface (and its forearm too long)
    f = evidence_factor(Q, np.ones(14, bool), L, d, fx, fy, cx, cy)
    assert f[6] < 0.35 and np.all(f[np.arange(14) != 6] == 1.0)
    # a point behind the surface (occluded by something in front) is not punished
    Q = P.copy()
    Q[7, 2] += 0.03
    d2 = _project_depth(P)
    f = evidence_factor(Q, np.ones(14, bool), np.full(14, np.nan), d2, fx, fy, cx, cy)
    assert np.all(f == 1.0)
    # segment length alone: a 15 cm too long thigh lowers the knee
    Q = P.copy()
    Q[10, 1] += 0.15
    f = evidence_factor(Q, np.ones(14, bool), L, np.zeros_like(d), fx, fy, cx, cy)
    assert 0.25 <= f[10] < 0.6 and f[12] < 1.0 and f[11] == 1.0
    # unobserved and off-image points carry no evidence; the factor never drops below the floor
    obs = np.ones(14, bool)
    obs[4] = False
    Q = P.copy()
    Q[4] = np.nan
    Q[5, 0] = 50.0
    f = evidence_factor(Q, obs, np.full(14, np.nan), d, fx, fy, cx, cy)
    assert f[4] == 1.0 and f[5] == 1.0 and f.min() >= 0.25


def _ranks(clip_dir):
    """(rho with evidence, rho source-only) of arm and leg key-points, Spearman(conf, 3D error)."""
    gt = load_ground_truth(clip_dir)
    track = drain(track_clip(open_clip(clip_dir), DetectConfig()))
    P, V, C = track.points(), track.visible(), track.confidence()
    acc = np.array([bool(f.diagnostics.get("template_accepted", True)) for f in track.frames])
    C0 = np.array([[SOURCE_CONFIDENCE.get(s, 0.7) for s in f.source] for f in track.frames]) \
        * np.where(acc, 1.0, 0.6)[:, None]
    err = np.linalg.norm(P - gt.keypoints_cam_m, axis=2)
    out = {}
    for name, idx in (("arms", ARMS), ("legs", LEGS)):
        m = V[:, idx] & np.isfinite(err[:, idx])
        e = err[:, idx][m]
        assert np.all(C[:, idx][m] <= C0[:, idx][m] + 1e-12)   # evidence only lowers a confidence
        out[name] = (spearmanr(C[:, idx][m], e).correlation, spearmanr(C0[:, idx][m], e).correlation)
        print(f"{Path(clip_dir).name} {name}: rho(conf, error) {out[name][1]:+.3f} source-only -> "
              f"{out[name][0]:+.3f} with evidence ({int(m.sum())} observed)")
    return out


def test_sample_clip_confidence_ranks_errors_better():
    r = _ranks(SAMPLE)
    # the evidence must rank the errors better than the source alone (rank correlations lower by
    # 0.02 for the arms, 0.01 for the legs, where there is less to gain), and the arms' confidence
    # must order their errors strongly (rho under -0.74)
    assert r["arms"][0] < r["arms"][1] - 0.02
    assert r["arms"][0] < -0.74
    assert r["legs"][0] < r["legs"][1] - 0.01


@pytest.mark.skipif(_CMU_MISSING is not None, reason=str(_CMU_MISSING))
def test_arms_crossing_confidence_ranks_errors_better(tmp_path):
    S.write_scenario(S.build_scenario("arms_crossing_in_front"), tmp_path / "clip")
    r = _ranks(tmp_path / "clip")
    # crossed arms: the evidence must improve the arms' ranking by 0.03, and their confidence must
    # still order the errors (rho under -0.5) where the forearms join across the trunk
    # (limbs.BRIDGE_M) and the joined joints keep the confidence of their source
    assert r["arms"][0] < r["arms"][1] - 0.03
    assert r["arms"][0] < -0.50
