"""Skeleton analysis of the foreground (thesis Sec. 3.2.4-3.2.5, Fig. 3.4).

- :func:`thin`: the skeleton image ``I_S`` by Zhang-Suen thinning, vectorised: each
  sub-iteration codes every pixel's 8 neighbours as one byte (``cv2.filter2D``) and looks the
  deletion rule up in a 256-entry table (``cv2.ximgproc`` is not in the headless wheel);
- :class:`SkeletonGraph`: the skeleton pixels as a graph (8-neighbours, edge length 1 or sqrt 2),
  the distance transform *along the skeleton* ``I_D`` from the start point ``p_S`` nearest to the
  centre of gravity (scipy's Dijkstra), end-points (one neighbour) and paths back to ``p_S``.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

__all__ = ["thin", "SkeletonGraph", "geodesic_distance"]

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


def _codes(img: np.ndarray) -> np.ndarray:
    return cv2.filter2D(img, cv2.CV_32F, _CODE_KERNEL, borderType=cv2.BORDER_CONSTANT).astype(np.uint8)


def thin(mask: np.ndarray, max_iter: int = 100) -> np.ndarray:
    """One-pixel-wide skeleton (bool, same shape) of ``mask`` by Zhang-Suen thinning."""
    img = np.ascontiguousarray(mask, dtype=np.uint8)
    for _ in range(max_iter):
        changed = False
        for table in (_ZS1, _ZS2):
            code = _codes(img)
            kill = table[code] & (img > 0)
            if kill.any():
                img[kill] = 0
                changed = True
        if not changed:
            break
    return img.astype(bool)


def _grid_graph(vs: np.ndarray, us: np.ndarray, shape: tuple[int, int], weights3d: np.ndarray | None = None,
                max_step_m: float = np.inf) -> csr_matrix:
    """Sparse 8-neighbour graph over pixels (vs, us); edge lengths in pixels or, with ``weights3d``
    ((N, 3) points of the nodes), in metres (edges longer than ``max_step_m`` dropped)."""
    n = vs.size
    index = -np.ones(shape, np.int64)
    index[vs, us] = np.arange(n)
    rows, cols, ws = [], [], []
    h, w = shape
    for dv, du, length in ((0, 1, 1.0), (1, 0, 1.0), (1, 1, np.sqrt(2.0)), (1, -1, np.sqrt(2.0))):
        v2, u2 = vs + dv, us + du
        ok = (v2 >= 0) & (v2 < h) & (u2 >= 0) & (u2 < w)
        j = np.full(n, -1, np.int64)
        j[ok] = index[v2[ok], u2[ok]]
        ok = j >= 0
        a, b = np.nonzero(ok)[0], j[ok]
        if weights3d is None:
            wt = np.full(a.size, length)
        else:
            wt = np.linalg.norm(weights3d[a] - weights3d[b], axis=1)
            keep = wt <= max_step_m
            a, b, wt = a[keep], b[keep], np.maximum(wt[keep], 1e-6)
        rows += [a, b]
        cols += [b, a]
        ws += [wt, wt]
    if not rows:
        return csr_matrix((n, n))
    return csr_matrix((np.concatenate(ws), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n))


def geodesic_distance(mask: np.ndarray, sources: np.ndarray, points: np.ndarray | None = None,
                      max_step_m: float = np.inf) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Geodesic distance inside ``mask`` from the ``sources`` (bool mask) to every mask pixel.

    points: (h, w, 3) 3D points: edge lengths in metres (steps over ``max_step_m``, depth jumps,
    are not edges); otherwise pixels. Returns (vs, us, dist) for the mask pixels (inf =
    unreachable).
    """
    vs, us = np.nonzero(mask)
    if vs.size == 0:
        return vs, us, np.zeros(0)
    P = None if points is None else points[vs, us].astype(np.float64)
    G = _grid_graph(vs, us, mask.shape, P, max_step_m)
    src = np.nonzero(sources[vs, us])[0]
    if src.size == 0:
        return vs, us, np.full(vs.size, np.inf)
    d = dijkstra(G, directed=False, indices=src, min_only=True)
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
        vs, us = np.nonzero(skel)
        if vs.size < 3:
            return None
        G = _grid_graph(vs, us, skel.shape)
        deg = np.diff(G.indptr)
        start = int(np.argmin((us - start_uv[0]) ** 2 + (vs - start_uv[1]) ** 2))
        dist, pred = dijkstra(G, directed=False, indices=start, return_predecessors=True)
        return cls(vs, us, deg, dist, pred, start)

    def endpoints(self, min_dist_px: float) -> np.ndarray:
        """Indices of end-points (degree 1) reachable and at least ``min_dist_px`` along the
        skeleton from the start (Sec. 3.2.4: shorter ones are artefacts)."""
        return np.nonzero((self.degree == 1) & np.isfinite(self.dist) & (self.dist >= min_dist_px))[0]

    def path_to_start(self, node: int) -> np.ndarray:
        """Node indices from ``node`` back to the start (inclusive)."""
        out = [node]
        p = int(self.pred[node])
        guard = self.vs.size + 1
        while p >= 0 and guard > 0:
            out.append(p)
            p = int(self.pred[p])
            guard -= 1
        return np.array(out, dtype=np.int64)

    def uv(self, nodes: np.ndarray) -> np.ndarray:
        return np.stack((self.us[nodes], self.vs[nodes]), axis=-1).astype(np.float64)
