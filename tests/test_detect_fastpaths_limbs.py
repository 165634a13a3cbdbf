"""The limb stage's fast paths give the same numbers as the plain forms they replace (issue 3 speed).

Like ``test_detect_fastpaths.py``: each test compares one fast path with a direct reference kept
here, exactly, on random input.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from depth_mocap.core.camera import Intrinsics
from depth_mocap.core.detect.accel import BACKENDS, use_backend
from depth_mocap.core.detect.grid import WorkGrid
from depth_mocap.core.detect.limbs import TrunkModel, depth_slices
from depth_mocap.core.vecmath import cross as _cross3


def _sweep_slices(z, mask, region, model, min_front_m, step_m, max_blob_px):
    """Depth slicing as the thesis describes it: the plane moves back level by level and stops at
    the first level where a blob grows over ``max_blob_px``."""
    vs, us = np.nonzero(region & mask & (z > 0))
    out = np.zeros(mask.shape, bool)
    if vs.size == 0:
        return out, math.inf
    front = model.depth(us.astype(np.float64), vs.astype(np.float64)) - z[vs, us]
    if not np.any(front > min_front_m):
        return out, math.inf
    levels = np.arange(min(0.6, float(front.max())), min_front_m - 1e-9, -step_m)
    if levels.size == 0 or levels[-1] > min_front_m + 1e-9:
        levels = np.r_[levels, min_front_m]
    reached, kept = math.inf, None
    front_img = np.full(mask.shape, -np.inf)
    front_img[vs, us] = front
    for lev in levels:
        img = front_img > lev
        if not img.any():
            continue
        n, _, st, _ = cv2.connectedComponentsWithStats(img.view(np.uint8), connectivity=8)
        if n > 1 and st[1:, cv2.CC_STAT_AREA].max() > max_blob_px:
            break
        kept, reached = img, float(lev)
    return (out if kept is None else kept), reached


def test_depth_slicing_by_bisection_equals_the_level_by_level_sweep():
    rng = np.random.default_rng(3)
    n_cut = 0
    for trial in range(400):
        h, w = int(rng.integers(20, 70)), int(rng.integers(20, 70))
        model = TrunkModel(np.array([3.0, rng.normal(0, 2e-3), rng.normal(0, 2e-3), 0.0]),
                           np.array([w / 2, h / 2]), np.array([1.0, 0.0]), 0.01, 100)
        vv, uu = np.mgrid[0:h, 0:w]
        trunk = model.depth(uu.astype(float), vv.astype(float))
        z = (trunk + rng.normal(0, 0.01, (h, w))).astype(np.float32)
        for _ in range(int(rng.integers(0, 4))):  # blobs in front of the trunk (arms, hands)
            cu, cv_, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(2, 12)
            blob = (uu - cu) ** 2 + (vv - cv_) ** 2 < r * r
            z[blob] -= np.float32(rng.uniform(0.02, 0.5))
        z[rng.random((h, w)) < 0.05] = 0  # holes
        mask = z > 0
        region = rng.random((h, w)) < 0.97
        max_blob = float(rng.uniform(5, 400))
        step = float(rng.choice([0.01, 0.03, 0.05]))
        a = depth_slices(z, mask, region, model, 0.03, step, max_blob)
        b = _sweep_slices(z, mask, region, model, 0.03, step, max_blob)
        assert np.array_equal(a[0], b[0]) and (a[1] == b[1] or (math.isinf(a[1]) and math.isinf(b[1]))), trial
        n_cut += bool(b[0].any()) and b[1] > 0.03
    assert n_cut > 20  # the search stopped before the last level in many trials, not only at the ends


def test_cross3_equals_np_cross():
    rng = np.random.default_rng(0)
    for _ in range(2000):
        a, b = rng.normal(size=3), rng.normal(size=3)
        assert np.array_equal(_cross3(a, b), np.cross(a, b))


def test_projection_of_a_few_points_equals_the_array_form():
    intr = Intrinsics(320, 240, 285.6, 285.1, 159.3, 119.7)
    g = WorkGrid.build(np.full((240, 320), 2.0, np.float32), intr, 2)
    rng = np.random.default_rng(1)
    for n in range(1, 12):
        for _ in range(100):
            p = rng.normal(size=(n, 3))
            p[:, 2] += rng.choice([-1.0, 2.0], size=n)
            if rng.random() < 0.2:
                p[int(rng.integers(0, n)), int(rng.integers(0, 3))] = np.nan
            z = p[:, 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                ref = np.stack((np.where(z > 0, g.intr.fx * p[:, 0] / z + g.intr.cx, np.nan),
                                np.where(z > 0, g.intr.fy * p[:, 1] / z + g.intr.cy, np.nan)), axis=-1)
            out = g.project(p)
            assert out.shape == (n, 2) and np.array_equal(out, ref, equal_nan=True)


def _capsule_distance_pixel_major(u, v, pts, radii):
    """The (n, S) form the segment-major capsule distance replaces (an earlier fast path)."""
    pts = np.asarray(pts, dtype=np.float64)
    a = pts[:-1]
    ab = pts[1:] - a
    ab0, ab1 = ab[:, 0], ab[:, 1]
    L2 = ab0 * ab0 + ab1 * ab1
    short = L2 < 1e-9
    uu, vv = u[:, None], v[:, None]
    t = (uu - a[:, 0]) * ab0
    t += (vv - a[:, 1]) * ab1
    t /= np.where(short, 1.0, L2)
    np.clip(t, 0.0, 1.0, out=t)
    t[:, short] = 0.0
    ex = uu - (a[:, 0] + t * ab0)
    ey = vv - (a[:, 1] + t * ab1)
    ex *= ex
    ey *= ey
    ex += ey
    d = np.sqrt(ex, out=ex)
    d -= np.asarray(radii, np.float64)
    return np.maximum(d.min(axis=1), 0.0)


@pytest.mark.parametrize("backend", BACKENDS)
def test_capsule_distance_segment_major_equals_the_pixel_major_form_exactly(backend):
    from depth_mocap.core.detect.limbs import capsule_distance

    rng = np.random.default_rng(11)
    for k in range(300):
        n = int(rng.integers(1, 3000))
        u, v = rng.uniform(-5, 80, n), rng.uniform(-5, 80, n)
        pts = rng.uniform(0, 70, (int(rng.integers(2, 6)), 2))
        if k % 7 == 0 and len(pts) > 2:
            pts[2] = pts[1]  # a zero-length segment
        radii = rng.uniform(0.5, 6, len(pts) - 1)
        with use_backend(backend):
            got = capsule_distance(u, v, pts, radii)
        assert np.array_equal(got, _capsule_distance_pixel_major(u, v, pts, radii))


def test_capsule_distances_of_several_chains_are_the_same_in_both_backends():
    """Several chains at once (the labeling's four limbs), zero-length segments, and a chain with a
    NaN vertex (NaN where it decides, as np.minimum gives)."""
    from depth_mocap.core.detect.limbs import capsule_distances

    rng = np.random.default_rng(21)
    n_nan = 0
    for k in range(200):
        n = int(rng.integers(1, 2000))
        u, v = rng.uniform(-5, 80, n), rng.uniform(-5, 80, n)
        chains = []
        for c in range(int(rng.integers(1, 5))):
            pts = rng.uniform(0, 70, (int(rng.integers(2, 5)), 2))
            if k % 5 == c:
                pts[int(rng.integers(0, len(pts)))] = pts[0] if rng.random() < 0.5 else np.nan
            chains.append((pts, rng.uniform(0.5, 6, len(pts) - 1)))
        out = {}
        for b in BACKENDS:
            with use_backend(b):
                out[b] = capsule_distances(u, v, chains)
        for x, y in zip(out["numba"], out["numpy"]):
            assert np.array_equal(x, y, equal_nan=True), k
            n_nan += int(np.isnan(y).any())
    assert n_nan > 5


def _limb_sources_image(limb_mask, P, root_uv, has_depth):
    """limb_sources as it was: on the full (h, w) images, the form the pixel lists replace."""
    from depth_mocap.core.detect.robust import median

    vs, us = np.nonzero(limb_mask & has_depth)
    if vs.size < 4:
        return None
    zl = P[vs, us, 2].astype(np.float64)
    dd = (us - root_uv[0]) ** 2 + (vs - root_uv[1]) ** 2
    near_root = dd <= np.partition(dd, int(0.15 * (dd.size - 1)))[int(0.15 * (dd.size - 1))] + 1.0
    z_ref = float(median(zl[near_root]))
    okz = np.abs(zl - z_ref) < 0.15
    if not okz.any():
        return None
    dmin = float(dd[okz].min())
    close = okz & (dd <= (math.sqrt(dmin) + 1.5) ** 2)
    src = np.zeros(limb_mask.shape, bool)
    src[vs[close], us[close]] = True
    return src


def _limb_sources_image_3d(limb_mask, P, root_cam, grid_px_m, has_depth, image_src):
    """The arms' start pixels on the full (h, w) images: those nearest to the root joint in 3D when
    the image start ``image_src`` ((h, w) bool or None) lies SOURCE_SWITCH_M farther from it."""
    from depth_mocap.core.detect.limb_start_pixels import SOURCE_MIN_PX, SOURCE_SWITCH_M
    from depth_mocap.core.detect.robust import median
    from depth_mocap.core.vecmath import row_norms

    vs, us = np.nonzero(limb_mask & has_depth)
    if vs.size < 4:
        return image_src
    pts = P[vs, us].astype(np.float64)
    dd = row_norms(pts - root_cam[None, :])
    near_root = dd <= np.partition(dd, int(0.15 * (dd.size - 1)))[int(0.15 * (dd.size - 1))] + grid_px_m
    z_ref = float(median(pts[near_root, 2]))
    okz = np.abs(pts[:, 2] - z_ref) < 0.15
    if not okz.any():
        return image_src
    lim = float(dd[okz].min()) + 1.5 * grid_px_m
    if okz.sum() >= SOURCE_MIN_PX:
        lim = max(lim, float(np.sort(dd[okz])[SOURCE_MIN_PX - 1]))
    close = okz & (dd <= lim)
    if image_src is not None:
        d_img = float(median(row_norms(P[image_src].astype(np.float64) - root_cam[None, :])))
        if d_img <= float(dd[close].min()) + SOURCE_SWITCH_M:
            return image_src
    src = np.zeros(limb_mask.shape, bool)
    src[vs[close], us[close]] = True
    return src


def _fit_limbs_one_at_a_time(masks, P, roots, lengths, radii, grid_px_m, depth_jump_m, end_lengths, barrier):
    """fit_limbs as it was: each limb's start pixels from full-crop images (a nonzero per limb), the
    geodesic distance by geodesic_distance on the label image, and the geodesic bins of each limb
    computed in its own fit."""
    from depth_mocap.core.detect.limb_fit import SOURCES_3D, fit_limb_geodesic
    from depth_mocap.core.detect.skeleton import geodesic_distance

    limb_sources = _limb_sources_image

    lab = np.zeros(P.shape[:2], np.int32)
    src = np.zeros(P.shape[:2], bool)
    names = [k for k in masks if masks[k].any() and np.all(np.isfinite(roots[k][1]))]
    has_depth = P[..., 2] > 0
    for i, k in enumerate(names):
        sk = limb_sources(masks[k], P, roots[k][0], has_depth)
        if k in SOURCES_3D:
            sk = _limb_sources_image_3d(masks[k], P, roots[k][1], grid_px_m, has_depth, sk)
        if sk is None:
            continue
        lab[masks[k] & has_depth] = i + 1
        src |= sk
    out = {k: None for k in masks}
    if not src.any():
        return out
    gv, gu, g = geodesic_distance(lab > 0, src, P, max_step_m=depth_jump_m, labels=lab)
    lv = lab[gv, gu]
    for i, k in enumerate(names):
        sel = (lv == i + 1) & np.isfinite(g)
        if np.count_nonzero(sel) < 4:
            continue
        out[k] = fit_limb_geodesic(gv[sel], gu[sel], g[sel], P, roots[k][1], lengths[k], radii[k], grid_px_m,
                                   end_lengths.get(k), barrier)
    return out


def test_fit_limbs_binning_all_limbs_at_once_equals_one_limb_at_a_time():
    from depth_mocap.core.detect.limbs import LIMBS, fit_limbs

    rng = np.random.default_rng(12)
    n_fits = 0
    for trial in range(60):
        h, w = int(rng.integers(40, 90)), int(rng.integers(40, 90))
        vv, uu = np.mgrid[0:h, 0:w].astype(np.float64)
        px_m = float(rng.uniform(0.01, 0.03))
        z = 2.5 + rng.normal(0, 0.01, (h, w)) + 0.002 * uu
        masks, roots = {}, {}
        taken = np.zeros((h, w), bool)
        for k in LIMBS:  # a thick random stroke per limb, disjoint from the others
            a = rng.uniform([0, 0], [w, h])
            b = a + rng.uniform(-40, 40, 2)
            d = b - a
            t = np.clip(((uu - a[0]) * d[0] + (vv - a[1]) * d[1]) / max(d @ d, 1e-9), 0, 1)
            m = np.hypot(uu - a[0] - t * d[0], vv - a[1] - t * d[1]) < rng.uniform(1.5, 4)
            m &= ~taken
            taken |= m
            z[m] -= rng.uniform(0.0, 0.3)
            masks[k] = m if rng.random() > 0.1 else np.zeros((h, w), bool)
            roots[k] = (a, np.array([(a[0] - w / 2) * px_m, (a[1] - h / 2) * px_m, 2.4]))
        z[rng.random((h, w)) < 0.03] = 0  # holes
        P = np.dstack(((uu - w / 2) * px_m * z, (vv - h / 2) * px_m * z, z)).astype(np.float32)
        P[z == 0] = 0
        rng2 = np.random.default_rng(100 + trial)
        for k in LIMBS:  # now and then a limb of 1-3 pixels: no start pixels, no part of the graph
            if rng2.random() < 0.15:
                mv, mu = np.nonzero(masks[k])
                n_keep = int(rng2.integers(1, 4))
                masks[k] = np.zeros((h, w), bool)
                masks[k][mv[:n_keep], mu[:n_keep]] = True
        lengths = {k: (0.3, 0.25) for k in LIMBS}
        radii = {k: (0.05, 0.04) for k in LIMBS}
        ends = {"left_arm": 0.15, "right_arm": 0.15}
        barrier = rng.random((h, w)) < 0.02
        got = fit_limbs(masks, P, roots, lengths, radii, px_m, 0.12, ends, barrier)
        want = _fit_limbs_one_at_a_time(masks, P, roots, lengths, radii, px_m, 0.12, ends, barrier)
        for k in LIMBS:
            assert (got[k] is None) == (want[k] is None)
            if got[k] is None:
                continue
            n_fits += 1
            for f in ("joints", "tip", "found", "polyline", "polyline_uv", "reliable"):
                assert np.array_equal(getattr(got[k], f), getattr(want[k], f), equal_nan=f != "found" and f != "reliable")
            assert (got[k].reach_m, got[k].n_px, got[k].coverage, got[k].bend, got[k].notes) == \
                (want[k].reach_m, want[k].n_px, want[k].coverage, want[k].bend, want[k].notes)
    assert n_fits > 100


@pytest.mark.parametrize("backend", BACKENDS)
def test_limb_sources_on_pixel_lists_equal_the_image_form(backend):
    from depth_mocap.core.detect.limbs import limb_sources

    rng = np.random.default_rng(14)
    n_found = 0
    for trial in range(300):
        h, w = int(rng.integers(5, 50)), int(rng.integers(5, 50))
        m = rng.random((h, w)) < rng.uniform(0.01, 0.8)
        z = (2 + rng.normal(0, 0.1, (h, w))).astype(np.float32)
        z[rng.random((h, w)) < 0.1] = 0
        P = np.dstack((rng.normal(0, 1, (h, w)), rng.normal(0, 1, (h, w)), z)).astype(np.float32)
        root = rng.uniform([-5, -5], [w + 5, h + 5])
        with use_backend(backend):
            got = limb_sources(m, P, root)
        want = _limb_sources_image(m, P, root, P[..., 2] > 0)
        assert (got is None) == (want is None)
        if got is not None:
            n_found += 1
            assert np.array_equal(got, want)
    assert n_found > 100


def test_limb_start_pixels_are_the_same_in_both_backends():
    """The image start (_source_index) and the 3D start (_source_index_3d) of random limbs: depths
    in one or two layers (the median's depth test keeps one), ties in the distances, even and odd
    counts near the root, fewer and more than SOURCE_MIN_PX candidates."""
    from depth_mocap.core.detect.limb_start_pixels import _source_index, _source_index_3d

    rng = np.random.default_rng(24)
    n_some = n_none = 0
    for trial in range(1500):
        n = int(rng.integers(1, 400))
        us, vs = rng.integers(0, 60, n), rng.integers(0, 60, n)
        zl = 2 + rng.normal(0, 0.05, n) + np.where(rng.random(n) < 0.3, rng.uniform(-0.5, 0.5), 0.0)
        if trial % 6 == 0:
            zl = np.round(zl, 1)
        root = rng.uniform(-5, 65, 2)
        dd = np.round(rng.uniform(0, 0.6, n), 2 if trial % 3 == 0 else 6)
        g = float(rng.uniform(0.01, 0.04))
        out = {}
        for b in BACKENDS:
            with use_backend(b):
                out[b] = (_source_index(us, vs, zl, root), _source_index_3d(dd, zl, g))
        for x, y in zip(out["numba"], out["numpy"]):
            assert (x is None) == (y is None), trial
            if y is not None:
                assert x.dtype == y.dtype and np.array_equal(x, y), trial
                n_some += 1
            else:
                n_none += 1
    assert n_some > 2000 and n_none > 10  # both outcomes, a start found and none, are compared many times


def _geodesic_seeds_image(region, seed_ok, root_uv, side, px_per_m):
    """The legs' geodesic seeds on full (h, w) images, the form the pixel-list one replaces."""
    ok = region & seed_ok & (side > 0.02 * px_per_m)
    vs, us = np.nonzero(ok)
    out = np.zeros(region.shape, bool)
    if vs.size == 0:
        return out
    dd = np.hypot(us - root_uv[0], vs - root_uv[1])
    dmin = float(dd.min())
    if dmin > 0.35 * px_per_m:
        return out
    near = dd <= dmin + 0.05 * px_per_m
    out[vs[near], us[near]] = True
    return out


def test_geodesic_seeds_and_split_on_pixel_lists_equal_the_image_forms():
    from depth_mocap.core.detect.limb_labels import _geodesic_split_px, _seed_index, geodesic_split

    rng = np.random.default_rng(13)
    n_seeded = 0
    for trial in range(150):
        h, w = int(rng.integers(10, 60)), int(rng.integers(10, 60))
        region = rng.random((h, w)) < rng.uniform(0.2, 0.9)
        seed_ok = rng.random((h, w)) < 0.8
        vv, uu = np.mgrid[0:h, 0:w]
        px_per_m = float(rng.uniform(20, 120))
        P = np.dstack((uu / px_per_m, vv / px_per_m, 2 + rng.normal(0, 0.02, (h, w)))).astype(np.float32)
        vs, us = np.nonzero(region)
        seeds_img, seeds_idx = {}, {}
        for k in ("left_leg", "right_leg"):
            root = rng.uniform([-5, -5], [w + 5, h + 5])
            side = (uu - rng.uniform(0, w)) * rng.choice([-1.0, 1.0])
            seeds_img[k] = _geodesic_seeds_image(region, seed_ok, root, side, px_per_m)
            seeds_idx[k] = _seed_index(us, vs, seed_ok[vs, us], side[vs, us], root, px_per_m)
            assert np.array_equal(np.nonzero(seeds_img[k][vs, us])[0], seeds_idx[k])
            n_seeded += seeds_idx[k].size > 0
        if vs.size:
            _, _, want = geodesic_split(region, P, seeds_img, 0.05)
            got = _geodesic_split_px(vs, us, region.shape, P, seeds_idx, 0.05)
            for k in want:
                assert np.array_equal(got[k], want[k])
    assert n_seeded > 50


def _point_at_distance_numpy(poly, centre, dist, start, d):
    """_point_at_distance as it was: numpy scalars and np.clip."""
    idx = np.nonzero(d[start:] >= dist)[0]
    if idx.size == 0:
        return None, -1
    j = start + int(idx[0])
    if j == 0:
        return poly[0].copy(), 0
    d0, d1 = d[j - 1], d[j]
    t = 0.0 if d1 - d0 < 1e-9 else float(np.clip((dist - d0) / (d1 - d0), 0.0, 1.0))
    return poly[j - 1] + t * (poly[j] - poly[j - 1]), j


def test_point_at_distance_on_python_floats_equals_the_numpy_scalar_form():
    from depth_mocap.core.detect.limb_joints import _point_at_distance
    from depth_mocap.core.vecmath import row_norms

    rng = np.random.default_rng(15)
    n_hit = 0
    for trial in range(2000):
        n = int(rng.integers(1, 40))
        poly = np.cumsum(rng.normal(0, 0.03, (n, 3)), axis=0) + rng.normal(0, 0.5, 3)
        if n > 2 and trial % 5 == 0:
            poly[1] = poly[0]  # a repeated vertex: equal distances
        centre = rng.normal(0, 0.5, 3)
        d = row_norms(poly - centre[None])
        dist = float(rng.uniform(0, 1.0)) if trial % 3 else float(d[int(rng.integers(0, n))])
        start = int(rng.integers(0, n + 1))
        got, gj = _point_at_distance(poly, centre, dist, start, d)
        want, wj = _point_at_distance_numpy(poly, centre, dist, start, d)
        assert gj == wj and (got is None) == (want is None)
        if got is not None:
            n_hit += 1
            assert np.array_equal(got, want)
        got2, gj2 = _point_at_distance(poly, centre, dist, min(start, n - 1))  # distances computed inside
        assert gj2 == _point_at_distance_numpy(poly, centre, dist, min(start, n - 1), d)[1]
    assert n_hit > 500


def test_head_pixels_on_the_disc_window_equal_the_whole_crop():
    from depth_mocap.core.detect.crop_geometry import _disc_window

    rng = np.random.default_rng(16)
    n_px = 0
    for trial in range(500):
        h, w = int(rng.integers(5, 90)), int(rng.integers(5, 90))
        hc = rng.uniform([-15, -15], [w + 15, h + 15])
        rad = float(rng.uniform(0.2, 25)) if trial % 10 else float(rng.integers(1, 12))  # whole radii too
        if trial % 17 == 0:
            hc = hc.round()
        ah = rng.normal(0, 1, 2)
        ah /= np.hypot(*ah)
        keep = rng.random((h, w)) < 0.8
        vals = rng.normal(0, 1, (h, w))
        vv, uu = np.ogrid[0:h, 0:w]
        disc = ((uu - hc[0]) ** 2 + (vv - hc[1]) ** 2 <= rad * rad) & keep
        along = (uu - hc[0]) * ah[0] + (vv - hc[1]) * ah[1]
        win = _disc_window(hc, rad, (h, w))
        uw, vw = uu[:, win[1]], vv[win[0]]
        disc_w = ((uw - hc[0]) ** 2 + (vw - hc[1]) ** 2 <= rad * rad) & keep[win]
        along_w = (uw - hc[0]) * ah[0] + (vw - hc[1]) * ah[1]
        assert np.count_nonzero(disc_w) == np.count_nonzero(disc)
        assert np.array_equal(along_w[disc_w], along[disc]) and np.array_equal(vals[win][disc_w], vals[disc])
        n_px += np.count_nonzero(disc)
    full = _disc_window(np.array([np.nan, 3.0]), 2.0, (10, 12))
    assert (full[0].start, full[0].stop, full[1].start, full[1].stop) == (0, 10, 0, 12)
    assert n_px > 10000


def _medial_bins_lexsort(gv, gu, g, P, bw, limb, n_limbs):
    """_medial_bins as it was: the pixels ordered by np.lexsort((z, bin))."""
    pts = P[gv, gu].astype(np.float64)
    b = (g / bw).astype(np.int64)
    mx = np.full(n_limbs, -1, np.int64)
    np.maximum.at(mx, limb, b)
    nbs = mx + 1
    base = np.zeros(n_limbs, np.int64)
    np.cumsum(nbs[:-1], out=base[1:])
    bb = b + base[limb]
    nb = int(nbs.sum())
    order = np.lexsort((pts[:, 2], bb))
    bs = bb[order]
    starts = np.searchsorted(bs, np.arange(nb))
    ends = np.searchsorted(bs, np.arange(nb), side="right")
    has = ends - starts > 0
    zmed = np.zeros(nb)
    zmed[has] = pts[order[(starts[has] + ends[has] - 1) // 2], 2]
    inl = np.abs(pts[:, 2] - zmed[bb]) < 0.08
    b_in = bb[inl]
    cnt = np.bincount(b_in, minlength=nb).astype(np.float64)
    p_in = pts[inl]
    sums = np.empty((nb, 5))
    for i in range(3):
        sums[:, i] = np.bincount(b_in, weights=p_in[:, i], minlength=nb)
    sums[:, 3] = np.bincount(b_in, weights=gu[inl], minlength=nb)
    sums[:, 4] = np.bincount(b_in, weights=gv[inl], minlength=nb)
    out = []
    for k in range(n_limbs):
        lo, hi = int(base[k]), int(base[k] + nbs[k])
        ck = cnt[lo:hi]
        keep = ck > 0
        if hi <= lo or np.count_nonzero(keep) < 2:
            out.append(None)
            continue
        out.append((hi - lo, ck, keep, sums[lo:hi][keep] / ck[keep, None]))
    return out


@pytest.mark.parametrize("backend", BACKENDS)
def test_medial_bins_by_radix_sort_equal_the_lexsort_form(backend):
    """The radix-sorted array form (backend numpy) and the compiled per-bin sort (numba) against
    the lexsort form."""
    from depth_mocap.core.detect.limb_medial_line import _medial_bins

    rng = np.random.default_rng(17)
    n_bins = 0
    for trial in range(300):
        h, w = int(rng.integers(5, 60)), int(rng.integers(5, 60))
        n = int(rng.integers(4, h * w + 1))
        flat = rng.choice(h * w, n, replace=False)
        gv, gu = np.sort(flat) // w, np.sort(flat) % w
        z = 2 + rng.normal(0, 0.05, (h, w))
        if trial % 4 == 0:
            z = np.round(z, 2)  # many equal depths within a bin
        P = np.dstack((rng.normal(0, 1, (h, w)), rng.normal(0, 1, (h, w)), z)).astype(np.float32)
        n_limbs = int(rng.integers(1, 5))
        limb = rng.integers(0, n_limbs, n)
        limb[:n_limbs] = np.arange(n_limbs)[: min(n_limbs, n)]
        g = rng.uniform(0, rng.uniform(0.05, 1.5), n)
        bw = float(rng.uniform(0.02, 0.05))
        with use_backend(backend):
            got = _medial_bins(gv, gu, g, P, bw, limb, n_limbs)
        want = _medial_bins_lexsort(gv, gu, g, P, bw, limb, n_limbs)
        for a, b in zip(got, want):
            assert (a is None) == (b is None)
            if a is not None:
                n_bins += a[0]
                assert a[0] == b[0] and all(np.array_equal(x, y) for x, y in zip(a[1:], b[1:]))
    assert n_bins > 3000


def test_side_strips_on_the_trunk_box_equal_the_full_grid_form():
    from types import SimpleNamespace

    from depth_mocap.core.detect.limb_candidates import _STRIP_MARGIN_M, side_strips

    rng = np.random.default_rng(18)
    n_px = 0
    for trial in range(200):
        h, w = int(rng.integers(5, 80)), int(rng.integers(5, 80))
        ax = rng.normal(0, 1, 2)
        ax /= np.hypot(*ax)
        tp = SimpleNamespace(shoulder_mid=rng.uniform([0, 0], [w, h]), side=np.array([ax[1], -ax[0]]), axis=ax,
                             params=np.r_[np.zeros(4), rng.uniform(5, 60), np.zeros(5)])
        body = SimpleNamespace(torso_width_m=float(rng.uniform(0.2, 0.4)))
        s, yaw_cos = float(rng.uniform(30, 120)), float(rng.uniform(0.2, 1.0))
        mask, trunk = rng.random((h, w)) < 0.7, rng.random((h, w)) < 0.7
        if trial % 2:  # the trunk region in a box of the crop (the template's), or nowhere
            box = np.zeros((h, w), bool)
            a0, b0 = int(rng.integers(0, h)), int(rng.integers(0, w))
            box[a0:int(rng.integers(a0, h + 1)), b0:int(rng.integers(b0, w + 1))] = True
            trunk &= box
        got = side_strips(mask, trunk, tp, body, s, yaw_cos)
        vv, uu = np.mgrid[0:h, 0:w]  # the full-grid form
        ru, rv = uu - tp.shoulder_mid[0], vv - tp.shoulder_mid[1]
        lat = np.abs(ru * tp.side[0] + rv * tp.side[1])
        along = -(ru * tp.axis[0] + rv * tp.axis[1])
        half = (0.5 * body.torso_width_m * max(yaw_cos, 0.5) + _STRIP_MARGIN_M) * s
        want = trunk & mask & (lat > half) & (along > 0.05 * s) & (along < tp.params[4])
        assert np.array_equal(got, want)
        n_px += np.count_nonzero(want)
    assert n_px > 1000


def _trunk_depth_model_stack(z, region, origin, side, px_per_m):
    """trunk_depth_model as it was: the design matrix by np.stack, the rms by np.mean (the least
    squares by the same solver: it is tested against lstsq on its own below)."""
    from depth_mocap.core.detect.trunk_surface import _least_squares
    from depth_mocap.core.detect.robust import median

    vs, us = np.nonzero(region & (z > 0))
    if vs.size < 12:
        return None
    zz = z[vs, us].astype(np.float64)
    du, dv = us - origin[0], vs - origin[1]
    s = du * side[0] + dv * side[1]
    A = np.stack((np.ones_like(du, dtype=np.float64), du, dv, s * s), axis=1)
    zz_med = median(zz)
    keep = np.abs(zz - zz_med) < 0.25
    coef = np.array([zz_med, 0, 0, 0], dtype=np.float64)
    for _ in range(3):
        if np.count_nonzero(keep) < 8:
            break
        coef = _least_squares(A[keep], zz[keep])
        coef[3] = min(max(coef[3], 0.0), 0.25 / max(px_per_m, 1e-6) ** 2 * 4)
        r = zz - A @ coef
        mad = 1.4826 * median(np.abs(r[keep])) + 0.01
        keep = (r > -mad) & (r < 3.0 * mad)
    r = zz - A @ coef
    rms = float(np.sqrt(np.mean(r[keep] ** 2))) if np.any(keep) else float("nan")
    return coef, rms, int(np.count_nonzero(keep))


def test_trunk_least_squares_equal_lstsq():
    """The normal-equation solve of the trunk's depth surface against lstsq: the same coefficients to
    1e-9 of their scale on trunk-like systems, lstsq itself where the pixels lie on a line."""
    from depth_mocap.core.detect.trunk_surface import _least_squares

    rng = np.random.default_rng(23)
    for trial in range(300):
        n = int(rng.integers(8, 3000))
        du, dv = rng.uniform(-60, 60, n), rng.uniform(-60, 60, n)
        side = rng.normal(0, 1, 2)
        side /= np.hypot(*side)
        sl = du * side[0] + dv * side[1]
        A = np.column_stack((np.ones(n), du, dv, sl * sl))
        b = 2.0 + 0.003 * du - 0.002 * dv + 1e-4 * sl * sl + rng.normal(0, 0.01, n)
        want = np.linalg.lstsq(A, b, rcond=None)[0]
        got = _least_squares(A, b)
        assert np.allclose(got, want, rtol=1e-9, atol=1e-12), (trial, got, want)
    line = np.column_stack((np.ones(20), np.arange(20.0), 2 * np.arange(20.0), np.arange(20.0) ** 2))
    b = rng.normal(size=20)
    assert np.array_equal(_least_squares(line, b), np.linalg.lstsq(line, b, rcond=None)[0])


def test_trunk_depth_model_equals_the_stack_and_mean_form():
    from depth_mocap.core.detect.limbs import trunk_depth_model

    rng = np.random.default_rng(19)
    n_fit = 0
    for trial in range(200):
        h, w = int(rng.integers(3, 70)), int(rng.integers(3, 70))
        vv, uu = np.mgrid[0:h, 0:w]
        z = (2.5 + 0.003 * uu - 0.002 * vv + 1e-4 * (uu - w / 2) ** 2 + rng.normal(0, 0.01, (h, w))).astype(np.float32)
        arm = rng.random((h, w)) < 0.15
        z[arm] -= np.float32(0.2)  # pixels in front: outliers
        z[rng.random((h, w)) < 0.05] = 0
        region = rng.random((h, w)) < 0.9
        origin, side = rng.uniform([0, 0], [w, h]), rng.normal(0, 1, 2)
        side /= np.hypot(*side)
        px = float(rng.uniform(20, 120))
        got = trunk_depth_model(z, region, origin, side, px)
        want = _trunk_depth_model_stack(z, region, origin, side, px)
        assert (got is None) == (want is None)
        if got is not None:
            n_fit += 1
            assert np.array_equal(got.coef, want[0]) and (got.n == want[2])
            assert got.rms_m == want[1] or (math.isnan(got.rms_m) and math.isnan(want[1]))
    assert n_fit > 150


def test_quarter_points_equal_linspace_rounded():
    from depth_mocap.core.detect.crop_geometry import _quarter_points

    for n in range(1, 20001):
        assert _quarter_points(n) == np.linspace(0, n - 1, 4).round().astype(int).tolist()


def test_open_grid_equals_np_ogrid():
    from depth_mocap.core.detect.crop_geometry import _open_grid

    for h, w in ((1, 1), (3, 7), (40, 25), (240, 320)):
        for got, want in zip(_open_grid((h, w)), np.ogrid[0:h, 0:w]):
            assert got.dtype == want.dtype and got.shape == want.shape and np.array_equal(got, want)


def test_python_clip_of_floats_equals_np_clip():
    rng = np.random.default_rng(20)
    xs = np.r_[rng.normal(0, 1, 5000), 0.0, 1.0, -0.05, 0.05, 0.3, np.inf, -np.inf]
    for x in xs:
        assert min(max(float(x), 0.0), 1.0) == float(np.clip(x, 0.0, 1.0))
        assert min(max(float(x), -0.05), 0.05) == float(np.clip(x, -0.05, 0.05))
    assert math.isnan(min(max(float("nan"), 0.0), 1.0)) and math.isnan(float(np.clip(np.nan, 0.0, 1.0)))


def _trunk_fore_full(z, mask, tp, s):
    """template_tracking.trunk_fore's array form: on the whole crop, the line-fit matrix by np.stack."""
    from depth_mocap.core.detect.robust import median

    vv, uu = np.ogrid[0:mask.shape[0], 0:mask.shape[1]]
    rel_u, rel_v = uu - tp.shoulder_mid[0], vv - tp.shoulder_mid[1]
    t = -(rel_u * tp.axis[0] + rel_v * tp.axis[1])
    lat = rel_u * tp.side[0] + rel_v * tp.side[1]
    hT = tp.params[4]
    band = mask & (z > 0) & (t > 0.08 * hT) & (t < 0.65 * hT) & (np.abs(lat) < 0.35 * tp.params[3])
    tb = np.rint(t[band]).astype(np.int64)
    if tb.size < 12:
        return None
    tb -= tb.min()
    zmax = np.full(tb.max() + 1, -np.inf)
    np.maximum.at(zmax, tb, z[band].astype(np.float64))
    rows = np.nonzero(np.isfinite(zmax))[0]
    if rows.size < 4:
        return None
    zr = zmax[rows]
    A = np.stack((np.ones(rows.size), rows.astype(np.float64)), axis=1)
    keep = np.ones(rows.size, bool)
    for _ in range(2):
        coef, *_ = np.linalg.lstsq(A[keep], zr[keep], rcond=None)
        r = zr - A @ coef
        keep = np.abs(r) < max(0.03, 2.5 * 1.4826 * median(np.abs(r)))
        if np.count_nonzero(keep) < 4:
            return None
    tan = float(coef[1] * s)
    return 1.0 / math.sqrt(1.0 + min(tan * tan, 8.0))


def test_trunk_lean_on_the_band_window_equals_the_whole_crop():
    from types import SimpleNamespace

    from depth_mocap.core.detect.crop_geometry import _band_window
    from depth_mocap.core.detect.template_tracking import trunk_fore

    rng = np.random.default_rng(21)
    n_found = 0
    for trial in range(400):
        h, w = int(rng.integers(5, 100)), int(rng.integers(5, 100))
        ang = rng.uniform(-np.pi, np.pi)
        ax = np.array([math.sin(ang), -math.cos(ang)])
        side = np.array([-ax[1], ax[0]]) if trial % 5 else rng.normal(0, 1, 2)  # orthonormal, or any
        tp = SimpleNamespace(shoulder_mid=rng.uniform([-10, -10], [w + 10, h + 10]), axis=ax, side=side,
                             params=np.r_[np.zeros(3), rng.uniform(3, 40), rng.uniform(5, 90), np.zeros(5)])
        vv, uu = np.mgrid[0:h, 0:w]
        z = (2.5 + rng.uniform(-0.01, 0.01) * vv + rng.normal(0, 0.005, (h, w))).astype(np.float32)
        z[rng.random((h, w)) < 0.1] = 0
        mask = rng.random((h, w)) < 0.9
        s = float(rng.uniform(30, 120))
        got = trunk_fore(z, mask, tp, s)
        want = _trunk_fore_full(z, mask, tp, s)
        assert got == want
        n_found += got is not None
        # the window holds every band pixel
        rows_w, cols_w = _band_window(tp.shoulder_mid, ax, side, 0.08 * tp.params[4], 0.65 * tp.params[4],
                                      0.35 * tp.params[3], (h, w))
        t = -((uu - tp.shoulder_mid[0]) * ax[0] + (vv - tp.shoulder_mid[1]) * ax[1])
        lat = (uu - tp.shoulder_mid[0]) * side[0] + (vv - tp.shoulder_mid[1]) * side[1]
        band = (t > 0.08 * tp.params[4]) & (t < 0.65 * tp.params[4]) & (np.abs(lat) < 0.35 * tp.params[3])
        inside = np.zeros((h, w), bool)
        inside[rows_w, cols_w] = True
        assert not np.any(band & ~inside)
    assert n_found > 100


def test_kept_region_pixels_from_the_region_mask_equal_the_label_gather():
    """label_limbs' kept-region pixels: nonzero of the region mask less the small regions' pixels,
    as nonzero(keep[lab]) gave them (same pixels, same raster order, same labels)."""
    rng = np.random.default_rng(22)
    n_dropped = 0
    for trial in range(300):
        h, w = int(rng.integers(3, 80)), int(rng.integers(3, 80))
        region = rng.random((h, w)) < rng.uniform(0.05, 0.7)
        n, lab, st, _ = cv2.connectedComponentsWithStats(region.view(np.uint8), connectivity=8)
        keep = np.zeros(n, bool)
        keep[1:] = st[1:, cv2.CC_STAT_AREA] >= rng.uniform(1, 30)
        want_v, want_u = np.nonzero(keep[lab])
        vs, us = np.nonzero(region)
        labs = lab[vs, us]
        if not keep[1:].all():
            big = keep[labs]
            vs, us, labs = vs[big], us[big], labs[big]
            n_dropped += 1
        assert np.array_equal(vs, want_v) and np.array_equal(us, want_u)
        assert np.array_equal(labs, lab[want_v, want_u])
    assert n_dropped > 100


def test_depth_slicing_on_the_region_box_equals_the_sweep_on_the_whole_crop():
    """depth_slices works on the bounding box of the region's pixels; regions here cover a part
    of the crop (the trunk box in the detector), blobs reach past them."""
    rng = np.random.default_rng(23)
    n_cut = n_box = 0
    for trial in range(300):
        h, w = int(rng.integers(20, 80)), int(rng.integers(20, 80))
        model = TrunkModel(np.array([3.0, rng.normal(0, 2e-3), rng.normal(0, 2e-3), 0.0]),
                           np.array([w / 2, h / 2]), np.array([1.0, 0.0]), 0.01, 100)
        vv, uu = np.mgrid[0:h, 0:w]
        z = (model.depth(uu.astype(float), vv.astype(float)) + rng.normal(0, 0.01, (h, w))).astype(np.float32)
        for _ in range(int(rng.integers(1, 6))):
            cu, cv_, r = rng.uniform(0, w), rng.uniform(0, h), rng.uniform(2, 12)
            z[(uu - cu) ** 2 + (vv - cv_) ** 2 < r * r] -= np.float32(rng.uniform(0.02, 0.5))
        z[rng.random((h, w)) < 0.05] = 0
        mask = z > 0
        a0, b0 = int(rng.integers(0, h)), int(rng.integers(0, w))
        a1, b1 = int(rng.integers(a0, h + 1)), int(rng.integers(b0, w + 1))
        region = np.zeros((h, w), bool)
        region[a0:a1, b0:b1] = rng.random((a1 - a0, b1 - b0)) < 0.9
        n_box += (a1 - a0) * (b1 - b0) < h * w
        max_blob = float(rng.uniform(5, 120))
        step = float(rng.choice([0.01, 0.03, 0.05]))
        a = depth_slices(z, mask, region, model, 0.03, step, max_blob)
        b = _sweep_slices(z, mask, region, model, 0.03, step, max_blob)
        assert a[0].shape == (h, w)
        assert np.array_equal(a[0], b[0]) and (a[1] == b[1] or (math.isinf(a[1]) and math.isinf(b[1]))), trial
        n_cut += bool(b[0].any()) and b[1] > 0.03
    assert n_cut > 15 and n_box > 250


def _along_segment_old(poly, start, length, lo, hi, fallback, allowed, d):
    """_along_segment as it was: the vertex directions by one expression with d[sel, None]."""
    sel = (d >= lo * length) & (d <= hi * length)
    if allowed is not None:
        sel &= allowed
    if np.count_nonzero(sel) < 2:
        return fallback
    u = (poly[sel] - start[None]) / d[sel, None]
    m = np.add.reduce(u, axis=0) / len(u)
    n = math.sqrt(m.dot(m))
    if n < 0.5:
        return fallback
    return start + length * m / n


def test_along_segment_from_an_index_equals_the_allowed_mask_form():
    from depth_mocap.core.detect.limb_joints import _along_segment
    from depth_mocap.core.vecmath import row_norms

    rng = np.random.default_rng(24)
    n_moved = 0
    for trial in range(1000):
        n = int(rng.integers(1, 40))
        poly = np.cumsum(rng.normal(0, 0.03, (n, 3)), axis=0)
        start = poly[0] + rng.normal(0, 0.02, 3)
        d = row_norms(poly - start[None])
        length = float(rng.uniform(0.05, 0.5))
        j = int(rng.integers(0, n + 1))
        allowed = np.zeros(n, bool)
        allowed[j:] = True
        fb = rng.normal(0, 1, 3)
        got = _along_segment(poly, start, length, 0.15, 0.75, fb, d=d, first=j)
        want = _along_segment_old(poly, start, length, 0.15, 0.75, fb, allowed, d)
        assert np.array_equal(got, want)
        assert np.array_equal(_along_segment(poly, start, length, 0.15, 0.75, fb, allowed, d), want)
        n_moved += got is not fb
    assert n_moved > 200


def test_axis_radii_by_where_equal_the_fill_and_set_form():
    rng = np.random.default_rng(25)
    for trial in range(500):
        nb = int(rng.integers(2, 60))
        keep = rng.random(nb) < 0.8
        bw, l0 = float(rng.uniform(0.02, 0.05)), float(rng.uniform(0.2, 0.5))
        r0, r1 = np.float64(rng.uniform(0.03, 0.06)), float(rng.uniform(0.02, 0.05))
        gm = (np.arange(nb)[keep] + 0.5) * bw
        want = np.full(int(keep.sum()), r0)
        want[gm > l0 * 0.9] = r1
        got = np.where(gm > l0 * 0.9, float(r1), float(r0))
        assert got.dtype == want.dtype and np.array_equal(got, want)


def test_capsule_distances_of_several_chains_at_once_equal_one_chain_at_a_time():
    from depth_mocap.core.detect.limbs import capsule_distances

    rng = np.random.default_rng(26)
    for k in range(300):
        n = int(rng.integers(1, 2000))
        u, v = rng.uniform(-5, 80, n), rng.uniform(-5, 80, n)
        chains = []
        for _ in range(int(rng.integers(1, 4))):
            pts = rng.uniform(0, 70, (int(rng.integers(2, 6)), 2))
            if k % 5 == 0 and len(pts) > 2:
                pts[1] = pts[0]  # a zero-length segment
            chains.append((pts, rng.uniform(0.5, 6, len(pts) - 1)))
        got = capsule_distances(u, v, chains)
        assert len(got) == len(chains)
        for g, (pts, radii) in zip(got, chains):
            assert np.array_equal(g, _capsule_distance_pixel_major(u, v, pts, radii))


def test_slice_differences_and_add_reduce_equal_np_diff_and_np_sum():
    rng = np.random.default_rng(27)
    for trial in range(300):
        a = rng.normal(0, 50, (int(rng.integers(2, 40)), int(rng.choice([2, 3]))))
        assert np.array_equal(a[1:] - a[:-1], np.diff(a, axis=0))
        x = rng.normal(0, 5, int(rng.integers(1, 300)))
        assert float(np.add.reduce(x)) == float(np.sum(x))
        assert np.array_equal(np.hypot(*np.diff(a[:, :2], axis=0).T), np.hypot((a[1:] - a[:-1])[:, 0], (a[1:] - a[:-1])[:, 1]))


def test_pixels_of_equals_np_nonzero():
    from depth_mocap.core.detect.grid import pixels_of

    rng = np.random.default_rng(29)
    shapes = [(0, 0), (0, 5), (5, 0), (1, 1), (1, 9), (9, 1)] + [tuple(rng.integers(1, 150, 2)) for _ in range(200)]
    for i, (h, w) in enumerate(shapes):
        img = rng.random((h, w)) < rng.uniform(0, 1)
        for a in (img, img.astype(np.int32) * 3, img.astype(np.float32), np.ascontiguousarray(img.T).T,
                  img[:, ::2], img[1:, 1:]):
            got, want = pixels_of(a), np.nonzero(a)
            for g, wnt in zip(got, want):
                assert g.dtype == wnt.dtype and np.array_equal(g, wnt)


def test_flat_index_gathers_and_puts_equal_the_two_index_forms():
    from depth_mocap.core.detect.grid import flat_pixels_of

    rng = np.random.default_rng(30)
    for trial in range(200):
        h, w = (int(x) for x in rng.integers(1, 120, 2))
        m = rng.random((h, w)) < rng.uniform(0, 1)
        fl, vs, us = flat_pixels_of(m)
        want_v, want_u = np.nonzero(m)
        assert np.array_equal(vs, want_v) and np.array_equal(us, want_u) and np.array_equal(fl, want_v * w + want_u)
        a = rng.normal(0, 1, (h, w)).astype(rng.choice([np.float32, np.float64]))
        P = rng.normal(0, 1, (h, w, 3)).astype(np.float32)
        strided = rng.normal(0, 1, (w, h)).T  # not C-contiguous
        assert np.array_equal(np.ravel(a).take(fl), a[vs, us])
        assert np.array_equal(np.reshape(P, (-1, 3)).take(fl, axis=0), P[vs, us])
        assert np.array_equal(np.ravel(strided).take(fl), strided[vs, us])
        sel = rng.random(vs.size) < 0.5
        got, want = np.zeros((h, w), bool), np.zeros((h, w), bool)
        np.put(got, fl[sel], True)
        want[vs[sel], us[sel]] = True
        assert np.array_equal(got, want)


def test_cross3_on_python_floats_equals_np_cross():
    rng = np.random.default_rng(31)
    for _ in range(5000):
        a, b = rng.normal(0, rng.uniform(0.01, 10), 3), rng.normal(0, rng.uniform(0.01, 10), 3)
        assert np.array_equal(_cross3(a, b), np.cross(a, b))


def _elbow_ik_3d(S, W, l1, l2, poly):
    """_elbow_ik as it was: the candidates' distances from an (36, n, 3) difference array."""
    from depth_mocap.core.detect.limb_joints import _IK_COS, _IK_SIN, _X_AXIS, _Y_AXIS

    d_vec = W - S
    d = math.sqrt(d_vec.dot(d_vec))
    if d < 1e-6:
        return None
    n = d_vec / d
    if d >= l1 + l2:
        return S + n * l1 * d / (l1 + l2)
    if d <= abs(l1 - l2):
        return None
    a = (l1 * l1 - l2 * l2 + d * d) / (2 * d)
    rho = math.sqrt(max(l1 * l1 - a * a, 0.0))
    c = S + n * a
    ref = _Y_AXIS if abs(n[1]) < 0.9 else _X_AXIS
    u = np.cross(n, ref)
    u /= math.sqrt(u.dot(u))
    v = np.cross(n, u)
    C = c[None] + rho * (_IK_COS[:, None] * u[None] + _IK_SIN[:, None] * v[None])
    D = C[:, None, :] - poly[None]
    dist = np.min(np.sqrt(np.add.reduce(D * D, axis=2)), axis=1)
    if dist.min() < 0.08:
        return C[int(np.argmin(dist))]
    return C[int(np.argmax(C[:, 1] + 0.5 * C[:, 2]))]


def test_elbow_ik_on_component_planes_equals_the_3d_difference_form():
    from depth_mocap.core.detect.limb_joints import _elbow_ik

    rng = np.random.default_rng(32)
    n_found = 0
    for trial in range(3000):
        S = rng.normal(0, 0.3, 3) + np.array([0, 0, 2.5])
        W = S + rng.normal(0, 0.3, 3)
        l1, l2 = float(rng.uniform(0.2, 0.35)), float(rng.uniform(0.2, 0.3))
        k = int(rng.integers(1, 40))
        poly = S + np.cumsum(rng.normal(0, 0.03, (k, 3)), axis=0)
        got, want = _elbow_ik(S, W, l1, l2, poly), _elbow_ik_3d(S, W, l1, l2, poly)
        assert (got is None) == (want is None)
        if got is not None:
            n_found += 1
            assert np.array_equal(got, want)
    assert n_found > 1000


def test_row_norms_equal_np_linalg_norm_with_nan_and_inf():
    from depth_mocap.core.vecmath import row_norms

    rng = np.random.default_rng(34)
    for trial in range(300):
        x = rng.normal(0, rng.uniform(0.01, 100), (int(rng.integers(0, 40)), 3))
        if x.size and trial % 3 == 0:
            x[rng.random(x.shape) < 0.1] = np.nan
            x[rng.random(x.shape) < 0.05] = np.inf
        assert np.array_equal(row_norms(x), np.linalg.norm(x, axis=1), equal_nan=True)
    # the column-by-column path for rows of three: long, float32, strided, Fortran-ordered and
    # (far, unreached, 3) stacks as _bridges makes them; other widths and one vector above
    for trial in range(60):
        n = int(rng.integers(1, 5000))
        x = rng.normal(0, rng.uniform(0.01, 100), (n, 3)).astype(np.float32 if trial % 2 else np.float64)
        for y in (x, x[::3], np.asfortranarray(x), x[: n // 2 + 1, None, :] - x[None, :7, :]):
            got = row_norms(y)
            assert got.dtype == y.dtype and np.array_equal(got, np.linalg.norm(y, axis=-1))
    for y in (rng.normal(size=(50, 2)), rng.normal(size=(50, 5)), rng.normal(size=3), np.arange(12).reshape(4, 3)):
        assert np.array_equal(row_norms(y), np.linalg.norm(y, axis=-1))


def test_histogram_bin_clamp_and_chain_array_equal_np_clip_and_np_stack():
    from depth_mocap.core.detect.limb_labels import HIST_BIN_M, HIST_LO_M, HIST_N

    rng = np.random.default_rng(35)
    for trial in range(300):
        dz = rng.normal(0, 1.0, int(rng.integers(1, 500)))
        x = ((dz - HIST_LO_M) / HIST_BIN_M).astype(int)
        got = np.minimum(np.maximum(x, 0), HIST_N - 1)
        want = np.clip(x, 0, HIST_N - 1)
        assert got.dtype == want.dtype and np.array_equal(got, want)
        rows = [rng.normal(0, 1, 3) for _ in range(4)]
        rows[int(rng.integers(0, 4))][0] = np.nan
        a, b = np.array(tuple(rows), np.float64), np.stack(tuple(rows))
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)
