"""Order statistics of the small arrays the detector works on (fast, and equal to numpy's).

``np.percentile`` / ``np.median`` go through numpy's generic reduction machinery, which costs
30-80 microseconds per call whatever the size; the detector calls them dozens of times per frame
on a few hundred values. These give the same numbers (numpy's default "linear" method, method 7
of Hyndman & Fan; the median as the mean of the two middle values in the input's dtype) from one
``np.partition``. Inputs are finite 1-D arrays (NaN handling is not reproduced) and are not
modified. The interpolation is numpy 1.x's: the two order statistics' difference in the input's
dtype, the rest in float64. numpy 2 interpolates float32 input in float32 (a last-bit difference),
so under Blender 5.1+ these keep numpy 1's numbers.
"""
from __future__ import annotations

import math

import numpy as np

__all__ = ["percentile", "median", "median3"]


def percentile(a: np.ndarray, q):
    """``np.percentile(a, q)`` for a finite non-empty 1-D array ``a``: a float for a scalar ``q``
    (0-100), else a (len(q),) float64 array."""
    arr = np.asarray(a).ravel()
    n = arr.size
    if n == 0:
        raise ValueError("percentile of an empty array")
    scalar = np.ndim(q) == 0
    qs = [float(q)] if scalar else [float(x) for x in q]
    spots = []
    kth = set()
    for qq in qs:
        v = (n - 1) * (qq / 100.0)  # numpy: (n - 1) * true_divide(q, 100), in float64
        lo = math.floor(v)
        if v >= n - 1:
            i0 = i1 = n - 1
        elif v < 0:
            i0 = i1 = 0
        else:
            i0, i1 = lo, lo + 1
        spots.append((i0, i1, v - lo))
        kth.add(i0)
        kth.add(i1)
    part = np.partition(arr, sorted(kth))
    out = []
    for i0, i1, t in spots:
        x0, x1 = part[i0], part[i1]
        diff = float(x1 - x0)  # numpy subtracts in the input's dtype, then lerps in float64
        out.append(float(x0) + diff * t if t < 0.5 else float(x1) - diff * (1.0 - t))
    return out[0] if scalar else np.array(out)


def median(a: np.ndarray):
    """``np.median(a)`` of a finite non-empty array (flattened), as a numpy scalar of its dtype
    (float64 for integers)."""
    arr = np.asarray(a).ravel()
    n = arr.size
    if n == 0:
        raise ValueError("median of an empty array")
    if arr.dtype.kind in "biu":
        arr = arr.astype(np.float64)
    h = n // 2
    if n % 2:
        return np.partition(arr, h)[h]
    part = np.partition(arr, (h - 1, h))
    mid = part[h - 1] + part[h]
    return mid.dtype.type(mid / 2)  # as np.mean: sum in the dtype, then divided


def median3(x: np.ndarray) -> np.ndarray:
    """Running median of three (n,) -> (n,), the ends repeated: ``median(x[i-1], x[i], x[i+1])``."""
    prv = np.concatenate((x[:1], x[:-1]))
    nxt = np.concatenate((x[1:], x[-1:]))
    return np.maximum(np.minimum(prv, x), np.minimum(np.maximum(prv, x), nxt))
