"""Rotations: SO(3) exponential and logarithm, quaternions, Euler angles, slerp.

The one rotation module of the package; every solver, reader and writer uses it.

Conventions:

- Rotation matrices act on column vectors, ``v_parent = R @ v_child``; shape ``(..., 3, 3)``.
- Quaternions are unit ``(w, x, y, z)`` arrays of shape ``(..., 4)``, named ``*_quat_wxyz``;
  conversions from matrices return ``w >= 0``.
- Rotation vectors ``w`` (axis times angle, rad) have shape ``(..., 3)``; :func:`log_so3`
  returns angles in ``[0, pi]``.
- Euler angles: ``axes`` is a string of ``X``/``Y``/``Z`` letters, one per angle.
  *Intrinsic* (``intrinsic=True``, the BVH rule): ``R = R_axes[0] @ R_axes[1] @ R_axes[2]``.
  *Extrinsic* (``intrinsic=False``, the Acclaim ASF/AMC rule): ``R = R_axes[2] @ R_axes[1] @ R_axes[0]``.

Everything is vectorised over leading axes. :func:`exp_so3` and :func:`log_so3` take a fast
scalar path for a single rotation (the solvers call them once per step).
"""
from __future__ import annotations

import math

import numpy as np

from ..errors import ConfigError

__all__ = [
    "skew",
    "exp_so3",
    "log_so3",
    "matrix_to_quat_wxyz",
    "quat_wxyz_to_matrix",
    "quat_wxyz_continuous",
    "quat_wxyz_slerp",
    "axis_rotation_matrix",
    "euler_to_matrix",
    "rotation_between_vectors",
    "rotation_about_z",
    "orthonormalize",
]

_AXIS_INDEX = {"X": 0, "Y": 1, "Z": 2}
#: Below this angle (rad) the exponential uses its series (the closed form's 1/theta terms lose digits).
_SMALL_ANGLE = 1e-6


def skew(v: np.ndarray) -> np.ndarray:
    """Cross-product matrices ``[v]_x`` ``(..., 3, 3)`` of vectors ``(..., 3)``: ``[v]_x u = v x u``."""
    v = np.asarray(v, dtype=np.float64)
    K = np.zeros(v.shape[:-1] + (3, 3))
    K[..., 0, 1], K[..., 0, 2], K[..., 1, 2] = -v[..., 2], v[..., 1], -v[..., 0]
    K[..., 1, 0], K[..., 2, 0], K[..., 2, 1] = v[..., 2], -v[..., 1], v[..., 0]
    return K


def exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of rotation vectors ``w`` ``(..., 3)`` rad (Rodrigues).

    ``R = I + (sin t / t) K + (2 sin^2(t/2) / t^2) K^2`` with ``K = [w]_x``, ``t = |w|``; the
    half-angle form of ``1 - cos t`` keeps full precision for small angles, and below
    1e-6 rad the series ``I + K + K^2 / 2`` is used.
    """
    w = np.asarray(w, dtype=np.float64)
    if w.shape == (3,):
        x, y, z = float(w[0]), float(w[1]), float(w[2])
        t = math.sqrt(x * x + y * y + z * z)
        if t < _SMALL_ANGLE:
            a, b = 1.0, 0.5
        else:
            a = math.sin(t) / t
            s = math.sin(0.5 * t) / t
            b = 2.0 * s * s
        xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
        return np.array([
            [1.0 - b * (yy + zz), b * xy - a * z, b * xz + a * y],
            [b * xy + a * z, 1.0 - b * (xx + zz), b * yz - a * x],
            [b * xz - a * y, b * yz + a * x, 1.0 - b * (xx + yy)],
        ])
    if w.shape[-1:] != (3,):
        raise ConfigError(f"rotation vectors must have shape (..., 3), got {w.shape}")
    t = np.sqrt(np.sum(w * w, axis=-1))
    small = t < _SMALL_ANGLE
    ts = np.where(small, 1.0, t)
    a = np.where(small, 1.0, np.sin(ts) / ts)
    s = np.sin(0.5 * ts) / ts
    b = np.where(small, 0.5, 2.0 * s * s)
    K = skew(w)
    return np.eye(3) + a[..., None, None] * K + b[..., None, None] * (K @ K)


def log_so3(R: np.ndarray) -> np.ndarray:
    """Rotation vectors ``(..., 3)`` rad, angle in ``[0, pi]``, of rotation matrices ``(..., 3, 3)``.

    The inverse of :func:`exp_so3`, through the quaternion (Shepperd's method, then
    ``2 atan2(|v|, w) v / |v|``): precise near 0 and near pi, where the ``acos`` of the trace
    loses half the digits. ``R`` is assumed orthonormal.
    """
    q = matrix_to_quat_wxyz(R)
    v = q[..., 1:]
    s = np.sqrt(np.sum(v * v, axis=-1))
    if q.ndim == 1:
        if s < 1e-12:
            return 2.0 * v
        return (2.0 * math.atan2(float(s), float(q[0])) / float(s)) * v
    small = s < 1e-12
    ss = np.where(small, 1.0, s)
    f = np.where(small, 2.0, 2.0 * np.arctan2(ss, q[..., 0]) / ss)
    return f[..., None] * v


def matrix_to_quat_wxyz(R: np.ndarray) -> np.ndarray:
    """Unit quaternions ``(..., 4)`` (w, x, y, z), ``w >= 0``, of rotation matrices ``(..., 3, 3)``.

    Shepperd's method (branch on the largest of trace and diagonal, so no division by a small
    number); ``R`` is assumed orthonormal.
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape == (3, 3):
        return _matrix_to_quat_single(R)
    lead = R.shape[:-2]
    m = R.reshape(-1, 3, 3)
    m00, m01, m02 = m[:, 0, 0], m[:, 0, 1], m[:, 0, 2]
    m10, m11, m12 = m[:, 1, 0], m[:, 1, 1], m[:, 1, 2]
    m20, m21, m22 = m[:, 2, 0], m[:, 2, 1], m[:, 2, 2]
    trace = m00 + m11 + m22
    case = np.argmax(np.stack([trace, m00, m11, m22], axis=1), axis=1)
    q = np.empty((m.shape[0], 4))
    c = case == 0
    s = 2.0 * np.sqrt(np.maximum(1.0 + trace[c], 1e-300))
    q[c] = np.stack([0.25 * s, (m21[c] - m12[c]) / s, (m02[c] - m20[c]) / s, (m10[c] - m01[c]) / s], axis=1)
    c = case == 1
    s = 2.0 * np.sqrt(np.maximum(1.0 + m00[c] - m11[c] - m22[c], 1e-300))
    q[c] = np.stack([(m21[c] - m12[c]) / s, 0.25 * s, (m01[c] + m10[c]) / s, (m02[c] + m20[c]) / s], axis=1)
    c = case == 2
    s = 2.0 * np.sqrt(np.maximum(1.0 + m11[c] - m00[c] - m22[c], 1e-300))
    q[c] = np.stack([(m02[c] - m20[c]) / s, (m01[c] + m10[c]) / s, 0.25 * s, (m12[c] + m21[c]) / s], axis=1)
    c = case == 3
    s = 2.0 * np.sqrt(np.maximum(1.0 + m22[c] - m00[c] - m11[c], 1e-300))
    q[c] = np.stack([(m10[c] - m01[c]) / s, (m02[c] + m20[c]) / s, (m12[c] + m21[c]) / s, 0.25 * s], axis=1)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[q[:, 0] < 0] *= -1.0
    return q.reshape(lead + (4,))


def _matrix_to_quat_single(R: np.ndarray) -> np.ndarray:
    """:func:`matrix_to_quat_wxyz` of one matrix, the same branches on plain floats."""
    (m00, m01, m02), (m10, m11, m12), (m20, m21, m22) = R.tolist()
    trace = m00 + m11 + m22
    case = int(np.argmax((trace, m00, m11, m22)))
    if case == 0:
        s = 2.0 * math.sqrt(max(1.0 + trace, 1e-300))
        q = (0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s)
    elif case == 1:
        s = 2.0 * math.sqrt(max(1.0 + m00 - m11 - m22, 1e-300))
        q = ((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s)
    elif case == 2:
        s = 2.0 * math.sqrt(max(1.0 + m11 - m00 - m22, 1e-300))
        q = ((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s)
    else:
        s = 2.0 * math.sqrt(max(1.0 + m22 - m00 - m11, 1e-300))
        q = ((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s)
    out = np.array(q)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0 else out


def quat_wxyz_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of quaternions ``(..., 4)`` (w, x, y, z); normalises first.

    Raises :class:`~depth_mocap.core.errors.ConfigError` for a zero or non-finite quaternion.
    """
    q = np.asarray(q_wxyz, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise ConfigError(f"quaternions must have shape (..., 4) (w, x, y, z), got {q.shape}")
    n = np.linalg.norm(q, axis=-1, keepdims=True)
    if not np.all(np.isfinite(n)) or np.any(n < 1e-9):
        raise ConfigError("cannot make a rotation from a zero or non-finite quaternion (w, x, y, z); "
                          "check the orientation data")
    w, x, y, z = np.moveaxis(q / n, -1, 0)
    R = np.empty(q.shape[:-1] + (3, 3), dtype=np.float64)
    R[..., 0, 0] = 1 - 2 * (y * y + z * z)
    R[..., 0, 1] = 2 * (x * y - w * z)
    R[..., 0, 2] = 2 * (x * z + w * y)
    R[..., 1, 0] = 2 * (x * y + w * z)
    R[..., 1, 1] = 1 - 2 * (x * x + z * z)
    R[..., 1, 2] = 2 * (y * z - w * x)
    R[..., 2, 0] = 2 * (x * z - w * y)
    R[..., 2, 1] = 2 * (y * z + w * x)
    R[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return R


def quat_wxyz_continuous(q_wxyz: np.ndarray, axis: int = 0) -> np.ndarray:
    """Flip quaternion signs along ``axis`` (time) so consecutive samples have a positive dot.

    ``q`` and ``-q`` are the same rotation; continuous signs make linear filtering and
    interpolation of the components meaningful. Returns a new array of the same shape.
    """
    q = np.moveaxis(np.array(q_wxyz, dtype=np.float64, copy=True), axis, 0)
    if q.shape[0] > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        flips = np.cumprod(np.where(dots < 0.0, -1.0, 1.0), axis=0)
        q[1:] *= flips[..., None]
    return np.moveaxis(q, 0, axis)


def quat_wxyz_slerp(q0_wxyz: np.ndarray, q1_wxyz: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation along the shortest arc, ``t=0 -> q0``, ``t=1 -> q1``.

    ``q0``, ``q1``: ``(..., 4)``; ``t``: broadcastable to ``(...)``. Returns unit ``(..., 4)``.
    """
    q0 = np.asarray(q0_wxyz, dtype=np.float64)
    q1 = np.asarray(q1_wxyz, dtype=np.float64)
    q0 = q0 / np.linalg.norm(q0, axis=-1, keepdims=True)
    q1 = q1 / np.linalg.norm(q1, axis=-1, keepdims=True)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)
    dot = np.clip(np.abs(dot), 0.0, 1.0)
    theta = np.arccos(dot)
    sin_theta = np.sin(theta)
    near = sin_theta < 1e-6
    safe = np.where(near, 1.0, sin_theta)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)


def axis_rotation_matrix(axis: str, angle_rad: np.ndarray) -> np.ndarray:
    """Right-handed rotation by ``angle_rad`` (any shape S) about ``axis`` ('X', 'Y' or 'Z').

    Returns ``(*S, 3, 3)`` float64.
    """
    key = axis.upper()
    if key not in _AXIS_INDEX:
        raise ValueError(f"rotation axis must be one of X, Y, Z, got {axis!r}")
    a = np.asarray(angle_rad, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros(a.shape + (3, 3), dtype=np.float64)
    i = _AXIS_INDEX[key]
    j, k = (i + 1) % 3, (i + 2) % 3
    R[..., i, i] = 1.0
    R[..., j, j] = c
    R[..., k, k] = c
    R[..., j, k] = -s
    R[..., k, j] = s
    return R


def euler_to_matrix(angles_rad: np.ndarray, axes: str, *, intrinsic: bool = True) -> np.ndarray:
    """Rotation matrices from Euler angles ``(..., k)`` about ``axes`` (k letters, e.g. 'ZYX').

    ``intrinsic=True``: ``R = R_axes[0] @ R_axes[1] @ ...`` (BVH channel order).
    ``intrinsic=False``: ``R = ... @ R_axes[1] @ R_axes[0]`` (ASF ``axis``/``dof`` order).
    ``k`` may be 0 (identity), 1, 2 or 3; repeated axes are allowed. Returns ``(..., 3, 3)``.
    """
    a = np.asarray(angles_rad, dtype=np.float64)
    if a.shape[-1:] != (len(axes),):
        raise ValueError(f"got angles of shape {a.shape} for the {len(axes)} axes {axes!r}")
    if not axes:
        return np.broadcast_to(np.eye(3), a.shape[:-1] + (3, 3)).copy()
    R = axis_rotation_matrix(axes[0], a[..., 0])
    for n in range(1, len(axes)):
        Rn = axis_rotation_matrix(axes[n], a[..., n])
        R = R @ Rn if intrinsic else Rn @ R
    return R


def rotation_between_vectors(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation ``R`` with ``R @ a/|a| == b/|b|``: for two 3-vectors (3, 3), for
    stacks of them (..., 3) the stack (..., 3, 3).

    Antiparallel vectors get a half turn about an axis perpendicular to ``a``.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    na = np.linalg.norm(a, axis=-1, keepdims=True)
    nb = np.linalg.norm(b, axis=-1, keepdims=True)
    if np.any(na < 1e-12) or np.any(nb < 1e-12):
        raise ValueError("rotation_between_vectors needs two non-zero vectors")
    a, b = np.broadcast_arrays(a / na, b / nb)
    v = np.cross(a, b)
    c = np.sum(a * b, axis=-1)
    K = skew(v)
    anti = c < -1.0 + 1e-10
    R = np.eye(3) + K + K @ K / np.where(anti, 1.0, 1.0 + c)[..., None, None]
    if np.any(anti):
        aa = a[anti]
        perp = np.cross(aa, [1.0, 0.0, 0.0])
        small = np.linalg.norm(perp, axis=-1) < 1e-6
        perp[small] = np.cross(aa[small], [0.0, 1.0, 0.0])
        perp /= np.linalg.norm(perp, axis=-1, keepdims=True)
        R[anti] = 2.0 * perp[:, :, None] * perp[:, None, :] - np.eye(3)
    return R


def rotation_about_z(angle_rad: float) -> np.ndarray:
    """Rotation (3, 3) by ``angle_rad`` about +z (a change of heading in the z-up world)."""
    return axis_rotation_matrix("Z", float(angle_rad))


def orthonormalize(R: np.ndarray) -> np.ndarray:
    """The rotation nearest ``R`` ``(..., 3, 3)`` in the Frobenius norm (``U V^T`` of its SVD):
    removes the drift that integrating many small rotations accumulates."""
    u, _, vt = np.linalg.svd(np.asarray(R, dtype=np.float64))
    return u @ vt
