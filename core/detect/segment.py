"""Background segmentation (thesis Sec. 3.2.2, Fig. 3.1 step 2) on the working grid.

1. the working volume ``[min_depth_m, max_depth_m]`` (the thesis's ``[0, Z_max]``);
2. per-pixel normals from central differences (Eq. 3.7, 3.8); the floor plane is fitted to the
   lowest large patch of pixels whose normal points up, and pixels near it whose normal deviates
   from its up vector by less than ``floor_angle_deg`` are background (Eq. 3.9), as is anything
   within ``floor_band_m`` of it (the thesis assumes a level camera, ``u = [0, 1, 0]``; here the
   up vector is the fitted floor normal, so a tilted camera works too);
3. beyond the thesis, for walls and clutter: neighbours whose depths differ by more than
   ``depth_jump_m`` are disconnected, and the connected component that looks most like the
   main person (person-sized, near, central, close to where the person was) is kept, with the
   pieces of the body a depth jump cut off (an arm pointing at the camera);
4. morphology: an opening of ``open_m`` and filling of holes up to ``hole_area_m2``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from .config import DetectConfig
from .grid import WorkGrid

__all__ = ["FloorPlane", "Segmentation", "surface_normals", "estimate_floor", "segment_person"]

_K3 = np.ones((3, 3), np.uint8)
_UP_GUESS = np.array([0.0, -1.0, 0.0])  # OpenCV camera: +y points down


@dataclass(frozen=True)
class FloorPlane:
    """Floor in the camera frame: height above the floor of point ``p`` is ``p . up_cam + offset_m``.

    up_cam: (3,) unit vector pointing up (away from the floor) in the OpenCV camera frame;
    area_m2: floor area that supported the fit.
    """

    up_cam: np.ndarray
    offset_m: float
    area_m2: float = 0.0

    def height(self, points: np.ndarray) -> np.ndarray:
        return points @ self.up_cam.astype(points.dtype) + np.asarray(self.offset_m, dtype=points.dtype)


@dataclass(frozen=True, eq=False)
class Segmentation:
    """The subject's pixels on the working grid and facts about the scene.

    mask: (h, w) bool person pixels; found: whether a person was chosen; bbox: (u0, v0, u1, v1)
    grid pixels, exclusive end; centroid_cam_m: (3,) mean person point; depth_median_m;
    depth_lo_m / depth_hi_m: 2nd / 98th percentile of the person's depths; area_m2; height_m:
    extent along the up vector; floor: the fitted plane (or None); normals_ok / floorlike: grid
    masks used (overlay, tests); n_candidates: person-like blobs seen; reason: why nobody was
    found ("" when found).
    """

    mask: np.ndarray
    found: bool
    bbox: tuple[int, int, int, int] = (0, 0, 0, 0)
    centroid_cam_m: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    depth_median_m: float = float("nan")
    depth_lo_m: float = float("nan")
    depth_hi_m: float = float("nan")
    area_m2: float = 0.0
    height_m: float = 0.0
    floor: FloorPlane | None = None
    floor_mask: np.ndarray | None = None
    n_candidates: int = 0
    reason: str = ""


def surface_normals(P: np.ndarray, valid: np.ndarray, step: int) -> tuple[np.ndarray, np.ndarray]:
    """Unit normals (h, w, 3) facing the camera and their validity (h, w) (Eq. 3.7, 3.8).

    ``n = (P[v+s, u] - P[v-s, u]) x (P[v, u+s] - P[v, u-s])`` (down-difference cross right-difference
    points towards the camera in the OpenCV frame); invalid where a neighbour has no depth.
    """
    s = max(1, int(step))
    h, w = valid.shape
    n = np.zeros((h, w, 3), np.float32)
    ok = np.zeros((h, w), bool)
    if h <= 2 * s or w <= 2 * s:
        return n, ok
    dv = P[2 * s:, s:-s] - P[:-2 * s, s:-s]
    du = P[s:-s, 2 * s:] - P[s:-s, :-2 * s]
    c = np.cross(dv, du)  # Eq. 3.7
    norm = np.linalg.norm(c, axis=-1)
    okc = (valid[2 * s:, s:-s] & valid[:-2 * s, s:-s] & valid[s:-s, 2 * s:] & valid[s:-s, :-2 * s]
           & valid[s:-s, s:-s] & (norm > 1e-12))
    n[s:-s, s:-s] = c / np.maximum(norm, 1e-12)[..., None]  # Eq. 3.8
    ok[s:-s, s:-s] = okc
    return n, ok


def _fit_plane(pts: np.ndarray, up_hint: np.ndarray) -> tuple[np.ndarray, float]:
    c = pts.mean(axis=0)
    cov = np.cov((pts - c).T)
    w, V = np.linalg.eigh(cov)
    n = V[:, 0]
    if n @ up_hint < 0:
        n = -n
    return n / np.linalg.norm(n), float(-n @ c)


def estimate_floor(P: np.ndarray, normals: np.ndarray, normals_ok: np.ndarray, focal_px: float,
                   cfg: DetectConfig, prior: FloorPlane | None) -> FloorPlane | None:
    """Fit the floor to the lowest large patch of upward-facing pixels; None when there is none.

    P: (h, w, 3) grid points; normals / normals_ok: :func:`surface_normals`; focal_px: grid focal
    length (pixel areas in m^2); prior: last frame's plane (tried first, the camera rarely moves).
    """
    cos_a = math.cos(math.radians(cfg.floor_angle_deg))
    up_g = _UP_GUESS if prior is None else prior.up_cam
    cand = normals_ok & (normals @ up_g.astype(np.float32) > cos_a)
    if np.count_nonzero(cand) < 20:
        return prior
    pts = P[cand].astype(np.float64)
    px_area = (pts[:, 2] / focal_px) ** 2
    min_area = 0.25  # m^2 of floor needed to trust a fit
    if prior is not None:
        h = pts @ prior.up_cam + prior.offset_m
        inl = np.abs(h) < 0.06
        if px_area[inl].sum() >= min_area:
            n, d = _fit_plane(pts[inl], prior.up_cam)
            if n @ prior.up_cam > math.cos(math.radians(10.0)):
                up = 0.8 * prior.up_cam + 0.2 * n
                up /= np.linalg.norm(up)
                off = 0.8 * prior.offset_m + 0.2 * d
                return FloorPlane(up, float(off), float(px_area[inl].sum()))
    # lowest well-supported height cluster along the up guess
    h = pts @ up_g
    lo, hi = float(h.min()), float(h.max())
    nb = max(1, int(math.ceil((hi - lo) / 0.02)))
    hist = np.bincount(np.minimum(((h - lo) / 0.02).astype(int), nb - 1), weights=px_area, minlength=nb)
    if hist.max() < min_area * 0.3:
        return prior
    good = np.nonzero(hist >= max(0.25 * hist.max(), 0.05))[0]
    h0 = lo + (good[0] + 0.5) * 0.02
    inl = np.abs(h - h0) < 0.05
    if px_area[inl].sum() < min_area:
        return prior
    n, d = _fit_plane(pts[inl], up_g)
    for _ in range(2):
        hh = pts @ n + d
        inl = np.abs(hh) < 0.04
        if np.count_nonzero(inl) < 10:
            return prior
        n, d = _fit_plane(pts[inl], n)
    if n @ up_g < math.cos(math.radians(35.0)) or px_area[inl].sum() < min_area:
        return prior
    return FloorPlane(n, float(d), float(px_area[inl].sum()))


def segment_person(grid: WorkGrid, cfg: DetectConfig, floor_prior: FloorPlane | None = None,
                   person_prior_cam_m: np.ndarray | None = None) -> Segmentation:
    """Segment the main person on ``grid`` (module notes). Never raises on empty input.

    person_prior_cam_m: (3,) where the person's centroid was in the last frame (or None).
    """
    z = grid.depth_m
    h, w = z.shape
    valid = z > 0
    empty = np.zeros((h, w), bool)
    if np.count_nonzero(valid) < 10:
        return Segmentation(empty, False, floor=floor_prior, reason="no valid depth")
    P = grid.points()
    f = grid.focal_px
    zref = float(np.median(z[valid])) if person_prior_cam_m is None else float(person_prior_cam_m[2])
    px_m = zref / f
    step = max(1, int(round(0.5 * cfg.normal_baseline_m / px_m)))
    normals, nok = surface_normals(P, valid, step)
    floor = estimate_floor(P, normals, nok, f, cfg, floor_prior)
    fg = valid.copy()
    floor_mask = empty
    if floor is not None:
        hgt = floor.height(P)
        flat = nok & (normals @ floor.up_cam.astype(np.float32) > math.cos(math.radians(cfg.floor_angle_deg)))
        floor_mask = valid & ((hgt < cfg.floor_band_m) | (flat & (hgt < cfg.floor_normal_band_m)))  # Eq. 3.9
        fg &= ~floor_mask
    up = floor.up_cam if floor is not None else _UP_GUESS
    # depth jumps: a pixel with a much nearer 8-neighbour is cut off from it (the far side only)
    zinf = np.where(fg, z, np.float32(1e6)).astype(np.float32)
    zmin = cv2.erode(zinf, _K3)
    cut = fg & (z - zmin > cfg.depth_jump_m)
    core = fg & ~cut
    n_lab, labels, cc, _ = cv2.connectedComponentsWithStats(core.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    if n_lab <= 1:
        return Segmentation(empty, False, floor=floor, floor_mask=floor_mask, reason="no foreground")
    area_all = np.bincount(labels.ravel(), weights=((z / f) ** 2).ravel(), minlength=n_lab)
    area_all[0] = 0.0
    hgt_img = P @ up.astype(np.float32)
    scored = []
    n_cand = 0
    for i in np.nonzero(area_all >= cfg.min_person_area_m2)[0]:
        a = float(area_all[i])
        n_cand += 1
        if a > 2.5:  # walls, big furniture
            continue
        x0, y0, ww, hh = cc[i, :4]
        sub = labels[y0:y0 + hh, x0:x0 + ww] == i
        pts = P[y0:y0 + hh, x0:x0 + ww][sub]
        hs = hgt_img[y0:y0 + hh, x0:x0 + ww][sub]
        c = pts.mean(axis=0).astype(np.float64)
        x_lo, x_hi = np.percentile(pts[:, 0], [2, 98])
        h_lo, h_hi = np.percentile(hs, [1, 99])
        width, height = float(x_hi - x_lo), float(h_hi - h_lo)
        at_border = y0 == 0 or y0 + hh >= h
        if width > cfg.max_person_width_m or height > cfg.max_person_height_m:
            continue
        if height < cfg.min_person_height_m and not at_border:
            continue
        ang = math.hypot(c[0], c[1]) / max(c[2], 1e-3)  # off-axis angle (rad)
        s = -0.35 * c[2] - 2.5 * ang - 1.0 * abs(height - 1.7) - 1.5 * abs(a - 0.45)
        if person_prior_cam_m is not None:
            s -= 4.0 * float(np.linalg.norm(c - person_prior_cam_m))
        scored.append((s, i, a, c, height))
    if not scored:
        return Segmentation(empty, False, floor=floor, floor_mask=floor_mask, n_candidates=n_cand,
                            reason="no blob of a person's size")
    scored.sort(key=lambda t: -t[0])
    _, best, area, cen, height = scored[0]
    person = labels == best
    # pieces a depth jump split off the body (an arm pointing at the camera): touching, not behind
    near = cv2.dilate(person.view(np.uint8), _K3, iterations=2).astype(bool)
    touching = np.unique(labels[near & core & ~person])
    zmed = float(np.median(z[person]))
    for j in touching:
        if j == 0 or j == best:
            continue
        if area_all[j] > 0.15:
            continue
        x0, y0, ww, hh = cc[j, :4]
        sub = labels[y0:y0 + hh, x0:x0 + ww] == j
        cj = P[y0:y0 + hh, x0:x0 + ww][sub].mean(axis=0)
        if cj[2] > zmed + 0.3 or np.linalg.norm(cj - cen) > 1.2:
            continue
        person[y0:y0 + hh, x0:x0 + ww] |= sub
    zs = z[person]
    z_lo, z_hi = np.percentile(zs, [2, 98])
    # cut pixels of the body itself (next to a nearer arm) come back
    grow = cv2.dilate(person.view(np.uint8), _K3, iterations=2).astype(bool)
    person |= cut & grow & (z <= z_hi + 0.05) & (z >= z_lo - 0.3)
    # morphology: opening (when it spans at least two grid pixels), then small holes filled
    k_open = int(round(cfg.open_m / px_m))
    if k_open >= 2:
        ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k_open, k_open))
        person = cv2.morphologyEx(person.view(np.uint8), cv2.MORPH_OPEN, ker).astype(bool)
    vs, us = np.nonzero(person)
    if vs.size == 0:
        return Segmentation(empty, False, floor=floor, floor_mask=floor_mask, reason="person vanished in morphology")
    u0, u1, v0, v1 = int(us.min()), int(us.max()) + 1, int(vs.min()), int(vs.max()) + 1
    if cfg.hole_area_m2 > 0:
        crop = ~person[v0:v1, u0:u1]
        nh, hl, hst, _ = cv2.connectedComponentsWithStats(crop.view(np.uint8), connectivity=4)
        max_px = cfg.hole_area_m2 / (px_m * px_m)
        bw, bh = u1 - u0, v1 - v0
        for j in range(1, nh):
            x, y, ww, hh, a = hst[j]
            if a <= max_px and x > 0 and y > 0 and x + ww < bw and y + hh < bh:
                sub = hl[y:y + hh, x:x + ww] == j
                person[v0 + y:v0 + y + hh, u0 + x:u0 + x + ww] |= sub
    zs = z[person & valid]
    pts = P[person & valid]
    hh = pts @ up.astype(np.float32)
    z_lo, z_med, z_hi = np.percentile(zs, [2, 50, 98])
    return Segmentation(
        mask=person, found=True, bbox=(u0, v0, u1, v1), centroid_cam_m=pts.mean(axis=0).astype(np.float64),
        depth_median_m=float(z_med), depth_lo_m=float(z_lo), depth_hi_m=float(z_hi),
        area_m2=float(np.sum((zs / f) ** 2)), height_m=float(np.percentile(hh, 99.5) - np.percentile(hh, 0.5)),
        floor=floor, floor_mask=floor_mask, n_candidates=n_cand,
    )
