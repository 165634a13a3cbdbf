"""Self-collision geometry of the human model (thesis App. A.1): capsules per segment, minimum
distances and collision points between non-adjacent segments.

The hot path is an exact, vectorised capsule-capsule distance (closest points of two segments,
C. Ericson, "Real-Time Collision Detection", 2005, Sec. 5.1.9, minus the radii) over all pairs at
once; :func:`fcl_capsule_distances` computes the same distances with python-fcl (the thesis used
SWIFT++) and is the independent check used by the tests.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .kinematics import KinematicState, capsule_segments
from .model import HumanModel

__all__ = ["CollisionResult", "capsule_distances", "segment_closest_points", "fcl_capsule_distances",
           "min_pair_distance"]

_EPS = 1e-12


@dataclass(frozen=True, eq=False)
class CollisionResult:
    """Minimum distances of the model's collision pairs (``model.collision_pairs``), metres.

    distance_m: (P,) surface distance, negative when the capsules overlap (penetration depth).
    point_a_m, point_b_m: (P, 3) collision points p_a, p_b on the surfaces of the pair's first and
    second capsule; normal: (P, 3) unit n_a = (p_b - p_a) / |p_b - p_a| (from A towards B, App. A.1;
    from axis to axis, so it stays defined when the capsules overlap).
    """

    distance_m: np.ndarray
    point_a_m: np.ndarray
    point_b_m: np.ndarray
    normal: np.ndarray


def segment_closest_points(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray):
    """Closest points of segments p1-q1 and p2-q2 (each (P, 3)); returns (c1, c2), each (P, 3).

    Ericson's clamped line solution with s always re-derived from the clamped t (which is the
    same point whenever t was interior, and makes point-like and parallel segments need no
    special case: safe divisions then pick a valid end)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = (d1 * d1).sum(1)
    e = (d2 * d2).sum(1)
    b = (d1 * d2).sum(1)
    c = (d1 * r).sum(1)
    f = (d2 * r).sum(1)
    s = np.clip((b * f - c * e) / np.maximum(a * e - b * b, _EPS), 0.0, 1.0)
    t = np.clip((b * s + f) / np.maximum(e, _EPS), 0.0, 1.0)
    s = np.clip((b * t - c) / np.maximum(a, _EPS), 0.0, 1.0)
    return p1 + s[:, None] * d1, p2 + t[:, None] * d2


def capsule_distances(model: HumanModel, state: KinematicState, pairs: np.ndarray | None = None) -> CollisionResult:
    """Exact minimum distances between the capsules of ``pairs`` (default: all collision pairs)."""
    seg = capsule_segments(model, state)
    pairs = model.collision_pairs if pairs is None else np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    ia, ib = pairs[:, 0], pairs[:, 1]
    sa, sb = seg[ia], seg[ib]
    ca, cb = segment_closest_points(sa[:, 0], sa[:, 1], sb[:, 0], sb[:, 1])
    diff = cb - ca
    dist = np.sqrt((diff * diff).sum(1))
    n = diff / np.maximum(dist, 1e-9)[:, None]
    bad = dist <= 1e-9
    if bad.any():  # axes intersect: any direction separates; take the first capsule's perpendicular
        n[bad] = np.array([1.0, 0.0, 0.0])
    ra, rb = model.capsule_radius_m[ia], model.capsule_radius_m[ib]
    return CollisionResult(dist - ra - rb, ca + ra[:, None] * n, cb - rb[:, None] * n, n)


def min_pair_distance(model: HumanModel, state: KinematicState) -> float:
    """Smallest surface distance over all collision pairs (inf if the model has none), metres."""
    if len(model.collision_pairs) == 0:
        return float("inf")
    return float(capsule_distances(model, state).distance_m.min())


def fcl_capsule_distances(model: HumanModel, state: KinematicState) -> np.ndarray:
    """(P,) surface distances of the collision pairs computed by python-fcl (negative: penetration
    depth when the capsules overlap).

    fcl's capsule-capsule distance is its closed form (axis segments' distance minus the radii),
    signed by itself. Its generic signed distance (``enable_signed_distance``, libccd's EPA) is not
    asked for: on some overlapping pairs (two mirror-image forearms crossing, seen on an AMD EPYC)
    it throws a C++ exception python-fcl does not catch, which aborts the whole process. A
    zero-length segment (the head's ball) is an fcl capsule of length 0, not an fcl sphere: fcl's
    sphere-capsule distance without the signed request reports -1 for any overlap, not its depth
    (a 7 mm overlap of the head and an upper arm read -1.0 m)."""
    import fcl

    seg = capsule_segments(model, state)
    objs = []
    for (p, q), r in zip(seg, model.capsule_radius_m):
        axis = q - p
        length = float(np.linalg.norm(axis))
        if length < 1e-9:
            geom, R = fcl.Capsule(float(r), 0.0), np.eye(3)
        else:
            z = axis / length
            x = np.cross(z, [1.0, 0.0, 0.0])
            if np.linalg.norm(x) < 1e-6:
                x = np.cross(z, [0.0, 1.0, 0.0])
            x /= np.linalg.norm(x)
            R = np.stack([x, np.cross(z, x), z], axis=1)
            geom = fcl.Capsule(float(r), length)
        objs.append(fcl.CollisionObject(geom, fcl.Transform(R, 0.5 * (p + q))))
    out = np.empty(len(model.collision_pairs))
    for k, (i, j) in enumerate(model.collision_pairs):
        req = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=False,
                                  gjk_solver_type=fcl.GJKSolverType.GST_INDEP)
        res = fcl.DistanceResult()
        out[k] = fcl.distance(objs[i], objs[j], req, res)
    return out
