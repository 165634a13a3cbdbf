"""Labelling the limb candidates (thesis Sec. 3.2.7, Eq. 3.16-3.23).

:func:`label_limbs`: the two-slice Bayesian labeling of Eq. 3.16-3.21 (temporal: distance to the
predicted limb, :func:`capsule_distances`, and depth histogram, :func:`depth_histogram`,
Eq. 3.17-3.18; spatial: share of a region over the left / right half of the torso, Eq. 3.19-3.20;
hybrid, Eq. 3.21) on the tracker's :class:`LimbPrediction` of each limb; beyond the thesis two more
cues: :func:`front_depth_slope`, the side a limb in front of the trunk recedes to (a forearm recedes
towards its elbow, so crossed forearms keep their labels), and :func:`geodesic_split`,
connectivity from each root over the depth-continuous limb pixels (legs).

All arrays are on the working-grid crop of the subject (see :mod:`.grid`).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .accel import compiled
from .graphs import geodesic_min, grid_graph
from .grid import flat_pixels_of, pixels_of
from .limb_names import LIMBS

__all__ = ["LimbPrediction", "label_limbs", "capsule_distance", "capsule_distances", "depth_histogram",
           "geodesic_split", "front_depth_slope", "HIST_LO_M", "HIST_BIN_M", "HIST_N", "GEO_STEP_M",
           "GEO_MARGIN_M", "GEO_GROUPS", "SPATIAL_FLOOR", "FRONT_SLOPE_MIN"]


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
