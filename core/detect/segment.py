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
   pieces of the body a depth jump cut off (an arm pointing at the camera); with several people
   (:class:`SubjectGate`, ``DetectConfig.subject``) the candidates beyond a gate around the
   subject's last position, or continuing another person's track, are never taken, and without a
   subject yet the rule ``choose`` picks among them;
4. morphology: an opening of ``open_m`` and filling of holes up to ``hole_area_m2``.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from ..vecmath import cross, row_norms
from .accel import compiled
from .config import DetectConfig
from .grid import WorkGrid, flat_pixels_of, pixels_of
from .robust import median, percentile

__all__ = ["FloorPlane", "Segmentation", "PersonCandidate", "SubjectGate", "CHOOSE_RULES", "ground_distance",
           "surface_normals", "estimate_floor", "segment_person", "SubjectCrop", "subject_crop"]

#: ``segment_person(choose=...)`` rules for picking a person without a subject prior
CHOOSE_RULES = ("auto", "nearest", "largest", "center", "pixel")

_K3 = np.ones((3, 3), np.uint8)
_K5 = np.ones((5, 5), np.uint8)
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


def ground_distance(a: np.ndarray, b: np.ndarray, up_cam: np.ndarray) -> np.ndarray:
    """Distance (m) between camera-frame points ``a`` and ``b`` ((..., 3), broadcast) across the floor:
    the component along the unit ``up_cam`` (3,) left out."""
    d = np.asarray(a, np.float64) - np.asarray(b, np.float64)
    up = np.asarray(up_cam, np.float64)
    d = d - (d @ up)[..., None] * up
    return np.sqrt(np.sum(d * d, axis=-1))


@dataclass(frozen=True, eq=False)
class PersonCandidate:
    """A person-like blob of one frame (the candidates :func:`segment_person` chose from).

    centroid_cam_m: (3,) mean point (OpenCV camera frame); area_m2; height_m: extent along the up
    vector; top_above_floor_m: its top above the floor (NaN without a floor); status: ``"chosen"``
    (the subject), ``"candidate"`` (not chosen), ``"outside_gate"`` (too far from the subject's last
    position to be it) or ``"other_person"`` (continues another person's track).
    """

    centroid_cam_m: np.ndarray
    area_m2: float
    height_m: float
    top_above_floor_m: float
    status: str = "candidate"


@dataclass(frozen=True, eq=False)
class SubjectGate:
    """Who may be the subject (several people; the rule is in :mod:`.tracker`).

    centroid_cam_m: (3,) where the subject was last seen; radius_m: a candidate whose centroid lies
    farther than this from it is not the subject; others_cam_m: (K, 3) where other people were last
    seen and others_radius_m (K,) how far each may have moved since: a candidate within that radius
    of another person, and nearer to that person than to the subject, is that person.
    top_above_floor_m: the subject's last top above the floor (re-acquisition; NaN = not used): a
    candidate's score loses 3 per metre its top differs from it. Distances are measured across
    the floor (:func:`ground_distance`, along ``up_cam``, the floor's up vector in the camera frame):
    the pieces of one body a person in front cuts apart (legs below, head above) stand at the same
    place whatever their height.
    """

    centroid_cam_m: np.ndarray
    radius_m: float
    others_cam_m: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    others_radius_m: np.ndarray = field(default_factory=lambda: np.zeros(0))
    top_above_floor_m: float = float("nan")
    up_cam: np.ndarray = field(default_factory=lambda: _UP_GUESS.copy())

    def status_of(self, c: np.ndarray) -> str:
        """``"candidate"``, ``"outside_gate"`` or ``"other_person"`` of a candidate centroid ``c`` (3,)."""
        d = float(ground_distance(c, self.centroid_cam_m, self.up_cam))
        if d > self.radius_m:
            return "outside_gate"
        if len(self.others_cam_m):
            do = ground_distance(self.others_cam_m, c, self.up_cam)
            if np.any((do < self.others_radius_m) & (do < d)):
                return "other_person"
        return "candidate"


@dataclass(frozen=True, eq=False)
class Segmentation:
    """The subject's pixels on the working grid and facts about the scene.

    mask: (h, w) bool person pixels; found: whether a person was chosen; bbox: (u0, v0, u1, v1)
    grid pixels, exclusive end; centroid_cam_m: (3,) mean person point; depth_median_m;
    depth_lo_m / depth_hi_m: 2nd / 98th percentile of the person's depths; area_m2; height_m:
    extent along the up vector; top_above_floor_m: height of the person's top above the floor (NaN
    without a floor), bottom_above_floor_m likewise of its lowest point; floor: the fitted plane
    (or None); floor_mask: the grid pixels removed as floor; n_candidates: person-like blobs seen;
    reason: why nobody was found ("" when found).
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
    top_above_floor_m: float = float("nan")
    bottom_above_floor_m: float = float("nan")
    floor: FloorPlane | None = None
    floor_mask: np.ndarray | None = None
    n_candidates: int = 0
    reason: str = ""
    candidates: tuple = ()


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
    kern = compiled(_surface_normals_loop)
    if kern is not None:
        kern(np.ascontiguousarray(P, dtype=np.float32), valid, s, n, ok)
        return n, ok
    dv = P[2 * s:, s:-s] - P[:-2 * s, s:-s]
    du = P[s:-s, 2 * s:] - P[s:-s, :-2 * s]
    c = cross(dv, du)  # Eq. 3.7
    norm = row_norms(c)
    okc = (valid[2 * s:, s:-s] & valid[:-2 * s, s:-s] & valid[s:-s, 2 * s:] & valid[s:-s, :-2 * s]
           & valid[s:-s, s:-s] & (norm > 1e-12))
    n[s:-s, s:-s] = c / np.maximum(norm, 1e-12)[..., None]  # Eq. 3.8
    ok[s:-s, s:-s] = okc
    return n, ok


def _surface_normals_loop(P, valid, s, n, ok):
    """numba kernel of :func:`surface_normals` (P: (h, w, 3) float32, h and w over 2 s): fills the
    interior of ``n`` and ``ok`` by the float32 operations of the array form, per pixel (as
    :func:`_normals_loop`), without its eight (h, w, 3) temporaries."""
    h, w = valid.shape
    tiny = np.float32(1e-12)
    for v in range(s, h - s):
        for u in range(s, w - s):
            dv0 = P[v + s, u, 0] - P[v - s, u, 0]
            dv1 = P[v + s, u, 1] - P[v - s, u, 1]
            dv2 = P[v + s, u, 2] - P[v - s, u, 2]
            du0 = P[v, u + s, 0] - P[v, u - s, 0]
            du1 = P[v, u + s, 1] - P[v, u - s, 1]
            du2 = P[v, u + s, 2] - P[v, u - s, 2]
            c0 = dv1 * du2 - dv2 * du1
            c1 = dv2 * du0 - dv0 * du2
            c2 = dv0 * du1 - dv1 * du0
            nn = np.float32(math.sqrt((c0 * c0 + c1 * c1) + c2 * c2))
            ok[v, u] = (valid[v + s, u] and valid[v - s, u] and valid[v, u + s] and valid[v, u - s]
                        and valid[v, u] and nn > tiny)
            d = nn if nn > tiny else tiny
            n[v, u, 0] = c0 / d
            n[v, u, 1] = c1 / d
            n[v, u, 2] = c2 / d


def normals_at(P: np.ndarray, valid: np.ndarray, vs: np.ndarray, us: np.ndarray,
               step: int) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 3.7-3.8 normals (N, 3) and validity (N,) at the pixels (vs, us) only."""
    h, w = valid.shape
    s = max(1, int(step))
    kern = compiled(_normals_loop) if h > 2 * s and w > 2 * s else None  # (else every pixel is at the border)
    if kern is not None:
        return kern(np.ascontiguousarray(P, dtype=np.float32).reshape(-1, 3), valid.reshape(-1),
                    np.ascontiguousarray(vs, dtype=np.int64), np.ascontiguousarray(us, dtype=np.int64), h, w, s)
    ok = (vs >= s) & (vs < h - s) & (us >= s) & (us < w - s)
    # flat pixel indices (pixels too near the border are read at (s, s) and marked invalid)
    flat = np.where(ok, vs, s)
    flat *= w
    flat += np.where(ok, us, s)
    sw = s * w
    vf = valid.ravel()
    ok &= np.take(vf, flat + sw)
    ok &= np.take(vf, flat - sw)
    ok &= np.take(vf, flat + s)
    ok &= np.take(vf, flat - s)
    P3 = P.reshape(-1, 3)
    dv = np.take(P3, flat + sw, axis=0)
    dv -= np.take(P3, flat - sw, axis=0)
    du = np.take(P3, flat + s, axis=0)
    du -= np.take(P3, flat - s, axis=0)
    c = cross(dv, du)
    n = row_norms(c)
    ok &= n > 1e-12
    return c / np.maximum(n, 1e-12)[:, None], ok


def _normals_loop(P3, valid, vs, us, h, w, s):
    """numba kernel of :func:`normals_at` for float32 points P3 (h w, 3): the same float32 differences,
    cross product (a1 b2 - a2 b1, ...), norm ((x^2 + y^2) + z^2, square root) and division; pixels
    too near the border are computed at (s, s) and marked invalid, as there."""
    n = vs.shape[0]
    out = np.empty((n, 3), np.float32)
    ok = np.empty(n, np.bool_)
    sw = s * w
    tiny = np.float32(1e-12)
    for i in range(n):
        inside = vs[i] >= s and vs[i] < h - s and us[i] >= s and us[i] < w - s
        f = vs[i] * w + us[i] if inside else s * w + s
        good = inside and valid[f + sw] and valid[f - sw] and valid[f + s] and valid[f - s]
        dv0 = P3[f + sw, 0] - P3[f - sw, 0]
        dv1 = P3[f + sw, 1] - P3[f - sw, 1]
        dv2 = P3[f + sw, 2] - P3[f - sw, 2]
        du0 = P3[f + s, 0] - P3[f - s, 0]
        du1 = P3[f + s, 1] - P3[f - s, 1]
        du2 = P3[f + s, 2] - P3[f - s, 2]
        c0 = dv1 * du2 - dv2 * du1
        c1 = dv2 * du0 - dv0 * du2
        c2 = dv0 * du1 - dv1 * du0
        nn = np.float32(math.sqrt((c0 * c0 + c1 * c1) + c2 * c2))
        ok[i] = good and nn > tiny
        d = nn if nn > tiny else tiny
        out[i, 0] = c0 / d
        out[i, 1] = c1 / d
        out[i, 2] = c2 / d
    return out, ok


def _fit_plane(pts: np.ndarray, up_hint: np.ndarray) -> tuple[np.ndarray, float]:
    c = np.add.reduce(pts, axis=0)  # pts.mean(axis=0): np.mean's sum, then its division
    c /= len(pts)
    # np.cov((pts - c).T) step by step (the same operations, without its argument handling)
    X = np.array((pts - c).T, dtype=np.float64)
    Xm = np.add.reduce(X, axis=1)
    Xm /= X.shape[1]
    X -= Xm[:, None]
    cov = np.dot(X, X.T)
    cov *= np.true_divide(1, X.shape[1] - 1)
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


def _component_sums_loop(labels, z, P3, f, n_lab):
    """numba kernel of segment_person's per-component sums: the image-plane area (sum of (z / f)^2)
    and the sums of the points' x, y, z, each label's values added in pixel order from 0 as
    np.bincount adds its weights (float64). Returns (area (n_lab,), sums (n_lab, 3))."""
    area = np.zeros(n_lab)
    sums = np.zeros((n_lab, 3))
    for i in range(labels.shape[0]):
        lab = labels[i]
        a = np.float64(z[i]) / f
        area[lab] += a * a
        for c in range(3):
            sums[lab, c] += np.float64(P3[i, c])
    return area, sums


def _centroid(P3: np.ndarray, sel: np.ndarray) -> np.ndarray:
    """(3,) float64 mean of the float32 points ``P3[sel]`` (sel: flat pixel indices, at least one) as
    ``P3[sel].mean(axis=0)`` computes it: float32 sums row after row (numpy reduces the points'
    axis sequentially, not pairwise: it is not the inner one), divided by the count in float32."""
    kern = compiled(_centroid_loop)
    if kern is not None:
        return kern(P3, sel).astype(np.float64)
    return np.take(P3, sel, axis=0).mean(axis=0).astype(np.float64)


def _centroid_loop(P3, sel):
    """numba kernel of :func:`_centroid` (without the gather): the float32 column sums in the order
    of ``sel``, each divided by the count as a float32."""
    acc = np.zeros(3, np.float32)
    for i in range(sel.size):
        r = sel[i]
        for c in range(3):
            acc[c] += P3[r, c]
    n = np.float32(sel.size)
    for c in range(3):
        acc[c] = acc[c] / n
    return acc


def _member_values(labels: np.ndarray, member: np.ndarray, P: np.ndarray, hgt: np.ndarray,
                   box: tuple[int, int, int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A candidate's points inside its bounding ``box`` (x0, y0, x1, y1): the x and z (camera,
    metres) of the (h, w, 3) float32 points ``P`` and the heights ``hgt`` (h, w) of the pixels
    whose component ``labels`` is a ``member`` (bool per label), in raster order, float32."""
    x0, y0, x1, y1 = box
    kern = compiled(_member_values_loop) if P.dtype == hgt.dtype == np.float32 else None
    if kern is not None:
        return kern(labels, member, P, hgt, x0, y0, x1, y1)
    sub = member[labels[y0:y1, x0:x1]]
    pts = P[y0:y1, x0:x1][sub]
    return pts[:, 0], pts[:, 2], hgt[y0:y1, x0:x1][sub]


def _member_values_loop(labels, member, P, hgt, x0, y0, x1, y1):
    """numba kernel of :func:`_member_values`: one pass over the box, the values copied."""
    n = (y1 - y0) * (x1 - x0)
    xs, zs, hs = np.empty(n, np.float32), np.empty(n, np.float32), np.empty(n, np.float32)
    k = 0
    for v in range(y0, y1):
        for u in range(x0, x1):
            if member[labels[v, u]]:
                xs[k], zs[k], hs[k] = P[v, u, 0], P[v, u, 2], hgt[v, u]
                k += 1
    return xs[:k], zs[:k], hs[:k]


def segment_person(grid: WorkGrid, cfg: DetectConfig, floor_prior: FloorPlane | None = None,
                   person_prior_cam_m: np.ndarray | None = None, refit_floor: bool = True,
                   gate: SubjectGate | None = None, choose: str = "auto",
                   pick_uv: np.ndarray | None = None) -> Segmentation:
    """Segment the main person on ``grid`` (module notes). Never raises on empty input.

    floor_prior: last frame's floor; with ``refit_floor`` False it is only refined from its own
    inliers (fast path for a static camera), else searched afresh.
    person_prior_cam_m: (3,) where the person's centroid was in the last frame (or None): the
    candidate's score loses 4 per metre from it.
    gate: who may be the subject (:class:`SubjectGate`; None = anyone).
    choose: without ``person_prior_cam_m``, how to pick among the candidates (:data:`CHOOSE_RULES`):
    ``"auto"`` the score (near, central, person-sized), ``"nearest"`` the smallest centroid depth,
    ``"largest"`` the largest area (m^2), ``"center"`` the centroid nearest the optical axis,
    ``"pixel"`` the candidate containing ``pick_uv`` ((2,) grid pixels u, v), else the one with a
    pixel nearest to it.
    """
    if choose not in CHOOSE_RULES or (choose == "pixel" and pick_uv is None):
        raise ValueError(f"choose must be one of {CHOOSE_RULES} (pixel with pick_uv), got {choose!r}")
    z = grid.depth_m
    h, w = z.shape
    valid = z > 0
    empty = np.zeros((h, w), bool)
    if np.count_nonzero(valid) < 10:
        return Segmentation(empty, False, floor=floor_prior, reason="no valid depth")
    P = grid.points()
    P3 = P.reshape(-1, 3)  # a view: points() is C-contiguous
    f = grid.focal_px
    zref = float(median(z[valid][::5])) if person_prior_cam_m is None else float(person_prior_cam_m[2])
    px_m = zref / f
    step = max(1, int(round(0.5 * cfg.normal_baseline_m / px_m)))
    fg, floor, floor_mask, hgt = _remove_floor(P, P3, valid, empty, f, step, cfg, floor_prior, refit_floor)
    up = floor.up_cam if floor is not None else _UP_GUESS
    # depth jumps: a pixel with a much nearer 8-neighbour is cut off from it (the far side only)
    zinf = np.where(fg, z, np.float32(1e6))  # float32 (z is)
    zmin = cv2.erode(zinf, _K3)
    cut = fg & (z - zmin > cfg.depth_jump_m)
    core = fg & ~cut
    n_lab, labels, cc, _ = cv2.connectedComponentsWithStats(core.view(np.uint8), connectivity=8, ltype=cv2.CV_32S)
    if n_lab <= 1:
        return Segmentation(empty, False, floor=floor, floor_mask=floor_mask, reason="no foreground")
    lab_flat = labels.ravel()
    cnt = np.maximum(cc[:, cv2.CC_STAT_AREA], 1).astype(np.float64)
    kern = compiled(_component_sums_loop)
    if kern is not None:
        area, sums = kern(lab_flat, z.ravel(), P3, float(f), n_lab)
        cen = sums / cnt[:, None]
    else:
        zf = z.ravel().astype(np.float64)
        area = np.bincount(lab_flat, weights=(zf / f) ** 2, minlength=n_lab)
        cen = np.empty((n_lab, 3))
        for i in range(3):  # bincount takes the float32 column as float64 itself
            np.divide(np.bincount(lab_flat, weights=P3[:, i], minlength=n_lab), cnt, out=cen[:, i])
    area[0] = 0.0
    hgt_img = (hgt - np.float32(floor.offset_m)) if hgt is not None else P @ up.astype(np.float32)
    # group the pieces depth jumps cut a body into (an arm across the trunk cuts the trunk behind
    # it): adjacent components of similar depth, not wall-sized, close in 3D
    Lf = labels.astype(np.float32)
    l_max = cv2.dilate(Lf, _K5)
    l_min = cv2.erode(np.where(labels > 0, Lf, np.float32(1e9)), _K5)
    two = (l_min < l_max) & (l_min < 1e8)
    parent = np.arange(n_lab)

    def find(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    if two.any():
        codes = np.unique(l_min[two].astype(np.int64) * n_lab + l_max[two].astype(np.int64))
        pa, pb = codes // n_lab, codes % n_lab
        ok = ((area[pa] < 1.5) & (area[pb] < 1.5) & (np.abs(cen[pa, 2] - cen[pb, 2]) < 0.45)
              & (row_norms(cen[pa] - cen[pb]) < 1.2))  # = np.linalg.norm(..., axis=1)
        for i, j in zip(pa[ok], pb[ok]):
            ri, rj = find(int(i)), find(int(j))
            if ri != rj:
                parent[max(ri, rj)] = min(ri, rj)
    roots = np.array([find(i) for i in range(n_lab)])
    roots[0] = 0
    g_area = np.bincount(roots, weights=area, minlength=n_lab)
    g_cnt = np.bincount(roots, weights=cnt * (np.arange(n_lab) > 0), minlength=n_lab)
    g_cen = np.stack([np.bincount(roots, weights=cen[:, i] * cnt * (np.arange(n_lab) > 0), minlength=n_lab)
                      for i in range(3)], axis=1) / np.maximum(g_cnt, 1)[:, None]
    scored, cands, n_cand = _score_candidates(g_area, g_cen, roots, cc, labels, P, hgt_img, h, floor, cfg, gate,
                                              person_prior_cam_m, choose, pick_uv)
    if not scored:
        gated = sum(c_.status != "candidate" for c_ in cands)
        reason = ("only other people in view (the subject is hidden or gone)" if gated else
                  "no blob of a person's size")
        return Segmentation(empty, False, floor=floor, floor_mask=floor_mask, n_candidates=n_cand,
                            reason=reason, candidates=tuple(cands))
    scored.sort(key=lambda t: -t[0])
    _, best, area_p, cen_p, height_p, i_best = scored[0]
    cands[i_best] = dataclasses.replace(cands[i_best], status="chosen")
    person = np.take(roots == best, labels)
    zs = z[person]
    person, box = _person_mask(person, cut, z, zs, cfg, px_m)
    if person is None:
        return Segmentation(empty, False, floor=floor, floor_mask=floor_mask, reason="person vanished in morphology")
    u0, v0, u1, v1 = box
    sel = np.flatnonzero(person & valid)
    zs = np.take(z.ravel(), sel)
    hh = np.take(hgt_img.ravel(), sel)
    sub = max(1, zs.size // 3000)
    z_lo, z_med, z_hi = percentile(zs[::sub], [2, 50, 98])
    h_lo, h_bot, h_top, h_hi = percentile(hh, [0.5, 0.3, 99.7, 99.5])
    return Segmentation(
        mask=person, found=True, bbox=(u0, v0, u1, v1), centroid_cam_m=_centroid(P3, sel),
        depth_median_m=float(z_med), depth_lo_m=float(z_lo), depth_hi_m=float(z_hi),
        area_m2=float(np.sum((zs / f) ** 2)), height_m=float(h_hi - h_lo),
        top_above_floor_m=float(h_top + floor.offset_m) if floor is not None else float("nan"),
        bottom_above_floor_m=float(h_bot + floor.offset_m) if floor is not None else float("nan"),
        floor=floor, floor_mask=floor_mask, n_candidates=n_cand, candidates=tuple(cands),
    )


def _remove_floor(P: np.ndarray, P3: np.ndarray, valid: np.ndarray, empty: np.ndarray, f: float, step: int,
                  cfg: DetectConfig, floor_prior: FloorPlane | None, refit_floor: bool):
    """:func:`segment_person`'s floor (Sec. 3.2.2, Eq. 3.7-3.9): last frame's plane refined from its
    own inliers (``refit_floor`` False), else searched afresh. P / P3: the grid's points (h, w, 3) /
    (h * w, 3); valid: (h, w) pixels with depth; f: focal length (grid px); step: the normals'
    baseline (px). Returns (foreground (h, w) bool, the floor or None, its pixels (h, w) bool, each
    pixel's height above it (h, w) float32 or None)."""
    fg = valid.copy()
    floor_mask = empty
    floor = None
    hgt = None
    cos_a = math.cos(math.radians(cfg.floor_angle_deg))
    if floor_prior is not None and not refit_floor:
        # the camera rarely moves: refine last frame's plane from its own inliers (every third
        # pixel), Eq. 3.7-3.9 normals only where the height alone does not decide
        up0 = floor_prior.up_cam.astype(np.float32)
        hgt = P @ up0 + np.float32(floor_prior.offset_m)
        inl = valid & (np.abs(hgt) < 0.05)
        pts = np.take(P3, np.flatnonzero(inl)[::3], axis=0).astype(np.float64)
        area = float(np.sum((pts[:, 2] / f) ** 2)) * 3
        floor = floor_prior
        if len(pts) >= 30 and area >= 0.25:
            n_new, d_new = _fit_plane(pts, floor_prior.up_cam)
            if n_new @ floor_prior.up_cam > math.cos(math.radians(8.0)):
                up = 0.8 * floor_prior.up_cam + 0.2 * n_new
                up /= np.linalg.norm(up)
                floor = FloorPlane(up, float(0.8 * floor_prior.offset_m + 0.2 * d_new), area)
                hgt = P @ up.astype(np.float32) + np.float32(floor.offset_m)
        mid = valid & (hgt >= cfg.floor_band_m) & (hgt < cfg.floor_normal_band_m)
        mi, mv, mu_ = flat_pixels_of(mid)
        nrm, nok_m = normals_at(P, valid, mv, mu_, step)
        flat = nok_m & (nrm @ floor.up_cam > cos_a)  # Eq. 3.9
        floor_mask = valid & (hgt < cfg.floor_band_m)
        floor_mask.ravel()[mi[flat]] = True
        fg &= ~floor_mask
    else:
        normals, nok = surface_normals(P, valid, step)
        floor = estimate_floor(P, normals, nok, f, cfg, floor_prior)
        if floor is not None:
            hgt = floor.height(P)
            flat = nok & (normals @ floor.up_cam.astype(np.float32) > cos_a)
            floor_mask = valid & ((hgt < cfg.floor_band_m) | (flat & (hgt < cfg.floor_normal_band_m)))  # Eq. 3.9
            fg &= ~floor_mask
    return fg, floor, floor_mask, hgt


def _score_candidates(g_area: np.ndarray, g_cen: np.ndarray, roots: np.ndarray, cc: np.ndarray, labels: np.ndarray,
                      P: np.ndarray, hgt_img: np.ndarray, h: int, floor: FloorPlane | None, cfg: DetectConfig,
                      gate: SubjectGate | None, person_prior_cam_m: np.ndarray | None, choose: str,
                      pick_uv: np.ndarray | None):
    """:func:`segment_person`'s person candidates among the grouped components (``roots``: each
    component's group; ``g_area`` / ``g_cen`` per group its area, m^2, and centroid, camera m; ``cc``
    the components' stats, ``labels`` their (h, w) image; ``hgt_img`` each pixel's height, m; ``h``
    the grid's rows): the groups of a person's size and shape, each scored by ``choose`` (module
    notes). Returns (scored: (score, group, area, centroid, height, index into the candidates),
    the candidates, the number of groups large enough to be looked at)."""
    n_lab = len(roots)
    scored = []
    cands: list[PersonCandidate] = []
    n_cand = 0
    for g in np.nonzero(g_area >= cfg.min_person_area_m2)[0]:
        if g == 0:
            continue
        a = float(g_area[g])
        n_cand += 1
        if a > 2.5:  # walls, big furniture
            continue
        members = np.nonzero(roots == g)[0]
        x0 = int(cc[members, 0].min())
        y0 = int(cc[members, 1].min())
        x1 = int((cc[members, 0] + cc[members, 2]).max())
        y1 = int((cc[members, 1] + cc[members, 3]).max())
        member = np.zeros(n_lab, bool)
        member[members] = True
        xs, zs_c, hs = _member_values(labels, member, P, hgt_img, (x0, y0, x1, y1))
        c = g_cen[g].astype(np.float64)
        x_lo, x_hi = percentile(xs, [2, 98])
        h_lo, h_hi = percentile(hs, [1, 99])
        width, height = float(x_hi - x_lo), float(h_hi - h_lo)
        at_border = y0 == 0 or y1 >= h
        if width > cfg.max_person_width_m or height > cfg.max_person_height_m:
            continue
        z_lo_c, z_hi_c = percentile(zs_c, [2, 98])
        if z_hi_c - z_lo_c > cfg.max_person_depth_m:  # a slanted wall, a desk, a floor patch left over
            continue
        if height < cfg.min_person_height_m and not at_border:
            continue
        top = float(h_hi + floor.offset_m) if floor is not None else float("nan")
        status = "candidate" if gate is None else gate.status_of(c)
        cands.append(PersonCandidate(c, a, height, top, status))
        if status != "candidate":
            continue
        ang = math.hypot(c[0], c[1]) / max(c[2], 1e-3)  # off-axis angle (rad)
        if person_prior_cam_m is not None or choose == "auto":
            s = -0.35 * c[2] - 2.5 * ang - 1.0 * abs(height - 1.7) - 1.5 * abs(a - 0.45)
            if person_prior_cam_m is not None:
                s -= 4.0 * float(np.linalg.norm(c - person_prior_cam_m))
            if gate is not None and math.isfinite(gate.top_above_floor_m) and math.isfinite(top):
                s -= 3.0 * abs(top - gate.top_above_floor_m)
        elif choose == "nearest":
            s = -float(c[2])
        elif choose == "largest":
            s = a
        elif choose == "center":
            s = -ang
        else:  # "pixel": 0 inside the blob, else minus the grid-pixel distance to its nearest pixel
            vs, us = pixels_of(member[labels[y0:y1, x0:x1]])
            s = -float(np.min(np.hypot(us + x0 - pick_uv[0], vs + y0 - pick_uv[1]))) if len(vs) else -math.inf
            if s > -0.75:
                s = 0.0
        scored.append((s, g, a, c, height, len(cands) - 1))
    return scored, cands, n_cand


def _person_mask(person: np.ndarray, cut: np.ndarray, z: np.ndarray, zs: np.ndarray, cfg: DetectConfig, px_m: float):
    """The chosen person's mask (h, w) bool cleaned: the pixels cut off at depth jumps next to it
    (within its depth range, from ``zs`` its depths) back, an opening, small holes filled. Returns
    (mask, its box (u0, v0, u1, v1) grid px), or (None, None) when nothing is left."""
    z_lo, z_hi = percentile(zs, [2, 98])
    # cut pixels of the body itself (next to a nearer arm) come back
    grow = cv2.dilate(person.view(np.uint8), _K3, iterations=2).astype(bool)
    person |= cut & grow & (z <= z_hi + 0.05) & (z >= z_lo - 0.3)
    # morphology: opening (when it spans at least two grid pixels), then small holes filled
    k_open = int(round(cfg.open_m / px_m))
    if k_open >= 2:
        ker = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k_open, k_open))
        person = cv2.morphologyEx(person.view(np.uint8), cv2.MORPH_OPEN, ker).astype(bool)
    bx, by, bw_, bh_ = cv2.boundingRect(person.view(np.uint8))  # box of the nonzero pixels
    if bw_ == 0:
        return None, None
    u0, u1, v0, v1 = bx, bx + bw_, by, by + bh_
    if cfg.hole_area_m2 > 0:
        crop = ~person[v0:v1, u0:u1]
        nh, hl, hst, _ = cv2.connectedComponentsWithStats(crop.view(np.uint8), connectivity=4)
        if nh > 1:
            max_px = cfg.hole_area_m2 / (px_m * px_m)
            bw, bh = u1 - u0, v1 - v0
            x, y, ww, hh_, a = hst[:, 0], hst[:, 1], hst[:, 2], hst[:, 3], hst[:, 4]
            fill = (a <= max_px) & (x > 0) & (y > 0) & (x + ww < bw) & (y + hh_ < bh)
            fill[0] = False
            if fill.any():
                person[v0:v1, u0:u1] |= fill[hl]
    return person, (u0, v0, u1, v1)


@dataclass(frozen=True, eq=False)
class SubjectCrop:
    """The subject's crop of the working grid, the detector's stages' frame: off (2,) its top-left
    corner in the grid (px); mask (h, w) bool the subject's pixels; z (h, w) float32 their depth (m,
    0 elsewhere); P (h, w, 3) float32 their camera points (x, y, z); s grid px per metre at the
    subject's median depth."""

    off: np.ndarray
    mask: np.ndarray
    z: np.ndarray
    P: np.ndarray
    s: float


def subject_crop(grid: WorkGrid, seg: Segmentation) -> SubjectCrop:
    """The :class:`SubjectCrop` of ``seg`` on ``grid``: its bounding box with 0.25 m of margin."""
    s = grid.px_per_m(seg.depth_median_m)
    margin = int(math.ceil(0.25 * s))
    u0, v0, u1, v1 = seg.bbox
    H, W = grid.shape
    u0, v0, u1, v1 = max(0, u0 - margin), max(0, v0 - margin), min(W, u1 + margin), min(H, v1 + margin)
    off = np.array([u0, v0], np.float64)
    mask = np.ascontiguousarray(seg.mask[v0:v1, u0:u1])
    # = np.where(mask, depth, 0).astype(np.float32): cv2.copyTo into a new (zero-filled) array
    z = cv2.copyTo(grid.depth_m[v0:v1, u0:u1], mask.view(np.uint8)).astype(np.float32, copy=False) \
        if mask.size else np.zeros(mask.shape, np.float32)
    P = np.empty(z.shape + (3,), np.float32)  # the crop's points (x, y, z)
    np.multiply(z, grid.ray_x[None, u0:u1], out=P[..., 0])
    np.multiply(z, grid.ray_y[v0:v1, None], out=P[..., 1])
    P[..., 2] = z
    return SubjectCrop(off, mask, z, P, s)
