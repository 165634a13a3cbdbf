"""Graphs over the working grid's pixels and geodesic distances on them, compiled where numba is.

The limb labeling and fitting (:mod:`.limbs`) and the skeleton analysis (:mod:`.skeleton`) order
pixels by their geodesic distance over a sparse 8-neighbour graph (edge lengths in pixels or 3D
metres). The graphs are small (a few hundred to a few thousand nodes a frame), so building them
with numpy and searching them with scipy's Dijkstra costs mostly per-call overhead: about 0.3 ms
to build one graph and 0.15 ms per search at 320x240, some 1.7 ms of a frame.

The two backends of :mod:`.accel` give the same numbers to the last bit:

- numba: one compiled loop builds the CSR arrays, a compiled binary-heap Dijkstra searches them;
- numpy: the neighbour-major numpy construction and :func:`scipy.sparse.csgraph.dijkstra`.

Why the results are identical: each edge length is computed by the same floating-point operations
in the same order (``sqrt((dx^2 + dz^2) + dy^2)``, floored at 1e-6 m), and a Dijkstra distance is
``min over in-neighbours u settled earlier of fl(d[u] + w)`` whatever the heap or tie order, since
every edge is longer than 0. Predecessors do depend on tie order, so :func:`shortest_path_tree`
chooses them by a rule of its own that both backends follow: of the neighbours a node's shortest
distance is reached from, the nearest to the source, then the lowest index.
"""
from __future__ import annotations

import math
from functools import cached_property

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from .accel import compiled

__all__ = ["PixelGraph", "grid_graph", "geodesic_min", "shortest_path_tree", "NO_PREDECESSOR"]

#: predecessor of the source and of unreachable nodes (scipy's value)
NO_PREDECESSOR = -9999

# the 8 neighbours (dv, du) in raster order, so each node's CSR columns come out sorted
_NB8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))
_NB8_LEN = np.array([math.sqrt(2.0) if dv and du else 1.0 for dv, du in _NB8])
_BACK_ROW = np.array([7, 6, 5, 4], np.intp)  # backward neighbour k's edge is its forward row 7 - k
_NB8_DV = np.array([dv for dv, _ in _NB8], np.intp)
_NB8_DU = np.array([du for _, du in _NB8], np.intp)
_BYTE_ONES = np.uint64(0x0101010101010101)
_MIN_EDGE_M = 1e-6


class PixelGraph:
    """A symmetric sparse graph over ``n`` pixels as canonical CSR arrays (sorted columns, no
    duplicates): indptr (n + 1,) int32, indices (nnz,) int32, data (nnz,) float64 edge lengths.
    ``csr`` is the scipy matrix of the same arrays (built on first use)."""

    __slots__ = ("indptr", "indices", "data", "n", "__dict__")

    def __init__(self, indptr: np.ndarray, indices: np.ndarray, data: np.ndarray, n: int):
        self.indptr, self.indices, self.data, self.n = indptr, indices, data, int(n)

    @cached_property
    def csr(self) -> csr_matrix:
        return csr_matrix((self.data, self.indices, self.indptr), shape=(self.n, self.n))

    @property
    def degree(self) -> np.ndarray:
        """Edges per node (n,)."""
        return np.diff(self.indptr)

    def plus(self, extra: csr_matrix) -> "PixelGraph":
        """This graph with the (symmetric, n x n) ``extra`` edges added (lengths summed where both
        hold an edge)."""
        s = self.csr + extra
        g = PixelGraph(s.indptr, s.indices, s.data, self.n)
        g.__dict__["csr"] = s
        return g


# -- construction --------------------------------------------------------------------------------------
def grid_graph(vs: np.ndarray, us: np.ndarray, shape: tuple[int, int], weights3d: np.ndarray | None = None,
               max_step_m: float = np.inf, labels: np.ndarray | None = None) -> PixelGraph:
    """Symmetric 8-neighbour graph over the pixels (vs, us) (distinct, raster order) of an image of
    ``shape``; edge lengths in pixels (1 or sqrt 2) or, with ``weights3d`` ((N, 3) points of the
    nodes), in metres (``sqrt((dx^2 + dz^2) + dy^2)``, at least 1e-6; edges longer than
    ``max_step_m`` dropped); with ``labels`` ((N,) ints) only pixels of the same label are joined."""
    n = int(vs.size)
    kern = compiled(_grid_graph_loop) if n else None
    if kern is not None:
        vs64 = np.ascontiguousarray(vs, dtype=np.int64)
        us64 = np.ascontiguousarray(us, dtype=np.int64)
        has_p = weights3d is not None
        pts = np.ascontiguousarray(weights3d, dtype=np.float64) if has_p else np.zeros((1, 3))
        has_l = labels is not None
        lab = np.ascontiguousarray(labels, dtype=np.int64) if has_l else np.zeros(1, np.int64)
        indptr, indices, data = kern(vs64, us64, int(shape[0]), int(shape[1]), pts, has_p, float(max_step_m),
                                     lab, has_l, _NB8_DV, _NB8_DU, _NB8_LEN)
        return PixelGraph(indptr, indices, data, n)
    return PixelGraph(*_grid_graph_numpy(vs, us, shape, weights3d, max_step_m, labels), n)


def _grid_graph_numpy(vs, us, shape, weights3d=None, max_step_m=np.inf, labels=None):
    """:func:`grid_graph`'s CSR arrays with numpy, built directly from one (8, N) neighbour gather.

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
        np.maximum(sq, _MIN_EDGE_M, out=sq)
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
    return indptr, np.take(nb, at, mode="clip"), data


def _grid_graph_loop(vs, us, h, w, pts, has_pts, max_step, labels, has_labels, dv, du, nb_len):
    """numba kernel of :func:`grid_graph`: node by node, its neighbours in raster order. An edge's
    length is computed from its two end points (the difference's sign does not change a square), in
    :func:`_grid_graph_numpy`'s order."""
    n = vs.shape[0]
    W2 = w + 2
    index = np.full((h + 2) * W2, -1, np.int32)
    for i in range(n):
        index[(vs[i] + 1) * W2 + us[i] + 1] = i
    indptr = np.zeros(n + 1, np.int32)
    indices = np.empty(8 * n, np.int32)
    data = np.empty(8 * n)
    e = 0
    for i in range(n):
        base = (vs[i] + 1) * W2 + us[i] + 1
        for k in range(8):
            j = index[base + dv[k] * W2 + du[k]]
            if j < 0:
                continue
            if has_labels and labels[j] != labels[i]:
                continue
            if has_pts:
                dx = pts[j, 0] - pts[i, 0]
                dy = pts[j, 1] - pts[i, 1]
                dz = pts[j, 2] - pts[i, 2]
                length = math.sqrt((dx * dx + dz * dz) + dy * dy)
                if not length <= max_step:
                    continue
                data[e] = length if length > 1e-6 else 1e-6
            else:
                data[e] = nb_len[k]
            indices[e] = j
            e += 1
        indptr[i + 1] = e
    return indptr, indices[:e].copy(), data[:e].copy()


# -- search --------------------------------------------------------------------------------------------
def geodesic_min(graph: PixelGraph, sources: np.ndarray) -> np.ndarray:
    """Length of the shortest path from the nearest of ``sources`` (node indices) to every node
    (n,) float64 (inf = unreachable); = ``dijkstra(graph.csr, indices=sources, min_only=True)``."""
    src = np.asarray(sources, dtype=np.int64).reshape(-1)
    if graph.n == 0:
        return np.zeros(0)
    if src.size and (src.min() < 0 or src.max() >= graph.n):
        raise ValueError(f"source nodes must lie in 0..{graph.n - 1}")
    kern = compiled(_dijkstra_loop)
    if kern is not None:
        return kern(graph.indptr, graph.indices, graph.data, src, graph.n)
    if src.size == 0:
        return np.full(graph.n, np.inf)
    return dijkstra(graph.csr, directed=True, indices=src, min_only=True)  # the graph is symmetric


def shortest_path_tree(graph: PixelGraph, source: int) -> tuple[np.ndarray, np.ndarray]:
    """Shortest distances from ``source`` (n,) float64 (inf = unreachable) and each node's
    predecessor on a shortest path (n,) int32 (:data:`NO_PREDECESSOR` for the source and the
    unreachable nodes): of the neighbours ``u`` with ``dist[u] + w(u, v) == dist[v]`` (every node
    but the source has one), the one with the least ``dist[u]``, then the lowest index. Following
    predecessors always reaches the source (each step is strictly nearer to it)."""
    dist = geodesic_min(graph, [int(source)])
    kern = compiled(_predecessor_loop)
    if kern is not None:
        return dist, kern(graph.indptr, graph.indices, graph.data, dist)
    n = graph.n
    rows = np.repeat(np.arange(n), np.diff(graph.indptr))
    cols = graph.indices
    via = dist[cols]
    reach = (via + graph.data == dist[rows]) & (via < dist[rows])
    r, c = rows[reach], cols[reach]
    order = np.lexsort((c, dist[c], r))  # per node: nearest neighbour first, then lowest index
    r, c = r[order], c[order]
    first = np.ones(r.size, bool)
    first[1:] = r[1:] != r[:-1]
    pred = np.full(n, NO_PREDECESSOR, np.int32)
    pred[r[first]] = c[first]
    return dist, pred


def _predecessor_loop(indptr, indices, data, dist):
    """numba kernel of :func:`shortest_path_tree`'s predecessors (its rule, node by node)."""
    n = dist.shape[0]
    pred = np.full(n, -9999, np.int32)
    for v in range(n):
        best = -1
        for e in range(indptr[v], indptr[v + 1]):
            u = indices[e]
            du = dist[u]
            if du < dist[v] and du + data[e] == dist[v]:
                if best < 0 or du < dist[best] or (du == dist[best] and u < best):
                    best = u
        if best >= 0:
            pred[v] = best
    return pred


def _dijkstra_loop(indptr, indices, data, sources, n):
    """numba kernel of :func:`geodesic_min`: Dijkstra with a binary heap of (distance, node) entries
    (a node is pushed again when its distance drops; stale entries are skipped when popped)."""
    dist = np.full(n, np.inf)
    done = np.zeros(n, np.bool_)
    cap = data.shape[0] + sources.shape[0] + 1
    hd = np.empty(cap)
    hn = np.empty(cap, np.int64)
    size = 0
    for s in sources:  # every source at distance 0: entries of equal keys form a heap in any order
        if dist[s] > 0.0:
            dist[s] = 0.0
            hd[size] = 0.0
            hn[size] = s
            size += 1
    while size > 0:
        d = hd[0]
        u = hn[0]
        size -= 1  # pop: the last entry sifts down from the root
        ld = hd[size]
        ln = hn[size]
        i = 0
        while True:
            c = 2 * i + 1
            if c >= size:
                break
            if c + 1 < size and hd[c + 1] < hd[c]:
                c += 1
            if hd[c] >= ld:
                break
            hd[i] = hd[c]
            hn[i] = hn[c]
            i = c
        hd[i] = ld
        hn[i] = ln
        if done[u]:
            continue
        done[u] = True
        for e in range(indptr[u], indptr[u + 1]):
            v = indices[e]
            if done[v]:
                continue
            nd = d + data[e]
            if nd < dist[v]:
                dist[v] = nd
                i = size  # push (nd, v)
                size += 1
                while i > 0:
                    p = (i - 1) >> 1
                    if hd[p] <= nd:
                        break
                    hd[i] = hd[p]
                    hn[i] = hn[p]
                    i = p
                hd[i] = nd
                hn[i] = v
    return dist
