"""The kinematics kernel (core.kin): rotations, the damped least-squares step, limits, collision
redirection. Property tests over random inputs (seeds 0-4); rotations checked against SciPy's."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from depth_mocap.core.errors import ConfigError
from depth_mocap.core.kin import collision, dls, limits, so3

SEEDS = range(5)


def _random_rotvecs(rng, n):
    """Rotation vectors over the whole ball, with angles near 0 and near pi included."""
    axes = rng.normal(size=(n, 3))
    axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    angles = np.concatenate([rng.uniform(0, np.pi, n - 6), [0.0, 1e-9, 1e-7, 1e-5, np.pi - 1e-7, np.pi - 1e-4]])
    return axes * angles[:, None]


@pytest.mark.parametrize("seed", SEEDS)
def test_exp_matches_scipy_and_is_a_rotation(seed):
    w = _random_rotvecs(np.random.default_rng(seed), 200)
    R = so3.exp_so3(w)
    np.testing.assert_allclose(R, Rotation.from_rotvec(w).as_matrix(), atol=1e-14)
    np.testing.assert_allclose(R @ np.swapaxes(R, -1, -2), np.broadcast_to(np.eye(3), R.shape), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)
    # the scalar path gives the batched path's matrix
    for i in range(0, 200, 17):
        np.testing.assert_allclose(so3.exp_so3(w[i]), R[i], atol=1e-15)


@pytest.mark.parametrize("seed", SEEDS)
def test_log_inverts_exp_up_to_a_half_turn(seed):
    w = _random_rotvecs(np.random.default_rng(seed), 200)
    R = so3.exp_so3(w)
    v = so3.log_so3(R)
    np.testing.assert_allclose(so3.exp_so3(v), R, atol=1e-13)
    inside = np.linalg.norm(w, axis=1) < np.pi - 1e-3          # below a half turn the vector is unique
    np.testing.assert_allclose(v[inside], w[inside], atol=1e-12)
    assert np.all(np.linalg.norm(v, axis=1) <= np.pi + 1e-12)
    for i in range(0, 200, 13):
        np.testing.assert_allclose(so3.log_so3(R[i]), v[i], atol=1e-15)
    # near zero the logarithm keeps relative precision (the acos of the trace would not)
    tiny = np.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(so3.log_so3(so3.exp_so3(tiny)), tiny, rtol=1e-6)


@pytest.mark.parametrize("seed", SEEDS)
def test_quaternion_round_trips(seed):
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(300, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1
    R = so3.quat_wxyz_to_matrix(q)
    np.testing.assert_allclose(R, Rotation.from_quat(q[:, [1, 2, 3, 0]]).as_matrix(), atol=1e-14)
    back = so3.matrix_to_quat_wxyz(R)
    np.testing.assert_allclose(back, q, atol=1e-14)
    assert np.all(back[:, 0] >= 0)
    for i in range(0, 300, 23):
        np.testing.assert_allclose(so3.matrix_to_quat_wxyz(R[i]), back[i], atol=1e-15)
    # half turns (w = 0: Shepperd's other branches)
    half = so3.exp_so3(np.eye(3) * np.pi)
    np.testing.assert_allclose(so3.quat_wxyz_to_matrix(so3.matrix_to_quat_wxyz(half)), half, atol=1e-14)


def test_bad_quaternions_and_shapes_are_clear_errors():
    with pytest.raises(ConfigError, match="zero or non-finite quaternion"):
        so3.quat_wxyz_to_matrix(np.zeros(4))
    with pytest.raises(ConfigError, match="zero or non-finite quaternion"):
        so3.quat_wxyz_to_matrix(np.array([np.nan, 0, 0, 1.0]))
    with pytest.raises(ConfigError, match=r"\(\.\.\., 4\)"):
        so3.quat_wxyz_to_matrix(np.ones(3))
    with pytest.raises(ConfigError, match=r"\(\.\.\., 3\)"):
        so3.exp_so3(np.ones((2, 4)))


@pytest.mark.parametrize("seed", SEEDS)
def test_slerp_and_continuity(seed):
    rng = np.random.default_rng(seed)
    w0, w1 = _random_rotvecs(rng, 8)[:2] * 0.5
    q0, q1 = so3.matrix_to_quat_wxyz(so3.exp_so3(w0)), so3.matrix_to_quat_wxyz(so3.exp_so3(w1))
    t = np.linspace(0, 1, 11)
    qs = so3.quat_wxyz_slerp(q0, q1, t)
    np.testing.assert_allclose(qs[0], q0, atol=1e-14)
    assert abs(abs(qs[-1] @ q1) - 1.0) < 1e-12
    # equal angular steps along the arc
    steps = np.linalg.norm(so3.log_so3(so3.quat_wxyz_to_matrix(qs[1:]) @ np.swapaxes(so3.quat_wxyz_to_matrix(qs[:-1]), -1, -2)), axis=1)
    np.testing.assert_allclose(steps, steps[0], atol=1e-12)
    flipped = qs * np.where(rng.random(11) < 0.5, -1.0, 1.0)[:, None]
    cont = so3.quat_wxyz_continuous(flipped)
    assert np.all(np.sum(cont[1:] * cont[:-1], axis=1) > 0)


@pytest.mark.parametrize("seed", SEEDS)
def test_rotation_between_vectors_and_orthonormalize(seed):
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=(50, 3)), rng.normal(size=(50, 3))
    R = so3.rotation_between_vectors(a, b)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R, a / np.linalg.norm(a, axis=1, keepdims=True)),
                               b / np.linalg.norm(b, axis=1, keepdims=True), atol=1e-12)
    Ranti = so3.rotation_between_vectors(a[0], -a[0])
    np.testing.assert_allclose(Ranti @ a[0], -a[0], atol=1e-12)
    noisy = so3.exp_so3(rng.normal(size=3)) + 1e-6 * rng.normal(size=(3, 3))
    O = so3.orthonormalize(noisy)
    np.testing.assert_allclose(O @ O.T, np.eye(3), atol=1e-14)
    assert np.linalg.norm(O - noisy) < 1e-5


@pytest.mark.parametrize("seed", SEEDS)
def test_damped_least_squares_is_eq_4_3(seed):
    """The n x n form equals W^-1 J^T (J W^-1 J^T + lambda^2 I)^-1 v (Eq. 4.3) with row weights."""
    rng = np.random.default_rng(seed)
    m, n = 12, 9
    J, v = rng.normal(size=(m, n)), rng.normal(size=m)
    wr, W, lam = rng.uniform(0.2, 2.0, m), rng.uniform(0.5, 5.0, n), 0.05
    x = dls.damped_solve(*dls.normal_equations(J, wr, v), lam, W)
    Js = np.sqrt(wr)[:, None] * J
    ref = (Js / W).T @ np.linalg.solve((Js / W) @ Js.T + lam ** 2 * np.eye(m), np.sqrt(wr) * v)
    np.testing.assert_allclose(x, ref, rtol=1e-9, atol=1e-12)


def test_capped_feedback():
    e = np.array([[0.1, 0.0, 0.0], [0.0, 0.0, 2.0], [0.0, 0.0, 0.0]])
    fb = dls.capped_feedback(e, 10.0, 2.0)
    np.testing.assert_allclose(fb, [[1.0, 0, 0], [0, 0, 2.0], [0, 0, 0]])
    fb = dls.capped_feedback(e, np.array([1.0, 0.5, 1.0]), 2.0)
    np.testing.assert_allclose(fb[:2], [[0.1, 0, 0], [0, 0, 1.0]])


@pytest.mark.parametrize("seed", SEEDS)
def test_limit_gradient_is_the_criterion_derivative_and_wln_weights(seed):
    rng = np.random.default_rng(seed)
    lo = rng.uniform(-2.0, 0.0, 10)
    hi = lo + rng.uniform(0.3, 3.0, 10)
    q = lo + (hi - lo) * rng.uniform(0.05, 0.95, 10)
    g = limits.limit_gradient(q, lo, hi)
    eps = 1e-7
    fd = np.array([(limits.limit_criterion(q + eps * e, lo, hi) - limits.limit_criterion(q - eps * e, lo, hi)) / (2 * eps)
                   for e in np.eye(10)])
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(limits.limit_gradient(0.5 * (lo + hi), lo, hi), 0.0, atol=1e-9)
    qd = rng.normal(size=10)
    w = limits.wln_weights(g, qd)
    toward = g * qd > 0
    np.testing.assert_allclose(w[toward], 1.0 + np.abs(g[toward]))
    np.testing.assert_array_equal(w[~toward], 1.0)
    assert np.all(limits.wln_weights(g, np.zeros(10)) == 1.0)   # a joint left still stays free
    assert limits.limit_margin(q, lo, hi) > 0
    assert limits.limit_margin(hi + 0.1, lo, hi) == pytest.approx(-0.1)
    np.testing.assert_array_equal(limits.clamp_to_limits(hi + 1, lo, hi), hi)


@pytest.mark.parametrize("seed", SEEDS)
def test_velocity_guarantees(seed):
    rng = np.random.default_rng(seed)
    qd, vmax = rng.normal(scale=3.0, size=8), rng.uniform(0.5, 2.0, 8)
    assert np.all(np.abs(limits.clip_rates(qd, vmax)) <= vmax)
    x = np.concatenate([rng.normal(size=6), qd])
    s = limits.scale_rates(x, x[6:], vmax)
    assert np.all(np.abs(s[6:]) <= vmax + 1e-12)
    ratio = s / x
    np.testing.assert_allclose(ratio, ratio[0])                 # one factor: the direction is kept
    np.testing.assert_array_equal(limits.scale_rates(x, 0.1 * vmax, vmax), x)


def test_blend_function():
    d_c = 0.03
    b = collision.blend(np.array([-1.0, 0.0, 0.5 * d_c, d_c, 3 * d_c, 1e3]), d_c, 15.0, 0.5)
    assert b[0] == pytest.approx(1.0) and b[1] > 0.999 and b[2] == pytest.approx(0.5)
    assert b[3] < 1e-3 and b[5] == 0.0
    assert np.all(np.diff(b) <= 0)


@pytest.mark.parametrize("seed", SEEDS)
def test_least_change_correction_is_the_constrained_minimum(seed):
    """With no damping the correction gives the rows exactly their rates and is the least change in
    the metric: any other change that does the same costs more."""
    rng = np.random.default_rng(seed)
    n, r = 10, 3
    J, delta = rng.normal(size=(r, n)), rng.normal(size=r)
    W = rng.uniform(0.5, 4.0, n)
    A = rng.normal(size=(n, n))
    H = A @ A.T + n * np.eye(n)
    for kw, cost in ((dict(dof_weights=W), lambda x: x @ (W * x)), (dict(hessian=H), lambda x: x @ H @ x)):
        dx = collision.least_change_correction(J, delta, damping=0.0, **kw)
        np.testing.assert_allclose(J @ dx, delta, atol=1e-10)
        null = np.linalg.svd(J)[2][r:]
        for _ in range(5):
            other = dx + null.T @ rng.normal(size=n - r)
            assert cost(other) > cost(dx)
    np.testing.assert_allclose(collision.least_change_correction(J, delta, dof_weights=np.ones(n), damping=0.0),
                               collision.least_change_correction(J, delta, hessian=np.eye(n), damping=0.0), atol=1e-12)
    with pytest.raises(ValueError):
        collision.least_change_correction(J, delta, damping=0.0)


@pytest.mark.parametrize("seed", SEEDS)
def test_hold_min_rates_and_approach_removal(seed):
    rng = np.random.default_rng(seed)
    n, p = 12, 6
    J, x = rng.normal(size=(p, n)), rng.normal(size=n)
    H = np.eye(n)
    floor = rng.normal(scale=0.5, size=p)
    out = collision.hold_min_rates(x, J, lambda rate: np.maximum(rate, floor), H, damping=1e-6, iterations=10)
    assert np.all(J @ out >= floor - 1e-4)
    b = np.array([0.0, 0.5, 1.0])
    np.testing.assert_allclose(collision.approach_removed(np.array([-1.0, -1.0, -1.0]), b), [-1.0, -0.5, 0.0])
    np.testing.assert_array_equal(collision.approach_removed(np.array([1.0, 2.0, 3.0]), b), [1.0, 2.0, 3.0])
    n_ = np.array([[0.0, 0.0, 1.0]])
    Ja, Jb = rng.normal(size=(1, 3, n)), rng.normal(size=(1, 3, n))
    np.testing.assert_allclose(collision.normal_rate_rows(n_, Ja, Jb), Jb[:, 2] - Ja[:, 2])
