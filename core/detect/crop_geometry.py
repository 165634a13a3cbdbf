"""Windows and line maps on the subject's crop (working-grid pixels, :mod:`.grid`) that the detector's
stages share: the rows and columns holding a disc or a band, signed offsets to lines, and the
quarter points of a path.
"""
from __future__ import annotations

import math

import numpy as np

from .accel import compiled

__all__ = ["line_maps"]


def _disc_window(centre: np.ndarray, radius: float, shape: tuple[int, int]) -> tuple[slice, slice]:
    """(rows, columns) slices of an (h, w) image holding every pixel within ``radius`` (px) of
    ``centre`` ((2,) u, v), with a pixel to spare each way; the whole image when they are not finite."""
    h, w = shape
    cu, cv_, r = float(centre[0]), float(centre[1]), float(radius)
    if not (math.isfinite(cu) and math.isfinite(cv_) and math.isfinite(r)):
        return slice(0, h), slice(0, w)
    r = abs(r)
    v0, v1 = min(max(math.floor(cv_ - r) - 1, 0), h), min(max(math.ceil(cv_ + r) + 2, 0), h)
    u0, u1 = min(max(math.floor(cu - r) - 1, 0), w), min(max(math.ceil(cu + r) + 2, 0), w)
    return slice(v0, max(v0, v1)), slice(u0, max(u0, u1))


def _open_grid(shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """``np.ogrid[0:h, 0:w]`` (rows (h, 1), columns (1, w), intp) without its index-trick overhead."""
    h, w = shape
    return np.arange(h, dtype=np.intp)[:, None], np.arange(w, dtype=np.intp)[None, :]


def line_maps(shape: tuple[int, int], points: np.ndarray, dirs: np.ndarray, scales: np.ndarray) -> np.ndarray:
    """Signed offsets of every pixel of an (h, w) crop along directions (grid px): map ``k`` is
    ``scales[k] * ((u - points[k, 0]) * dirs[k, 0] + (v - points[k, 1]) * dirs[k, 1])`` (u the
    column, v the row), (k, h, w) float64. With a unit normal of a line it is the pixel's signed
    distance to that line (the crotch line, the trunk axis, the hip midline of Sec. 3.2.6-3.2.7);
    scales of +-1 give either side. The kernel writes all maps in one pass with the same products
    and sums as the broadcast array form."""
    kern = compiled(_line_maps_loop)
    if kern is not None:
        return kern(shape[0], shape[1], np.ascontiguousarray(points, np.float64), np.ascontiguousarray(dirs, np.float64),
                    np.ascontiguousarray(scales, np.float64))
    vv, uu = _open_grid(shape)
    out = np.empty((len(scales),) + tuple(shape))
    for k in range(len(scales)):
        np.multiply(scales[k], (uu - points[k, 0]) * dirs[k, 0] + (vv - points[k, 1]) * dirs[k, 1], out=out[k])
    return out


def _line_maps_loop(h, w, points, dirs, scales):
    """numba kernel of :func:`line_maps`: per pixel and map the column and row terms, their sum and
    its scaling, in the array form's order."""
    m = scales.shape[0]
    out = np.empty((m, h, w))
    for k in range(m):
        p0, p1, d0, d1, sc = points[k, 0], points[k, 1], dirs[k, 0], dirs[k, 1], scales[k]
        for v in range(h):
            row = (v - p1) * d1
            for u in range(w):
                out[k, v, u] = sc * ((u - p0) * d0 + row)
    return out


def _band_window(origin: np.ndarray, axis: np.ndarray, side: np.ndarray, t_lo: float, t_hi: float, half: float,
                 shape: tuple[int, int]) -> tuple[slice, slice]:
    """(rows, columns) slices of an (h, w) image holding every pixel whose offset ``r`` from
    ``origin`` has ``t_lo < -r . axis < t_hi`` and ``|r . side| < half`` (the corners of that
    parallelogram, two pixels to spare each way); the whole image when it is degenerate or not finite."""
    h, w = shape
    a0, a1, s0, s1 = float(axis[0]), float(axis[1]), float(side[0]), float(side[1])
    det = s0 * a1 - a0 * s1  # of (t, lat) = ((-a0, -a1), (s0, s1)) r
    vals = (a0, a1, s0, s1, det, float(t_lo), float(t_hi), float(half), float(origin[0]), float(origin[1]))
    if not all(math.isfinite(x) for x in vals) or abs(det) < 1e-6:
        return slice(0, h), slice(0, w)
    us_, vs_ = [], []
    for tt in (float(t_lo), float(t_hi)):
        for ll in (-float(half), float(half)):
            us_.append((s1 * tt + a1 * ll) / det)
            vs_.append((-s0 * tt - a0 * ll) / det)
    cu, cv_ = float(origin[0]), float(origin[1])
    u0, u1 = min(max(math.floor(cu + min(us_)) - 2, 0), w), min(max(math.ceil(cu + max(us_)) + 3, 0), w)
    v0, v1 = min(max(math.floor(cv_ + min(vs_)) - 2, 0), h), min(max(math.ceil(cv_ + max(vs_)) + 3, 0), h)
    return slice(v0, max(v0, v1)), slice(u0, max(u0, u1))


def _quarter_points(n: int) -> list[int]:
    """``np.linspace(0, n - 1, 4).round().astype(int)`` as a list (the same products, rounded half
    to even as np.round does)."""
    step = (n - 1) / 3
    return [0, round(step), round(2 * step), n - 1]
