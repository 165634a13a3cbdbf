"""Depth-homogeneous segments and their adjacency graph (thesis Sec. 5.2.2, first step).

Starting from all of the subject's pixels, every cluster that is too large or not homogeneous in
depth is split in two by k-means with k = 2 (seeded by the cluster's principal axis), recursively,
until each leaf is small and flat enough. The recursion is run level by level over all clusters at
once (bincount reductions, batched 3x3 eigen-decompositions), so a frame costs a few milliseconds
whatever the number of leaves. Leaves form the segment set S; two segments are adjacent when their
pixels touch on the image grid, and the edge weight is ``w_e = exp(-alpha d_e)`` with ``d_e`` the
median depth difference across their common boundary (alpha = 20 / m in the thesis).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["PersonCloud", "Segments", "segment_cloud", "cloud_from_depth"]


@dataclass(frozen=True, eq=False)
class PersonCloud:
    """The subject's depth points of one frame.

    points_m: (N, 3) OpenCV camera frame, metres; pixel: (N, 2) int (row, column) on an image grid
    of ``shape`` (h, w) (any resolution; neighbouring grid pixels are adjacent).
    """

    points_m: np.ndarray
    pixel: np.ndarray
    shape: tuple[int, int]

    def __post_init__(self) -> None:
        p = np.asarray(self.points_m, dtype=np.float64)
        px = np.asarray(self.pixel, dtype=np.int64)
        if p.ndim != 2 or p.shape[1] != 3 or px.shape != (len(p), 2):
            raise ConfigError(f"a person cloud needs points (N, 3) and pixels (N, 2), got {p.shape} and {px.shape}")
        if not np.all(np.isfinite(p)):
            raise ConfigError("person cloud points must be finite")
        h, w = (int(x) for x in self.shape)
        if len(px) and (px.min() < 0 or px[:, 0].max() >= h or px[:, 1].max() >= w):
            raise ConfigError(f"person cloud pixels fall outside the {h}x{w} grid")
        object.__setattr__(self, "points_m", p)
        object.__setattr__(self, "pixel", px)
        object.__setattr__(self, "shape", (h, w))

    def __len__(self) -> int:
        return len(self.points_m)


def cloud_from_depth(depth_m: np.ndarray, intrinsics, mask: np.ndarray | None = None, stride: int = 1) -> PersonCloud:
    """The points of a (H, W) depth image (metres, 0 = none) inside ``mask`` (default: every valid
    pixel), on every ``stride``-th pixel, as a :class:`PersonCloud` on the strided grid."""
    z = np.asarray(depth_m, dtype=np.float64)
    if z.shape != (intrinsics.height, intrinsics.width):
        raise ConfigError(f"depth {z.shape} does not match the {intrinsics.width}x{intrinsics.height} camera")
    ok = np.isfinite(z) & (z > 0)
    if mask is not None:
        ok &= np.asarray(mask, dtype=bool)
    s = max(1, int(stride))
    ok[:, :] &= (np.arange(z.shape[0])[:, None] % s == 0) & (np.arange(z.shape[1])[None, :] % s == 0)
    v, u = np.nonzero(ok)
    zz = z[v, u]
    pts = np.stack([(u - intrinsics.cx) / intrinsics.fx * zz, (v - intrinsics.cy) / intrinsics.fy * zz, zz], 1)
    return PersonCloud(pts, np.stack([v // s, u // s], 1), ((z.shape[0] + s - 1) // s, (z.shape[1] + s - 1) // s))


@dataclass(frozen=True, eq=False)
class Segments:
    """Leaves of the recursive 2-means and their graph.

    label: (N,) segment of each point; n: number of segments; centre_m: (n, 3) mean point;
    size: (n,) points per segment; edges: (E, 2) adjacent segment pairs (i < j); edge_depth_m: (E,)
    d_e; edge_weight: (E,) w_e = exp(-alpha d_e); levels: recursion depth used.
    """

    label: np.ndarray
    n: int
    centre_m: np.ndarray
    size: np.ndarray
    edges: np.ndarray
    edge_depth_m: np.ndarray
    edge_weight: np.ndarray
    levels: int


def _cluster_moments(p: np.ndarray, lab: np.ndarray, n: int):
    cnt = np.bincount(lab, minlength=n).astype(np.float64)
    safe = np.maximum(cnt, 1.0)
    mean = np.stack([np.bincount(lab, p[:, k], n) for k in range(3)], 1) / safe[:, None]
    d = p - mean[lab]
    cov = np.empty((n, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(lab, d[:, a] * d[:, b], n) / safe
    return cnt, mean, cov


def segment_cloud(cloud: PersonCloud, max_extent_m: float = 0.06, max_depth_std_m: float = 0.02,
                  min_points: int = 6, alpha_per_m: float = 20.0, max_levels: int = 14) -> Segments:
    """Recursive 2-means segmentation of ``cloud`` and its adjacency graph (Sec. 5.2.2).

    A cluster is split while its spatial standard deviation along its principal axis exceeds
    ``max_extent_m`` or its depth standard deviation exceeds ``max_depth_std_m`` (and it holds at
    least ``2 * min_points`` points). Depth is weighted 3x in the clustering so that splits follow
    depth discontinuities (an arm in front of the chest) before image distance.
    """
    for name, v in (("max_extent_m", max_extent_m), ("max_depth_std_m", max_depth_std_m),
                    ("alpha_per_m", alpha_per_m)):
        if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
            raise ConfigError(f"segment_cloud: {name} must be a positive number, got {v!r}")
    N = len(cloud)
    if N == 0:
        z = np.zeros(0)
        return Segments(np.zeros(0, np.int64), 0, np.zeros((0, 3)), np.zeros(0, np.int64), np.zeros((0, 2), np.int64),
                        z, z, 0)
    p = cloud.points_m
    f = p * np.array([1.0, 1.0, 3.0])          # feature space: depth weighted
    lab = np.zeros(N, dtype=np.int64)
    n = 1
    level = 0
    # a cluster that is not split at one level has the same points, so the same moments, at every
    # later level: it is final. Each level works only on the points of the clusters split at the
    # level before (the sums over a cluster's points run in the same order, so the numbers are the
    # same as over the whole cloud); the new labels are the ranks of ``2 lab + side`` (np.unique's
    # numbering) over every point.
    active = np.ones(1, bool)
    for level in range(1, max_levels + 1):
        ia = np.flatnonzero(active[lab])
        fa, la = f[ia], lab[ia]
        cnt, mean, cov = _cluster_moments(fa, la, n)                   # zero for the final clusters
        w, V = np.linalg.eigh(cov)                                      # ascending eigenvalues
        major_sd = np.sqrt(np.maximum(w[:, 2], 0.0))
        zsd = np.sqrt(np.maximum(cov[:, 2, 2], 0.0)) / 3.0
        split = ((major_sd > max_extent_m) | (zsd > max_depth_std_m)) & (cnt >= 2 * min_points)
        if not split.any():
            break
        axis = V[:, :, 2]
        isp = ia[split[la]]                                             # points of the split clusters
        fs, ls = f[isp], lab[isp]
        side = (np.einsum("nk,nk->n", fs - mean[ls], axis[ls]) > 0).astype(np.int64)
        # two Lloyd iterations of 2-means inside every split cluster
        for _ in range(2):
            key = ls * 2 + side
            c2 = np.bincount(key, minlength=2 * n).astype(np.float64)
            m2 = np.stack([np.bincount(key, fs[:, k], 2 * n) for k in range(3)], 1) / np.maximum(c2, 1.0)[:, None]
            d0 = ((fs - m2[ls * 2]) ** 2).sum(1)
            d1 = ((fs - m2[ls * 2 + 1]) ** 2).sum(1)
            both = (c2[ls * 2] > 0) & (c2[ls * 2 + 1] > 0)
            side = np.where(both, (d1 < d0).astype(np.int64), side)
        key = lab * 2
        key[isp] += side
        present = np.zeros(2 * n, bool)
        present[key] = True
        rank = np.cumsum(present) - 1
        lab = rank[key]
        n = int(rank[-1]) + 1
        active = np.zeros(n, bool)
        kids = np.flatnonzero(split)
        for half in (0, 1):
            k = 2 * kids + half
            active[rank[k[present[k]]]] = True
    cnt, mean, _ = _cluster_moments(p, lab, n)
    # adjacency on the image grid: 4-neighbours with different segments
    h, w = cloud.shape
    img = np.full((h, w), -1, dtype=np.int64)
    zimg = np.zeros((h, w))
    img[cloud.pixel[:, 0], cloud.pixel[:, 1]] = lab
    zimg[cloud.pixel[:, 0], cloud.pixel[:, 1]] = p[:, 2]
    pairs, dz = [], []
    for a, b, za, zb in ((img[:, :-1], img[:, 1:], zimg[:, :-1], zimg[:, 1:]),
                         (img[:-1, :], img[1:, :], zimg[:-1, :], zimg[1:, :]),
                         (img[:-1, :-1], img[1:, 1:], zimg[:-1, :-1], zimg[1:, 1:]),
                         (img[:-1, 1:], img[1:, :-1], zimg[:-1, 1:], zimg[1:, :-1])):
        m = (a >= 0) & (b >= 0) & (a != b)
        pairs.append(np.stack([np.minimum(a[m], b[m]), np.maximum(a[m], b[m])], 1))
        dz.append(np.abs(za[m] - zb[m]))
    pr = np.concatenate(pairs) if pairs else np.zeros((0, 2), np.int64)
    dzz = np.concatenate(dz) if dz else np.zeros(0)
    if len(pr):
        key = pr[:, 0] * n + pr[:, 1]
        order = np.argsort(key, kind="stable")
        key, dzz = key[order], dzz[order]
        uk, start = np.unique(key, return_index=True)
        # median depth step over each boundary (sorted within each run)
        ends = np.append(start[1:], len(key))
        run = np.repeat(np.arange(len(uk)), ends - start)
        o2 = np.lexsort((dzz, run))
        dzs = dzz[o2]
        med = dzs[(start + ends - 1) // 2]
        edges = np.stack([uk // n, uk % n], 1)
    else:
        edges, med = np.zeros((0, 2), np.int64), np.zeros(0)
    return Segments(lab, n, mean, cnt.astype(np.int64), edges, med, np.exp(-alpha_per_m * med), level)
