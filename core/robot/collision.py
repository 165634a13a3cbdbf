"""Self-collision geometry of a robot for python-fcl, and link-to-link distances.

:class:`RobotCollision` turns every collision shape of every link into an fcl object
(primitives natively; meshes as their convex hull, ``simplify="convex"``, or as the triangle
mesh itself, ``simplify="mesh"``) and measures the distance between the links of every
checked pair: the non-adjacent link pairs (:meth:`RobotModel.adjacent_link_pairs` are
excluded) that are apart in the rest pose. Pairs already touching in the rest pose (the zero
configuration clipped into the limits) are touching by design, e.g. the neighbour links of a
humanoid's waist or hip, and are excluded too; :attr:`RobotCollision.excluded` lists every
excluded pair with its reason.

Distances are signed (metres, negative = penetration depth) for primitives and convex hulls
(fcl's GJK/EPA); ``simplify="mesh"`` gives 0 or a small value for penetrating triangle meshes
instead (fcl has no signed distance between BVH meshes).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import RobotModelError
from .meshes import convex_hull_arrays
from .model import Geometry, RobotModel

__all__ = ["SIMPLIFY_MODES", "ExcludedPair", "DistanceReport", "RobotCollision"]

SIMPLIFY_MODES = ("convex", "mesh")


@dataclass(frozen=True)
class ExcludedPair:
    """A link pair not checked for collision: ``reason`` says why."""

    a: str
    b: str
    reason: str


@dataclass(frozen=True, eq=False)
class DistanceReport:
    """Distances of the checked pairs over N frames.

    distances_m: (N, P) signed distance per pair (:attr:`RobotCollision.pairs` order), metres.
    exact: (N, P) bool; False where a pair's bounding capsules were farther apart than the
    cutoff, and ``distances_m`` holds the gap between their bounding capsules (a lower bound).
    points_a, points_b: (N, P, 3) world nearest points on link a and b (only exact pairs;
    NaN elsewhere), or None when not requested.
    """

    distances_m: np.ndarray
    exact: np.ndarray
    points_a: np.ndarray | None = None
    points_b: np.ndarray | None = None

    @property
    def min_distance_m(self) -> np.ndarray:
        """(N,) the smallest distance of any checked pair per frame (inf when no pair is checked)."""
        if self.distances_m.shape[1] == 0:
            return np.full(self.distances_m.shape[0], np.inf)
        return self.distances_m.min(axis=1)


def _fcl():
    try:
        import fcl
    except ImportError as exc:  # pragma: no cover - a pinned dependency
        raise RobotModelError(f"python-fcl is needed for robot self-collision ({exc}); pip install python-fcl") from exc
    return fcl


def _bounding_capsule(pts: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """A capsule (segment ends p0, p1 (3,), radius) containing the convex hull of ``pts`` (K, 3).

    Axis: the principal direction; radius: the largest distance from that axis; the segment is
    as short as the caps allow (every point within the radius of it)."""
    c = pts.mean(axis=0)
    d = pts - c
    if len(pts) < 2 or float(np.abs(d).max()) < 1e-12:
        return c, c.copy(), 1e-9
    u = np.linalg.svd(d, full_matrices=False)[2][0]
    t = d @ u
    r = np.linalg.norm(d - t[:, None] * u, axis=1)
    R = float(r.max()) * (1.0 + 1e-9) + 1e-12
    h = np.sqrt(np.maximum(R * R - r * r, 0.0))
    t1, t0 = float((t - h).max()), float((t + h).min())
    if t0 > t1:  # short and fat: every point is within R of any axis point in [t1, t0]
        tm = 0.5 * (t0 + t1)
        return c + tm * u, c + tm * u, R
    return c + t0 * u, c + t1 * u, R


def _shape(g: Geometry, simplify: str):
    """(fcl geometry, bounding capsule (p0, p1, radius) in the geometry frame)."""
    fcl = _fcl()
    s = g.size
    z = np.array([0.0, 0.0, 1.0])
    if g.kind == "box":
        corners = 0.5 * np.array(s) * np.array([[x, y, w] for x in (-1, 1) for y in (-1, 1) for w in (-1, 1)])
        return fcl.Box(*s), _bounding_capsule(corners)
    if g.kind == "sphere":
        return fcl.Sphere(s[0]), (np.zeros(3), np.zeros(3), s[0])
    if g.kind == "cylinder":
        return fcl.Cylinder(s[0], s[1]), (-0.5 * s[1] * z, 0.5 * s[1] * z, s[0])
    if g.kind == "capsule":
        return fcl.Capsule(s[0], s[1]), (-0.5 * s[1] * z, 0.5 * s[1] * z, s[0])
    if simplify == "convex":
        v, f = convex_hull_arrays(g.mesh_path, g.size)
        faces = np.hstack([np.full((len(f), 1), 3, dtype=np.int64), f]).ravel()
        geom = fcl.Convex(np.ascontiguousarray(v), len(f), faces)
    else:
        v, f = g.mesh_arrays()
        geom = fcl.BVHModel()
        geom.beginModel(len(v), len(f))
        geom.addSubModel(np.ascontiguousarray(v), np.ascontiguousarray(f))
        geom.endModel()
    return geom, _bounding_capsule(v)


def _segment_distances(a0, a1, b0, b1) -> np.ndarray:
    """Distances (...) between segments [a0, a1] and [b0, b1] (..., 3) (closest points clamped)."""
    d1, d2, r = a1 - a0, b1 - b0, a0 - b0
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    f = np.einsum("...i,...i->...", d2, r)
    c = np.einsum("...i,...i->...", d1, r)
    b = np.einsum("...i,...i->...", d1, d2)
    den = a * e - b * b
    eps = 1e-12
    A, E = np.maximum(a, eps), np.maximum(e, eps)
    # general case (Ericson, Real-Time Collision Detection 5.1.9): s on the infinite lines, clamped
    s = np.where(den > eps, np.clip((b * f - c * e) / np.maximum(den, eps), 0.0, 1.0), 0.0)
    t = (b * s + f) / E
    s = np.where(t < 0.0, np.clip(-c / A, 0.0, 1.0), np.where(t > 1.0, np.clip((b - c) / A, 0.0, 1.0), s))
    t = np.clip(t, 0.0, 1.0)
    # degenerate segments (points): a point against a segment, or two points
    s = np.where(e <= eps, np.clip(-c / A, 0.0, 1.0), s)
    t = np.where(e <= eps, 0.0, t)
    t = np.where(a <= eps, np.clip(f / E, 0.0, 1.0), t)
    s = np.where(a <= eps, 0.0, s)
    t = np.where((a <= eps) & (e <= eps), 0.0, t)
    pa = a0 + s[..., None] * d1
    pb = b0 + t[..., None] * d2
    return np.linalg.norm(pa - pb, axis=-1)


class RobotCollision:
    """fcl collision objects for a robot's links and the link pairs to check.

    model: the robot. simplify: "convex" (mesh -> convex hull, signed distances; default) or
    "mesh" (the triangle mesh as a BVH). rest_q: (J,) the rest pose (default:
    :meth:`RobotModel.neutral_q`): a non-adjacent pair at most ``max_rest_hops`` movable joints
    apart in the tree that is closer than ``rest_margin_m`` there touches by design (a hip or
    wrist with three short links) and is excluded. Pairs farther apart that collide in the rest
    pose stay checked and are listed in ``rest_collisions``. exclude: extra (link_a, link_b)
    pairs to skip.

    Attributes: ``pairs`` (P tuples (a, b) of link names, checked), ``excluded``
    (tuple of :class:`ExcludedPair`), ``rest_distances_m`` (P,) distances in the rest pose,
    ``rest_collisions``, ``links`` (names of the links that have collision geometry).
    """

    def __init__(self, model: RobotModel, simplify: str = "convex", rest_q=None,
                 rest_margin_m: float = 0.0, max_rest_hops: int = 3, exclude=()):
        if simplify not in SIMPLIFY_MODES:
            raise RobotModelError(f"simplify must be one of {', '.join(SIMPLIFY_MODES)}, got {simplify!r}")
        fcl = _fcl()
        self.model = model
        self.simplify = simplify
        self._fcl = fcl
        link_ids, objs, offsets, centres, radii, owner, capsule = [], [], [], [], [], [], []
        for li, lk in enumerate(model.links):
            if not lk.collisions:
                continue
            link_ids.append(li)
            for g in lk.collisions:
                geom, (p0, p1, r) = _shape(g, simplify)
                objs.append(fcl.CollisionObject(geom, fcl.Transform()))
                offsets.append(np.asarray(g.T_link_geom))
                R, t = g.T_link_geom[:3, :3], g.T_link_geom[:3, 3]
                centres.append([R @ p0 + t, R @ p1 + t])       # bounding capsule in the link frame
                radii.append(r)
                owner.append(li)
                capsule.append(g.kind == "capsule")
        self.links = tuple(model.link_names[i] for i in link_ids)
        self._objs = objs
        self._owner = np.array(owner, dtype=np.int64)
        self._offsets = np.array(offsets).reshape(-1, 4, 4)
        self._caps = np.array(centres).reshape(-1, 2, 3)
        self._radii = np.array(radii, dtype=np.float64)
        self._capsule = np.array(capsule, dtype=bool)
        self._req = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=True)
        # capsule against capsule: fcl's closed form (axis segments' distance minus the radii), signed
        # by itself, with the same nearest points' direction; its generic signed distance (libccd's
        # EPA) throws a C++ exception python-fcl does not catch on some overlapping pairs (two
        # mirror-image capsules crossing), which aborts the whole process, Blender included
        self._req_closed = fcl.DistanceRequest(enable_nearest_points=True, enable_signed_distance=False)

        adjacent = model.adjacent_link_pairs()
        names = model.link_names
        known = set(names)
        extra = set()
        for a, b in exclude:
            if a not in known or b not in known:
                raise RobotModelError(f"excluded pair ({a!r}, {b!r}) names a link the model does not have")
            extra.add((min(a, b), max(a, b)))
        groups = model.rigid_groups()
        cand, excluded = [], []
        for ia in range(len(link_ids)):
            for ib in range(ia + 1, len(link_ids)):
                a, b = names[link_ids[ia]], names[link_ids[ib]]
                key = (min(a, b), max(a, b))
                if key in adjacent:
                    why = "same rigid body (fixed joint)" if groups[a] == groups[b] else "adjacent (joined by a joint)"
                    excluded.append(ExcludedPair(key[0], key[1], why))
                elif key in extra:
                    excluded.append(ExcludedPair(key[0], key[1], "excluded by the caller"))
                else:
                    cand.append((link_ids[ia], link_ids[ib]))
        q0 = model.neutral_q() if rest_q is None else np.asarray(rest_q, dtype=np.float64)
        self.rest_q = np.array(q0, dtype=np.float64)
        self._set_pairs(cand)
        d0 = self.query(model.fk(q0)).distances_m[0] if cand else np.zeros(0)
        keep, rest_hits = [], []
        for k, (ia, ib) in enumerate(cand):
            a, b = sorted((names[ia], names[ib]))
            hops = model.joints_between(a, b)
            if d0[k] <= rest_margin_m and hops <= max_rest_hops:
                excluded.append(ExcludedPair(a, b, f"touching in the rest pose by design ({hops} joints apart, "
                                                   f"distance {d0[k] * 1000:.1f} mm)"))
                continue
            keep.append(k)
            if d0[k] <= rest_margin_m:
                rest_hits.append((a, b, float(d0[k])))
        keep = self._drop_hull_artefacts(cand, keep, q0, max_rest_hops, excluded)
        self._set_pairs([cand[k] for k in keep])
        self.rest_distances_m = d0[keep]
        self.rest_distances_m.setflags(write=False)
        self.excluded = tuple(excluded)
        #: checked pairs that collide in the rest pose although they are far apart in the tree
        #: (a rest pose that is itself in collision, e.g. Talos' zero pose with hands in the thighs)
        self.rest_collisions = tuple(rest_hits)

    def _drop_hull_artefacts(self, cand, keep, q0, max_hops, excluded, samples=64, share=0.5):
        """Near pairs (at most ``max_hops`` joints apart) that collide in at least ``share`` of
        ``samples`` poses of the joints between them (uniform within their limits, the rest of the
        body at rest; a fixed seed) are excluded: their convex hulls overlap whenever the joint
        moves (a thigh's hull against a concave pelvis's), so they say nothing about the robot.
        The same test as a setup assistant's "often in collision"."""
        m = self.model
        names = m.link_names
        near = [k for k in keep if m.joints_between(names[cand[k][0]], names[cand[k][1]]) <= max_hops]
        if not near:
            return keep
        rng = np.random.default_rng(0)
        idx = m.joint_index
        lo = np.where(np.isfinite(m.lower), m.lower, -np.pi)
        hi = np.where(np.isfinite(m.upper), m.upper, np.pi)
        self._set_pairs([cand[k] for k in near])
        Q = np.tile(q0, (samples, 1))
        cols = [[idx[j.name] for j in m.joints_on_path(names[cand[k][0]], names[cand[k][1]]) if j.name in idx]
                for k in near]
        # one batch per pair would repeat the FK; sample every near pair's joints at once instead
        # (pairs sharing joints see the same draws, which is what each of them needs)
        allc = sorted({c for cc in cols for c in cc})
        Q[:, allc] = rng.uniform(lo[allc], hi[allc], (samples, len(allc)))
        D = self.query(m.fk(Q)).distances_m                          # (samples, len(near))
        hits = (D < 0).mean(axis=0)
        drop = {near[i] for i in range(len(near)) if hits[i] >= share}
        for k in sorted(drop):
            a, b = sorted((names[cand[k][0]], names[cand[k][1]]))
            excluded.append(ExcludedPair(a, b, f"in collision in {100 * hits[near.index(k)]:.0f} % of sampled poses "
                                               "of the joints between them (overlapping convex hulls)"))
        return [k for k in keep if k not in drop]

    def _set_pairs(self, link_pairs):
        self.pairs = tuple((self.model.link_names[a], self.model.link_names[b]) for a, b in link_pairs)
        oa, ob, pi = [], [], []
        for k, (a, b) in enumerate(link_pairs):
            ia, ib = np.flatnonzero(self._owner == a), np.flatnonzero(self._owner == b)
            for x in ia:
                for y in ib:
                    oa.append(x)
                    ob.append(y)
                    pi.append(k)
        self._oa = np.array(oa, dtype=np.int64)
        self._ob = np.array(ob, dtype=np.int64)
        self._pi = np.array(pi, dtype=np.int64)
        self._closed = self._capsule[self._oa] & self._capsule[self._ob]

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    def _frames(self, fk_T) -> np.ndarray:
        T = np.asarray(fk_T, dtype=np.float64)
        if T.ndim == 3:
            T = T[None]
        if T.ndim != 4 or T.shape[1:] != (self.model.n_links, 4, 4):
            raise RobotModelError(f"fk_T must be ({self.model.n_links}, 4, 4) or (N, {self.model.n_links}, 4, 4) "
                                  f"link poses from RobotModel.fk, got {np.shape(fk_T)}")
        return T

    def query(self, fk_T, cutoff_m: float | None = None, points: bool = False) -> DistanceReport:
        """Distances of every checked pair for link poses ``fk_T`` ((L, 4, 4) or (N, L, 4, 4), RobotModel.fk).

        cutoff_m: only pairs whose bounding capsules are within this gap get an exact fcl
        distance; the others report the capsules' gap (a lower bound). None: every pair exactly.
        points: also return the world nearest points.
        """
        T = self._frames(fk_T)
        n, P = T.shape[0], self.n_pairs
        TO = T[:, self._owner] @ self._offsets                          # (N, O, 4, 4) object poses
        C = (np.einsum("noij,okj->noki", T[:, self._owner, :3, :3], self._caps)
             + T[:, self._owner][:, :, None, :3, 3])                        # (N, O, 2, 3) bounding capsules
        ca, cb = C[:, self._oa], C[:, self._ob]
        gap = (_segment_distances(ca[:, :, 0], ca[:, :, 1], cb[:, :, 0], cb[:, :, 1])
               - self._radii[self._oa] - self._radii[self._ob])         # (N, S) lower bounds per shape pair
        dist = np.full((n, P), np.inf)
        exact = np.zeros((n, P), dtype=bool)
        pa = np.full((n, P, 3), np.nan) if points else None
        pb = np.full((n, P, 3), np.nan) if points else None
        fcl = self._fcl
        todo = np.ones_like(gap, dtype=bool) if cutoff_m is None else gap <= cutoff_m
        objs = self._objs
        for f in range(n):
            need = np.flatnonzero(todo[f])
            used = np.unique(np.concatenate([self._oa[need], self._ob[need]]))
            for o in used:
                objs[o].setTransform(fcl.Transform(TO[f, o, :3, :3], TO[f, o, :3, 3]))
            for s in need:
                res = fcl.DistanceResult()
                req = self._req_closed if self._closed[s] else self._req
                d = fcl.distance(objs[self._oa[s]], objs[self._ob[s]], req, res)
                k = self._pi[s]
                if d < dist[f, k]:
                    dist[f, k] = d
                    exact[f, k] = True
                    if points:
                        pa[f, k], pb[f, k] = res.nearest_points
            # shape pairs skipped by the cutoff: their bounding-capsule gap bounds the distance
            # from below; where it is below the exact part, the pair's figure is that bound
            if cutoff_m is not None:
                lb = np.full(P, np.inf)
                skip = ~todo[f]
                np.minimum.at(lb, self._pi[skip], gap[f, skip])
                lower = lb < dist[f]
                dist[f, lower] = lb[lower]
                exact[f, lower] = False
        return DistanceReport(dist, exact, pa, pb)

    def min_distances(self, fk_T, cutoff_m: float | None = None) -> np.ndarray:
        """(N, P) signed distance (m) of every checked pair (:attr:`pairs` order); see :meth:`query`."""
        return self.query(fk_T, cutoff_m=cutoff_m).distances_m
