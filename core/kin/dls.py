"""Weighted damped least squares: the velocity step of closed-loop IK (thesis Eq. 4.2-4.3).

A step stacks task rows ``J`` (m, n) with desired rates ``v`` (m,) and row weights ``w`` (m,)
and solves the weighted damped least-squares problem

    min_x  sum_i w_i (J_i x - v_i)^2 + lambda^2 x^T W x,

whose solution ``x = (J^T diag(w) J + lambda^2 W)^-1 J^T diag(w) v`` is Eq. 4.3's
``W^-1 J^T (J W^-1 J^T + lambda^2 I)^-1 v`` in its n x n form (the one that is cheap when there
are more task rows than degrees of freedom). ``W`` is diagonal: per-DOF base weights times the
joint-limit weights of :mod:`.limits`. Both the human solver (:mod:`~depth_mocap.core.human.clik`)
and the robot solver (:mod:`~depth_mocap.core.robot.retarget`) are built on these pieces.
"""
from __future__ import annotations

import numpy as np

__all__ = ["capped_feedback", "normal_equations", "damped_solve"]


def capped_feedback(error: np.ndarray, gain, cap: float) -> np.ndarray:
    """Closed-loop feedback ``K e`` (Eq. 4.2) per task point, each row's norm capped at ``cap``.

    ``error`` (k, 3) m; ``gain`` a scalar or (k,) per point (1/s); ``cap`` m/s. The cap keeps a
    far target (a re-acquired limb, a bad detection) from commanding a jump. Returns (k, 3) m/s.
    """
    g = np.asarray(gain, dtype=np.float64)
    fb = (g[:, None] if g.ndim == 1 else g) * error
    n = np.linalg.norm(fb, axis=1)
    return fb * np.where(n > cap, cap / np.maximum(n, 1e-12), 1.0)[:, None]


def normal_equations(J: np.ndarray, row_weights: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(J^T diag(w) J, J^T diag(w) v)`` of task rows ``J`` (m, n), weights (m,), rates (m,)."""
    Jw = J * np.asarray(row_weights, dtype=np.float64)[:, None]
    return Jw.T @ J, Jw.T @ v


def damped_solve(JtJ: np.ndarray, rhs: np.ndarray, damping: float, dof_weights: np.ndarray) -> np.ndarray:
    """``(J^T W_r J + lambda^2 diag(W)) ^-1 J^T W_r v`` (Eq. 4.3) from :func:`normal_equations`.

    ``damping`` is lambda (the rate units of the task per unit of DOF rate); ``dof_weights`` (n,)
    the diagonal of W (> 0). Returns the DOF rates (n,)."""
    return np.linalg.solve(JtJ + (damping * damping) * np.diag(dof_weights), rhs)
