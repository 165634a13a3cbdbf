"""Skeleton analysis of the foreground (thesis Sec. 3.2.4-3.2.5, Fig. 3.4).

- :func:`thin`: the skeleton image ``I_S`` by Zhang-Suen thinning, vectorised: each
  sub-iteration codes every pixel's 8 neighbours as one byte (``cv2.filter2D``) and looks the
  deletion rule up in a 256-entry table (``cv2.ximgproc`` is not in the headless wheel);
- :class:`SkeletonGraph`: the skeleton pixels as a graph (8-neighbours, edge length 1 or sqrt 2),
  the distance transform *along the skeleton* ``I_D`` from the start point ``p_S`` nearest to the
  centre of gravity (scipy's Dijkstra), end-points (one neighbour) and paths back to ``p_S``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .grid import pixels_of

__all__ = ["thin", "SkeletonGraph", "geodesic_distance", "LimbBranch", "SkeletonAnalysis", "analyse_skeleton"]

# neighbour order P2..P9 (Zhang & Suen 1984): N, NE, E, SE, S, SW, W, NW as (dv, du)
_NB = ((-1, 0), (-1, 1), (0, 1), (1, 1), (1, 0), (1, -1), (0, -1), (-1, -1))
_CODE_KERNEL = np.zeros((3, 3), np.float32)
for _k, (_dv, _du) in enumerate(_NB):
    _CODE_KERNEL[1 + _dv, 1 + _du] = float(1 << _k)


def _zs_tables() -> tuple[np.ndarray, np.ndarray]:
    t1 = np.zeros(256, bool)
    t2 = np.zeros(256, bool)
    for code in range(256):
        p = [(code >> k) & 1 for k in range(8)]  # P2..P9
        b = sum(p)
        a = sum((p[k] == 0 and p[(k + 1) % 8] == 1) for k in range(8))
        P2, P3, P4, P5, P6, P7, P8, P9 = p
        base = 2 <= b <= 6 and a == 1
        t1[code] = base and P2 * P4 * P6 == 0 and P4 * P6 * P8 == 0
        t2[code] = base and P2 * P4 * P8 == 0 and P2 * P6 * P8 == 0
    return t1, t2


_ZS1, _ZS2 = _zs_tables()


_ZS1_LUT = _ZS1.astype(np.uint8)
_ZS2_LUT = _ZS2.astype(np.uint8)


def _codes(img: np.ndarray) -> np.ndarray:
    """(h, w) uint8 neighbour code of every pixel of the 0/1 image ``img`` (exact: at most 255)."""
    return cv2.filter2D(img, cv2.CV_8U, _CODE_KERNEL, borderType=cv2.BORDER_CONSTANT)


def thin(mask: np.ndarray, max_iter: int = 100) -> np.ndarray:
    """One-pixel-wide skeleton (bool, same shape) of ``mask`` by Zhang-Suen thinning.

    Works on the bounding box of the foreground only: thinning only deletes pixels, and the
    neighbours of the box's edge pixels outside it are background, as ``_codes``'s constant zero
    border makes them, so the result is the same as on the whole image."""
    full = np.ascontiguousarray(mask, dtype=np.uint8)
    x, y, bw, bh = cv2.boundingRect(full)
    out = np.zeros(full.shape, bool)
    if bw == 0 or bh == 0:
        return out
    out[y:y + bh, x:x + bw] = _thin_box(full[y:y + bh, x:x + bw].copy(), max_iter)
    return out


def _thin_box(img: np.ndarray, max_iter: int) -> np.ndarray:
    """:func:`thin` of a contiguous 0/1 uint8 image, in place; returns it as bool.

    The rule's verdict is subtracted with saturation: a background pixel the table marks stays 0,
    so no masking with the image is needed, and a sub-iteration deleted something when the pixel
    count fell."""
    n = cv2.countNonZero(img)
    for _ in range(max_iter):
        n_before = n
        for lut in (_ZS1_LUT, _ZS2_LUT):
            cv2.subtract(img, cv2.LUT(_codes(img), lut), dst=img)  # the deletion rule looked up per pixel
        n = cv2.countNonZero(img)
        if n == n_before:
            break
    return img.astype(bool)


# the 8 neighbours (dv, du) in raster order, so each node's CSR columns come out sorted
_NB8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
_NB8_LEN = np.array([math.sqrt(2.0) if dv and du else 1.0 for dv, du in _NB8])
_BACK_ROW = np.array([7, 6, 5, 4], np.intp)  # backward neighbour k's edge is its forward row 7 - k
_NB8_DV = np.array([dv for dv, _ in _NB8], np.intp)
_NB8_DU = np.array([du for _, du in _NB8], np.intp)
_BYTE_ONES = np.uint64(0x0101010101010101)


def _grid_graph(vs: np.ndarray, us: np.ndarray, shape: tuple[int, int], weights3d: np.ndarray | None = None,
                max_step_m: float = np.inf, labels: np.ndarray | None = None) -> csr_matrix:
    """Sparse symmetric 8-neighbour graph over pixels (vs, us) (canonical CSR: sorted columns, no
    duplicates); edge lengths in pixels or, with ``weights3d`` ((N, 3) points of the nodes), in
    metres (edges longer than ``max_step_m`` dropped); with ``labels`` ((N,) ints) only pixels of
    the same label are joined. Built directly as CSR from one (8, N) neighbour gather.

    The tables are neighbour-major ((8, N + 1): row k holds every node's neighbour k, so each
    numpy call runs over one long contiguous row instead of N rows of 4 or 8); column N is a
    sentinel, the node index of pixels that are no node, whose entries read "no edge". Every index
    is in range, so ``np.take(..., mode="clip")`` (no bounds check, no buffered output) is exact."""
    n = vs.size
    h, w = shape
    W2 = w + 2
    n1 = n + 1
    index = np.full((h + 2) * W2, n, np.int32)  # node index image with a one-pixel border of n
    flat = np.empty(n1, np.intp)
    np.multiply(vs, W2, out=flat[:n])
    flat[:n] += us
    flat[:n] += W2 + 1  # (vs + 1) * W2 + (us + 1)
    flat[n] = 0  # the sentinel's column: a border pixel (its entries are never used)
    index[flat[:n]] = np.arange(n, dtype=np.int32)
    nb = np.take(index, _NB8_DV[:, None] * W2 + _NB8_DU[:, None] + flat[None, :], mode="clip")  # (8, n + 1) node or n
    # edges are tested and weighed once, towards the 4 forward neighbours (rows 4-7); a backward
    # edge (row k < 4) is the forward edge 7 - k of that neighbour
    fwd = nb[4:, :n]
    ok = np.empty((8, n1), bool)
    ok[:, n] = False
    ok_f = ok[4:, :n]
    if weights3d is None:
        wt = None  # pixel steps: column k's edge is _NB8_LEN[k] (the table reads the same backwards)
        np.less(fwd, n, out=ok_f)
    else:
        p = np.empty((3, n1))
        p[:, :n] = weights3d.T
        p[:, n] = np.nan  # the sentinel's edges are NaN long: never <= max_step_m
        wt = np.empty((8, n1))
        sq = wt[4:, :n]
        dk = np.empty((4, n))
        # the squared 3D step, summed as (x^2 + z^2) + y^2: the order of np.einsum("ijk,ijk->ij"), so
        # the lengths are the same to the last bit (a 3-vector dot product's order depends on the CPU)
        for c, first in ((0, True), (2, False), (1, False)):
            np.take(p[c], fwd, out=dk, mode="clip")
            dk -= p[c, None, :n]
            if first:
                np.multiply(dk, dk, out=sq)
            else:
                dk *= dk
                sq += dk
        np.sqrt(sq, out=sq)
        np.less_equal(sq, max_step_m, out=ok_f)
        np.maximum(sq, 1e-6, out=sq)
    if labels is not None:
        lab_x = np.empty(n1, labels.dtype)
        lab_x[:n] = labels
        lab_x[n] = 0  # any value: the sentinel is excluded already (fwd < n, or its NaN length)
        ok_f &= np.take(lab_x, fwd, mode="clip") == labels[None, :]
    mirror = nb[:4, :n] + _BACK_ROW[:, None] * n1  # flat index of the neighbour's forward entry
    np.take(ok, mirror, out=ok[:4, :n], mode="clip")
    okr = np.ascontiguousarray(ok[:, :n].T)  # node-major (n, 8): the CSR rows
    # edges per node: a row's 8 bytes (0 or 1 each) read as one uint64 and summed by a multiplication
    # (the byte sum lands in the top byte; at most 8, so no carry)
    indptr = np.zeros(n1, np.int32)
    np.cumsum((okr.view(np.uint64)[:, 0] * _BYTE_ONES) >> np.uint64(56), out=indptr[1:])
    sel = np.flatnonzero(okr)  # row-major: each node's columns in raster order
    col = sel & 7
    at = col * n1
    at += sel >> 3  # the entries' flat index in the (8, n + 1) tables
    if wt is None:
        data = _NB8_LEN.take(col)
    else:
        np.take(wt, mirror, out=wt[:4, :n], mode="clip")
        data = np.take(wt, at, mode="clip")
    return csr_matrix((data, np.take(nb, at, mode="clip"), indptr), shape=(n, n))


def geodesic_distance(mask: np.ndarray, sources: np.ndarray, points: np.ndarray | None = None,
                      max_step_m: float = np.inf, labels: np.ndarray | None = None
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodesic distance inside ``mask`` from the ``sources`` (bool mask) to every mask pixel.

    points: (h, w, 3) 3D points: edge lengths in metres (steps over ``max_step_m``, depth jumps,
    are not edges); otherwise pixels. labels: (h, w) ints; paths stay within one label (several
    regions at once). Returns (vs, us, dist) for the mask pixels (inf = unreachable).
    """
    vs, us = pixels_of(mask)
    if vs.size == 0:
        return vs, us, np.zeros(0)
    P = None if points is None else points[vs, us].astype(np.float64)
    lab = None if labels is None else labels[vs, us]
    G = _grid_graph(vs, us, mask.shape, P, max_step_m, lab)
    src = np.nonzero(sources[vs, us])[0]
    if src.size == 0:
        return vs, us, np.full(vs.size, np.inf)
    d = dijkstra(G, directed=True, indices=src, min_only=True)  # G is symmetric
    return vs, us, d


@dataclass(frozen=True, eq=False)
class SkeletonGraph:
    """Skeleton pixels (vs, us), their degree, ``I_D`` (distance along the skeleton from the start
    pixel, grid pixels) and Dijkstra predecessors (-9999 = none)."""

    vs: np.ndarray
    us: np.ndarray
    degree: np.ndarray
    dist: np.ndarray
    pred: np.ndarray
    start: int

    @classmethod
    def build(cls, skel: np.ndarray, start_uv: np.ndarray) -> "SkeletonGraph | None":
        vs, us = pixels_of(skel)
        if vs.size < 3:
            return None
        G = _grid_graph(vs, us, skel.shape)
        deg = np.diff(G.indptr)
        start = int(np.argmin((us - start_uv[0]) ** 2 + (vs - start_uv[1]) ** 2))
        dist, pred = dijkstra(G, directed=True, indices=start, return_predecessors=True)  # symmetric
        return cls(vs, us, deg, dist, pred, start)

    def endpoints(self, min_dist_px: float) -> np.ndarray:
        """Indices of end-points (degree 1) reachable and at least ``min_dist_px`` along the
        skeleton from the start (Sec. 3.2.4: shorter ones are artefacts)."""
        return np.nonzero((self.degree == 1) & np.isfinite(self.dist) & (self.dist >= min_dist_px))[0]

    def path_to_start(self, node: int) -> np.ndarray:
        """Node indices from ``node`` back to the start (inclusive)."""
        pred = self._pred_list
        out = [node]
        p = pred[node]
        guard = self.vs.size + 1
        while p >= 0 and guard > 0:
            out.append(p)
            p = pred[p]
            guard -= 1
        return np.array(out, dtype=np.int64)

    @cached_property
    def _pred_list(self) -> list:
        """The predecessors as a Python list (walks much faster than numpy scalars)."""
        return self.pred.tolist()

    @cached_property
    def _uv(self) -> np.ndarray:
        """Every node's (u, v), float (n, 2)."""
        return np.stack((self.us, self.vs), axis=-1).astype(np.float64)

    def uv(self, nodes: np.ndarray) -> np.ndarray:
        """(len(nodes), 2) float (u, v) of the nodes."""
        return self._uv.take(nodes, axis=0)


@dataclass(frozen=True, eq=False)
class LimbBranch:
    """A skeleton branch from an end-point ``p_i`` to its entry point ``q_i`` into the trunk.

    kind: "arm" or "leg"; side: +1 on the image right of the torso axis, -1 left; path_uv: (n, 2)
    crop pixels from the entry point to the end-point; length_m: 2D length of the path (metres at
    the subject's depth); direction: (2,) unit vector entry -> end-point.
    """

    kind: str
    side: int
    path_uv: np.ndarray
    length_m: float
    direction: np.ndarray

    @property
    def end_uv(self) -> np.ndarray:
        return self.path_uv[-1]

    @property
    def entry_uv(self) -> np.ndarray:
        return self.path_uv[0]


@dataclass(frozen=True, eq=False)
class SkeletonAnalysis:
    """Sec. 3.2.4-3.2.5: skeleton ``I_S`` (bool crop), its graph, the limb branches found and the
    verdicts: ``noc`` (non-occluded configuration), ``tpose``; ``arms`` / ``legs``: branches per
    side (+1 image right, -1 left) or None."""

    skeleton: np.ndarray
    graph: SkeletonGraph | None
    branches: tuple[LimbBranch, ...]
    arms: dict
    legs: dict
    noc: bool
    tpose: bool
    reason: str = ""


def analyse_skeleton(mask: np.ndarray, parts: dict[str, np.ndarray], template, calib, px_per_m: float,
                     need_legs: bool, tpose_angle_deg: float) -> SkeletonAnalysis:
    """Limb detection from the skeleton and the test for self-occlusions (Sec. 3.2.4-3.2.5).

    mask: foreground crop; parts: rasterised template (:meth:`HNTTemplate.rasterize`); template:
    the fitted :class:`HNTTemplate`. An end-point is kept when its distance along the skeleton from
    ``p_S`` exceeds an anthropometric minimum; its branch enters the trunk at ``q_i``; a branch is an
    arm when ``q_i`` lies in the shoulder region, a leg when it enters through the waist.
    The configuration is non-occluded when both arms (and legs) are found, each longer than an
    anthropometric minimum; a T-pose when moreover both arms point sideways within
    ``tpose_angle_deg`` of the shoulder line.
    """
    s = px_per_m
    skel = thin(mask)
    vs, us = pixels_of(mask)
    empty = SkeletonAnalysis(skel, None, (), {}, {}, False, False)
    if vs.size < 20:
        return empty
    cog = np.array([us.mean(), vs.mean()])
    g = SkeletonGraph.build(skel, cog)
    if g is None:
        return empty
    ends = g.endpoints(0.18 * calib.height_m * s)
    axis, side = template.axis, template.side
    sm = template.shoulder_mid
    hT = template.params[4]
    trunk = parts["torso"] | parts["waist"] | parts["neck"] | parts["head"]
    h, w = mask.shape
    branches = []
    hc = template.head_centre
    for e in ends:
        path = g.path_to_start(int(e))  # end-point ... start
        uv = g.uv(path)
        inside = trunk[g.vs[path], g.us[path]]
        if inside[0]:
            continue  # the end-point itself lies in the trunk (head end-point, spurs)
        k = int(np.argmax(inside)) if inside.any() else len(path) - 1
        if np.hypot(*(uv[0] - hc)) < 2.2 * template.head_radius and parts["head"][g.vs[path[k]], g.us[path[k]]]:
            continue  # hair / head top end-point
        q = uv[k]
        seg = uv[: k + 1][::-1]  # entry -> end
        if len(seg) < 3:
            continue
        step = seg[1:] - seg[:-1]
        length_px = float(np.hypot(step[:, 0], step[:, 1]).sum())
        rel = q - sm
        t_up = float(rel @ axis)  # height above the shoulder line (px, negative below)
        lat = float(rel @ side)
        in_waist = bool(parts["waist"][int(q[1]), int(q[0])])
        d = seg[-1] - seg[0]
        dn = d / max(np.hypot(*d), 1e-9)
        end_t = float((seg[-1] - sm) @ axis)
        if in_waist or (t_up < -0.8 * hT and end_t < -hT):
            kind = "leg"
            sd = 1 if float((q - template.waist) @ side) >= 0 else -1
        elif t_up > -0.6 * hT:
            kind = "arm"
            sd = 1 if lat >= 0 else -1
        else:
            continue
        branches.append(LimbBranch(kind, sd, seg, length_px / s, dn))
    arms: dict = {}
    legs: dict = {}
    for kind, dct in (("arm", arms), ("leg", legs)):
        cands = sorted((b for b in branches if b.kind == kind), key=lambda b: -b.length_m)
        if len(cands) >= 2:
            a, b = cands[0], cands[1]
            if a.side == b.side:
                # both enter through one point (legs touching below the waist): by end-point order
                la = float((a.end_uv - template.waist) @ side)
                lb = float((b.end_uv - template.waist) @ side)
                a = LimbBranch(a.kind, 1 if la >= lb else -1, a.path_uv, a.length_m, a.direction)
                b = LimbBranch(b.kind, -a.side, b.path_uv, b.length_m, b.direction)
            dct[a.side] = a
            dct[b.side] = b
        elif cands:
            dct[cands[0].side] = cands[0]
    min_arm = 0.42 * calib.arm_m
    min_leg = 0.5 * calib.leg_m
    ok_arms = len(arms) == 2 and all(b.length_m >= min_arm for b in arms.values())
    ok_legs = (not need_legs) or (len(legs) == 2 and all(b.length_m >= min_leg for b in legs.values()))
    noc = ok_arms and ok_legs
    tpose = False
    reason = ""
    if noc:
        cos_t = math.cos(math.radians(tpose_angle_deg))
        tpose = all(abs(float(b.direction @ side)) >= cos_t and b.length_m >= 0.7 * calib.arm_m
                    for b in arms.values())
        if tpose and need_legs:
            tpose = all(float(-b.direction @ axis) >= math.cos(math.radians(30)) for b in legs.values())
    else:
        reason = f"{len(arms)} arm / {len(legs)} leg branches"
    return SkeletonAnalysis(skel, g, tuple(branches), arms, legs, noc, tpose, reason)
