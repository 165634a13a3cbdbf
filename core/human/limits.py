"""Joint-limit avoidance (thesis Sec. 4.4): the weighted least-norm (WLN) scheme of Chan and
Dubey, with the performance criterion H(q), its gradient (Eq. 4.6) and the weights (Eq. 4.7).

All functions are vectorised over the 19 joint DOF; ``limits_rad`` is (19, 2) lower, upper.
"""
from __future__ import annotations

import numpy as np

__all__ = ["limit_criterion", "limit_gradient", "wln_weights", "limit_margin_rad", "clamp_to_limits"]

#: Largest WLN weight (Eq. 4.7 tends to infinity at a limit; a finite cap keeps the solve regular).
MAX_WEIGHT = 1e8


def _interior(q: np.ndarray, limits_rad: np.ndarray, eps: float = 1e-9) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    lo, hi = limits_rad[:, 0], limits_rad[:, 1]
    q = np.clip(q, lo + eps, hi - eps)
    return q, lo, hi


def limit_criterion(q: np.ndarray, limits_rad: np.ndarray) -> float:
    """H(q) = 1/4 sum (q_max - q_min)^2 / ((q_max - q)(q - q_min)) (Sec. 4.4; the thesis's
    typeset numerator (q_max - q)^2 is a typo for the range squared, which is what makes the
    gradient it states, Eq. 4.6, the derivative of H)."""
    q, lo, hi = _interior(np.asarray(q, float), limits_rad)
    return float(0.25 * np.sum((hi - lo) ** 2 / ((hi - q) * (q - lo))))


def limit_gradient(q: np.ndarray, limits_rad: np.ndarray) -> np.ndarray:
    """(19,) dH/dq_i = (q_max - q_min)^2 (2 q_i - q_max - q_min) / (4 (q_max - q_i)^2 (q_i - q_min)^2) (Eq. 4.6)."""
    q, lo, hi = _interior(np.asarray(q, float), limits_rad)
    g = (hi - lo) ** 2 * (2.0 * q - hi - lo) / (4.0 * (hi - q) ** 2 * (q - lo) ** 2)
    return np.clip(g, -MAX_WEIGHT, MAX_WEIGHT)


def wln_weights(grad: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """(19,) w_JL,i = 1 + |dH/dq_i| if the joint moves towards its limit, else 1 (Eq. 4.7).

    "Moving towards" is the sign of Delta|dH/dq_i|; it is predicted to first order from the
    intended joint velocity ``qdot`` (19,): d|g_i|/dt = sign(g_i) (d^2H/dq_i^2) qdot_i with
    d^2H/dq_i^2 > 0, so Delta|g_i| >= 0 iff g_i qdot_i >= 0. (The thesis takes the difference
    between successive steps; that history never releases a joint resting exactly on its limit,
    where the clamp puts it, because its gradient no longer changes.)"""
    a = np.abs(grad)
    toward = grad * qdot >= 0.0
    return np.minimum(np.where(toward, 1.0 + a, 1.0), MAX_WEIGHT)


def limit_margin_rad(q: np.ndarray, limits_rad: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Smallest distance of any (masked) joint to its nearest limit, rad; negative = outside."""
    q = np.asarray(q, float)
    m = np.minimum(q - limits_rad[:, 0], limits_rad[:, 1] - q)
    if mask is not None:
        m = m[np.asarray(mask, bool)]
    return float(m.min()) if m.size else float("inf")


def clamp_to_limits(q: np.ndarray, limits_rad: np.ndarray) -> np.ndarray:
    """Projection onto the limit box (the hard guarantee applied after every solver step)."""
    return np.clip(np.asarray(q, float), limits_rad[:, 0], limits_rad[:, 1])
