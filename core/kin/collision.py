"""Self-collision avoidance in the velocity step (thesis App. A, Eq. A.1-A.7).

For a pair of bodies with nearest points ``p_a``, ``p_b``, unit normal ``n`` (from a to b) and
signed distance ``d``, the relative normal rate is ``d_dot = n^T (J_b(p_b) - J_a(p_a)) x_dot``
(one row per pair: the motion both bodies share, the root or the waist, cancels). The pieces:

- :func:`blend`: b(d) of Eq. A.7, 1 deep in the critical zone, 0 outside it;
- :func:`normal_rate_rows`: the rows ``n^T (J_b - J_a)``;
- :func:`approach_removed`: the rate with its approaching part removed in proportion to
  b(d) (Eq. A.2 blended as in Eq. A.6; separating rates are left alone);
- :func:`least_change_correction`: the smallest change of ``x_dot`` (in the metric of the
  tracking objective) that gives chosen rows chosen rates: A.3 with the true orthogonal
  complement in place of the selection matrix, so the tasks keep being tracked in the null
  space of the constraint;
- :func:`hold_min_rates`: the rows kept at or above wanted rates by repeated corrections on
  the rows that fall short (an active set), for a velocity-damper floor.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

__all__ = ["blend", "normal_rate_rows", "approach_removed", "least_change_correction", "hold_min_rates"]


def blend(d_m: np.ndarray, d_c, alpha: float, delta: float) -> np.ndarray:
    """b(d) = e^{-alpha (d/d_c - delta)} / (1 + e^{-alpha (d/d_c - delta)}) (Eq. A.7), overflow-safe.

    ``d_m`` distances (m), ``d_c`` the critical distance (m, scalar or per pair), ``alpha`` the
    steepness, ``delta`` where b = 1/2 as a fraction of d_c."""
    x = alpha * (np.asarray(d_m, float) / d_c - delta)
    return 0.5 * (1.0 - np.tanh(0.5 * x))


def normal_rate_rows(normals: np.ndarray, J_a: np.ndarray, J_b: np.ndarray) -> np.ndarray:
    """(P, n) rows ``n_p^T (J_b,p - J_a,p)`` from normals (P, 3) and point Jacobians (P, 3, n)."""
    return np.einsum("pi,pij->pj", normals, J_b - J_a)


def approach_removed(rate: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``d_dot + b max(-d_dot, 0)``: the approaching part of each rate removed in proportion to b."""
    return rate + b * np.maximum(-rate, 0.0)


def least_change_correction(J: np.ndarray, delta: np.ndarray, *, dof_weights: np.ndarray | None = None,
                            hessian: np.ndarray | None = None, damping: float, relative_damping: bool = False
                            ) -> np.ndarray:
    """The change ``dx = H^-1 J^T (J H^-1 J^T + c^2 I)^-1 delta`` of the DOF rates that moves the
    rows ``J`` (r, n) by ``delta`` (r,) at the least cost ``dx^T H dx`` (the KKT step of the
    equality-constrained least squares, damped by ``c`` = ``damping``).

    The metric is either diagonal, ``dof_weights`` (n,) (the DOF weights W of Eq. 4.3), or the
    tracking objective's whole Hessian ``hessian`` (n, n) (``J^T W_r J + lambda^2 W``: the
    correction then goes to the DOF whose tasks give way most cheaply). ``relative_damping``
    scales c^2 by the mean diagonal of ``J H^-1 J^T`` (units-free). Returns (n,)."""
    if (dof_weights is None) == (hessian is None):
        raise ValueError("least_change_correction needs exactly one of dof_weights and hessian")
    HJ = (J / dof_weights).T if hessian is None else np.linalg.solve(hessian, J.T)
    M = J @ HJ
    c2 = damping * damping
    if relative_damping:
        c2 *= float(np.mean(np.diag(M)))
    M[np.diag_indices_from(M)] += c2
    return HJ @ np.linalg.solve(M, delta)


def hold_min_rates(x: np.ndarray, J: np.ndarray, wanted: Callable[[np.ndarray], np.ndarray], hessian: np.ndarray,
                   damping: float, iterations: int = 3) -> np.ndarray:
    """``x`` corrected so that every row's rate ``J @ x`` reaches ``wanted(J @ x)`` (at least).

    Rows that fall short join the active set, which is then given its wanted rates (rows
    already above keep theirs) by :func:`least_change_correction` in the metric ``hessian``
    with relative damping; repeated up to ``iterations`` times, since a correction can push
    other rows short. Returns the corrected (n,) rates."""
    sel = np.zeros(len(J), dtype=bool)
    for _ in range(iterations):
        rate = J @ x
        want = wanted(rate)
        short = want > rate + 1e-9
        sel |= short
        if not short.any():
            break
        target = np.maximum(want[sel], rate[sel])
        x = x + least_change_correction(J[sel], target - rate[sel], hessian=hessian, damping=damping,
                                        relative_damping=True)
    return x
