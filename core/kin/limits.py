"""Joint and velocity limits (thesis Sec. 4.4): the weighted least-norm (WLN) joint-limit
avoidance of Chan and Dubey, with the performance criterion H(q), its gradient (Eq. 4.6) and
the weights (Eq. 4.7), and the hard guarantees applied after each step.

Every function is vectorised over joints: ``q`` (n,), ``lower`` / ``upper`` (n,) rad (or m for
prismatic joints), all finite with ``lower < upper`` unless stated.
"""
from __future__ import annotations

import numpy as np

__all__ = ["MAX_WEIGHT", "limit_criterion", "limit_gradient", "wln_weights", "limit_margin",
           "clamp_to_limits", "clip_rates", "scale_rates"]

#: Largest WLN weight (Eq. 4.7 tends to infinity at a limit; a finite cap keeps the solve regular).
MAX_WEIGHT = 1e8


def _interior(q, lower, upper, eps: float = 1e-9):
    lo, hi = np.asarray(lower, float), np.asarray(upper, float)
    return np.clip(np.asarray(q, float), lo + eps, hi - eps), lo, hi


def limit_criterion(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """H(q) = 1/4 sum (q_max - q_min)^2 / ((q_max - q)(q - q_min)) (Sec. 4.4; the thesis's
    typeset numerator (q_max - q)^2 is a typo for the range squared, which is what makes the
    gradient it states, Eq. 4.6, the derivative of H)."""
    q, lo, hi = _interior(q, lower, upper)
    return float(0.25 * np.sum((hi - lo) ** 2 / ((hi - q) * (q - lo))))


def limit_gradient(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """(n,) dH/dq_i = (q_max - q_min)^2 (2 q_i - q_max - q_min) / (4 (q_max - q_i)^2 (q_i - q_min)^2)
    (Eq. 4.6), clipped to +-MAX_WEIGHT."""
    q, lo, hi = _interior(q, lower, upper)
    g = (hi - lo) ** 2 * (2.0 * q - hi - lo) / (4.0 * (hi - q) ** 2 * (q - lo) ** 2)
    return np.clip(g, -MAX_WEIGHT, MAX_WEIGHT)


def wln_weights(grad: np.ndarray, qdot: np.ndarray) -> np.ndarray:
    """(n,) w_JL,i = 1 + |dH/dq_i| if the joint moves towards its limit, else 1 (Eq. 4.7).

    "Moving towards" is the sign of Delta|dH/dq_i|; it is predicted to first order from the
    intended joint rate ``qdot`` (n,): d|g_i|/dt = sign(g_i) (d^2H/dq_i^2) qdot_i with
    d^2H/dq_i^2 > 0, so Delta|g_i| > 0 iff g_i qdot_i > 0. (The thesis takes the difference
    between successive steps; that history never releases a joint resting exactly on its limit,
    where the clamp puts it, because its gradient no longer changes.) A joint the intended
    step leaves still (qdot_i = 0: no task moves it) keeps the weight 1, so a later correction
    of the step, collision avoidance, may still turn it."""
    a = np.abs(grad)
    toward = grad * qdot > 0.0
    return np.minimum(np.where(toward, 1.0 + a, 1.0), MAX_WEIGHT)


def limit_margin(q: np.ndarray, lower: np.ndarray, upper: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Smallest distance of any (masked) joint to its nearest limit; negative = outside; inf if none."""
    q = np.asarray(q, float)
    m = np.minimum(q - np.asarray(lower, float), np.asarray(upper, float) - q)
    if mask is not None:
        m = m[np.asarray(mask, bool)]
    return float(m.min()) if m.size else float("inf")


def clamp_to_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Projection onto the limit box (the hard guarantee applied after every solver step)."""
    return np.clip(np.asarray(q, float), lower, upper)


def clip_rates(qdot: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """Each joint rate clipped to ``[-vmax_i, vmax_i]`` (n,): the per-joint velocity guarantee."""
    return np.clip(qdot, -vmax, vmax)


def scale_rates(x: np.ndarray, qdot: np.ndarray, vmax: np.ndarray) -> np.ndarray:
    """``x`` scaled by the one factor that brings every joint rate ``qdot`` (n,) within ``vmax``
    (n,): the velocity guarantee that keeps the direction of the whole step (so constraints that
    are linear in the step, like a collision pair's approach rate, stay satisfied)."""
    over = np.abs(qdot) > vmax
    if not over.any():
        return x
    return x * float(np.min(vmax[over] / np.abs(qdot[over])))
