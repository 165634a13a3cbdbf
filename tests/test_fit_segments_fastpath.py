"""The recursive 2-means of ``core.fit.segments.segment_cloud`` gives the same segments as the
plain form it replaced (every level over the whole cloud, labels renumbered by ``np.unique``).

The fast form works at each level only on the points of the clusters split at the level before
(a cluster left whole keeps its points, so its moments, and is never split again). The plain
form is written out below as the reference and both run on random clouds; the labels and the
segment moments must be equal exactly (equal floats), so the speed-up cannot shift a result.
"""
from __future__ import annotations

import cv2
import numpy as np
import pytest

from depth_mocap.core.fit.segments import PersonCloud, _cluster_moments, segment_cloud


def _plain_labels(cloud: PersonCloud, max_extent_m: float, max_depth_std_m: float, min_points: int,
                  max_levels: int) -> tuple[np.ndarray, int, int]:
    """Reference: the recursion over every point at every level (labels, n, levels)."""
    f = cloud.points_m * np.array([1.0, 1.0, 3.0])
    lab = np.zeros(len(f), dtype=np.int64)
    n, level = 1, 0
    for level in range(1, max_levels + 1):
        cnt, mean, cov = _cluster_moments(f, lab, n)
        w, V = np.linalg.eigh(cov)
        major_sd = np.sqrt(np.maximum(w[:, 2], 0.0))
        zsd = np.sqrt(np.maximum(cov[:, 2, 2], 0.0)) / 3.0
        split = ((major_sd > max_extent_m) | (zsd > max_depth_std_m)) & (cnt >= 2 * min_points)
        if not split.any():
            break
        axis = V[:, :, 2]
        sel = split[lab]
        side = (np.einsum("nk,nk->n", f - mean[lab], axis[lab]) > 0).astype(np.int64)
        for _ in range(2):
            key = lab * 2 + side
            c2 = np.bincount(key, minlength=2 * n).astype(np.float64)
            m2 = np.stack([np.bincount(key, f[:, k], 2 * n) for k in range(3)], 1) / np.maximum(c2, 1.0)[:, None]
            d0 = ((f - m2[lab * 2]) ** 2).sum(1)
            d1 = ((f - m2[lab * 2 + 1]) ** 2).sum(1)
            both = (c2[lab * 2] > 0) & (c2[lab * 2 + 1] > 0)
            side = np.where(both, (d1 < d0).astype(np.int64), side)
        key = np.where(sel, lab * 2 + side, lab * 2)
        _, lab = np.unique(key, return_inverse=True)
        lab = lab.reshape(-1).astype(np.int64)
        n = int(lab.max()) + 1
    return lab, n, level


def _cloud(rng: np.random.Generator, h: int, w: int) -> PersonCloud:
    """Random blobs at several depths with noise (a body-like mix of surfaces and depth steps)."""
    mask = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 4.0) > 0.5
    z = 2.0 + 0.6 * cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 6.0) \
        + 0.01 * rng.standard_normal((h, w)).astype(np.float32)
    z += 0.3 * (cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 3.0) > 0.55)  # depth steps
    v, u = np.nonzero(mask)
    zz = z[v, u].astype(np.float64)
    pts = np.stack([(u - w / 2) / 280.0 * zz, (v - h / 2) / 280.0 * zz, zz], 1)
    return PersonCloud(pts, np.stack([v, u], 1), (h, w))


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("params", [dict(), dict(max_extent_m=0.03), dict(max_depth_std_m=0.008, max_levels=20),
                                    dict(min_points=2, max_levels=6)])
def test_segment_cloud_equals_the_plain_recursion(seed, params):
    rng = np.random.default_rng(seed)
    cloud = _cloud(rng, 90 + 10 * seed, 70 + 7 * seed)
    assert len(cloud) > 500
    kw = dict(max_extent_m=0.06, max_depth_std_m=0.02, min_points=6, max_levels=14)
    kw.update(params)
    seg = segment_cloud(cloud, **kw)
    lab, n, level = _plain_labels(cloud, **kw)
    assert seg.n == n and seg.levels == level and n > 10
    np.testing.assert_array_equal(seg.label, lab)
    cnt, mean, _ = _cluster_moments(cloud.points_m, lab, n)
    np.testing.assert_array_equal(seg.size, cnt.astype(np.int64))
    np.testing.assert_array_equal(seg.centre_m, mean)
