"""The labeling LP (thesis Eq. 5.1-5.6, core.fit.labeling) solved through highspy: the optimum and the
labels agree with an independent formulation of the same LP solved by scipy's linprog (the oracle),
the reused solver instance carries no state from one call to the next, nothing is printed, and a
failing LP raises SolverError."""
from __future__ import annotations

import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
from scipy import sparse
from scipy.optimize import linprog

from depth_mocap.core.errors import SolverError
from depth_mocap.core.fit import LabelingConfig, label_segments
from depth_mocap.core.fit.segments import Segments

ROOT = Path(__file__).resolve().parents[1]


def _random_instance(rng: np.random.Generator):
    """Segments (n of them, random adjacency with i < j, weights in (0.05, 1)), costs (n, M) and
    forbidden (n, M) in the ranges the tracker produces (capped squared distances times sizes)."""
    n = int(rng.integers(3, 90))
    M = int(rng.integers(2, 9))
    pairs = np.array([(i, j) for i in range(n) for j in range(i + 1, min(n, i + 6))], dtype=np.int64)
    edges = pairs[rng.random(len(pairs)) < 0.5]
    if len(edges) == 0:
        edges = np.zeros((0, 2), np.int64)
    size = rng.integers(1, 400, n).astype(np.int64)
    seg = Segments(np.repeat(np.arange(n), 2), n, rng.normal(size=(n, 3)), size, edges,
                   rng.random(len(edges)), rng.uniform(0.05, 1.0, len(edges)), 3)
    costs = rng.random((n, M)) ** 2 * 0.0625 * size[:, None]
    forbidden = rng.random((n, M)) < 0.3
    forbidden[rng.random(n) < 0.05] = True           # a few segments with every label forbidden
    smooth = float(rng.choice([0.0, 0.004, 0.05, 0.5, 5.0]))
    return seg, costs, forbidden, LabelingConfig(smoothness_m2=smooth)


def _oracle(seg: Segments, costs: np.ndarray, forbidden: np.ndarray, lam: float):
    """The same LP written out independently: Z_ej for every edge and label (no pruning), Eq. 5.3
    substituted into Eq. 5.1, solved by scipy.optimize.linprog. Returns (A (n, M), objective)."""
    n, M = costs.shape
    fb = forbidden.copy()
    fb[fb.all(axis=1)] = False
    E = len(seg.edges)
    nA, nZ = n * M, E * M
    A_col = lambda i, j: i * M + j  # noqa: E731
    rows, cols, vals = [], [], []
    r = 0
    for e, (p, q) in enumerate(seg.edges):
        for j in range(M):
            z = nA + e * M + j
            for sign in (1.0, -1.0):                 # sign (A_pj - A_qj) - Z_ej <= 0
                rows += [r, r, r]
                cols += [A_col(p, j), A_col(q, j), z]
                vals += [sign, -sign, -1.0]
                r += 1
    A_ub = sparse.coo_matrix((vals, (rows, cols)), shape=(r, nA + nZ)) if r else None
    b_ub = np.zeros(r) if r else None
    A_eq = sparse.coo_matrix((np.ones(nA), (np.repeat(np.arange(n), M), np.arange(nA))), shape=(n, nA + nZ))
    obj = np.concatenate([costs.ravel(), np.repeat(lam * 0.5 * seg.edge_weight, M)])
    bounds = [(0.0, 0.0 if f else 1.0) for f in fb.ravel()] + [(0.0, None)] * nZ
    res = linprog(obj, A_ub=A_ub, b_ub=b_ub, A_eq=A_eq, b_eq=np.ones(n), bounds=bounds, method="highs")
    assert res.status == 0, res.message
    return res.x[:nA].reshape(n, M), float(res.fun)


def test_highs_labeling_agrees_with_linprog_on_random_instances():
    rng = np.random.default_rng(5)
    n_frac = 0
    for _ in range(40):
        seg, costs, fb, cfg = _random_instance(rng)
        res = label_segments(seg, costs, fb, cfg)
        A_ref, obj_ref = _oracle(seg, costs, fb, cfg.smoothness_m2)
        assert res.objective == pytest.approx(obj_ref, rel=1e-7, abs=1e-9)
        # random continuous costs and weights: the optimum is unique, so the solutions and labels agree
        np.testing.assert_allclose(res.A, A_ref, atol=1e-6)
        np.testing.assert_array_equal(res.segment_label, np.argmax(A_ref, axis=1))
        np.testing.assert_array_equal(res.point_label, res.segment_label[seg.label])
        assert res.integral == bool(np.all(A_ref.max(axis=1) >= 1.0 - 1e-6))
        assert not np.any(res.A[res.forbidden] > 1e-9)
        n_frac += not res.integral
    print(f"40 random instances: {n_frac} with a fractional relaxation")


def test_reused_solver_carries_no_state_between_calls():
    rng = np.random.default_rng(11)
    seg, costs, fb, cfg = _random_instance(rng)
    first = label_segments(seg, costs, fb, cfg)
    other = label_segments(seg, costs[::-1].copy(), fb[::-1].copy(), LabelingConfig(smoothness_m2=0.3))
    again = label_segments(seg, costs, fb, cfg)
    np.testing.assert_array_equal(again.A, first.A)
    assert again.objective == first.objective
    assert not np.array_equal(other.A, first.A)


def test_first_solve_in_a_thread_prints_nothing(capfd):
    """Every thread gets its own HiGHS instance; creating and running it writes nothing to stdout/stderr
    (HiGHS prints its banner unless output is switched off before the first call)."""
    rng = np.random.default_rng(2)
    seg, costs, fb, cfg = _random_instance(rng)
    capfd.readouterr()
    out = {}
    t = threading.Thread(target=lambda: out.setdefault("res", label_segments(seg, costs, fb, cfg)))
    t.start()
    t.join()
    captured = capfd.readouterr()
    assert out["res"].segment_label.shape == (seg.n,)
    assert captured.out == "" and captured.err == ""


def test_unbounded_lp_raises_solver_error():
    # a negative edge weight makes lambda w_e Z_e unbounded below (Z_e has no upper bound)
    seg = Segments(np.arange(3), 3, np.zeros((3, 3)), np.ones(3, np.int64), np.array([[0, 1], [1, 2]]),
                   np.zeros(2), np.array([1.0, -1.0]), 1)
    with pytest.raises(SolverError, match="Eq. 5.1-5.6"):
        label_segments(seg, np.zeros((3, 2)), config=LabelingConfig(smoothness_m2=0.01))


def test_labeling_works_after_another_highs_user_started_the_thread_pool():
    """HiGHS keeps one thread pool per process; a highspy model solved first with the default thread
    setting must not make the labeling fail (fresh interpreter: the pool cannot be reset in-process)."""
    code = """
import numpy as np, highspy
h = highspy.Highs()
h.silent()
x = h.addVariable(0, 1)
h.minimize(x)
from depth_mocap.core.fit import label_segments, LabelingConfig
from depth_mocap.core.fit.segments import Segments
seg = Segments(np.arange(4), 4, np.zeros((4, 3)), np.ones(4, np.int64), np.array([[0, 1], [1, 2], [2, 3]]),
               np.zeros(3), np.ones(3), 1)
c = np.array([[0.0, 1.0], [0.003, 0.0], [0.0, 1.0], [1.0, 0.0]])
print("LABELS", label_segments(seg, c, config=LabelingConfig(smoothness_m2=0.01)).segment_label.tolist())
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "LABELS [0, 0, 0, 1]" in proc.stdout, proc.stdout
