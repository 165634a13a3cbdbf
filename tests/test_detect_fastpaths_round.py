"""Fast paths of the 2026-12 speed round give the same numbers as the forms they replaced.

Like ``test_detect_fastpaths.py``: each test keeps the replaced form here and compares it with the
current code exactly, on random input.
"""
from __future__ import annotations

import numpy as np


def _old_sanitize(depth_m, lo, hi):
    """grid.sanitize_depth before the round (np.copyto into zeros)."""
    d = np.asarray(depth_m, dtype=np.float32)
    ok = d >= lo
    ok &= d <= hi
    out = np.zeros(d.shape, np.float32)
    np.copyto(out, d, where=ok)
    return out


def _garbage(rng, shape):
    """float32 images with NaN, +-inf, negative, zero and -0.0 values."""
    d = rng.uniform(-1, 9, shape).astype(np.float32)
    pick = rng.random(shape)
    d[pick < 0.05] = np.nan
    d[(pick >= 0.05) & (pick < 0.08)] = np.inf
    d[(pick >= 0.08) & (pick < 0.1)] = -np.inf
    d[(pick >= 0.1) & (pick < 0.15)] = 0.0
    d[(pick >= 0.15) & (pick < 0.17)] = -0.0
    return d


def test_sanitize_depth_equals_the_copyto_form_to_the_bit():
    from depth_mocap.core.detect.grid import sanitize_depth

    rng = np.random.default_rng(43)
    for trial in range(300):  # many allocations: each new output must come zero-filled
        shape = tuple(int(x) for x in rng.integers(0, 50, 2))
        d = _garbage(rng, shape)
        for arr in (d, d[:, ::2], d.astype(np.float64), d.T):  # contiguous, strided, float64, transposed
            got, want = sanitize_depth(arr, 0.3, 8.0), _old_sanitize(arr, 0.3, 8.0)
            assert got.dtype == np.float32 and got.shape == want.shape
            assert np.array_equal(got.view(np.uint32), want.view(np.uint32))
            assert got is not arr and not np.shares_memory(got, arr)


def _old_masked(keep, d):
    """np.where(keep, d, np.float32(0)) of _block_reduce before the round."""
    return np.where(keep, d, np.float32(0))


def test_block_reduce_masked_copy_equals_np_where_to_the_bit():
    import cv2

    from depth_mocap.core.detect.grid import _block_reduce

    rng = np.random.default_rng(44)
    for trial in range(300):
        shape = tuple(int(x) for x in rng.integers(1, 60, 2))
        d = _garbage(rng, shape)
        keep = rng.random(shape) < rng.uniform(0, 1)
        got = cv2.copyTo(d, keep.view(np.uint8))
        assert np.array_equal(got.view(np.uint32), _old_masked(keep, d).view(np.uint32))
    # the whole reduction against the form with np.where, on sanitised depth
    for trial in range(100):
        k = int(rng.integers(1, 6))
        shape = tuple(int(x) for x in rng.integers(k, 80, 2))
        d = _old_sanitize(_garbage(rng, shape), 0.3, 8.0)
        got = _block_reduce(d, k)
        h, w = d.shape[0] // k, d.shape[1] // k
        dd = np.ascontiguousarray(d[: h * k, : w * k])
        valid = dd > 0
        zi = np.fmax(dd, np.float32(1e6) * ~valid)
        mn = cv2.erode(zi, np.ones((k, k), np.uint8), anchor=(0, 0), borderType=cv2.BORDER_REPLICATE)[::k, ::k]
        mn_up = cv2.resize(mn, (w * k, h * k), interpolation=cv2.INTER_NEAREST)
        keep = (dd < mn_up + np.float32(0.08)) & valid
        s = cv2.resize(_old_masked(keep, dd), (w, h), interpolation=cv2.INTER_AREA)
        n = cv2.resize(keep.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
        frac = cv2.resize(valid.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
        want = np.zeros((h, w), np.float32)
        ok = (frac * 3 >= 1 - 1e-6) & (n > 0)
        want[ok] = s[ok] / n[ok]
        assert np.array_equal(got.view(np.uint32), want.view(np.uint32))


def test_crop_depth_masked_copy_equals_np_where_to_the_bit():
    """The np.where form replaced by a masked cv2.copyTo: the tracker's crop depth
    (np.where(mask, depth[v0:v1, u0:u1], 0).astype(np.float32), a strided slice)."""
    import cv2

    rng = np.random.default_rng(45)
    for trial in range(300):
        shape = tuple(int(x) for x in rng.integers(1, 70, 2))
        z = _garbage(rng, shape)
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
    """limbs.front_depth_slope before the round (np.where(..., g, 0).astype(np.float32))."""
    import cv2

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
