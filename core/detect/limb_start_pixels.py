"""Where a limb's geodesic distance starts (the per-limb fit, :mod:`.limb_fit`): the limb's pixels
nearest to its root joint in the image (:func:`limb_sources`), or in 3D for the arms when the image's
are far from the root in 3D (a fist raised to the shoulder).

All arrays are on the working-grid crop of the subject (see :mod:`.grid`).
"""
from __future__ import annotations

import math

import numpy as np

from ..vecmath import row_norms
from .accel import compiled
from .grid import pixels_of
from .robust import median

__all__ = ["limb_sources", "SOURCES_3D", "SOURCE_SWITCH_M", "SOURCE_MIN_PX"]


def limb_sources(limb_mask: np.ndarray, P: np.ndarray, root_uv: np.ndarray,
                 has_depth: np.ndarray | None = None) -> np.ndarray | None:
    """Start pixels of a limb's geodesic distance: its pixels nearest to the root joint whose depth
    agrees with the limb near the root (a stray pixel of another depth never starts it).
    has_depth: ``P[..., 2] > 0`` when the caller has it already. Returns an (h, w) bool image or None."""
    vs, us = pixels_of(limb_mask & (P[..., 2] > 0 if has_depth is None else has_depth))
    close = _source_index(us, vs, P[vs, us, 2].astype(np.float64), root_uv)
    if close is None:
        return None
    src = np.zeros(limb_mask.shape, bool)
    src[vs[close], us[close]] = True
    return src


def _source_index(us: np.ndarray, vs: np.ndarray, zl: np.ndarray, root_uv: np.ndarray) -> np.ndarray | None:
    """:func:`limb_sources` on a limb's pixel lists (us, vs: its pixels with depth, raster order; zl:
    their depths, float64): the indices (ascending) of its start pixels, or None."""
    if vs.size < 4:
        return None
    dd = (us - root_uv[0]) ** 2 + (vs - root_uv[1]) ** 2
    kern = compiled(_start_pixels_loop)
    if kern is not None:
        idx = kern(dd, np.ascontiguousarray(zl, dtype=np.float64), 1.0, True, 0)
        return idx if idx.size else None
    kth = int(0.15 * (dd.size - 1))
    near_root = dd <= np.partition(dd, kth)[kth] + 1.0
    z_ref = float(median(zl[near_root]))
    okz = np.abs(zl - z_ref) < 0.15
    if not okz.any():
        return None
    dmin = float(dd[okz].min())
    return np.flatnonzero(okz & (dd <= (math.sqrt(dmin) + 1.5) ** 2))


#: the limbs whose geodesic may start at the pixels nearest to the root joint in 3D rather than in
#: the image: a fist raised to the shoulder lies next to the shoulder in the image, and a medial
#: line started there runs the arm backwards. The 3D start is taken when the image start lies
#: SOURCE_SWITCH_M farther from the root in 3D than the limb's nearest pixel does. Only then: always
#: starting in 3D cost the arm coming back from behind the back 10 points of its elbows and wrists
#: found, and the upper-body mode 1 cm of wrist error on the sample clip. Legs keep the image start:
#: the hip's depth is only the trunk model's, and on the accuracy matrix a 3D start gave 1.9 % more
#: ankles, 15.8 cm off in the median
SOURCES_3D = ("left_arm", "right_arm")
SOURCE_SWITCH_M = 0.15
#: the 3D start takes at least this many pixels (one stray pixel nearest to the root would start a
#: geodesic that reaches nothing)
SOURCE_MIN_PX = 10


def _source_index_3d(dd: np.ndarray, zl: np.ndarray, grid_px_m: float) -> np.ndarray | None:
    """:func:`_source_index` by 3D distance: the indices (ascending) of a limb's start pixels among
    its points, given their distances ``dd`` (n,) from the root joint and depths ``zl`` (n,) (m,
    raster order): of those whose depth agrees (15 cm) with the median depth of the 15 % of the
    limb nearest to the root, the ones within 1.5 grid pixels (``grid_px_m``) of the nearest one,
    and at least the :data:`SOURCE_MIN_PX` nearest. None below 4 points."""
    if dd.size < 4:
        return None
    kern = compiled(_start_pixels_loop)
    if kern is not None:
        idx = kern(np.ascontiguousarray(dd, dtype=np.float64), np.ascontiguousarray(zl, dtype=np.float64),
                   float(grid_px_m), False, SOURCE_MIN_PX)
        return idx if idx.size else None
    kth = int(0.15 * (dd.size - 1))
    near_root = dd <= np.partition(dd, kth)[kth] + grid_px_m
    z_ref = float(median(zl[near_root]))
    okz = np.abs(zl - z_ref) < 0.15
    if not okz.any():
        return None
    dz = dd[okz]
    lim = float(dz.min()) + 1.5 * grid_px_m
    if dz.size >= SOURCE_MIN_PX:
        lim = max(lim, float(np.partition(dz, SOURCE_MIN_PX - 1)[SOURCE_MIN_PX - 1]))
    return np.flatnonzero(okz & (dd <= lim))


def _start_pixels_loop(dd, zl, near_pad, image, min_px):
    """numba kernel of :func:`_source_index` (``image``: ``dd`` squared image distances in grid px,
    near_pad 1 px) and :func:`_source_index_3d` (3D distances, near_pad the grid pixel size, at
    least ``min_px`` pixels): the same order statistics (np.partition), median (the mean of the two
    middle values of an even count) and tests. An empty result means None."""
    n = dd.shape[0]
    kth = int(0.15 * (n - 1))
    lim = np.partition(dd, kth)[kth] + near_pad
    m = 0
    for i in range(n):
        if dd[i] <= lim:
            m += 1
    zn = np.empty(m)
    m = 0
    for i in range(n):
        if dd[i] <= lim:
            zn[m] = zl[i]
            m += 1
    h = m // 2
    part = np.partition(zn, h)
    if m % 2:
        z_ref = part[h]
    else:
        z_ref = (part[:h].max() + part[h]) / 2
    nz = 0
    dmin = np.inf
    for i in range(n):
        if abs(zl[i] - z_ref) < 0.15:
            nz += 1
            if dd[i] < dmin:
                dmin = dd[i]
    if nz == 0:
        return np.empty(0, np.int64)
    if image:
        r = math.sqrt(dmin) + 1.5
        lim = r * r
    else:
        lim = dmin + 1.5 * near_pad
        if nz >= min_px:
            dz = np.empty(nz)
            nz = 0
            for i in range(n):
                if abs(zl[i] - z_ref) < 0.15:
                    dz[nz] = dd[i]
                    nz += 1
            kv = np.partition(dz, min_px - 1)[min_px - 1]
            if kv > lim:
                lim = kv
    out = np.empty(n, np.int64)
    k = 0
    for i in range(n):
        if abs(zl[i] - z_ref) < 0.15 and dd[i] <= lim:
            out[k] = i
            k += 1
    return out[:k].copy()


def _start_in_3d(close: np.ndarray | None, pts: np.ndarray, root_cam: np.ndarray, grid_px_m: float
                 ) -> np.ndarray | None:
    """A limb's start pixels (indices into its points ``pts`` (n, 3)): the image start ``close``
    (:func:`_source_index`, or None), or the 3D start (:func:`_source_index_3d`) when there is no
    image start or it lies :data:`SOURCE_SWITCH_M` farther from ``root_cam`` than the 3D one."""
    dd = row_norms(pts - root_cam[None, :])  # each point's distance from the root, once
    c3 = _source_index_3d(dd, pts[:, 2], grid_px_m)
    if c3 is None or close is None:
        return close if c3 is None else c3
    return c3 if float(median(dd[close])) > float(dd[c3].min()) + SOURCE_SWITCH_M else close
