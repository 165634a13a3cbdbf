"""The trunk's front-surface depth (thesis Sec. 3.2.7): :func:`trunk_depth_model` fits ``z(u, v)``, a
least-squares plane plus a curvature term across the body, refitted without the pixels in front of it
(arms); it gives the trunk depth behind an arm and the depth of the joint plane.

All arrays are on the working-grid crop of the subject (see :mod:`.grid`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .grid import flat_pixels_of
from .robust import median

__all__ = ["TrunkModel", "trunk_depth_model"]


@dataclass(frozen=True, eq=False)
class TrunkModel:
    """Trunk front-surface depth ``z = c0 + c1 (u - u0) + c2 (v - v0) + c3 s^2`` (metres; ``s`` the
    lateral grid-pixel offset from the torso axis); ``rms_m`` fit residual; ``n`` pixels used."""

    coef: np.ndarray
    origin: np.ndarray
    side: np.ndarray
    rms_m: float
    n: int

    def depth(self, u: np.ndarray, v: np.ndarray, lateral: bool = True) -> np.ndarray:
        du, dv = u - self.origin[0], v - self.origin[1]
        z = self.coef[0] + self.coef[1] * du + self.coef[2] * dv
        if lateral:
            s = du * self.side[0] + dv * self.side[1]
            z = z + self.coef[3] * s * s
        return z


def _least_squares(A: np.ndarray, b: np.ndarray) -> np.ndarray:
    """argmin |A x - b| of a tall (n, 4) system by its normal equations (a third of lstsq's time on
    the trunk's few hundred pixels; the columns 1, du, dv, s^2 are well scaled for it), by lstsq
    when they are singular or ill-conditioned (pixels on a line)."""
    M = A.T @ A
    sv = np.linalg.svd(M, compute_uv=False)  # = np.linalg.cond(M) (its ratio), a third of its time
    s_max, s_min = float(sv[0]), float(sv[-1])
    # cond < 1e12; a zero or NaN smallest value (no pixels' spread at all) fails it as inf / NaN would
    if s_min > 0.0 and s_max / s_min < 1e12:
        return np.linalg.solve(M, A.T @ b)
    return np.linalg.lstsq(A, b, rcond=None)[0]


def trunk_depth_model(z: np.ndarray, region: np.ndarray, origin: np.ndarray, side: np.ndarray,
                      px_per_m: float) -> TrunkModel | None:
    """Fit :class:`TrunkModel` to the valid depths ``z`` (crop) inside ``region`` (bool)."""
    flat, vs, us = flat_pixels_of(region & (z > 0))
    if vs.size < 12:
        return None
    zz = np.ravel(z).take(flat).astype(np.float64)  # = z[vs, us]
    du, dv = us - origin[0], vs - origin[1]
    s = du * side[0] + dv * side[1]
    A = np.empty((du.size, 4))  # columns 1, du, dv, s^2 (as np.stack of them)
    A[:, 0] = 1.0
    A[:, 1] = du
    A[:, 2] = dv
    np.multiply(s, s, out=A[:, 3])
    zz_med = median(zz)
    keep = np.abs(zz - zz_med) < 0.25
    coef = np.array([zz_med, 0, 0, 0], dtype=np.float64)
    for _ in range(3):
        if np.count_nonzero(keep) < 8:
            break
        coef = _least_squares(A[keep], zz[keep])
        # curvature of a human trunk: the sides recede, never bulge towards the camera
        coef[3] = min(max(coef[3], 0.0), 0.25 / max(px_per_m, 1e-6) ** 2 * 4)
        r = zz - A @ coef
        mad = 1.4826 * median(np.abs(r[keep])) + 0.01
        # arms in front (negative residual) drop out. Occluders only ever lie in front of the
        # trunk, so the cut is one-sided: one robust sigma in front, three behind. A symmetric
        # cut keeps arms covering much of the trunk, which pull the surface towards the camera
        keep = (r > -mad) & (r < 3.0 * mad)
    r = zz - A @ coef
    if keep.any():
        rk = r[keep]
        rk *= rk
        rms = math.sqrt(float(np.add.reduce(rk) / rk.size))  # = np.sqrt(np.mean(r[keep] ** 2))
    else:
        rms = float("nan")
    return TrunkModel(coef, np.asarray(origin, np.float64), np.asarray(side, np.float64), rms,
                      int(np.count_nonzero(keep)))
