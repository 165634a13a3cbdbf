"""Coarse body-part labeling by linear programming (thesis Sec. 5.2.2, Eq. 5.1-5.6).

Segments (:mod:`.segments`) get one of M part labels (:data:`.skin.PART_NAMES`) by the uniform
labeling problem of Kleinberg and Tardos:

    min  sum_i sum_j c(i, j) A_ij + lambda sum_e w_e Z_e                        (Eq. 5.1)
    s.t. sum_j A_ij = 1                                                       (Eq. 5.2)
         Z_e = 1/2 sum_j Z_ej,  Z_ej >= A_pj - A_qj,  Z_ej >= A_qj - A_pj          (Eq. 5.3-5.5)
         A_ij in {0, 1}  relaxed to  0 <= A_ij <= 1                             (Eq. 5.6)

``c(i, j)`` is the sum of squared distances of the segment's points to part j of the predicted
model surface (capped, so that one far part does not dominate), ``w_e = exp(-alpha d_e)``, and
``lambda`` (``smoothness_m2``, m^2) sets how many squared metres of data cost one unit of label
disagreement on a flat boundary (the thesis folds it into its costs). Constraints become bounds:

- head / torso constraint: a segment outside the tracked head sphere gets A_i,head = 0, outside the
  tracked trunk region A_i,torso = 0 (from the detected key-points when visible, else the model);
- reach: a segment farther from a shoulder (hip) than the arm (leg) can reach gets A = 0 for it;
- depth slicing: a segment well in front of the trunk surface is a limb (A_head = A_torso = 0,
  the thesis's A_i3 + A_i4 = 1 generalised to the whole body).

The LP is built as one sparse column-wise HiGHS model (the Eq. 5.2 equality rows and the Eq. 5.4-5.5
``<= 0`` rows in one matrix with row bounds) and solved by ``highspy`` directly (dual simplex, presolve
off, one thread), with one silent solver instance per thread reused across frames (the model is
replaced on every call, so no state carries over). The result records whether the relaxation came
out integral, and fractional rows are rounded to their largest entry (deterministic; the thesis
observed integral solutions throughout, as did Anguelov et al.).
"""
from __future__ import annotations

import threading
from dataclasses import dataclass

import highspy
import numpy as np
from scipy import sparse

from ..errors import ConfigError, SolverError
from .segments import Segments

__all__ = ["LabelingConfig", "LabelingResult", "label_segments", "segment_costs", "segment_samples"]


@dataclass(frozen=True)
class LabelingConfig:
    """Settings of :func:`label_segments` (metres)."""

    smoothness_m2: float = 0.004        # lambda of Eq. 5.1 (m^2 per unit of w_e Z_e)
    cost_cap_m: float = 0.25            # squared distances are capped at this distance
    samples_per_segment: int = 12       # points per segment that enter c(i, j)
    head_radius_factor: float = 1.9     # head constraint: sphere of this many head radii
    trunk_margin_m: float = 0.10        # torso constraint: beyond the trunk surface by more than this
    reach_factor: float = 1.15          # reach constraint: limb length times this
    slice_front_m: float = 0.09         # depth slicing: this far in front of the trunk surface = limb
    integral_tol: float = 1e-6

    def __post_init__(self) -> None:
        for k, v in self.__dict__.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v < 0:
                raise ConfigError(f"LabelingConfig.{k} must be a non-negative number, got {v!r}")
        if self.samples_per_segment < 1:
            raise ConfigError("LabelingConfig.samples_per_segment must be at least 1")


@dataclass(frozen=True, eq=False)
class LabelingResult:
    """segment_label: (n,) part index per segment; point_label: (N,) per point; integral: whether the
    LP solution was integral; fractional_rows: segments rounded; objective: LP optimum; n_segments,
    n_edges; A: (n, M) the relaxed solution; forbidden: (n, M) bool bounds set to 0."""

    segment_label: np.ndarray
    point_label: np.ndarray
    integral: bool
    fractional_rows: int
    objective: float
    n_segments: int
    n_edges: int
    A: np.ndarray
    forbidden: np.ndarray


def segment_samples(seg: Segments, samples: int) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``samples`` evenly spaced point indices per segment: (idx (n, samples) int, valid (n,
    samples) bool)."""
    lab = seg.label
    n = seg.n
    order = np.argsort(lab, kind="stable")
    start = np.searchsorted(lab[order], np.arange(n))
    size = seg.size
    k = np.minimum(size, samples)
    ranks = (np.arange(samples)[None, :] * (size[:, None] / np.maximum(k[:, None], 1))).astype(np.int64)
    valid = np.arange(samples)[None, :] < k[:, None]
    idx = order[np.minimum(start[:, None] + ranks, max(len(lab) - 1, 0))]
    return idx, valid


def segment_costs(seg: Segments, sample_part_dist_m: np.ndarray, valid: np.ndarray, cap_m: float) -> np.ndarray:
    """(n, M) c(i, j): the sum over the segment's sampled points (``segment_samples``) of the squared
    (capped) distance to part j, ``sample_part_dist_m`` (n, S, M), scaled to the segment's full size
    (so large segments weigh more)."""
    d2 = np.minimum(sample_part_dist_m, cap_m) ** 2
    c = (d2 * valid[:, :, None]).sum(1)
    k = valid.sum(1)
    return c * (seg.size / np.maximum(k, 1))[:, None]


def label_segments(seg: Segments, costs: np.ndarray, forbidden: np.ndarray | None = None,
                   config: LabelingConfig | None = None) -> LabelingResult:
    """Solve Eq. 5.1-5.6 (relaxed) for ``costs`` (n, M) with ``forbidden`` (n, M) bool (A = 0)."""
    cfg = LabelingConfig() if config is None else config
    c = np.asarray(costs, dtype=np.float64)
    n = seg.n
    if c.ndim != 2 or c.shape[0] != n or c.shape[1] < 1 or not np.all(np.isfinite(c)):
        raise ConfigError(f"costs must be a finite ({n}, M) array, got shape {c.shape}")
    M = c.shape[1]
    fb = np.zeros((n, M), bool) if forbidden is None else np.asarray(forbidden, bool).copy()
    if fb.shape != (n, M):
        raise ConfigError(f"forbidden must have shape ({n}, {M}), got {fb.shape}")
    fb[fb.all(axis=1)] = False               # contradictory constraints: leave that segment free
    if n == 0:
        z = np.zeros(0, np.int64)
        return LabelingResult(z, np.zeros(len(seg.label), np.int64), True, 0, 0.0, 0, 0, np.zeros((0, M)), fb)
    E = len(seg.edges)
    nA = n * M
    # Z_ej only where label j is allowed at one end at least: with A_pj = A_qj = 0 forced, |A_pj - A_qj|
    # is 0 and its Z_ej would be 0 at the optimum (dropping it is exact and shrinks the LP); the same
    # holds for a self-loop p = q, which would also put two entries into one matrix cell
    p, q = seg.edges[:, 0], seg.edges[:, 1]
    ke, kj = np.nonzero(~(fb[p] & fb[q]) & (p != q)[:, None])        # (E, M) -> kept pairs
    nZ = len(ke)
    # columns: A_ij at i * M + j, then Z_ej at nA + k for the kept pairs k = (ke[k], kj[k])
    # objective: c for A, lambda w_e / 2 for every Z_ej (Eq. 5.3 substituted)
    cost = np.concatenate([c.ravel(), cfg.smoothness_m2 * 0.5 * seg.edge_weight[ke]])
    col_lower = np.zeros(nA + nZ)
    col_upper = np.concatenate([np.where(fb.ravel(), 0.0, 1.0), np.full(nZ, np.inf)])   # Eq. 5.6 relaxed
    # rows: n of Eq. 5.2 (sum_j A_ij = 1), then nZ of +(A_pj - A_qj) - Z_ej <= 0 and nZ of
    # -(A_pj - A_qj) - Z_ej <= 0 (Eq. 5.4-5.5); written row-wise (each row's pattern is fixed), then
    # transposed to the column-wise form HiGHS takes
    pqz = np.stack([p[ke] * M + kj, q[ke] * M + kj, nA + np.arange(nZ)], 1).ravel()   # A_pj, A_qj, Z_ej
    indices = np.concatenate([np.arange(nA), pqz, pqz])
    data = np.concatenate([np.ones(nA), np.tile([1.0, -1.0, -1.0], nZ), np.tile([-1.0, 1.0, -1.0], nZ)])
    indptr = np.concatenate([np.arange(n) * M, nA + 3 * np.arange(2 * nZ + 1)])
    n_rows = n + 2 * nZ
    csc = sparse.csr_matrix((data, indices, indptr), shape=(n_rows, nA + nZ)).tocsc()
    row_lower = np.concatenate([np.ones(n), np.full(2 * nZ, -np.inf)])
    row_upper = np.concatenate([np.ones(n), np.zeros(2 * nZ)])
    x, objective = _solve_lp(cost, col_lower, col_upper, row_lower, row_upper, csc)
    A = x[:nA].reshape(n, M)
    frac = A.max(axis=1) < 1.0 - cfg.integral_tol
    slab = np.argmax(A, axis=1)
    return LabelingResult(slab, slab[seg.label], bool(not frac.any()), int(frac.sum()), objective, n, E, A, fb)


_SOLVERS = threading.local()


def _highs() -> highspy._Highs:
    """This thread's HiGHS instance: silent, single-threaded, created on first use. ``highspy._Highs``
    (exported by highspy) is the compiled solver that ``highspy.Highs`` wraps; the wrapper's constructor
    installs Python callbacks, which makes HiGHS print its banner before ``output_flag`` can be set."""
    h = getattr(_SOLVERS, "highs", None)
    if h is None:
        h = highspy._Highs()
        # presolve off: on these LPs (~300-1000 columns, a 0/+-1 matrix) HiGHS' presolve took about
        # twice as long as the whole simplex solve (measured on benchmarks/bench_lpicp.py's frames)
        for name, value in (("output_flag", False), ("threads", 1), ("presolve", "off")):
            if h.setOptionValue(name, value) != highspy.HighsStatus.kOk:
                raise SolverError(f"HiGHS rejected option {name}={value!r}: reinstall the pinned highspy "
                                  f"(requirements/extension-py311.txt)")
        _SOLVERS.highs = h
    return h


def _solve_lp(cost: np.ndarray, col_lower: np.ndarray, col_upper: np.ndarray, row_lower: np.ndarray,
              row_upper: np.ndarray, csc: sparse.csc_matrix) -> tuple[np.ndarray, float]:
    """min cost x  s.t.  row_lower <= csc x <= row_upper, col_lower <= x <= col_upper; (x, objective)."""
    h = _highs()
    n_rows, n_cols = csc.shape
    # the pointer overload reads n_cols integrality entries: all continuous (kContinuous = 0), an LP
    status = h.passModel(n_cols, n_rows, csc.nnz, int(highspy.MatrixFormat.kColwise),
                         int(highspy.ObjSense.kMinimize), 0.0, cost, col_lower, col_upper, row_lower, row_upper,
                         csc.indptr, csc.indices, csc.data, np.zeros(n_cols, np.int32))
    if status == highspy.HighsStatus.kError:
        raise SolverError("the labeling LP (Eq. 5.1-5.6) was rejected by HiGHS (malformed model): "
                          "check the segments' edges and the costs")
    h.run()
    if h.getModelStatus() == highspy.HighsModelStatus.kNotset and h.getOptionValue("threads")[1] != 0:
        # another HiGHS user in this process started HiGHS' global thread pool with another size
        # first, so HiGHS refuses threads=1: join that pool (the dual simplex here runs serially)
        h.setOptionValue("threads", 0)
        h.run()
    model_status = h.getModelStatus()
    if model_status != highspy.HighsModelStatus.kOptimal:
        raise SolverError(f"the labeling LP (Eq. 5.1-5.6) failed: HiGHS reports "
                          f"{h.modelStatusToString(model_status)!r}")
    return np.asarray(h.getSolution().col_value), float(h.getInfo().objective_function_value)
