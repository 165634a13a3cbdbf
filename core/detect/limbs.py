"""Limb detection, labeling and fitting for self-occluded configurations (thesis Sec. 3.2.6-3.2.7).

All arrays are on the working-grid crop of the subject (see :mod:`.grid`).

- :func:`trunk_depth_model`: the trunk's surface depth ``z(u, v)``, a least-squares plane plus a
  curvature term across the body, refitted without the pixels in front of it; it gives the
  trunk depth behind an arm and the depth of the joint plane;
- :func:`depth_slices`: Sec. 3.2.7 step 3: a slicing plane moves from the camera towards the
  trunk; connected blobs in front of it are limb candidates until a blob grows too large to be
  an arm (``R_5``, ``R_6``);
- :func:`candidate_regions`: limb pixels beside the trunk (open arms / legs, ``R_1``, ``R_2``:
  the foreground outside the HNT template) and in front of it, split into upper and lower body
  at the crotch line of the waist template (Sec. 3.2.6);
- :func:`label_limbs`: the two-slice Bayesian labeling of Eq. 3.16-3.21 (temporal: distance to
  the predicted limb and depth histogram, Eq. 3.17-3.18; spatial: share of a region over the
  left / right half of the torso, Eq. 3.19-3.20; hybrid, Eq. 3.21) and the occlusion states of
  Eq. 3.22-3.23; beyond the thesis two more cues: :func:`front_depth_slope`, the side a limb in
  front of the trunk recedes to (a forearm recedes towards its elbow, so crossed forearms keep
  their labels), and :func:`geodesic_split`, connectivity from each root over the depth-continuous
  limb pixels (legs);
- :func:`fit_limbs` / :func:`fit_limb_geodesic`: the per-limb fit of Eq. 3.24-3.25, here in 3D:
  the labelled pixels are ordered by their geodesic distance (metres, over the 3D points) from the
  limb's root into a medial polyline (surface points pushed back by the limb radius along their
  rays), and the articulated limb (root -> elbow / knee -> wrist / ankle, lengths from the body
  calibration) is laid along it, so foreshortened limbs keep their true segment lengths; the
  thesis's 2D criterion ``E = N01 + N10 + w |l1 - l2|`` becomes "the joints lie on the medial line
  at the calibrated lengths", with the elbow of an arm pointing at the camera from two-link
  inverse kinematics; joints that are only guessed (tip, extrapolation, inverse kinematics) are
  flagged not ``reliable`` and reported as predicted.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from ..vecmath import cross, row_norms
from .grid import flat_pixels_of, pixels_of
from .robust import median, median3
from .accel import compiled
from .graphs import geodesic_min, grid_graph

__all__ = ["LIMBS", "LIMB_KEYPOINTS", "TrunkModel", "trunk_depth_model", "depth_slices", "LimbFit",
           "fit_limbs", "fit_limb_geodesic", "limb_sources", "label_limbs", "geodesic_split", "front_depth_slope",
           "capsule_distance", "capsule_distances", "LimbPrediction", "depth_histogram"]

#: limb names in label order (label id = 3 + index; 1 = head, 2 = trunk)
LIMBS = ("left_arm", "right_arm", "left_leg", "right_leg")
#: key-point indices (KEYPOINT_NAMES) of each limb's root, middle and end joint
LIMB_KEYPOINTS = {"left_arm": (2, 4, 6), "right_arm": (3, 5, 7), "left_leg": (8, 10, 12), "right_leg": (9, 11, 13)}
LABEL_HEAD, LABEL_TRUNK = 1, 2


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


def capsule_distance(u: np.ndarray, v: np.ndarray, pts: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Distance (grid px) of pixels (u, v) (n,) to the edge of a 2D capsule chain (Eq. 3.18): 0 inside.

    pts: (K, 2) chain vertices; radii: (K - 1,) segment half widths (px). All segments at once in
    (S, n) arrays (one long contiguous row per segment: an (n, S) layout runs numpy's inner loop
    over only S elements n times); every element is computed as by one segment at a time.
    """
    return capsule_distances(u, v, [(pts, radii)])[0]


def capsule_distances(u: np.ndarray, v: np.ndarray, chains: list) -> list[np.ndarray]:
    """:func:`capsule_distance` of the pixels (u, v) to each of several chains ((pts, radii) pairs)
    at once: the segments of all chains in one (S, n) stack (each element computed as by one
    segment at a time), then each chain's minimum over its own rows. Returns one (n,) array per chain."""
    a_l, ab_l, r_l, sizes = [], [], [], []
    for pts, radii in chains:
        pts = np.asarray(pts, dtype=np.float64)
        a_l.append(pts[:-1])
        ab_l.append(pts[1:] - pts[:-1])                       # (S, 2), all segments at once
        r_l.append(np.asarray(radii, np.float64))
        sizes.append(len(pts) - 1)
    a, ab, rad = np.concatenate(a_l), np.concatenate(ab_l), np.concatenate(r_l)
    kern = compiled(_capsule_loop)
    if kern is not None:
        d = kern(np.ascontiguousarray(u, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64), a, ab, rad,
                 np.array(sizes, np.int64))
        return list(d)
    ab0, ab1 = ab[:, 0, None], ab[:, 1, None]                 # (S, 1)
    a0, a1 = a[:, 0, None], a[:, 1, None]
    L2 = ab0 * ab0 + ab1 * ab1
    short = L2[:, 0] < 1e-9                                   # a point, not a segment: t = 0
    t = u[None, :] - a0                                       # (S, n) projection on each segment
    t *= ab0
    ty = v[None, :] - a1
    ty *= ab1
    t += ty
    t /= np.where(short[:, None], 1.0, L2)
    np.clip(t, 0.0, 1.0, out=t)
    t[short] = 0.0
    ex = t * ab0
    ex += a0
    np.subtract(u[None, :], ex, out=ex)                       # u - (a0 + t ab0)
    ey = np.multiply(t, ab1, out=ty)
    ey += a1
    np.subtract(v[None, :], ey, out=ey)
    ex *= ex
    ey *= ey
    ex += ey
    d = np.sqrt(ex, out=ex)  # = np.hypot within an ulp, a third of its time
    d -= rad[:, None]
    out = []
    o = 0
    for S in sizes:  # each chain's nearest segment (a minimum: exact, in any grouping)
        m = np.minimum.reduce(d[o:o + S], axis=0)
        out.append(np.maximum(m, 0.0, out=m))
        o += S
    return out


def _capsule_loop(u, v, a, ab, rad, sizes):
    """numba kernel of :func:`capsule_distances`: pixel by pixel, segment by segment, each value by
    the array form's operations in its order; a chain's minimum propagates NaN as np.minimum does.
    Returns (chains, n)."""
    n = u.shape[0]
    out = np.empty((sizes.shape[0], n))
    o = 0
    for ci in range(sizes.shape[0]):
        for j in range(n):
            m = 0.0
            for s in range(o, o + sizes[ci]):
                ab0 = ab[s, 0]
                ab1 = ab[s, 1]
                L2 = ab0 * ab0 + ab1 * ab1
                if L2 < 1e-9:  # a point, not a segment
                    t = 0.0
                else:
                    t = ((u[j] - a[s, 0]) * ab0 + (v[j] - a[s, 1]) * ab1) / L2
                    if t < 0.0:
                        t = 0.0
                    elif t > 1.0:
                        t = 1.0
                ex = u[j] - (t * ab0 + a[s, 0])
                ey = v[j] - (t * ab1 + a[s, 1])
                d = math.sqrt(ex * ex + ey * ey) - rad[s]
                if s == o or d != d:
                    m = d
                elif m == m and d < m:
                    m = d
            out[ci, j] = m if m != m or m > 0.0 else 0.0
        o += sizes[ci]
    return out


@dataclass(eq=False)
class LimbPrediction:
    """What the tracker expects of one limb in this frame (grid-crop pixels / metres).

    chain_uv: (4, 2) root, middle joint, end joint, tip; radii_px: (3,); depth_hist: (B,)
    histogram of the limb's depths relative to its root (bins of ``hist_bin_m`` from
    ``hist_lo_m``); tracked: the limb was visible in the last frame (``O^{t-1} = 0``);
    area_px: predicted projected area ``A`` of Eq. 3.22-3.23; root_depth_m: root depth.
    """

    chain_uv: np.ndarray
    radii_px: np.ndarray
    depth_hist: np.ndarray | None
    tracked: bool
    area_px: float
    root_depth_m: float


HIST_LO_M, HIST_BIN_M, HIST_N = -0.9, 0.03, 50


def depth_histogram(dz: np.ndarray) -> np.ndarray:
    """Smoothed, normalised histogram (HIST_N,) of depths relative to the limb root (H of Eq. 3.17)."""
    idx = np.minimum(np.maximum(((dz - HIST_LO_M) / HIST_BIN_M).astype(int), 0), HIST_N - 1)  # = np.clip
    h = np.bincount(idx, minlength=HIST_N).astype(np.float64)
    h = np.convolve(h, np.array([0.25, 0.5, 1.0, 0.5, 0.25]), mode="same")
    h /= max(h.max(), 1e-9)
    return 0.05 + 0.95 * h


def _hist_lookup(hist: np.ndarray | None, dz: np.ndarray) -> np.ndarray:
    if hist is None:
        return np.ones(dz.shape)
    idx = np.minimum(np.maximum(((dz - HIST_LO_M) / HIST_BIN_M).astype(int), 0), HIST_N - 1)  # = np.clip
    return hist[idx]


def geodesic_split(region: np.ndarray, P: np.ndarray, seeds: dict[str, np.ndarray], max_step_m: float
                   ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Geodesic distance (metres over the depth-connected 3D points of ``region``) from each limb's
    seed pixels: the limb a pixel is geodesically nearest to is the one it hangs from.

    region: (h, w) bool pixels; P: (h, w, 3) their camera points; seeds: limb -> (h, w) bool start
    pixels (inside ``region``); max_step_m: neighbours farther apart in 3D are not joined (a forearm
    crossing in front of the other one, a hand in front of the body). Returns (vs, us, dist) with
    the region pixels and per limb their distance (inf = not reachable from its seeds). One graph
    for all limbs (:func:`.graphs.grid_graph`), one Dijkstra per limb.
    """
    vs, us = pixels_of(region)
    if vs.size == 0:
        return vs, us, {k: np.zeros(0) for k in seeds}
    src = {k: np.nonzero(sd[vs, us])[0] for k, sd in seeds.items()}
    return vs, us, _geodesic_split_px(vs, us, region.shape, P, src, max_step_m)


def _geodesic_split_px(vs: np.ndarray, us: np.ndarray, shape: tuple[int, int], P: np.ndarray,
                       src: dict[str, np.ndarray], max_step_m: float) -> dict[str, np.ndarray]:
    """:func:`geodesic_split` on the region's pixels (vs, us) (raster order, non-empty) with each
    limb's seeds as indices into them."""
    out: dict[str, np.ndarray] = {}
    pts = np.reshape(P, (-1, P.shape[-1])).take(vs * shape[1] + us, axis=0)  # = P[vs, us]
    G = grid_graph(vs, us, shape, pts.astype(np.float64), max_step_m)
    for k, sk in src.items():
        out[k] = geodesic_min(G, sk)
    return out


#: geodesic labeling: 3D step that still joins two neighbouring pixels of one limb (m), and the
#: margin by which one limb's geodesic distance must beat the other's to decide a pixel (m)
GEO_STEP_M, GEO_MARGIN_M = 0.05, 0.03
#: the limb groups labelled geodesically: on the simulated scenarios the legs gain by it; on the arms
#: the front slope and the Bayesian weights did as well without it (arms crossing in front: 63 % of
#: the forearm key-points found with it off, 56 % on; an arm returning to the side: 40 % / 48 %)
GEO_GROUPS = ("legs",)
#: share of a tracked limb's temporal weight (Eq. 3.17-3.18) kept on the far side of the trunk axis /
#: hip midline (the spatial term's floor): a leg crossing in front of the other lies on the wrong side
#: of the midline, so the legs lean on the temporal term more (crossing legs: 54 % of the knees and
#: ankles found with 0.7, 49 % with the arms' 0.35)
SPATIAL_FLOOR = {"arms": 0.35, "legs": 0.7}


def _seed_index(us: np.ndarray, vs: np.ndarray, seed_ok: np.ndarray, side: np.ndarray, root_uv: np.ndarray,
                px_per_m: float) -> np.ndarray:
    """Seed pixels of one limb for :func:`geodesic_split` among a region's pixels (us, vs; raster
    order): those allowed by ``seed_ok`` ((n,) bool), on the limb's own side of the axis (``side``,
    (n,) grid px, > 2 cm), nearest to its root joint (within 5 cm of the nearest one, and that one
    at most 0.35 m from the root). Returns their indices into us, vs (ascending)."""
    ok = np.nonzero(seed_ok & (side > 0.02 * px_per_m))[0]
    if ok.size == 0:
        return ok
    dd = np.hypot(us[ok] - root_uv[0], vs[ok] - root_uv[1])
    dmin = float(dd.min())
    if dmin > 0.35 * px_per_m:
        return ok[:0]
    return ok[dd <= dmin + 0.05 * px_per_m]


def front_depth_slope(z: np.ndarray, front: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """Depth slope (metres per grid pixel) along the image direction ``direction`` ((2,) unit
    vector) of the limb pixels in front of the trunk (``front``, (h, w) bool; ``z`` (h, w) depth):
    a forearm held in front of the body recedes towards its elbow, so the slope's sign across the
    trunk axis tells the side of the arm it hangs from, even where the forearms cross (measured on
    the simulated arms-crossing and washing clips: 90-100 % of a forearm's pixels have the sign of
    its own side). Smoothed by a normalised Gaussian over the front pixels only; 0 elsewhere and
    where the depth changes more along the perpendicular of ``direction`` than along it.
    Returns (h, w) float32.
    """
    wgt = (front & (z > 0)).astype(np.float32)
    if not wgt.any():
        return np.zeros(z.shape, np.float32)
    zs = cv2.GaussianBlur(z.astype(np.float32) * wgt, (5, 5), 1.0) \
        / np.maximum(cv2.GaussianBlur(wgt, (5, 5), 1.0), 1e-6)
    gx = cv2.Sobel(zs, cv2.CV_32F, 1, 0, ksize=3) * 0.125  # Sobel 3x3 = 8 x the slope
    gy = cv2.Sobel(zs, cv2.CV_32F, 0, 1, ksize=3) * 0.125
    dx, dy = np.float32(direction[0]), np.float32(direction[1])
    g = gx * dx + gy * dy
    across = gy * dx - gx * dy
    # only where the limb recedes mostly across the trunk axis (a forearm swinging in the sagittal
    # plane recedes along it: its small lateral slope is noise)
    # = np.where(..., g, 0).astype(np.float32) (g is float32): cv2.copyTo into a new, zero-filled array
    return cv2.copyTo(g, ((wgt > 0) & (np.abs(g) > np.abs(across))).view(np.uint8))


#: least depth slope (m per grid pixel) across the trunk axis that assigns a pixel in front of the
#: trunk to the arm on the side it recedes to (:func:`front_depth_slope`)
FRONT_SLOPE_MIN = 0.002


def label_limbs(cand: np.ndarray, z: np.ndarray, groups: dict[str, np.ndarray], preds: dict[str, LimbPrediction | None],
                side_sign: dict[str, np.ndarray], px_per_m: float, gamma_per_m: float,
                min_region_px: float, max_dist_px: float, points: np.ndarray | None = None,
                seed_ok: np.ndarray | None = None, front_slope: dict[str, np.ndarray] | None = None
                ) -> dict[str, np.ndarray]:
    """Assign candidate pixels to limbs (Eq. 3.16-3.21); returns a bool mask per limb.

    cand: (h, w) bool candidate pixels; groups: ``"arms"`` / ``"legs"`` -> bool mask of the pixels
    that may belong to that group (upper / lower body); preds: per limb its prediction (tracked,
    or a neutral-pose guess with ``tracked=False``) or None; side_sign: per limb a (h, w) float,
    positive on the limb's side of the trunk axis / hip midline (grid px).

    Each pixel ``x`` of a group goes to the limb with the larger weight
    ``w_k(x) = T_k(x) S_k(x)``: the temporal term ``T_k = exp(-gamma d_k(x)) H_k(I_x)`` of
    Eq. 3.17-3.18 for a limb tracked in the last frame, and the spatial context ``S_k``, the side of
    the trunk the pixel lies on (Eq. 3.19-3.20, a soft step across the axis). When both limbs are
    tracked the temporal term dominates (case P1 of Eq. 3.16), when neither is the spatial one
    (P2), and a region that does not overlap the enlarged tracked limb goes to the untracked one
    (P3 / P4, Eq. 3.21), which is how a limb reappears.

    Beyond the thesis, with ``points`` ((h, w, 3) camera points) and ``seed_ok`` ((h, w) bool, the
    pixels a limb's geodesic may start from), connectivity decides before the weights do in the
    groups of ``GEO_GROUPS``: a pixel reached from one limb's root over depth-continuous limb
    pixels (:func:`geodesic_split`) clearly sooner than from the other's belongs to it (a shin
    crossing the midline stays with its own thigh); pixels neither root reaches keep the
    Bayesian label. With ``front_slope`` (limb -> (h, w) depth slope
    towards that limb's side, :func:`front_depth_slope`, nonzero on the pixels in front of the
    trunk), a pixel in front of the trunk receding clearly (``FRONT_SLOPE_MIN``) towards one arm's
    side belongs to that arm: the direction to its elbow, the spatial context of Eq. 3.19-3.20 for
    limbs in front of the trunk, where the side of the axis a pixel lies on says nothing.
    """
    out = {k: np.zeros(cand.shape, bool) for k in LIMBS}
    gamma_px = gamma_per_m / px_per_m
    soft_px = 0.04 * px_per_m
    for gname, (ka, kb) in (("arms", ("left_arm", "right_arm")), ("legs", ("left_leg", "right_leg"))):
        gmask = groups.get(gname)
        if gmask is None:
            continue
        region_mask = cand & gmask
        n, lab, st, _ = cv2.connectedComponentsWithStats(region_mask.view(np.uint8), connectivity=8)
        keep = np.zeros(n, bool)
        keep[1:] = st[1:, cv2.CC_STAT_AREA] >= min_region_px
        if not keep.any():
            continue
        # the kept regions' pixels (raster order): the region's pixels less those of small regions
        # (flat raster indices too: one-index gathers np.ravel(a).take(fl) = a[vs, us])
        fl, vs, us = flat_pixels_of(region_mask)
        labs = np.ravel(lab).take(fl)
        if not keep[1:].all():
            big = keep[labs]
            fl, vs, us, labs = fl[big], vs[big], us[big], labs[big]
        uf, vf = us.astype(np.float64), vs.astype(np.float64)
        zz = np.ravel(z).take(fl).astype(np.float64)
        w = {}
        dist = {}
        side_px = {}
        have = [k for k in (ka, kb) if preds.get(k) is not None]  # both limbs' capsules in one stack
        caps = dict(zip(have, capsule_distances(uf, vf, [(preds[k].chain_uv, preds[k].radii_px) for k in have]))) \
            if have else {}
        for k in (ka, kb):
            pr = preds.get(k)
            side_px[k] = np.ravel(side_sign[k]).take(fl)
            sk = 0.5 + 0.5 * np.tanh(side_px[k] / soft_px)  # spatial context (Eq. 3.19-3.20)
            if pr is None:
                w[k] = 0.05 * sk
                dist[k] = np.full(vs.shape, np.inf)
                continue
            d = caps[k]
            dist[k] = d
            if pr.tracked:  # Eq. 3.17-3.18
                w[k] = np.exp(-gamma_px * d) * _hist_lookup(pr.depth_hist, zz - pr.root_depth_m) \
                    * (SPATIAL_FLOOR[gname] + (1.0 - SPATIAL_FLOOR[gname]) * sk)
            else:
                w[k] = np.exp(-0.3 * gamma_px * d) * sk * 0.5
        is_a = w[ka] >= w[kb]
        ta = preds.get(ka) is not None and preds[ka].tracked
        tb = preds.get(kb) is not None and preds[kb].tracked
        if ta != tb:
            # Eq. 3.21: a region clear of the enlarged tracked limb belongs to the other limb
            kt = ka if ta else kb
            d_t = dist[kt]
            near_t = d_t <= 0.5 * max_dist_px
            ov = np.bincount(labs, weights=near_t.astype(np.float64), minlength=n) \
                / np.maximum(np.bincount(labs, minlength=n), 1)
            clear = ov[labs] < 0.3
            if ta:
                is_a &= ~clear
            else:
                is_a |= clear
        if points is not None and seed_ok is not None and gname in GEO_GROUPS and preds.get(ka) is not None \
                and preds.get(kb) is not None:
            ok_px = np.ravel(seed_ok).take(fl)
            seeds = {k: _seed_index(us, vs, ok_px, side_px[k], preds[k].chain_uv[0], px_per_m) for k in (ka, kb)}
            if seeds[ka].size and seeds[kb].size:
                gd = _geodesic_split_px(vs, us, region_mask.shape, points, seeds, GEO_STEP_M)
                da, db = gd[ka], gd[kb]
                is_a = np.where(da + GEO_MARGIN_M < db, True, np.where(db + GEO_MARGIN_M < da, False, is_a))
        if front_slope is not None and ka in front_slope and kb in front_slope:
            ga = np.ravel(front_slope[ka]).take(fl) - np.ravel(front_slope[kb]).take(fl)
            is_a = np.where(ga > 2 * FRONT_SLOPE_MIN, True, np.where(ga < -2 * FRONT_SLOPE_MIN, False, is_a))
        np.put(out[ka], fl[is_a], True)  # out[ka][vs[is_a], us[is_a]] = True (C-contiguous)
        np.put(out[kb], fl[~is_a], True)
    return out


@dataclass(eq=False)
class LimbFit:
    """Result of :func:`fit_limb_geodesic` (camera frame metres; NaN rows where not found).

    joints: (3, 3) root, middle (elbow / knee), end (wrist / ankle) joint centres; tip: (3,)
    found: (3,) bool which joints were observed; polyline: (n, 3) medial axis points;
    polyline_uv: (n, 2) their grid-crop pixels; reach_m: 3D distance from the root to the tip;
    n_px: labelled pixels used; coverage: length of the medial line over the two segments' (<= 1);
    reliable: (3,) bool, joints found by the lengths along a medial line that reaches them, and an
    elbow placed by inverse kinematics where the medial line bends at it (:data:`IK_SEEN_M`)
    (the others, placed at the tip, extrapolated or by inverse kinematics off the line, are kept
    for tracking but not reported as observed: measured on simulated clips they are wrong by over
    15 cm in 40-100 % of the frames).
    """

    joints: np.ndarray
    tip: np.ndarray
    found: np.ndarray
    polyline: np.ndarray
    polyline_uv: np.ndarray
    reach_m: float
    n_px: int
    coverage: float
    depth_hist: np.ndarray | None = None
    bend: float = 0.0
    notes: list = field(default_factory=list)
    reliable: np.ndarray = field(default_factory=lambda: np.ones(3, bool))


def _vnorm(x: np.ndarray) -> float:
    """``np.linalg.norm(x)`` of a real 1-D array (the same dot product and square root) as a float."""
    return math.sqrt(x.dot(x))


def _point_at_distance(poly: np.ndarray, centre: np.ndarray, dist: float, start: int,
                       d: np.ndarray | None = None) -> tuple[np.ndarray | None, int]:
    """First point along ``poly`` (from index ``start``) at 3D distance ``dist`` from ``centre``
    (linear interpolation between the polyline vertices); (None, -1) when never reached.
    d: the vertices' distances from ``centre`` when the caller has them."""
    if d is None:
        d = row_norms(poly - centre[None])
    if start >= d.size:
        return None, -1
    reached = d[start:] >= dist
    first = int(reached.argmax())  # the first True, if any
    if not reached[first]:
        return None, -1
    j = start + first
    if j == 0:
        return poly[0].copy(), 0
    d0, d1 = float(d[j - 1]), float(d[j])  # the same IEEE arithmetic as on numpy scalars
    t = 0.0 if d1 - d0 < 1e-9 else min(max((dist - d0) / (d1 - d0), 0.0), 1.0)  # = np.clip
    return poly[j - 1] + t * (poly[j] - poly[j - 1]), j


def _along_segment(poly: np.ndarray, start: np.ndarray, length: float, lo: float, hi: float, fallback: np.ndarray,
                   allowed: np.ndarray | None = None, d: np.ndarray | None = None, first: int = 0) -> np.ndarray:
    """``start + length * d`` with ``d`` the mean direction from ``start`` to the polyline vertices
    lying ``lo``-``hi`` of ``length`` away (the segment's own axis); ``fallback`` when too few.
    allowed: (n,) bool vertices that may count; first: only vertices from this index on count.
    d: the vertices' distances from ``start`` when the caller has them."""
    if d is None:
        d = row_norms(poly - start[None])
    kern = compiled(_mean_direction_loop) if allowed is None else None
    if kern is not None:
        m, n_sel = kern(poly, start, d, lo * length, hi * length, first)
    else:
        sel = (d >= lo * length) & (d <= hi * length)
        if allowed is not None:
            sel &= allowed
        if first > 0:
            sel[:first] = False
        n_sel = int(np.count_nonzero(sel))
        if n_sel >= 2:
            u = poly[sel]  # a copy: (poly[sel] - start) / d[sel, None] in place
            u -= start
            u /= d[sel][:, None]
            m = np.add.reduce(u, axis=0) / n_sel  # = u.mean(axis=0)
    if n_sel < 2:
        return fallback
    n = math.sqrt(m.dot(m))  # = np.linalg.norm(m)
    if n < 0.5:
        return fallback
    return start + length * m / n


def _mean_direction_loop(poly, start, d, lo_m, hi_m, first):
    """numba kernel of :func:`_along_segment`'s mean direction: the unit vectors from ``start`` to
    the vertices from index ``first`` on whose distance ``d`` lies in [lo_m, hi_m], summed vertex by
    vertex from the first (numpy's reduction over the rows) and divided by their number; returns
    (mean (3,), number)."""
    m = np.zeros(3)
    k = 0
    for i in range(first, poly.shape[0]):
        if d[i] >= lo_m and d[i] <= hi_m:
            for c in range(3):
                u = (poly[i, c] - start[c]) / d[i]
                m[c] = u if k == 0 else m[c] + u
            k += 1
    if k > 0:
        m /= k
    return m, k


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


#: an arm's labelled pixels that the geodesic from its root does not reach, in blobs of at least
#: BRIDGE_MIN_AREA_M2 (image-plane area at the limb), join its medial line across a 3D gap of at
#: most BRIDGE_M from the reached pixels within BRIDGE_FAR_M (geodesic) of its far end; at most
#: BRIDGE_ROUNDS joins one after another. This is the forearm in front of the trunk. It is cut off
#: from the upper arm beside the trunk where it lies within the slicing's first step of the trunk
#: surface (the elbow and wrist held against the belly): without the join the medial line ends at
#: the trunk and the wrist is not reported. The fit's notes then say "bridged". Measured on the
#: accuracy matrix over five seeds of the template's sampling: found 93.14 -> 94.25 %, limb joints
#: within 10 cm 79.42 -> 80.43 %, more than 15 cm off 3.90 -> 4.35 % (the joined forearms' joints
#: are 10 cm off in the median)
BRIDGE_M, BRIDGE_FAR_M, BRIDGE_ROUNDS, BRIDGE_MIN_AREA_M2 = 0.10, 0.08, 2, 0.002


def _bridges(g: np.ndarray, fin: np.ndarray, lv_all: np.ndarray, pts: np.ndarray, limbs: list, G,
             min_px: float):
    """Edges for :func:`fit_limbs`' graph that join each of ``limbs`` (indices; pixel labels are
    index + 1) to its unreached blobs (see BRIDGE_M): (symmetric sparse matrix of 3D lengths, the
    limbs joined), or None when no blob is within reach."""
    rows, cols, gaps, joined = [], [], [], []
    comp = None
    for i in limbs:
        mine = lv_all == i + 1
        unr = np.flatnonzero(mine & ~fin)
        if unr.size < min_px:
            continue
        rea = np.flatnonzero(mine & fin)
        if rea.size == 0:
            continue
        gr = g[rea]
        far = rea[gr >= gr.max() - BRIDGE_FAR_M]
        d = row_norms(pts[far][:, None, :] - pts[unr][None, :, :])  # (far, unreached) 3D gaps
        near = d < BRIDGE_M
        if not near.any():
            continue
        if comp is None:
            # G is symmetric: its strongly connected components are its connected components,
            # found without the transposed copy that directed=False makes
            comp = connected_components(G.csr, directed=True, connection="strong")[1]
        cu = comp[unr]
        near &= (np.bincount(cu)[cu] >= min_px)[None, :]  # blobs, not stray labelled pixels
        a, b = np.nonzero(near)
        if a.size == 0:
            continue
        rows.append(far[a])
        cols.append(unr[b])
        gaps.append(d[a, b])
        joined.append(i)
    if not rows:
        return None
    r, c = np.concatenate(rows), np.concatenate(cols)
    w = np.maximum(np.concatenate(gaps), 1e-6)
    n = len(lv_all)
    M = csr_matrix((np.concatenate((w, w)), (np.concatenate((r, c)), np.concatenate((c, r)))), shape=(n, n))
    return M, joined


def fit_limbs(masks: dict[str, np.ndarray], P: np.ndarray, roots: dict, lengths: dict, radii: dict,
              grid_px_m: float, depth_jump_m: float, end_lengths: dict | None = None,
              barrier: np.ndarray | None = None, bridge: bool = True) -> dict[str, "LimbFit | None"]:
    """:func:`fit_limb_geodesic` for several limbs with one geodesic-distance computation (disjoint
    masks): masks, roots ((uv, cam) per limb), lengths, radii and end_lengths are keyed by limb.
    barrier: (h, w) bool pixels where a limb region is cut off (the trunk template): a medial line
    ending next to it ends there, not at the finger tips. The geodesic starts at each limb's pixels
    nearest to its root in the image, or in 3D for the limbs of :data:`SOURCES_3D` when the image's
    are far from the root in 3D (:func:`_start_in_3d`). bridge: the arms (the limbs with an end
    length) join their unreached blobs (BRIDGE_M)."""
    names = [k for k in masks if masks[k].any() and np.isfinite(roots[k][1]).all()]
    out: dict = {k: None for k in masks}
    if not names:
        return out
    # every limb's pixels with depth from one label image and one nonzero (raster order, as a
    # nonzero per limb gives them); each limb's start pixels on its pixel lists
    lab = np.zeros(P.shape[:2], np.int32)
    for i, k in enumerate(names):
        lab[masks[k]] = i + 1
    lab *= P[..., 2] > 0  # only pixels with depth
    flat, vs, us = flat_pixels_of(lab)
    lv_all = lab.reshape(-1).take(flat)  # = lab[vs, us]
    pts = np.reshape(P, (-1, P.shape[-1])).take(flat, axis=0).astype(np.float64)  # = P[vs, us]
    src_parts, dropped = [], []
    for i, k in enumerate(names):
        mine = np.flatnonzero(lv_all == i + 1)
        close = _source_index(us[mine], vs[mine], pts[mine, 2], roots[k][0])
        if k in SOURCES_3D:
            close = _start_in_3d(close, pts[mine], roots[k][1], grid_px_m)
        if close is None:
            dropped.append(i + 1)
        else:
            src_parts.append(mine[close])
    if not src_parts:
        return out
    src = np.sort(np.concatenate(src_parts))
    if dropped:  # a limb without start pixels is no part of the graph
        node = ~np.isin(lv_all, dropped)
        src = (np.cumsum(node) - 1)[src]
        vs, us, lv_all, pts = vs[node], us[node], lv_all[node], pts[node]
    # the geodesic distance over the limbs' 3D points, paths within one limb (geodesic_distance on
    # the pixel lists)
    G = grid_graph(vs, us, lab.shape, pts, depth_jump_m, lv_all)
    g = geodesic_min(G, src)
    fin = np.isfinite(g)
    # arms: the blobs of a limb's pixels that the geodesic does not reach join it across a short
    # 3D gap (:func:`_bridges`), at most BRIDGE_ROUNDS times
    arms = [i for i, k in enumerate(names) if end_lengths is not None and end_lengths.get(k) is not None]
    bridged = np.zeros(len(names), bool)
    for _ in range(BRIDGE_ROUNDS if arms and bridge else 0):
        extra = _bridges(g, fin, lv_all, pts, arms, G, BRIDGE_MIN_AREA_M2 / (grid_px_m * grid_px_m))
        if extra is None:
            break
        G = G.plus(extra[0])
        bridged[extra[1]] = True
        g = geodesic_min(G, src)
        fin = np.isfinite(g)
    lv = lv_all[fin] - 1  # limb index of each reached pixel
    n_sel = np.bincount(lv, minlength=len(names))
    ok = n_sel >= 4
    if not ok.any():
        return out
    # the limbs' geodesic bins in one pass (:func:`_medial_bins`), then one fit per limb
    slot = np.cumsum(ok) - 1  # limb index -> its place among the fitted limbs
    take = ok[lv]
    fv, fu, fg, fl = vs[fin][take], us[fin][take], g[fin][take], slot[lv[take]]
    bw = max(0.025, 1.3 * grid_px_m)
    bins = _medial_bins(fv, fu, fg, P, bw, fl, int(ok.sum()), pts[fin][take])
    for i, k in enumerate(names):
        if not ok[i]:
            continue
        bk = bins[slot[i]]
        if bk is None:
            continue
        mine = fl == slot[i]
        out[k] = fit_limb_geodesic(fv[mine], fu[mine], fg[mine], P, roots[k][1], lengths[k], radii[k], grid_px_m,
                                   None if end_lengths is None else end_lengths.get(k), barrier, _bins=bk)
        if bridged[i] and out[k] is not None:
            out[k].notes.insert(0, "bridged")
    return out


#: an elbow placed by inverse kinematics within IK_SEEN_M of the limb's medial line is where the
#: line bends, seen, not guessed, when the line starts within IK_SEEN_SPAN of the upper arm's
#: length from the root and runs on for IK_SEEN_SPAN of each segment's length before and after
#: the elbow (not the line's first vertex, where a hidden upper arm would join, nor a forearm
#: in front of the shoulder pointing back at it)
IK_SEEN_M, IK_SEEN_SPAN = 0.03, 0.3
#: an arm's elbow or wrist the checks above withhold (the inverse kinematics' elbow off the medial
#: line, no elbow at an upper arm's 3D length, a wrist extrapolated or cut off at the trunk) is seen
#: along the medial line where the line runs straight along the arm: it starts within IK_SEEN_SPAN
#: of the upper arm's length from the shoulder, its point an upper arm's length along it is at least
#: ALONG_STRAIGHT of that length from the shoulder in 3D (the chord over the arc: 1 for a straight
#: line), and the line runs on IK_SEEN_SPAN of the forearm past it. The elbow is then placed an
#: upper arm's length from the shoulder towards that point; the wrist a forearm's length from the
#: elbow towards the line's point a forearm further along, when that point is at least
#: ALONG_STRAIGHT of a forearm from the elbow's point on the line. On the matrix's withheld joints of
#: five template seeds (the fits before the rule): 291 elbows 4.9 cm off in the median, 283 within
#: 10 cm, none over 15 cm; 169 wrists 4.1 cm off, 168 within 10 cm (with 0.85: 175 and 85 joints,
#: with 0.7: 5 elbows and 5 wrists more than 15 cm off; the points on the line themselves, not at
#: the lengths: 7.3 / 8.6 cm). The fit's notes then say "mid along line" / "end along line"
ALONG_STRAIGHT = 0.75


def _arc_lengths(poly: np.ndarray) -> np.ndarray:
    """(n,) arc length of each vertex of the polyline ``poly`` (n, 3) from its first, metres."""
    return np.concatenate((_ZERO1, np.cumsum(row_norms(poly[1:] - poly[:-1]))))  # np.diff of poly


def _point_along(poly: np.ndarray, arc: np.ndarray, length: float) -> np.ndarray:
    """The point of the polyline ``poly`` at arc length ``length`` (``arc``: each vertex's, rising;
    arc[0] <= length <= arc[-1])."""
    k = max(int(np.searchsorted(arc, length)), 1)
    t = (length - arc[k - 1]) / max(arc[k] - arc[k - 1], 1e-9)
    return poly[k - 1] + t * (poly[k] - poly[k - 1])


def _polyline_locate(poly: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    """The point of the polyline ``poly`` (n, 3), n >= 2, nearest to ``p`` (3,): (its distance from
    ``p``, its arc length from ``poly[0]``, the polyline's whole length), metres."""
    a = poly[:-1]
    d = poly[1:] - a
    seg = row_norms(d)
    t = np.einsum("ij,ij->i", p[None, :] - a, d) / np.maximum(seg * seg, 1e-18)
    np.clip(t, 0.0, 1.0, out=t)
    dist = row_norms(a + t[:, None] * d - p[None, :])
    k = int(np.argmin(dist))
    before = float(np.add.reduce(seg[:k])) + float(t[k] * seg[k])
    return float(dist[k]), before, float(np.add.reduce(seg))


#: the 36 candidate angles of the elbow circle in :func:`_elbow_ik`, and the reference axes
_IK_ANGLES = np.linspace(0, 2 * np.pi, 36, endpoint=False)
_IK_COS, _IK_SIN = np.cos(_IK_ANGLES), np.sin(_IK_ANGLES)
_Y_AXIS, _X_AXIS = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
_ZERO1 = np.zeros(1)


def _elbow_ik(S: np.ndarray, W: np.ndarray, l1: float, l2: float, poly: np.ndarray) -> np.ndarray | None:
    """Two-link inverse kinematics: the elbow on the circle |E - S| = l1, |E - W| = l2 nearest to the
    limb's medial line (or, with nothing near, the lowest and farthest point: hidden below / behind)."""
    d_vec = W - S
    d = _vnorm(d_vec)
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
    u = cross(n, ref)
    u /= _vnorm(u)
    v = cross(n, u)
    kern = compiled(_elbow_circle_loop) if len(poly) else None
    if kern is not None:
        C, dist = kern(c, rho, u, v, np.ascontiguousarray(poly, dtype=np.float64), _IK_COS, _IK_SIN)
    else:
        C, dist = _elbow_circle(c, rho, u, v, poly)
    if dist.min() < 0.08:
        return C[int(np.argmin(dist))]
    return C[int(np.argmax(C[:, 1] + 0.5 * C[:, 2]))]


def _elbow_circle(c: np.ndarray, rho: float, u: np.ndarray, v: np.ndarray, poly: np.ndarray) -> tuple:
    """:func:`_elbow_ik`'s 36 candidate elbows ``c + rho (cos a u + sin a v)`` (36, 3) and each one's
    distance to the nearest vertex of ``poly`` (36,)."""
    C = c[None] + rho * (_IK_COS[:, None] * u[None] + _IK_SIN[:, None] * v[None])
    # each candidate's distance to the nearest vertex: (36, n) component planes, the squares summed
    # as (x^2 + y^2) + z^2, the order of np.add.reduce over a last axis of 3 (= np.linalg.norm)
    pT = poly.T
    dx = C[:, 0, None] - pT[0]
    dy = C[:, 1, None] - pT[1]
    dz = C[:, 2, None] - pT[2]
    dx *= dx
    dy *= dy
    dx += dy
    dz *= dz
    dx += dz
    return C, np.sqrt(dx, out=dx).min(axis=1)


def _elbow_circle_loop(c, rho, u, v, poly, cos_a, sin_a):
    """numba kernel of :func:`_elbow_circle` (poly (n, 3) float64, n >= 1): the same products, sums
    and square roots per candidate and vertex; a row's minimum is NaN from its first NaN on, as
    np.minimum's."""
    m, n = cos_a.shape[0], poly.shape[0]
    C = np.empty((m, 3))
    dist = np.empty(m)
    for i in range(m):
        for k in range(3):
            C[i, k] = c[k] + rho * (cos_a[i] * u[k] + sin_a[i] * v[k])
        best = np.inf
        for j in range(n):
            dx = C[i, 0] - poly[j, 0]
            dy = C[i, 1] - poly[j, 1]
            dz = C[i, 2] - poly[j, 2]
            dd = math.sqrt((dx * dx + dy * dy) + dz * dz)
            if dd < best or dd != dd:
                best = dd
            if best != best:
                break
        dist[i] = best
    return C, dist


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


def fit_limb_geodesic(gv: np.ndarray, gu: np.ndarray, g: np.ndarray, P: np.ndarray, root_cam: np.ndarray,
                      lengths_m: tuple[float, float], radii_m: tuple[float, float], grid_px_m: float,
                      end_m: float | None = None, barrier: np.ndarray | None = None,
                      _bins: tuple | None = None) -> "LimbFit | None":
    """Articulated fit of one limb (Eq. 3.24-3.25 in 3D, see module notes).

    gv, gu, g: the limb's pixels (crop rows / columns) and their geodesic distance (metres) from
    the limb's root end; P: (h, w, 3) crop points; root_cam: the root joint (shoulder / hip) in the
    camera frame; lengths_m: (upper, lower) segment lengths; radii_m: their radii; grid_px_m: grid
    pixel size at the limb; end_m: hand length (arms: the wrist also from the finger tips, unless
    the medial line ends at the ``barrier``, where the limb region was cut off). _bins: this limb's
    entry of :func:`_medial_bins` when :func:`fit_limbs` binned several limbs at once.
    """
    n_px = int(gv.size)
    # geodesic bins -> medial polyline (the data of Eq. 3.24 on the limb's own pixels)
    bw = max(0.025, 1.3 * grid_px_m)
    if _bins is None:
        _bins = _medial_bins(gv, gu, g, P, bw)[0]
        if _bins is None:
            return None
    nb, cnt, keep, means = _bins
    uvm = means[:, 3:]
    poly, good = _axis_polyline(means, np.flatnonzero(keep), bw, lengths_m[0] * 0.9, radii_m)
    weight = cnt[keep]
    if not good.all():
        poly, uvm, weight = poly[good], uvm[good], weight[good]
    # drop a bin holding a single stray pixel at the far end
    if len(poly) > 3 and weight[-1] <= 1:
        poly, uvm, weight = poly[:-1], uvm[:-1], weight[:-1]
    if len(poly) < 2:
        return None
    l1, l2 = lengths_m
    joints = np.full((3, 3), np.nan)
    found = np.zeros(3, bool)
    joints[0] = root_cam
    found[0] = True
    tip = poly[-1].copy()
    reach = _vnorm(tip - root_cam)
    notes = []
    # (a) by lengths from the root: the elbow / knee where the medial line is l1 from the root,
    # along the upper segment's own axis; the end joint l2 further along the lower segment's axis
    d_root = row_norms(poly - root_cam[None])
    E, j = _point_at_distance(poly, root_cam, l1, 0, d_root)
    if E is None:
        if reach >= 0.75 * l1:
            E, j = poly[-1].copy(), len(poly) - 1  # the lower segment is hidden or folded back
            notes.append("mid at tip")
    else:
        E = _along_segment(poly, root_cam, l1, 0.4, 0.95, E, d=d_root)
    W = None
    if E is not None:
        d_mid = row_norms(poly - E[None])
        W, _ = _point_at_distance(poly, E, l2, max(j, 0), d_mid)
        beyond = max(j, 0)  # the vertices from the middle joint's on
        if W is None:
            far = _vnorm(poly[-1] - E)
            if far >= 0.6 * l2:
                W = _along_segment(poly, E, l2, 0.15, min(0.75, 0.85 * far / l2), poly[-1].copy(), d=d_mid,
                                   first=beyond)
                notes.append("end extrapolated")
        else:
            # the lower segment's direction from 15-75 % of its length: hands and feet, which bend
            # away from the segment, do not pull the end joint
            W = _along_segment(poly, E, l2, 0.15, 0.75, W, d=d_mid, first=beyond)
    # (b) arms: the wrist a hand's length back from the finger tips along the medial line; when the
    # hand is seen (the line reaches far enough) it decides, and the elbow follows from the two
    # segment lengths (the elbow of an arm pointing at the camera is hidden behind its hand)
    truncated = False
    if barrier is not None and len(uvm):
        tu, tv = int(round(uvm[-1][0])), int(round(uvm[-1][1]))
        h, w = barrier.shape
        win = barrier[max(0, tv - 2):min(h, tv + 3), max(0, tu - 2):min(w, tu + 3)]
        truncated = bool(win.any())
        if truncated:
            notes.append("tip at trunk")
    if end_m is not None and len(poly) >= 2 and not truncated:
        rp = poly[::-1]
        arc = _arc_lengths(rp)
        back = end_m - 0.5 * bw
        if arc[-1] > back:
            Wb = _point_along(rp, arc, back)
            hand_seen = reach >= l1 + 0.6 * l2
            if W is None or (hand_seen and _vnorm(Wb - W) > 0.06):
                W = Wb
                notes.append("end from tip")
            elif _vnorm(Wb - W) <= 0.06:
                W = 0.5 * (W + Wb)
        if W is not None:
            Ei = _elbow_ik(root_cam, W, l1, l2, poly)
            if Ei is not None and (E is None or abs(_vnorm(W - E) - l2) > 0.06):
                E = Ei
                notes.append("mid by IK")
    if E is not None:
        joints[1] = E
        found[1] = True
    if W is not None and E is not None:
        joints[2] = W
        found[2] = True
    # coverage: how much of the two segments the medial line spans (a crude stand-in for N01 + N10)
    coverage = float(min(1.0, len(poly) * bw / max(l1 + l2, 1e-6)))
    reliable = found.copy()
    if end_m is None:  # legs: the feet make the extrapolated ankle reliable
        notes_checked = [n for n in notes if n != "end extrapolated"]
    else:
        notes_checked = notes
    if "mid at tip" in notes_checked:
        reliable[1:] = False
    if "mid by IK" in notes:
        # an elbow on the circle of the two lengths that the medial line passes through is seen
        # there (the line bends at it); elsewhere the circle's point is a guess
        dist, before, total = _polyline_locate(poly, E)
        lead = _vnorm(poly[0] - root_cam)  # the line should start at the root
        if dist > IK_SEEN_M or lead > IK_SEEN_SPAN * l1 or before < IK_SEEN_SPAN * l1 \
                or total - before < IK_SEEN_SPAN * l2:
            reliable[1] = False
        if "end from tip" in notes and reach < l1 + 0.8 * l2:
            reliable[2] = False
    if "end extrapolated" in notes_checked:
        reliable[2] = False
    if end_m is not None and not (reliable[1] and reliable[2]):
        Es, Ws = _joints_along_line(poly, root_cam, l1, l2)
        if Es is not None and not reliable[1]:
            joints[1] = Es
            found[1] = reliable[1] = True
            notes.append("mid along line")
        if Ws is not None and not reliable[2]:
            joints[2] = Ws
            found[2] = reliable[2] = True
            notes.append("end along line")
    bend = 0.0  # the angle at the middle joint
    if found[1] and found[2]:
        u1, u2 = joints[1] - root_cam, joints[2] - joints[1]
        den = _vnorm(u1) * _vnorm(u2)
        if den > 1e-9:
            bend = math.degrees(math.acos(min(1.0, max(-1.0, float(u1 @ u2) / den))))
    return LimbFit(joints, tip, found, poly, uvm, reach, n_px, coverage, bend=bend, notes=notes, reliable=reliable)


def _joints_along_line(poly: np.ndarray, root_cam: np.ndarray, l1: float, l2: float
                       ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(elbow, wrist) from the medial line ``poly`` where it runs straight along the arm (see
    ALONG_STRAIGHT), each None where it does not: the elbow the upper arm's length ``l1`` from the
    shoulder ``root_cam`` towards the line's point an upper arm's length along it (its first vertex
    counted from the shoulder), the wrist the forearm's length ``l2`` from that elbow towards the
    line's point a forearm further along."""
    lead = _vnorm(poly[0] - root_cam)
    if lead > IK_SEEN_SPAN * l1:
        return None, None
    arc = _arc_lengths(poly)
    arc += lead
    if arc[-1] - l1 < IK_SEEN_SPAN * l2:
        return None, None
    on_line = _point_along(poly, arc, l1)
    ray = on_line - root_cam
    chord = _vnorm(ray)
    if chord < ALONG_STRAIGHT * l1:
        return None, None
    elbow = root_cam + ray * (l1 / chord)
    if arc[-1] < l1 + l2:
        return elbow, None
    w_line = _point_along(poly, arc, l1 + l2)
    if _vnorm(w_line - on_line) < ALONG_STRAIGHT * l2:
        return elbow, None
    to_w = w_line - elbow
    return elbow, elbow + to_w * (l2 / _vnorm(to_w))
