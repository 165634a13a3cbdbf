"""Depth slicing (thesis Sec. 3.2.7 step 3): a slicing plane moves from the camera towards the trunk;
connected blobs in front of it are limb candidates until a blob grows too large to be an arm
(``R_5``, ``R_6``).

All arrays are on the working-grid crop of the subject (see :mod:`.grid`).
"""
from __future__ import annotations

import math

import cv2
import numpy as np

from .grid import flat_pixels_of
from .trunk_surface import TrunkModel

__all__ = ["depth_slices"]


def depth_slices(z: np.ndarray, mask: np.ndarray, region: np.ndarray, model: TrunkModel, min_front_m: float,
                 step_m: float, max_blob_px: float) -> tuple[np.ndarray, float]:
    """Depth slicing (Sec. 3.2.7 step 3): foreground pixels of ``region`` in front of the trunk.

    The slicing plane starts 0.6 m in front of the trunk surface and moves back in ``step_m``
    steps down to ``min_front_m``; the blobs in front of it are kept until one of them grows over
    ``max_blob_px`` pixels (then it is the trunk itself showing through). Returns the blob mask and
    the slice depth reached (metres in front of the trunk; inf when nothing is in front).
    """
    flat, vs, us = flat_pixels_of(region & mask & (z > 0))
    out = np.zeros(mask.shape, bool)
    if vs.size == 0:
        return out, math.inf
    front = model.depth(us.astype(np.float64), vs.astype(np.float64)) - np.ravel(z).take(flat)  # z[vs, us]
    if not np.any(front > min_front_m):
        return out, math.inf
    levels = np.arange(min(0.6, float(front.max())), min_front_m - 1e-9, -step_m)
    if levels.size == 0 or levels[-1] > min_front_m + 1e-9:
        levels = np.concatenate((levels, [min_front_m]))  # = np.r_[levels, min_front_m]
    # metres in front of the trunk; -inf off the region. On the bounding box of the region's pixels:
    # every pixel in front of a slicing plane, so every blob, lies inside it (the same blobs)
    v0, v1, u0, u1 = int(vs[0]), int(vs[-1]) + 1, int(us.min()), int(us.max()) + 1
    front_img = np.full((v1 - v0, u1 - u0), -np.inf)
    front_img[vs - v0, us - u0] = front

    def too_big(i: int) -> bool:
        img = front_img > levels[i]  # in front of the slicing plane
        n, _, st, _ = cv2.connectedComponentsWithStats(img.view(np.uint8), connectivity=8)
        return n > 1 and st[1:, cv2.CC_STAT_AREA].max() > max_blob_px

    # the plane stops at the first level (from the front) where a blob grows too large; each deeper
    # level keeps a superset of the pixels, so its largest blob never shrinks: a binary search finds
    # the level the step-by-step sweep stops at, with fewer labelings
    lo, hi = 0, len(levels)  # too_big is False below lo (nothing yet), True from hi on
    while lo < hi:
        mid = (lo + hi) // 2
        if too_big(mid):
            hi = mid
        else:
            lo = mid + 1
    if lo == 0:
        return out, math.inf
    img = front_img > levels[lo - 1]
    if not img.any():
        return out, math.inf
    out[v0:v1, u0:u1] = img
    return out, float(levels[lo - 1])
