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

The LP is solved sparse by HiGHS (``scipy.optimize.linprog(method="highs")``); the result records
whether the relaxation came out integral, and fractional rows are rounded to their largest entry
(deterministic; the thesis observed integral solutions throughout, as did Anguelov et al.).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import sparse
from scipy.optimize import linprog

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
    # is 0 and its Z_ej would be 0 at the optimum (dropping it is exact and shrinks the LP)
    if E:
        p, q = seg.edges[:, 0], seg.edges[:, 1]
        keep = ~(fb[p] & fb[q])                                       # (E, M)
        ke, kj = np.nonzero(keep)
    else:
        ke = kj = np.zeros(0, dtype=np.int64)
    nZ = len(ke)
    # objective: c for A, lambda w_e / 2 for every Z_ej (Eq. 5.3 substituted)
    obj = np.concatenate([c.ravel(), cfg.smoothness_m2 * 0.5 * seg.edge_weight[ke]])
    # Eq. 5.2
    rows = np.repeat(np.arange(n), M)
    A_eq = sparse.csr_matrix((np.ones(nA), (rows, np.arange(nA))), shape=(n, nA + nZ))
    b_eq = np.ones(n)
    # Eq. 5.4-5.5: +-(A_pj - A_qj) - Z_ej <= 0
    if nZ:
        ep, eq = p[ke] * M + kj, q[ke] * M + kj
        ez = nA + np.arange(nZ)
        r = np.arange(nZ)
        rr = np.concatenate([r, r, r, r + nZ, r + nZ, r + nZ])
        cc = np.concatenate([ep, eq, ez, ep, eq, ez])
        one = np.ones(nZ)
        data = np.concatenate([one, -one, -one, -one, one, -one])
        A_ub = sparse.csr_matrix((data, (rr, cc)), shape=(2 * nZ, nA + nZ))
        b_ub = np.zeros(2 * nZ)
    else:
        A_ub, b_ub = None, None
    ub = np.concatenate([np.where(fb.ravel(), 0.0, 1.0), np.full(nZ, np.inf)])
    bounds = np.stack([np.zeros(nA + nZ), ub], 1)
    res = linprog(obj, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=b_eq, bounds=bounds, method="highs")
    if res.status != 0 or res.x is None:
        raise SolverError(f"the labeling LP (Eq. 5.1-5.6) failed: {res.message}")
    A = res.x[:nA].reshape(n, M)
    frac = A.max(axis=1) < 1.0 - cfg.integral_tol
    slab = np.argmax(A, axis=1)
    return LabelingResult(slab, slab[seg.label], bool(not frac.any()), int(frac.sum()), float(res.fun), n, E, A, fb)
