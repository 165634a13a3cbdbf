"""The detector's fast paths give the same numbers as the plain implementations they replace.

Issue 3's speed work swapped numpy's generic reductions and per-pixel graph building for cheaper
equivalents (:mod:`core.detect.robust`, :func:`core.detect.graphs.grid_graph`, ``thin``, the
template's mask look-up, the key-point history). Each test compares one of them with a direct,
slow reference on random input, exactly (equal floats), so a speed-up can never shift a result.
"""
from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from depth_mocap.core.camera import Intrinsics
from depth_mocap.core.detect.keypoint_output import ROOT_OF, KeypointHistory
from depth_mocap.core.detect.grid import WorkGrid, sanitize_depth
from depth_mocap.core.detect.robust import median, median3, percentile
from depth_mocap.core.detect.accel import BACKENDS, use_backend
from depth_mocap.core.detect.graphs import grid_graph
from depth_mocap.core.detect.skeleton import SkeletonGraph, geodesic_distance, thin
from depth_mocap.core.detect.template_model import _lookup, _rot


def _blobs(rng, h, w, sigma=3.0, level=0.5):
    return cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), sigma) > level


# -- order statistics ----------------------------------------------------------------------------------
@pytest.mark.parametrize("dtype", [np.float32, np.float64, np.int64])
def test_percentile_and_median_equal_numpy(dtype):
    if dtype is np.float32 and np.lib.NumpyVersion(np.__version__) >= "2.0.0":
        pytest.skip("numpy 2 interpolates float32 percentiles in float32; robust.percentile keeps numpy 1's float64")
    rng = np.random.default_rng(1)
    qs = [0, 100, 50, 97, 70, [2, 98], [1, 99], [2, 50, 98], [0.5, 0.3, 99.7, 99.5]]
    for trial in range(600):
        n = int(rng.integers(1, 300))
        a = (rng.normal(2.0, 0.5, n) * (100 if dtype is np.int64 else 1)).astype(dtype)
        if trial % 5 == 0:
            a = np.round(a, 1).astype(dtype)  # ties
        before = a.copy()
        q = qs[trial % len(qs)]
        want, got = np.percentile(a, q), percentile(a, q)
        assert np.array_equal(np.asarray(want), np.asarray(got)), (n, q)
        m0, m1 = np.median(a), median(a)
        assert m0 == m1 and np.asarray(m0).dtype == np.asarray(m1).dtype, n
        assert np.array_equal(a, before)  # inputs are not modified
    with pytest.raises(ValueError):
        percentile(np.zeros(0), 50)
    with pytest.raises(ValueError):
        median(np.zeros(0))


def test_median3_is_the_running_median_of_three():
    rng = np.random.default_rng(2)
    for n in list(range(1, 8)) + [40, 101]:
        x = np.round(rng.normal(size=n), 1)
        want = np.median(np.stack((np.r_[x[0], x[:-1]], x, np.r_[x[1:], x[-1]])), axis=0)
        assert np.array_equal(median3(x), want)


# -- graphs on the pixel grid --------------------------------------------------------------------------
def _reference_graph(vs, us, shape, pts=None, max_step=np.inf, labels=None):
    """Dense reference: every 8-neighbour pair, lengths in px or metres."""
    n = vs.size
    index = {(int(v), int(u)): i for i, (v, u) in enumerate(zip(vs, us))}
    dense = np.zeros((n, n))
    for i, (v, u) in enumerate(zip(vs, us)):
        for dv in (-1, 0, 1):
            for du in (-1, 0, 1):
                j = index.get((int(v) + dv, int(u) + du))
                if j is None or j == i or (labels is not None and labels[i] != labels[j]):
                    continue
                if pts is None:
                    wt = math.sqrt(2.0) if dv and du else 1.0
                else:
                    d = pts[j] - pts[i]
                    # the squares summed in the graph's order, (x^2 + z^2) + y^2, written out: a
                    # 3-vector dot product's order depends on the CPU (numpy's dispatch: the same on
                    # earlier machines, (x^2 + y^2) + z^2 on an AMD EPYC)
                    wt = float(np.sqrt((d[0] * d[0] + d[2] * d[2]) + d[1] * d[1]))
                    if not wt <= max_step:
                        continue
                    wt = max(wt, 1e-6)
                dense[i, j] = wt
    return dense


@pytest.mark.parametrize("backend", BACKENDS)
def test_grid_graph_matches_a_dense_reference_and_is_canonical(backend):
    rng = np.random.default_rng(3)
    for trial in range(40):
        h, w = (int(x) for x in rng.integers(4, 30, 2))
        m = _blobs(rng, h, w, 1.5, 0.45)
        vs, us = np.nonzero(m)
        if vs.size < 2:
            continue
        pts = rng.random((vs.size, 3)) * 0.1
        labels = rng.integers(0, 3, vs.size)
        for args in ((), (pts, 0.07), (pts, 0.07, labels), (None, np.inf, labels)):
            with use_backend(backend):
                G = grid_graph(vs, us, m.shape, *args).csr
            ref = _reference_graph(vs, us, m.shape, *args)
            assert np.array_equal(G.toarray(), ref)
            assert G.has_canonical_format  # sorted columns, no duplicates
            assert (abs(G - G.T)).nnz == 0  # symmetric: directed Dijkstra on it is the undirected one


@pytest.mark.parametrize("backend", BACKENDS)
def test_geodesic_distance_equals_undirected_dijkstra_on_the_reference(backend):
    rng = np.random.default_rng(4)
    m = _blobs(rng, 40, 30)
    P = np.dstack((rng.random((40, 30)), rng.random((40, 30)), 1 + rng.random((40, 30)))).astype(np.float32) * 0.05
    src = np.zeros(m.shape, bool)
    vs0, us0 = np.nonzero(m)
    src[vs0[0], us0[0]] = True
    with use_backend(backend):
        vs, us, d = geodesic_distance(m, src, P, max_step_m=0.06)
    ref = _reference_graph(vs, us, m.shape, P[vs, us].astype(np.float64), 0.06)
    want = dijkstra(ref, directed=False, indices=np.nonzero(src[vs, us])[0], min_only=True)
    assert np.allclose(d, want, rtol=0, atol=1e-12, equal_nan=True)
    assert np.array_equal(np.isinf(d), np.isinf(want))


@pytest.mark.parametrize("backend", BACKENDS)
def test_skeleton_graph_paths_follow_the_predecessors(backend):
    rng = np.random.default_rng(5)
    sk = thin(_blobs(rng, 60, 50))
    with use_backend(backend):
        g = SkeletonGraph.build(sk, np.array([25.0, 30.0]))
    assert g is not None
    for node in np.nonzero(np.isfinite(g.dist))[0][:50]:
        path = g.path_to_start(int(node))
        assert path[0] == node and path[-1] == g.start
        for a, b in zip(path[:-1], path[1:]):
            assert g.pred[a] == b


# -- thinning ------------------------------------------------------------------------------------------
def _reference_thin(mask):
    """Zhang & Suen (1984), pixel by pixel."""
    img = np.pad(mask.astype(np.uint8), 1)
    changed = True
    while changed:
        changed = False
        for step in (0, 1):
            kill = []
            for v in range(1, img.shape[0] - 1):
                for u in range(1, img.shape[1] - 1):
                    if not img[v, u]:
                        continue
                    p = [img[v - 1, u], img[v - 1, u + 1], img[v, u + 1], img[v + 1, u + 1], img[v + 1, u],
                         img[v + 1, u - 1], img[v, u - 1], img[v - 1, u - 1]]
                    b = sum(p)
                    a = sum(p[k] == 0 and p[(k + 1) % 8] == 1 for k in range(8))
                    if not (2 <= b <= 6 and a == 1):
                        continue
                    P2, P3, P4, P5, P6, P7, P8, P9 = p
                    if step == 0 and P2 * P4 * P6 == 0 and P4 * P6 * P8 == 0:
                        kill.append((v, u))
                    if step == 1 and P2 * P4 * P8 == 0 and P2 * P6 * P8 == 0:
                        kill.append((v, u))
            for v, u in kill:
                img[v, u] = 0
            changed |= bool(kill)
    return img[1:-1, 1:-1].astype(bool)


@pytest.mark.parametrize("backend", BACKENDS)
def test_thin_equals_pixelwise_zhang_suen(backend):
    rng = np.random.default_rng(6)
    for trial in range(12):
        m = _blobs(rng, int(rng.integers(8, 40)), int(rng.integers(8, 40)), float(rng.uniform(1, 3)), 0.5)
        before = m.copy()
        with use_backend(backend):
            got = thin(m)
        assert np.array_equal(got, _reference_thin(m))
        assert np.array_equal(m, before)
    # the max_iter cut-off: the same partial skeleton after each number of iterations
    m = _blobs(rng, 40, 40, 3.0, 0.4)
    parts = []
    for it in (1, 2, 3, 100):
        with use_backend(backend):
            parts.append(thin(m, max_iter=it))
        with use_backend("numpy"):
            assert np.array_equal(parts[-1], thin(m, max_iter=it))
    assert not np.array_equal(parts[0], parts[-1])


def test_thin_kernel_equals_the_table_form_on_body_sized_masks():
    """The compiled loop (border pixels only) against the table form (every pixel), on 300 random
    masks the size of a subject's crop, with holes and thin strands."""
    rng = np.random.default_rng(26)
    for trial in range(300):
        h, w = int(rng.integers(20, 130)), int(rng.integers(20, 80))
        m = _blobs(rng, h, w, float(rng.uniform(0.8, 4)), float(rng.uniform(0.35, 0.6)))
        with use_backend("numba"):
            a = thin(m)
        with use_backend("numpy"):
            b = thin(m)
        assert np.array_equal(a, b), trial


@pytest.mark.parametrize("backend", BACKENDS)
def test_thin_on_the_bounding_box_equals_thinning_the_whole_image(backend):
    """``thin`` works on the foreground's bounding box: blobs far inside a large empty image, blobs
    touching each image edge, single pixels and an empty image give the pixel-wise result."""
    with use_backend(backend):
        _thin_on_boxes()


def _thin_on_boxes():
    rng = np.random.default_rng(16)
    for trial in range(10):
        h, w = int(rng.integers(10, 30)), int(rng.integers(10, 30))
        m = np.zeros((h + 40, w + 40), bool)
        m[7:7 + h, 23:23 + w] = _blobs(rng, h, w, float(rng.uniform(1, 3)), 0.5)
        assert np.array_equal(thin(m), _reference_thin(m))
        edge = _blobs(rng, h, w, 2.0, 0.45)
        edge[:, [0, -1]] = True if trial % 2 else edge[:, [0, -1]]  # foreground on the image's edges
        edge[[0, -1], :] = True if trial % 3 == 0 else edge[[0, -1], :]
        assert np.array_equal(thin(edge), _reference_thin(edge))
    dot = np.zeros((9, 9), bool)
    dot[4, 4] = True
    assert np.array_equal(thin(dot), dot)
    empty = np.zeros((6, 5), bool)
    out = thin(empty)
    assert out.dtype == bool and out.shape == (6, 5) and not out.any()


# -- template helpers, grid, history -------------------------------------------------------------------
def test_mask_lookup_is_nearest_pixel_and_false_outside():
    rng = np.random.default_rng(7)
    m = _blobs(rng, 30, 20)
    u = rng.uniform(-5, 25, (6, 40))
    v = rng.uniform(-5, 35, (6, 40))
    u[0, :3] = [np.nan, np.inf, -np.inf]
    got = _lookup(m, u, v)
    for i in range(u.shape[0]):
        for j in range(u.shape[1]):
            ok = np.isfinite(u[i, j]) and np.isfinite(v[i, j])
            ui, vi = (int(np.rint(u[i, j])), int(np.rint(v[i, j]))) if ok else (-1, -1)
            want = ok and 0 <= ui < 20 and 0 <= vi < 30 and bool(m[vi, ui])
            assert got[i, j] == want


def test_rotation_of_one_vector_matches_the_batched_form():
    rng = np.random.default_rng(8)
    for _ in range(200):
        v, a = rng.normal(size=2), float(rng.uniform(-7, 7))
        batched = _rot(np.stack([v, v]), np.array([a, a]))
        assert np.array_equal(_rot(v, a), batched[0])


def test_grid_projection_of_one_point_matches_the_batched_form():
    intr = Intrinsics(320, 240, 262.5, 263.1, 159.3, 121.7)
    grid = WorkGrid.build(np.full((240, 320), 2.0, np.float32), intr, 2, (40, 30, 250, 200))
    rng = np.random.default_rng(9)
    for i in range(300):
        p = rng.normal(0, 1, 3)
        p[2] = (rng.uniform(-1, 5), 0.0, np.nan)[i % 3]
        assert np.array_equal(grid.project(p), grid.project(p[None])[0], equal_nan=True)
        uv = rng.uniform(-50, 200, 2)
        assert np.array_equal(grid.ray(uv), grid.ray(uv[None])[0])


def test_sanitize_depth_zeroes_invalid_and_out_of_volume_values():
    d = np.array([[np.nan, np.inf, -np.inf, -1.0], [0.0, 0.3, 7.0, 7.5], [0.29, 2.0, 6.99, 1e9]])
    out = sanitize_depth(d, 0.3, 7.0)
    want = np.array([[0, 0, 0, 0], [0, 0.3, 7.0, 0], [0, 2.0, 6.99, 0]], np.float32)
    assert out.dtype == np.float32 and np.array_equal(out, want)
    assert np.isnan(d[0, 0])  # the input is left alone


def _reference_history_step(state, t, points, observed, decay, max_s, neutral):
    """The history update written plainly with numpy rows: the reference the fast form must equal."""
    off, vel, seen, missed, last_t = state
    dt = 0.0 if last_t is None else float(np.clip(t - last_t, 0.0, 1.0))
    out = np.array(points, dtype=np.float64)
    scale = np.ones(14)
    for pass_roots in (True, False):
        for j in range(14):
            root = ROOT_OF[j]
            if (root < 0) != pass_roots:
                continue
            rn = None if root < 0 else out[root]
            if observed[j]:
                new = out[j] if root < 0 else out[j] - rn
                if np.all(np.isfinite(new)) and np.all(np.isfinite(off[j])) and dt > 0 and missed[j] == 0:
                    vel[j] = 0.5 * vel[j] + 0.5 * ((new - off[j]) / dt)
                elif missed[j] > 0:
                    vel[j] = 0.0
                off[j] = new
                seen[j] = t
                missed[j] = 0
                continue
            missed[j] += 1
            have = np.all(np.isfinite(off[j])) and (t - seen[j]) <= max_s + 1e-9
            if have and (root < 0 or np.all(np.isfinite(rn))):
                vel[j] *= decay
                off[j] = off[j] + vel[j] * dt
                out[j] = off[j] if root < 0 else rn + off[j]
                scale[j] = 0.5 * decay ** min(missed[j], 30)
            elif neutral is not None and np.all(np.isfinite(neutral[j])):
                out[j] = neutral[j]
                if root >= 0 and np.all(np.isfinite(rn)) and np.all(np.isfinite(neutral[root])):
                    out[j] = rn + (neutral[j] - neutral[root])
                scale[j] = 0.1
            elif np.all(np.isfinite(off[j])) and (root < 0 or np.all(np.isfinite(rn))):
                out[j] = off[j] if root < 0 else rn + off[j]
                scale[j] = 0.05
            else:
                out[j] = np.nan
                scale[j] = 0.0
    return out, scale, (off, vel, seen, missed, t)


def test_keypoint_history_matches_the_row_by_row_reference():
    rng = np.random.default_rng(10)
    hist = KeypointHistory()
    state = (np.full((14, 3), np.nan), np.zeros((14, 3)), np.full(14, -np.inf), np.zeros(14, np.int64), None)
    for f in range(60):
        t = f / 30.0
        pts = rng.normal(0, 0.5, (14, 3)) + np.array([0, 0, 2.5])
        obs = rng.random(14) > (0.7 if 20 <= f < 35 else 0.2)
        pts[~obs] = np.nan
        neutral = None if f % 4 else pts + 0.01
        out, pred, scale = hist.update(t, pts, obs, 0.85, 1.0, neutral)
        want, want_scale, state = _reference_history_step(state, t, pts, obs, 0.85, 1.0, neutral)
        assert np.array_equal(out, want, equal_nan=True), f
        assert np.array_equal(scale, want_scale), f
        assert np.array_equal(pred, ~obs)
        assert np.array_equal(hist.offset, state[0], equal_nan=True) and np.array_equal(hist.vel, state[1])


def test_limb_norm_helpers_equal_numpy_norm():
    from depth_mocap.core.detect.limb_joints import _vnorm
    from depth_mocap.core.vecmath import row_norms as _row_norms

    rng = np.random.default_rng(17)
    for trial in range(300):
        x = rng.normal(size=3) * 10.0 ** rng.integers(-6, 3)
        assert _vnorm(x) == np.linalg.norm(x)
        X = rng.normal(size=(int(rng.integers(1, 40)), 3))
        assert np.array_equal(_row_norms(X), np.linalg.norm(X, axis=1))
        D = X[None, :, :] - X[: min(5, len(X)), None, :]
        assert np.array_equal(np.sqrt(np.add.reduce(D * D, axis=2)), np.linalg.norm(D, axis=2))
    assert math.isnan(_vnorm(np.array([np.nan, 0.0, 1.0])))


def test_capsule_distance_equals_the_segment_by_segment_form():
    """All segments of a chain at once give the numbers of one segment at a time (to rounding: the
    fast form takes the square root of the summed squares where the plain one calls np.hypot, which
    can differ in the last bit; 1e-12 px is a thousand times that at these magnitudes)."""
    from depth_mocap.core.detect.limbs import capsule_distance

    def plain(u, v, pts, radii):
        best = np.full(u.shape, np.inf)
        for a, b, r in zip(pts[:-1], pts[1:], radii):
            ab = b - a
            L2 = float(ab @ ab)
            t = np.zeros(u.shape) if L2 < 1e-9 else np.clip(((u - a[0]) * ab[0] + (v - a[1]) * ab[1]) / L2, 0.0, 1.0)
            best = np.minimum(best, np.hypot(u - (a[0] + t * ab[0]), v - (a[1] + t * ab[1])) - r)
        return np.maximum(best, 0.0)

    rng = np.random.default_rng(5)
    for k in range(200):
        n = int(rng.integers(1, 3000))
        u, v = rng.uniform(-5, 80, n), rng.uniform(-5, 80, n)
        pts = rng.uniform(0, 70, (4, 2))
        if k % 7 == 0:
            pts[2] = pts[1]  # a zero-length segment
        radii = rng.uniform(0.5, 6, 3)
        np.testing.assert_allclose(capsule_distance(u, v, pts, radii), plain(u, v, pts, radii), rtol=0, atol=1e-12)


# -- segmentation and grid fast paths (compared with the plain numpy forms they replace) ----------------
def _reference_block_reduce(d, k):
    """The grid reduction written plainly with np.where and a k x k erosion: the reference form."""
    h, w = d.shape[0] // k, d.shape[1] // k
    d = np.ascontiguousarray(d[: h * k, : w * k])
    valid = d > 0
    zi = np.where(valid, d, np.float32(1e6))
    mn = cv2.erode(zi, np.ones((k, k), np.uint8), anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)[::k, ::k]
    mn_up = cv2.resize(mn, (w * k, h * k), interpolation=cv2.INTER_NEAREST)
    keep = valid & (d < mn_up + np.float32(0.08))
    s = cv2.resize(np.where(keep, d, np.float32(0)), (w, h), interpolation=cv2.INTER_AREA)
    n = cv2.resize(keep.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    frac = cv2.resize(valid.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
    out = np.zeros((h, w), np.float32)
    ok = (frac * 3 >= 1 - 1e-6) & (n > 0)
    out[ok] = s[ok] / n[ok]
    return out


def _messy_depth(rng, h, w):
    d = (rng.random((h, w)) * 9 - 1).astype(np.float32)
    sel = rng.random((h, w))
    d[sel < 0.1] = np.nan
    d[(sel >= 0.1) & (sel < 0.13)] = np.inf
    d[(sel >= 0.13) & (sel < 0.16)] = -np.inf
    d[(sel >= 0.16) & (sel < 0.3)] = 0.0
    d[(sel >= 0.3) & (sel < 0.33)] = -0.0
    return d


def test_block_reduce_and_sanitize_equal_the_plain_forms_on_any_input():
    from depth_mocap.core.detect.grid import _block_reduce

    rng = np.random.default_rng(21)
    for trial in range(150):
        h, w = (int(x) for x in rng.integers(4, 50, 2))
        d = _messy_depth(rng, h, w)
        smooth = cv2.GaussianBlur(rng.random((h, w)).astype(np.float32), (0, 0), 2) * 4  # coherent regions
        smooth[smooth < 1.5] = 0
        for src in (d, smooth):
            for k in (2, 3, 4):
                if min(h, w) >= k:
                    # the exact float64 block sums of today's form against float32 area means: the
                    # same blocks kept, the same means to float32 rounding; depths that are not
                    # finite count as invalid (the reference takes them as depths)
                    want = _reference_block_reduce(np.where(np.isfinite(src), src, np.float32(0)), k)
                    got = _block_reduce(src, k)
                    assert got.dtype == np.float32 and np.array_equal(got > 0, want > 0), (trial, k)
                    np.testing.assert_allclose(got, want, rtol=1e-6, atol=0)
            for arr in (src, src.astype(np.float64)):
                want = np.array(arr, dtype=np.float32, copy=True)
                want[~((want >= 0.3) & (want <= 7.0))] = 0.0
                before = arr.copy()
                got = sanitize_depth(arr, 0.3, 7.0)
                assert got.dtype == np.float32 and np.array_equal(got, want)
                assert np.array_equal(np.signbit(got), np.signbit(want))
                assert np.array_equal(arr, before, equal_nan=True)  # the input is left alone


# the 2026-12 speed round (masked copies through cv2.copyTo), against the forms they replaced
def _old_sanitize(depth_m, lo, hi):
    """grid.sanitize_depth in its plain form (np.copyto into zeros): the reference."""
    d = np.asarray(depth_m, dtype=np.float32)
    ok = d >= lo
    ok &= d <= hi
    out = np.zeros(d.shape, np.float32)
    np.copyto(out, d, where=ok)
    return out


def test_sanitize_depth_equals_the_copyto_form_to_the_bit():
    rng = np.random.default_rng(43)
    for trial in range(300):  # many allocations: each new output must come zero-filled
        shape = tuple(int(x) for x in rng.integers(0, 50, 2))
        d = _messy_depth(rng, *shape)
        for arr in (d, d[:, ::2], d.astype(np.float64), d.T):  # contiguous, strided, float64, transposed
            got, want = sanitize_depth(arr, 0.3, 8.0), _old_sanitize(arr, 0.3, 8.0)
            assert got.dtype == np.float32 and got.shape == want.shape
            assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
            assert got is not arr and not np.shares_memory(got, arr)


def _old_masked(keep, d):
    """_block_reduce's masking in its plain form, np.where(keep, d, np.float32(0)): the reference."""
    return np.where(keep, d, np.float32(0))


def test_block_reduce_masked_copy_equals_np_where_to_the_bit():
    from depth_mocap.core.detect.grid import _block_reduce

    rng = np.random.default_rng(44)
    for trial in range(300):
        shape = tuple(int(x) for x in rng.integers(1, 60, 2))
        d = _messy_depth(rng, *shape)
        keep = rng.random(shape) < rng.uniform(0, 1)
        got = cv2.copyTo(d, keep.view(np.uint8))
        assert np.array_equal(got.view(np.uint32), _old_masked(keep, d).view(np.uint32))
    # the whole reduction against the form with np.where, on sanitised depth (to float32 rounding:
    # today's sums are exact, the reference's float32 area means round)
    for trial in range(100):
        k = int(rng.integers(1, 6))
        shape = tuple(int(x) for x in rng.integers(k, 80, 2))
        d = _old_sanitize(_messy_depth(rng, *shape), 0.3, 8.0)
        got, want = _block_reduce(d, k), _reference_block_reduce(d, k)
        assert np.array_equal(got > 0, want > 0)
        np.testing.assert_allclose(got, want, rtol=1e-6, atol=0)


def test_crop_depth_masked_copy_equals_np_where_to_the_bit():
    """The np.where form replaced by a masked cv2.copyTo: the tracker's crop depth
    (np.where(mask, depth[v0:v1, u0:u1], 0).astype(np.float32), a strided slice)."""
    rng = np.random.default_rng(45)
    for trial in range(300):
        shape = tuple(int(x) for x in rng.integers(1, 70, 2))
        z = _messy_depth(rng, *shape)
        fg = rng.random(shape) < rng.uniform(0, 1)
        v0, u0 = (int(x) for x in rng.integers(0, 3, 2))
        sl = z[v0:, u0:]
        if sl.size == 0:
            continue
        m = np.ascontiguousarray(fg[v0:, u0:])
        got = cv2.copyTo(sl, m.view(np.uint8)).astype(np.float32, copy=False)
        want = np.where(m, sl, 0).astype(np.float32)
        assert got.dtype == want.dtype and np.array_equal(got.view(np.uint32), want.view(np.uint32))


def _old_front_depth_slope(z, front, direction):
    """limbs.front_depth_slope in its plain form (np.where(..., g, 0).astype(np.float32)): the reference."""
    wgt = (front & (z > 0)).astype(np.float32)
    if not wgt.any():
        return np.zeros(z.shape, np.float32)
    zs = cv2.GaussianBlur(z.astype(np.float32) * wgt, (5, 5), 1.0) \
        / np.maximum(cv2.GaussianBlur(wgt, (5, 5), 1.0), 1e-6)
    gx = cv2.Sobel(zs, cv2.CV_32F, 1, 0, ksize=3) * 0.125
    gy = cv2.Sobel(zs, cv2.CV_32F, 0, 1, ksize=3) * 0.125
    dx, dy = np.float32(direction[0]), np.float32(direction[1])
    g = gx * dx + gy * dy
    across = gy * dx - gx * dy
    return np.where((wgt > 0) & (np.abs(g) > np.abs(across)), g, 0).astype(np.float32)


def test_front_depth_slope_equals_the_np_where_form():
    from depth_mocap.core.detect.limbs import front_depth_slope

    rng = np.random.default_rng(46)
    for trial in range(200):
        shape = tuple(int(x) for x in rng.integers(1, 60, 2))
        z = rng.uniform(1.5, 3.5, shape).astype(np.float32)
        z[rng.random(shape) < 0.2] = 0.0
        front = rng.random(shape) < rng.uniform(0, 1)
        ang = rng.uniform(-np.pi, np.pi)
        d = np.array([np.cos(ang), np.sin(ang)])
        got, want = front_depth_slope(z, front, d), _old_front_depth_slope(z, front, d)
        assert got.dtype == np.float32 and np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_normals_and_plane_fit_equal_np_cross_and_np_cov():
    from depth_mocap.core.detect import segment as S

    rng = np.random.default_rng(22)
    for trial in range(60):
        h, w = (int(x) for x in rng.integers(8, 40, 2))
        P = rng.normal(0, 1, (h, w, 3)).astype(np.float32)
        valid = rng.random((h, w)) > 0.2
        P[trial % 3 == 0] = 0.0  # some rows of zero points: zero normals
        for step in (1, 2, 3):
            # whole-image normals against np.cross / np.linalg.norm (Eq. 3.7, 3.8)
            n, ok = S.surface_normals(P, valid, step)
            s = step
            if h > 2 * s and w > 2 * s:
                c = np.cross(P[2 * s:, s:-s] - P[:-2 * s, s:-s], P[s:-s, 2 * s:] - P[s:-s, :-2 * s])
                nrm = np.linalg.norm(c, axis=-1)
                assert np.array_equal(n[s:-s, s:-s], c / np.maximum(nrm, 1e-12)[..., None])
                okc = (valid[2 * s:, s:-s] & valid[:-2 * s, s:-s] & valid[s:-s, 2 * s:] & valid[s:-s, :-2 * s]
                       & valid[s:-s, s:-s] & (nrm > 1e-12))
                assert np.array_equal(ok[s:-s, s:-s], okc) and not ok[:s].any() and not ok[:, -s:].any()
            # normals at chosen pixels, some near or beyond the border
            vs = rng.integers(-2, h + 2, 50)
            us = rng.integers(-2, w + 2, 50)
            vs, us = np.clip(vs, 0, h - 1), np.clip(us, 0, w - 1)
            got_n, got_ok = S.normals_at(P, valid, vs, us, step)
            inb = (vs >= s) & (vs < h - s) & (us >= s) & (us < w - s)
            v, u = np.where(inb, vs, s), np.where(inb, us, s)
            want_ok = inb & valid[v + s, u] & valid[v - s, u] & valid[v, u + s] & valid[v, u - s]
            c = np.cross(P[v + s, u] - P[v - s, u], P[v, u + s] - P[v, u - s])
            nrm = np.linalg.norm(c, axis=1)
            want_ok &= nrm > 1e-12
            assert np.array_equal(got_ok, want_ok)
            assert np.array_equal(got_n, c / np.maximum(nrm, 1e-12)[:, None])
        # the plane fit against np.mean / np.cov
        pts = rng.normal(0, 1, (int(rng.integers(3, 3000)), 3)) * [2.0, 0.05, 3.0] + rng.normal(0, 2, 3)
        hint = np.array([0.0, -1.0, 0.0])
        c0 = pts.mean(axis=0)
        wv, V = np.linalg.eigh(np.cov((pts - c0).T))
        nn = V[:, 0] if V[:, 0] @ hint >= 0 else -V[:, 0]
        got_n, got_d = S._fit_plane(pts, hint)
        assert np.array_equal(got_n, nn / np.linalg.norm(nn)) and got_d == float(-nn @ c0)


def test_template_rasterisation_equals_the_vector_form():
    from depth_mocap.core.detect.body import BodyCalibration
    from depth_mocap.core.detect.template_model import HNTTemplate, _neck_widths, _waist_dims

    def reference_polygons(t):
        p, a, b, T = t.params, t.axis, t.side, t.shoulder_mid
        wT, hT = p[3], p[4]
        torso = np.array([T - b * wT / 2, T + b * wT / 2, T + b * wT / 2 - a * hT, T - b * wT / 2 - a * hT])
        nh = float(p[9])
        wn1, wn2 = _neck_widths(wT, t.calib)
        neck = np.array([T - b * wn2 / 2, T + b * wn2 / 2, T + b * wn1 / 2 + a * nh, T - b * wn1 / 2 + a * nh])
        W, aw = t.waist, t.waist_axis
        bw = np.array([-aw[1], aw[0]])
        ww1, ww2, hw = _waist_dims(wT, t.calib, t.px_per_m, t.fore)
        waist = np.array([W - bw * ww1 / 2, W + bw * ww1 / 2, W + bw * ww2 / 2 - aw * hw, W - bw * ww2 / 2 - aw * hw])
        hc = t.head_centre
        return {"torso": torso, "neck": neck, "waist": waist, "head": np.array([hc[0], hc[1], p[7]])}

    rng = np.random.default_rng(23)
    calib = BodyCalibration.from_height(1.75)
    for trial in range(300):
        prm = np.array([rng.uniform(10, 50), rng.uniform(10, 40), rng.normal(0, 0.4), rng.uniform(8, 20),
                        rng.uniform(10, 25), rng.normal(0, 0.3), rng.uniform(3, 8), rng.uniform(2, 6),
                        rng.normal(0, 0.3), rng.uniform(0.5, 4)])
        if trial % 7 == 0:
            prm[:2] = np.round(prm[:2] * 2) / 2  # half-pixel positions: rounding ties
        t = HNTTemplate(prm, 0.0, True, float(rng.uniform(20, 60)), calib, fore=float(rng.uniform(0.5, 1)))
        want = reference_polygons(t)
        got = t.polygons()
        assert all(np.array_equal(got[k], want[k]) and got[k].dtype == want[k].dtype for k in want)
        shape = (60, 70)
        parts = t.rasterize(shape)
        for name in ("torso", "neck", "waist"):
            m = np.zeros(shape, np.uint8)
            cv2.fillConvexPoly(m, np.round(want[name] * 16).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
            assert parts[name].dtype == bool and np.array_equal(parts[name], m.astype(bool)), (trial, name)
        m = np.zeros(shape, np.uint8)
        hx, hy, r = want["head"]
        cv2.circle(m, (int(round(hx * 16)), int(round(hy * 16))), int(round(r * 16)), 1, -1, shift=4)
        assert np.array_equal(parts["head"], m.astype(bool))
        assert np.array_equal(parts["trunk"], parts["torso"] | parts["neck"] | parts["waist"] | parts["head"])


# -- HNT template scoring and hypotheses ---------------------------------------------------------------
def _reference_score_params(P, mask, calib, s, up_angle, measured, predicted=None, fore=1.0):
    """score_params part by part (the plain form the one-pass scorer must equal): (logp, N, temporal)."""
    from depth_mocap.core.detect import template_model as T

    n = len(P)
    x, y = P[:, 0:1], P[:, 1:2]
    al = P[:, 2:3] + up_angle
    ax_, ay_ = np.sin(al), -np.cos(al)
    bx_, by_ = -ay_, ax_
    wT, hT, r0, c, nh = P[:, 3:4], P[:, 4:5], P[:, 7:8], P[:, 6:7], P[:, 9:10]
    wn1, wn2 = T._neck_widths(wT, calib)
    ww1, ww2, hw = T._waist_dims(wT, calib, s, fore)
    U, V = np.empty((n, T._N_SAMPLES)), np.empty((n, T._N_SAMPLES))
    i1 = T._N_TORSO + T._N_NECK + 2 * T._N_BUF
    S1, T1 = np.empty((n, i1)), np.empty((n, i1))
    a, b = T._N_TORSO, T._N_TORSO + T._N_NECK
    S1[:, :a], T1[:, :a] = T._TS_OFF * wT, -T._TT * hT
    S1[:, a:b] = T._NS_OFF * (0.5 * (wn2 + (wn1 - wn2) * T._NT))
    T1[:, a:b] = T._NT * nh
    sb = wn2 / 2 + 0.12 * wT + T._BS * (0.22 * wT)
    tb = T._BT_NECK * nh + 0.04 * hT
    S1[:, b:b + T._N_BUF], S1[:, b + T._N_BUF:] = sb, -sb
    T1[:, b:b + T._N_BUF], T1[:, b + T._N_BUF:] = tb, tb
    U[:, :i1] = x + S1 * bx_ + T1 * ax_
    V[:, :i1] = y + S1 * by_ + T1 * ay_
    phi, be = P[:, 5:6], P[:, 8:9]
    ahx, ahy = np.cos(phi) * ax_ - np.sin(phi) * ay_, np.sin(phi) * ax_ + np.cos(phi) * ay_
    hx, hy = x + ax_ * nh + ahx * c, y + ay_ * nh + ahy * c
    i2, i3 = i1 + T._N_HEAD, i1 + T._N_HEAD + T._N_HBUF
    U[:, i1:i2], V[:, i1:i2] = hx + r0 * T._HR * T._HA_COS, hy + r0 * T._HR * T._HA_SIN
    angb = np.arctan2(ahy, ahx) + T._HB_ANG
    U[:, i2:i3], V[:, i2:i3] = hx + r0 * T._HB_RAD * np.cos(angb), hy + r0 * T._HB_RAD * np.sin(angb)
    awx, awy = np.cos(be) * ax_ - np.sin(be) * ay_, np.sin(be) * ax_ + np.cos(be) * ay_
    wx, wy = x - ax_ * hT, y - ay_ * hT
    sbw = ww1 / 2 + 0.08 * wT + T._BS_WAIST * wT
    S3 = np.concatenate((T._WS_OFF * (0.5 * (ww1 + (ww2 - ww1) * T._WT_)), sbw, -sbw), axis=1)
    T3 = np.concatenate((-T._WT_ * hw, T._BT_WAIST * hw, T._BT_WAIST * hw))
    U[:, i3:], V[:, i3:] = wx + S3 * (-awy) + T3 * awx, wy + S3 * awx + T3 * awy
    fg = T._lookup(mask, U, V)
    f = np.add.reduceat(fg, T._SPLITS, axis=1, dtype=np.float64) / T._COUNTS[None]
    f_t, f_n, f_nb1, f_nb2, f_h, f_hb, f_w, f_wb1, f_wb2 = f.T
    N = np.stack((1 - f_h, f_hb, 1 - f_n, 0.5 * (f_nb1 + f_nb2), 1 - f_t, 1 - f_w, 0.5 * (f_wb1 + f_wb2)), axis=1)
    loglik = -(N * T._LAMBDA[None]).sum(axis=1)
    mu, sig = T._priors(calib, s, measured, fore)
    q = np.concatenate((r0, wT, hT, c, nh, c + nh + hT), axis=1)
    logprior = -0.5 * (((q - mu[None]) / sig[None]) ** 2).sum(axis=1)
    logprior -= 0.5 * ((P[:, 5] / 0.45) ** 2 + (P[:, 8] / 0.5) ** 2)
    temporal = np.zeros(n)
    if predicted is not None:
        d_pos = np.hypot(x[:, 0] - predicted[0], y[:, 0] - predicted[1]) / (0.04 * s)
        d_head = np.hypot(hx[:, 0] - predicted[10], hy[:, 0] - predicted[11]) / (0.05 * s)
        temporal = -0.5 * (d_pos ** 2 + d_head ** 2 + ((P[:, 2] - predicted[2]) / 0.15) ** 2)
    return loglik + logprior + temporal, N, temporal


def _body_mask(rng, h=90, w=70):
    """A rough person silhouette (head, trunk, limbs) with holes and specks."""
    m = np.zeros((h, w), np.uint8)
    cx = w / 2 + rng.normal(0, 3)
    cv2.circle(m, (int(cx), int(h * 0.12)), int(rng.uniform(4, 7)), 1, -1)
    cv2.rectangle(m, (int(cx - 10), int(h * 0.22)), (int(cx + 10), int(h * 0.55)), 1, -1)
    for side in (-1, 1):
        ang = rng.uniform(0.2, 2.6)
        e = (int(cx + side * 10 + side * 25 * math.sin(ang)), int(h * 0.25 + 25 * math.cos(ang)))
        cv2.line(m, (int(cx + side * 9), int(h * 0.25)), e, 1, int(rng.integers(3, 6)))
        cv2.line(m, (int(cx + side * 5), int(h * 0.55)), (int(cx + side * rng.uniform(5, 20)), h - 3), 1, 6)
    m = m.astype(bool)
    return m ^ (rng.random((h, w)) < 0.01)


def test_template_scorer_equals_the_part_by_part_form_row_by_row():
    from depth_mocap.core.detect.body import BodyCalibration
    from depth_mocap.core.detect.template_model import score_params
    from depth_mocap.core.detect.template_search import _perturb

    rng = np.random.default_rng(31)
    calib = BodyCalibration.from_height(1.75)
    for trial in range(120):
        mask = _body_mask(rng) if trial % 3 else _blobs(rng, 60, 50)
        s, up, fore = float(rng.uniform(30, 80)), float(rng.normal(0, 0.3)), float(rng.uniform(0.5, 1))
        base = np.array([35, 22, rng.normal(0, 0.3), 0.35 * s, 0.5 * s, 0, 0.15 * s, 0.1 * s, 0, 0.06 * s])
        n = int(rng.integers(1, 80))
        P = _perturb(rng, base, n, float(rng.uniform(0.3, 4)), 0.03 * s)
        if trial % 5 == 0:
            P[rng.integers(n), rng.integers(10)] = (np.nan, np.inf, -np.inf)[trial % 3]
        if trial % 7 == 0:
            P[:, 0:2] = np.round(P[:, 0:2] * 2) / 2  # half-pixel positions
        pred = None if trial % 4 == 0 else np.r_[base, rng.uniform(20, 50, 2)]
        with np.errstate(invalid="ignore"):
            want = _reference_score_params(P, mask, calib, s, up, bool(trial % 2), pred, fore)
            got = score_params(P, mask, calib, s, up, bool(trial % 2), pred, fore, with_temporal=True)
            for w_, g_ in zip(want, got):
                assert g_.shape == w_.shape and np.array_equal(g_, w_, equal_nan=True), trial
            # each row's score depends on that row only (fit_template reuses scores across batches)
            for j in rng.choice(n, size=min(n, 4), replace=False):
                one = score_params(P[j:j + 1], mask, calib, s, up, bool(trial % 2), pred, fore, with_temporal=True)
                assert all(np.array_equal(o[0], g_[j], equal_nan=True) for o, g_ in zip(one, got)), (trial, j)


def test_perturb_and_head_centre_equal_the_array_forms():
    from depth_mocap.core.detect.body import BodyCalibration
    from depth_mocap.core.detect.template_search import _STEP, HNTTemplate, _head_centre_xy, _perturb

    calib = BodyCalibration.from_height(1.7)
    rng = np.random.default_rng(8)
    for trial in range(200):
        base = rng.normal(5, 3, 10)
        base[9] = rng.uniform(-1, 3)  # h_N on both sides of the 1 px floor of its step
        n, scale, unit = int(rng.integers(1, 50)), float(rng.uniform(0.1, 2)), float(rng.uniform(0.5, 3))
        seed = int(rng.integers(1 << 30))
        r1, r2 = np.random.default_rng(seed), np.random.default_rng(seed)
        step = _STEP.copy()
        step[[0, 1]] *= unit
        for i in (3, 4, 6, 7):
            step[i] *= base[i]
        step[9] *= max(base[9], 1.0)
        want = base[None] + r1.standard_normal((n, 10)) * step[None] * scale
        want[:, 9] = np.maximum(want[:, 9], 0.5)
        assert np.array_equal(_perturb(r2, base, n, scale, unit), want)
        assert r1.bit_generator.state == r2.bit_generator.state  # the same draws
        t = HNTTemplate(base, 0.0, True, 40.0, calib)
        assert np.array_equal(np.array(_head_centre_xy(base)), t.head_centre)


def _reference_thesis_initial_params(mask, calib, s, up_angle):
    """thesis_initial_params scanning every step and every shoulder row (the plain form the blocked
    scan must equal)."""
    from depth_mocap.core.detect.template_model import _lookup, _priors

    vs, us = np.nonzero(mask)
    if vs.size < 20:
        return None
    cog = np.array([us.mean(), vs.mean()])
    h, w = mask.shape
    if not _lookup(mask, np.array([cog[0]]), np.array([cog[1]]))[0]:
        j = int(np.argmin((us - cog[0]) ** 2 + (vs - cog[1]) ** 2))
        cog = np.array([us[j], vs[j]], dtype=np.float64)
    R = int(max(h, w))
    steps = np.arange(R, dtype=np.float64)
    ang = up_angle + np.radians(np.arange(-60, 61, 10)) + np.pi / 2
    d = np.stack((np.cos(ang), np.sin(ang)), axis=1)

    def run_len(origin, dirs):
        inside = _lookup(mask, origin[..., 0, None] + dirs[..., 0, None] * steps,
                         origin[..., 1, None] + dirs[..., 1, None] * steps)
        inside[..., 0] = True
        return np.argmin(inside, axis=-1).astype(np.float64)

    lens = run_len(np.broadcast_to(cog, (len(d), 2)), d) + run_len(np.broadcast_to(cog, (len(d), 2)), -d)
    i = int(np.argmin(lens))
    width, seg_dir = float(lens[i]), d[i]
    axis = np.array([seg_dir[1], -seg_dir[0]])
    if axis @ np.array([math.sin(up_angle), -math.cos(up_angle)]) < 0:
        axis = -axis
    fwd, bwd = run_len(cog[None], seg_dir[None])[0], run_len(cog[None], -seg_dir[None])[0]
    centre = cog + seg_dir * 0.5 * (fwd - bwd)
    ts = np.arange(0, R, dtype=np.float64)
    pts = centre[None] + axis[None] * ts[:, None]
    narrow = ((run_len(pts, np.broadcast_to(seg_dir, pts.shape)) + run_len(pts, np.broadcast_to(-seg_dir, pts.shape))
               < 0.9 * width) & _lookup(mask, pts[:, 0], pts[:, 1]))
    cand = np.nonzero(narrow & (ts > 0.15 * calib.torso_height_m * s))[0]
    t_sh = calib.torso_height_m * s * 0.6 if cand.size == 0 else float(ts[cand[0]])
    shoulder_mid = centre + axis * t_sh
    alpha = math.atan2(axis[0], -axis[1]) - up_angle
    alpha = (alpha + math.pi) % (2 * math.pi) - math.pi
    mu, _ = _priors(calib, s, False)
    wT = min(width, mu[1] * 1.15) if width > 0.5 * mu[1] else mu[1]
    return np.array([shoulder_mid[0], shoulder_mid[1], alpha, wT, mu[2], 0.0, mu[3], mu[0], 0.0, mu[4]])


def test_thesis_initial_params_equals_the_full_scan():
    from depth_mocap.core.detect.body import BodyCalibration
    from depth_mocap.core.detect.template import thesis_initial_params

    calib = BodyCalibration.from_height(1.75)
    rng = np.random.default_rng(12)
    for trial in range(150):
        if trial % 10 == 0:
            mask = np.ones((int(rng.integers(5, 40)), int(rng.integers(5, 40))), bool)  # runs that never end
        elif trial % 3:
            mask = _body_mask(rng, int(rng.integers(60, 140)), int(rng.integers(50, 90)))
        else:
            mask = _blobs(rng, 70, 60, level=float(rng.uniform(0.45, 0.55)))
        s, up = float(rng.uniform(20, 90)), float(rng.normal(0, 0.4))
        want = _reference_thesis_initial_params(mask, calib, s, up)
        got = thesis_initial_params(mask, calib, s, up)
        assert (want is None) == (got is None) and (want is None or np.array_equal(got, want)), trial


def test_skeleton_graph_uv_is_the_stacked_node_coordinates():
    rng = np.random.default_rng(4)
    sk = thin(_body_mask(rng))
    g = SkeletonGraph.build(sk, np.array([35.0, 40.0]))
    nodes = rng.integers(0, g.vs.size, 30)
    for sel in (nodes, nodes[:1], np.zeros(0, np.int64)):
        want = np.stack((g.us[sel], g.vs[sel]), axis=-1).astype(np.float64)
        got = g.uv(sel)
        assert got.dtype == want.dtype and np.array_equal(got, want)
