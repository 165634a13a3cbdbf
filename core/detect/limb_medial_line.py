"""A limb's medial line from its labelled pixels (the data of thesis Eq. 3.24 on the limb's own
pixels, :mod:`.limb_fit`): the pixels binned by their geodesic distance from the root, each bin's
robust mean surface point, pushed back along its viewing ray onto the limb's axis.

All arrays are on the working-grid crop of the subject (see :mod:`.grid`).
"""
from __future__ import annotations

import math

import numpy as np

from ..vecmath import row_norms
from .accel import compiled
from .robust import median3

__all__: list[str] = []


def _medial_bins(gv: np.ndarray, gu: np.ndarray, g: np.ndarray, P: np.ndarray, bw: float,
                 limb: np.ndarray | None = None, n_limbs: int = 1, pts: np.ndarray | None = None) -> list:
    """Geodesic bins of one or several limbs at once (the data of Eq. 3.24 on each limb's pixels).

    gv, gu, g: pixels and their geodesic distance (metres); limb: (n,) limb index 0..n_limbs-1 of
    each pixel (None: one limb); bw: bin width (m). A bin's point is the mean of its pixels within
    8 cm of the bin's median depth (no single pixel decides). Each limb's bins get their own range of
    bin numbers, so one stable sort and one bincount per coordinate serve all limbs with the numbers
    of one limb at a time (the same elements, summed in the same order). Returns per limb
    (nb, cnt, keep, means) with means (n_kept, 5) of x, y, z, u, v, or None when fewer than two bins
    hold inliers. pts: ``P[gv, gu]`` as float64 when the caller has it.
    """
    if pts is None:
        pts = P[gv, gu].astype(np.float64)
    b = (g / bw).astype(np.int64)
    if limb is None:
        nbs = np.array([int(b.max()) + 1])
        base = np.zeros(1, np.int64)
        bb = b
    else:
        mx = np.full(n_limbs, -1, np.int64)
        np.maximum.at(mx, limb, b)
        nbs = mx + 1
        base = np.zeros(n_limbs, np.int64)
        np.cumsum(nbs[:-1], out=base[1:])
        bb = b + base[limb]
    nb = int(nbs.sum())
    kern = compiled(_bin_sums_loop) if int(bb.min()) >= 0 else None
    if kern is not None:
        cnt, sums = kern(bb, pts, np.ascontiguousarray(gu, dtype=np.float64), np.ascontiguousarray(gv, dtype=np.float64),
                         nb)
    else:
        cnt, sums = _bin_sums(bb, pts, gu, gv, nb)
    # every bin's mean at once (an empty bin divided by 1: dropped below), the same quotients
    keep_all = cnt > 0
    means_all = sums / np.where(keep_all, cnt, 1.0)[:, None]
    out = []
    for k in range(len(nbs)):
        lo, hi = int(base[k]), int(base[k] + nbs[k])
        keep = keep_all[lo:hi]
        if hi <= lo or np.count_nonzero(keep) < 2:
            out.append(None)
            continue
        out.append((hi - lo, cnt[lo:hi], keep, means_all[lo:hi][keep]))
    return out


def _bin_sums(bb: np.ndarray, pts: np.ndarray, gu: np.ndarray, gv: np.ndarray, nb: int):
    """:func:`_medial_bins`' per-bin pixel counts (nb,) and sums (nb, 5) of x, y, z, u, v over each
    bin's inliers (within 8 cm of the bin's median depth: the lower middle of its sorted depths)."""
    # the pixels by bin, by depth within a bin: only each bin's run of sorted depths is used (its
    # middle value), which any such order gives; a sort by depth, then a stable (radix) sort of the
    # bin numbers as 16-bit integers, is several times faster than np.lexsort((z, bin))
    if nb <= 65536 and int(bb.min()) >= 0:
        order = np.argsort(pts[:, 2])
        order = order[np.argsort(bb[order].astype(np.uint16), kind="stable")]
        per_bin = np.bincount(bb, minlength=nb)
        ends = np.cumsum(per_bin)  # each bin's run in the sorted order
        starts = ends - per_bin
    else:
        order = np.lexsort((pts[:, 2], bb))
        bs = bb[order]
        starts = np.searchsorted(bs, np.arange(nb))
        ends = np.searchsorted(bs, np.arange(nb), side="right")
    cnt_all = ends - starts
    has = cnt_all > 0
    zmed = np.zeros(nb)
    zmed[has] = pts[order[(starts[has] + ends[has] - 1) // 2], 2]
    inl = np.abs(pts[:, 2] - zmed[bb]) < 0.08
    b_in = bb[inl]
    cnt = np.bincount(b_in, minlength=nb).astype(np.float64)
    sums = np.empty((nb, 5))  # per bin: x, y, z, u, v sums
    for i in range(3):
        sums[:, i] = np.bincount(b_in, weights=pts[:, i][inl], minlength=nb)
    sums[:, 3] = np.bincount(b_in, weights=gu[inl], minlength=nb)
    sums[:, 4] = np.bincount(b_in, weights=gv[inl], minlength=nb)
    return cnt, sums


def _bin_sums_loop(bb, pts, gu, gv, nb):
    """numba kernel of :func:`_bin_sums`: the bins' depths gathered and sorted bin by bin, then the
    inliers' counts and sums added in pixel order from 0 (as np.bincount adds its weights)."""
    n = bb.shape[0]
    per = np.zeros(nb, np.int64)
    for i in range(n):
        per[bb[i]] += 1
    start = np.zeros(nb + 1, np.int64)
    for b in range(nb):
        start[b + 1] = start[b] + per[b]
    fill = start[:nb].copy()
    zs = np.empty(n)
    for i in range(n):
        zs[fill[bb[i]]] = pts[i, 2]
        fill[bb[i]] += 1
    zmed = np.zeros(nb)
    for b in range(nb):
        if per[b] > 0:
            run = np.sort(zs[start[b]:start[b + 1]])
            zmed[b] = run[(per[b] - 1) // 2]
    cnt = np.zeros(nb)
    sums = np.zeros((nb, 5))
    for i in range(n):
        b = bb[i]
        if abs(pts[i, 2] - zmed[b]) < 0.08:
            cnt[b] += 1.0
            sums[b, 0] += pts[i, 0]
            sums[b, 1] += pts[i, 1]
            sums[b, 2] += pts[i, 2]
            sums[b, 3] += gu[i]
            sums[b, 4] += gv[i]
    return cnt, sums


def _axis_polyline(means: np.ndarray, bins: np.ndarray, bw: float, split_m: float,
                   radii_m: tuple[float, float]) -> tuple[np.ndarray, np.ndarray]:
    """The limb's axis polyline from its medial bins (:func:`fit_limb_geodesic`, Eq. 3.24 data):
    each bin's mean surface point (``means`` (n, 5), x, y, z first; ``bins`` their bin numbers of
    width ``bw`` m) pushed back along its viewing ray by ~pi/4 of the radius (the mean depth of a
    cylinder's visible half lies pi/4 r in front of its axis; the lower segment's radius beyond
    ``split_m`` along the limb), (n, 3); and which vertices are kept (n,) bool: not off the depth
    of both neighbours by 0.1 m or more (flying pixels, a crossing limb; all with fewer than three)."""
    kern = compiled(_axis_polyline_loop)
    if kern is not None:
        return kern(means, bins, bw, split_m, float(radii_m[0]), float(radii_m[1]))
    mean = means[:, :3]
    gm = (bins + 0.5) * bw
    r_axis = np.where(gm > split_m, float(radii_m[1]), float(radii_m[0]))
    ray = mean / row_norms(mean)[:, None]
    poly = mean + ray * (0.785 * r_axis)[:, None]
    if len(poly) < 3:
        return poly, np.ones(len(poly), bool)
    zp = poly[:, 2]
    return poly, np.abs(zp - median3(zp)) < 0.1


def _axis_polyline_loop(means, bins, bw, split_m, r0, r1):
    """numba kernel of :func:`_axis_polyline`: per vertex the same norm ((x^2 + y^2) + z^2, as
    row_norms), quotients, products and sums; the running median of three by np.minimum /
    np.maximum, as median3."""
    n = means.shape[0]
    poly = np.empty((n, 3))
    for i in range(n):
        off = 0.785 * (r1 if (bins[i] + 0.5) * bw > split_m else r0)
        x, y, z = means[i, 0], means[i, 1], means[i, 2]
        norm = math.sqrt((x * x + y * y) + z * z)
        poly[i, 0] = x + (x / norm) * off
        poly[i, 1] = y + (y / norm) * off
        poly[i, 2] = z + (z / norm) * off
    good = np.ones(n, np.bool_)
    if n >= 3:
        for i in range(n):
            prv, cur, nxt = poly[max(i - 1, 0), 2], poly[i, 2], poly[min(i + 1, n - 1), 2]
            med = np.maximum(np.minimum(prv, cur), np.minimum(np.maximum(prv, cur), nxt))
            good[i] = abs(cur - med) < 0.1
    return poly, good
