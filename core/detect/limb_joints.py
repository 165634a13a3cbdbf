"""Joints along a limb's medial polyline (the geometry of the per-limb fit, thesis Eq. 3.24-3.25 in
3D, :mod:`.limb_fit`): the point at a 3D distance from a joint, a segment's own axis, arc lengths,
two-link inverse kinematics of the elbow, and the elbow and wrist along a straight medial line.

Polylines are (n, 3) camera-frame points, metres.
"""
from __future__ import annotations

import math

import numpy as np

from ..vecmath import cross, row_norms
from .accel import compiled

__all__ = ["IK_SEEN_M", "IK_SEEN_SPAN", "ALONG_STRAIGHT"]


def _vnorm(x: np.ndarray) -> float:
    """``np.linalg.norm(x)`` of a real 1-D array (the same dot product and square root) as a float."""
    return math.sqrt(x.dot(x))


def _point_at_distance(poly: np.ndarray, centre: np.ndarray, dist: float, start: int,
                       d: np.ndarray | None = None) -> tuple[np.ndarray | None, int]:
    """First point along ``poly`` (from index ``start``) at 3D distance ``dist`` from ``centre``
    (linear interpolation between the polyline vertices); (None, -1) when never reached.
    d: the vertices' distances from ``centre`` when the caller has them."""
    if d is None:
        d = row_norms(poly - centre[None])
    if start >= d.size:
        return None, -1
    reached = d[start:] >= dist
    first = int(reached.argmax())  # the first True, if any
    if not reached[first]:
        return None, -1
    j = start + first
    if j == 0:
        return poly[0].copy(), 0
    d0, d1 = float(d[j - 1]), float(d[j])  # the same IEEE arithmetic as on numpy scalars
    t = 0.0 if d1 - d0 < 1e-9 else min(max((dist - d0) / (d1 - d0), 0.0), 1.0)  # = np.clip
    return poly[j - 1] + t * (poly[j] - poly[j - 1]), j


def _along_segment(poly: np.ndarray, start: np.ndarray, length: float, lo: float, hi: float, fallback: np.ndarray,
                   allowed: np.ndarray | None = None, d: np.ndarray | None = None, first: int = 0) -> np.ndarray:
    """``start + length * d`` with ``d`` the mean direction from ``start`` to the polyline vertices
    lying ``lo``-``hi`` of ``length`` away (the segment's own axis); ``fallback`` when too few.
    allowed: (n,) bool vertices that may count; first: only vertices from this index on count.
    d: the vertices' distances from ``start`` when the caller has them."""
    if d is None:
        d = row_norms(poly - start[None])
    kern = compiled(_mean_direction_loop) if allowed is None else None
    if kern is not None:
        m, n_sel = kern(poly, start, d, lo * length, hi * length, first)
    else:
        sel = (d >= lo * length) & (d <= hi * length)
        if allowed is not None:
            sel &= allowed
        if first > 0:
            sel[:first] = False
        n_sel = int(np.count_nonzero(sel))
        if n_sel >= 2:
            u = poly[sel]  # a copy: (poly[sel] - start) / d[sel, None] in place
            u -= start
            u /= d[sel][:, None]
            m = np.add.reduce(u, axis=0) / n_sel  # = u.mean(axis=0)
    if n_sel < 2:
        return fallback
    n = math.sqrt(m.dot(m))  # = np.linalg.norm(m)
    if n < 0.5:
        return fallback
    return start + length * m / n


def _mean_direction_loop(poly, start, d, lo_m, hi_m, first):
    """numba kernel of :func:`_along_segment`'s mean direction: the unit vectors from ``start`` to
    the vertices from index ``first`` on whose distance ``d`` lies in [lo_m, hi_m], summed vertex by
    vertex from the first (numpy's reduction over the rows) and divided by their number; returns
    (mean (3,), number)."""
    m = np.zeros(3)
    k = 0
    for i in range(first, poly.shape[0]):
        if d[i] >= lo_m and d[i] <= hi_m:
            for c in range(3):
                u = (poly[i, c] - start[c]) / d[i]
                m[c] = u if k == 0 else m[c] + u
            k += 1
    if k > 0:
        m /= k
    return m, k


#: an elbow placed by inverse kinematics within IK_SEEN_M of the limb's medial line is where the
#: line bends, seen, not guessed, when the line starts within IK_SEEN_SPAN of the upper arm's
#: length from the root and runs on for IK_SEEN_SPAN of each segment's length before and after
#: the elbow (not the line's first vertex, where a hidden upper arm would join, nor a forearm
#: in front of the shoulder pointing back at it)
IK_SEEN_M, IK_SEEN_SPAN = 0.03, 0.3
#: an arm's elbow or wrist the checks above withhold (the inverse kinematics' elbow off the medial
#: line, no elbow at an upper arm's 3D length, a wrist extrapolated or cut off at the trunk) is seen
#: along the medial line where the line runs straight along the arm: it starts within IK_SEEN_SPAN
#: of the upper arm's length from the shoulder, its point an upper arm's length along it is at least
#: ALONG_STRAIGHT of that length from the shoulder in 3D (the chord over the arc: 1 for a straight
#: line), and the line runs on IK_SEEN_SPAN of the forearm past it. The elbow is then placed an
#: upper arm's length from the shoulder towards that point; the wrist a forearm's length from the
#: elbow towards the line's point a forearm further along, when that point is at least
#: ALONG_STRAIGHT of a forearm from the elbow's point on the line. On the matrix's withheld joints of
#: five template seeds (the fits before the rule): 291 elbows 4.9 cm off in the median, 283 within
#: 10 cm, none over 15 cm; 169 wrists 4.1 cm off, 168 within 10 cm (with 0.85: 175 and 85 joints,
#: with 0.7: 5 elbows and 5 wrists more than 15 cm off; the points on the line themselves, not at
#: the lengths: 7.3 / 8.6 cm). The fit's notes then say "mid along line" / "end along line"
ALONG_STRAIGHT = 0.75


def _arc_lengths(poly: np.ndarray) -> np.ndarray:
    """(n,) arc length of each vertex of the polyline ``poly`` (n, 3) from its first, metres."""
    return np.concatenate((_ZERO1, np.cumsum(row_norms(poly[1:] - poly[:-1]))))  # np.diff of poly


def _point_along(poly: np.ndarray, arc: np.ndarray, length: float) -> np.ndarray:
    """The point of the polyline ``poly`` at arc length ``length`` (``arc``: each vertex's, rising;
    arc[0] <= length <= arc[-1])."""
    k = max(int(np.searchsorted(arc, length)), 1)
    t = (length - arc[k - 1]) / max(arc[k] - arc[k - 1], 1e-9)
    return poly[k - 1] + t * (poly[k] - poly[k - 1])


def _polyline_locate(poly: np.ndarray, p: np.ndarray) -> tuple[float, float, float]:
    """The point of the polyline ``poly`` (n, 3), n >= 2, nearest to ``p`` (3,): (its distance from
    ``p``, its arc length from ``poly[0]``, the polyline's whole length), metres."""
    a = poly[:-1]
    d = poly[1:] - a
    seg = row_norms(d)
    t = np.einsum("ij,ij->i", p[None, :] - a, d) / np.maximum(seg * seg, 1e-18)
    np.clip(t, 0.0, 1.0, out=t)
    dist = row_norms(a + t[:, None] * d - p[None, :])
    k = int(np.argmin(dist))
    before = float(np.add.reduce(seg[:k])) + float(t[k] * seg[k])
    return float(dist[k]), before, float(np.add.reduce(seg))


#: the 36 candidate angles of the elbow circle in :func:`_elbow_ik`, and the reference axes
_IK_ANGLES = np.linspace(0, 2 * np.pi, 36, endpoint=False)
_IK_COS, _IK_SIN = np.cos(_IK_ANGLES), np.sin(_IK_ANGLES)
_Y_AXIS, _X_AXIS = np.array([0.0, 1.0, 0.0]), np.array([1.0, 0.0, 0.0])
_ZERO1 = np.zeros(1)


def _elbow_ik(S: np.ndarray, W: np.ndarray, l1: float, l2: float, poly: np.ndarray) -> np.ndarray | None:
    """Two-link inverse kinematics: the elbow on the circle |E - S| = l1, |E - W| = l2 nearest to the
    limb's medial line (or, with nothing near, the lowest and farthest point: hidden below / behind)."""
    d_vec = W - S
    d = _vnorm(d_vec)
    if d < 1e-6:
        return None
    n = d_vec / d
    if d >= l1 + l2:
        return S + n * l1 * d / (l1 + l2)
    if d <= abs(l1 - l2):
        return None
    a = (l1 * l1 - l2 * l2 + d * d) / (2 * d)
    rho = math.sqrt(max(l1 * l1 - a * a, 0.0))
    c = S + n * a
    ref = _Y_AXIS if abs(n[1]) < 0.9 else _X_AXIS
    u = cross(n, ref)
    u /= _vnorm(u)
    v = cross(n, u)
    kern = compiled(_elbow_circle_loop) if len(poly) else None
    if kern is not None:
        C, dist = kern(c, rho, u, v, np.ascontiguousarray(poly, dtype=np.float64), _IK_COS, _IK_SIN)
    else:
        C, dist = _elbow_circle(c, rho, u, v, poly)
    if dist.min() < 0.08:
        return C[int(np.argmin(dist))]
    return C[int(np.argmax(C[:, 1] + 0.5 * C[:, 2]))]


def _elbow_circle(c: np.ndarray, rho: float, u: np.ndarray, v: np.ndarray, poly: np.ndarray) -> tuple:
    """:func:`_elbow_ik`'s 36 candidate elbows ``c + rho (cos a u + sin a v)`` (36, 3) and each one's
    distance to the nearest vertex of ``poly`` (36,)."""
    C = c[None] + rho * (_IK_COS[:, None] * u[None] + _IK_SIN[:, None] * v[None])
    # each candidate's distance to the nearest vertex: (36, n) component planes, the squares summed
    # as (x^2 + y^2) + z^2, the order of np.add.reduce over a last axis of 3 (= np.linalg.norm)
    pT = poly.T
    dx = C[:, 0, None] - pT[0]
    dy = C[:, 1, None] - pT[1]
    dz = C[:, 2, None] - pT[2]
    dx *= dx
    dy *= dy
    dx += dy
    dz *= dz
    dx += dz
    return C, np.sqrt(dx, out=dx).min(axis=1)


def _elbow_circle_loop(c, rho, u, v, poly, cos_a, sin_a):
    """numba kernel of :func:`_elbow_circle` (poly (n, 3) float64, n >= 1): the same products, sums
    and square roots per candidate and vertex; a row's minimum is NaN from its first NaN on, as
    np.minimum's."""
    m, n = cos_a.shape[0], poly.shape[0]
    C = np.empty((m, 3))
    dist = np.empty(m)
    for i in range(m):
        for k in range(3):
            C[i, k] = c[k] + rho * (cos_a[i] * u[k] + sin_a[i] * v[k])
        best = np.inf
        for j in range(n):
            dx = C[i, 0] - poly[j, 0]
            dy = C[i, 1] - poly[j, 1]
            dz = C[i, 2] - poly[j, 2]
            dd = math.sqrt((dx * dx + dy * dy) + dz * dz)
            if dd < best or dd != dd:
                best = dd
            if best != best:
                break
        dist[i] = best
    return C, dist


def _joints_along_line(poly: np.ndarray, root_cam: np.ndarray, l1: float, l2: float
                       ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """(elbow, wrist) from the medial line ``poly`` where it runs straight along the arm (see
    ALONG_STRAIGHT), each None where it does not: the elbow the upper arm's length ``l1`` from the
    shoulder ``root_cam`` towards the line's point an upper arm's length along it (its first vertex
    counted from the shoulder), the wrist the forearm's length ``l2`` from that elbow towards the
    line's point a forearm further along."""
    lead = _vnorm(poly[0] - root_cam)
    if lead > IK_SEEN_SPAN * l1:
        return None, None
    arc = _arc_lengths(poly)
    arc += lead
    if arc[-1] - l1 < IK_SEEN_SPAN * l2:
        return None, None
    on_line = _point_along(poly, arc, l1)
    ray = on_line - root_cam
    chord = _vnorm(ray)
    if chord < ALONG_STRAIGHT * l1:
        return None, None
    elbow = root_cam + ray * (l1 / chord)
    if arc[-1] < l1 + l2:
        return elbow, None
    w_line = _point_along(poly, arc, l1 + l2)
    if _vnorm(w_line - on_line) < ALONG_STRAIGHT * l2:
        return elbow, None
    to_w = w_line - elbow
    return elbow, elbow + to_w * (l2 / _vnorm(to_w))
