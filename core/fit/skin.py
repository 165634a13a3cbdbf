"""Body surface ("skin") of the human model for dense fitting (thesis Sec. 5.2.3).

The thesis fits a polygonal skin mesh; here every body part is a union of *lozenges*: the points
within radius ``r`` of a rectangle (centre, two orthogonal half-extent axes in a body frame).
A lozenge with one zero extent is a capsule and with two zero extents a sphere. The trunk is two
lozenges (pelvis and chest) whose rectangle gives the trunk its flat front, the head a short
vertical lozenge, each limb segment a capsule. Closest surface points and signed distances are
exact and vectorised over points x primitives, so no vertex index is needed, and a surface point
seen from a data point faces that point (the visible side of the model).

Girths follow the simulator's anthropometric ratios (ANSUR-like means over stature, see
``core.sim.body``), scaled with the subject: the stature implied by the model's segment lengths
and the girth implied by its collision radii (``BodyDimensions``), which the T-pose calibration
measures.

Parts (labels of Sec. 5.2.2, whole body): head, torso, left_arm, right_arm, left_leg, right_leg;
the upper-body mode uses the first four (the thesis's M = 4).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..human.kinematics import KinematicState
from ..human.model import HumanModel
from ...rigs import human as rig

__all__ = ["PART_NAMES", "UPPER_PART_NAMES", "SkinModel", "SurfaceMatch", "girth_from_calibration"]

PART_NAMES: tuple[str, ...] = ("head", "torso", "left_arm", "right_arm", "left_leg", "right_leg")
UPPER_PART_NAMES: tuple[str, ...] = PART_NAMES[:4]

# skin girths as fractions of stature (core.sim.body ratios; limb radii averaged along the segment)
_SKIN_RATIOS = {
    "head_r": 0.050, "neck_r": 0.034,
    "chest_half_width": 0.092, "chest_half_depth": 0.068,
    "pelvis_half_width": 0.100, "pelvis_half_depth": 0.070,
    "upper_arm_r": 0.027, "forearm_r": 0.021, "thigh_r": 0.043, "shin_r": 0.031, "foot_r": 0.021,
}


def girth_from_calibration(cal) -> float | None:
    """The subject's build (1 = average) from the detector's ``BodyCalibration``: its measured chest
    width (the HNT template's torso width in T-pose / open frames) against the skin's stature
    ratio; None when the calibration is only the anthropometric prior (``source == "prior"``) or
    the ratio is implausible. Only the chest width counts: the calibration's limb radii and pelvis
    width are priors or derived from the chest (a median over them put a 1.3-girth subject at
    1.06), and its chest half depth is too noisy (2.7-7.0 % of stature on bodies of girth 0.85-1.3)."""
    h = float(getattr(cal, "height_m", float("nan")))
    w = float(getattr(cal, "torso_width_m", float("nan")))
    if getattr(cal, "source", "prior") == "prior" or not (np.isfinite(h) and h > 0 and np.isfinite(w)):
        return None
    g = w / (2 * _SKIN_RATIOS["chest_half_width"] * h)
    return float(g) if 0.5 < g < 2.0 else None


@dataclass(frozen=True, eq=False)
class SurfaceMatch:
    """Closest skin points of M data points, each restricted to one part (observation frame).

    point_m: (M, 3) closest surface point; normal: (M, 3) outward unit normal there; distance_m:
    (M,) signed distance of the data point to the surface (negative inside); body: (M,) index of the
    body (``rig.BODY_NAMES``) carrying that surface point; primitive: (M,) its primitive.
    """

    point_m: np.ndarray
    normal: np.ndarray
    distance_m: np.ndarray
    body: np.ndarray
    primitive: np.ndarray


@dataclass(frozen=True, eq=False)
class SkinModel:
    """Lozenge primitives attached to the bodies of a :class:`HumanModel`.

    body: (P,) body index; part: (P,) part index into ``part_names``; centre_m: (P, 3), axis_u /
    axis_v: (P, 3) unit axes, half_u_m / half_v_m: (P,) half extents, radius_m: (P,), all in the
    body frame. part_names: the labels in use ('full': 6 parts, 'upper': 4).
    """

    body: np.ndarray
    part: np.ndarray
    centre_m: np.ndarray
    axis_u: np.ndarray
    axis_v: np.ndarray
    half_u_m: np.ndarray
    half_v_m: np.ndarray
    radius_m: np.ndarray
    part_names: tuple[str, ...]
    names: tuple[str, ...]

    @classmethod
    def build(cls, model: HumanModel, girth: float | None = None) -> "SkinModel":
        """The skin of ``model``, scaled to its dimensions; ``girth`` (1 = average build, e.g. from
        :func:`girth_from_calibration`) scales every radius and half width except the skull's
        (default: the model's collision radii against their stature ratios)."""
        d = model.dims
        h = d.implied_height_m
        if girth is None:
            g = float(np.median([getattr(d, n) / (r * h) for n, r in rig.RADIUS_RATIOS.items()]))
        else:
            g = float(girth)
            if not np.isfinite(g):
                raise ConfigError(f"girth must be a finite scale (1 = average build), got {girth!r}")
        g = float(np.clip(g, 0.6, 1.8))
        s = {k: v * h * g for k, v in _SKIN_RATIOS.items()}
        s["head_r"] = _SKIN_RATIOS["head_r"] * h  # skulls do not follow girth
        b = {n: i for i, n in enumerate(rig.BODY_NAMES)}
        X, Y, Z = np.array([1.0, 0.0, 0.0]), np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])
        T, hd = d.torso_m, d.head_m
        prims = []

        def add(name, body, part, centre, u, hu, v, hv, r):
            prims.append((name, b[body], PART_NAMES.index(part), np.asarray(centre, float), u, max(hu, 0.0), v,
                          max(hv, 0.0), r))

        # trunk: pelvis from the hip-joint level to the waist, chest up to the shoulders (flat front)
        y_lo, y_hi = -d.hip_drop_m, 0.1 * T     # hip-joint level to just above the waist
        add("pelvis", "pelvis", "torso", (0.0, 0.5 * (y_lo + y_hi), 0.0), X,
            s["pelvis_half_width"] - s["pelvis_half_depth"], Y, 0.5 * (y_hi - y_lo), s["pelvis_half_depth"])
        ch_lo, ch_hi = 0.25 * T, T - 0.35 * s["chest_half_depth"]
        add("chest", "torso", "torso", (0.0, 0.5 * (ch_lo + ch_hi), 0.0), X,
            s["chest_half_width"] - s["chest_half_depth"], Y, 0.5 * (ch_hi - ch_lo), s["chest_half_depth"])
        add("neck", "torso", "head", (0.0, T + 0.25 * hd, 0.0), X, 0.0, Y, 0.2 * hd, s["neck_r"])
        add("head", "torso", "head", (0.0, T + hd, 0.0), X, 0.0, Y, 0.25 * s["head_r"], s["head_r"])
        for side in ("left", "right"):
            ua, fa = d.upper_arm_m, d.forearm_m + 0.5 * d.hand_m
            add(f"{side}_upper_arm", f"{side}_upper_arm", f"{side}_arm", (0.0, -0.5 * ua, 0.0), X, 0.0, Y, 0.5 * ua,
                s["upper_arm_r"])
            add(f"{side}_forearm", f"{side}_forearm", f"{side}_arm", (0.0, -0.5 * fa, 0.0), X, 0.0, Y, 0.5 * fa,
                s["forearm_r"])
            add(f"{side}_thigh", f"{side}_thigh", f"{side}_leg", (0.0, -0.5 * d.thigh_m, 0.0), X, 0.0, Y,
                0.5 * d.thigh_m, s["thigh_r"])
            add(f"{side}_shin", f"{side}_shin", f"{side}_leg", (0.0, -0.5 * d.shin_m, 0.0), X, 0.0, Y, 0.5 * d.shin_m,
                s["shin_r"])
            # the foot, fixed to the shin (the model has no ankle joint): heel to toes along +z (forward)
            # at half the ankle height (0.039 H) below the ankle; foot length 0.12 H (Drillis & Contini)
            fz0, fz1 = -0.025 * h, 0.095 * h
            add(f"{side}_foot", f"{side}_shin", f"{side}_leg", (0.0, -d.shin_m - 0.0195 * h, 0.5 * (fz0 + fz1)),
                Z, 0.5 * (fz1 - fz0), X, 0.0, s["foot_r"])
        parts = PART_NAMES if model.body == "full" else UPPER_PART_NAMES
        keep = [p for p in prims if PART_NAMES[p[2]] in parts]
        arr = lambda i, dt=float: np.array([p[i] for p in keep], dtype=dt)  # noqa: E731
        out = cls(body=arr(1, np.int64), part=arr(2, np.int64), centre_m=arr(3), axis_u=arr(4), half_u_m=arr(5),
                  axis_v=arr(6), half_v_m=arr(7), radius_m=arr(8), part_names=parts, names=tuple(p[0] for p in keep))
        for a in (out.body, out.part, out.centre_m, out.axis_u, out.axis_v, out.half_u_m, out.half_v_m, out.radius_m):
            a.setflags(write=False)
        return out

    @property
    def n_parts(self) -> int:
        return len(self.part_names)

    def world(self, state: KinematicState):
        """(centre (P, 3), axis_u (P, 3), axis_v (P, 3)) in the observation frame for ``state``."""
        R = state.R[self.body]
        c = state.origin_m[self.body] + np.einsum("pij,pj->pi", R, self.centre_m)
        return c, np.einsum("pij,pj->pi", R, self.axis_u), np.einsum("pij,pj->pi", R, self.axis_v)

    def _closest_all(self, state: KinematicState, points_m: np.ndarray):
        """Closest points on every primitive: (q (N, P, 3) rectangle points, dist (N, P) to the
        rectangle)."""
        c, u, v = self.world(state)
        d = points_m[:, None, :] - c[None]
        su = np.clip(np.einsum("npk,pk->np", d, u), -self.half_u_m, self.half_u_m)
        sv = np.clip(np.einsum("npk,pk->np", d, v), -self.half_v_m, self.half_v_m)
        q = c[None] + su[..., None] * u[None] + sv[..., None] * v[None]
        dist = np.linalg.norm(points_m[:, None, :] - q, axis=2)
        return q, dist

    def signed_distance(self, state: KinematicState, points_m: np.ndarray) -> np.ndarray:
        """(N,) signed distance of each point to the whole skin (exact for the union of lozenges;
        negative inside)."""
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        _, dist = self._closest_all(state, p)
        return (dist - self.radius_m[None]).min(axis=1)

    def render_depth(self, state: KinematicState, intrinsics, max_depth_m: float = 8.0,
                     iterations: int = 64) -> np.ndarray:
        """(H, W) float32 z-depth of the skin seen by ``intrinsics`` (a ``core.camera.Intrinsics``;
        OpenCV camera = observation frame), 0 where no surface; by sphere tracing the exact distance
        field, so it is the model's own visible surface (tests and visibility checks)."""
        H, W = intrinsics.height, intrinsics.width
        u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
        rays = np.stack([(u - intrinsics.cx) / intrinsics.fx, (v - intrinsics.cy) / intrinsics.fy,
                         np.ones_like(u)], -1).reshape(-1, 3)
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        t = np.full(len(rays), 0.05)
        alive = np.arange(len(rays))
        hit = np.zeros(len(rays), dtype=bool)
        for _ in range(iterations):
            if alive.size == 0:
                break
            d = self.signed_distance(state, rays[alive] * t[alive, None])
            t[alive] += np.maximum(d, 0.0)
            done = d < 2e-4
            hit[alive[done]] = True
            alive = alive[~done & (t[alive] < max_depth_m)]
        z = np.where(hit, t * rays[:, 2], 0.0)
        return z.reshape(H, W).astype(np.float32)

    def part_distances(self, state: KinematicState, points_m: np.ndarray) -> np.ndarray:
        """(N, n_parts) unsigned distance of each point to each part's surface, metres."""
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        _, dist = self._closest_all(state, p)
        sd = np.abs(dist - self.radius_m[None])
        out = np.full((len(p), self.n_parts), np.inf)
        for j in range(self.n_parts):
            sel = self.part == j
            if sel.any():
                out[:, j] = sd[:, sel].min(axis=1)
        return out

    def _part_primitives(self) -> np.ndarray:
        """(n_parts, K) primitive indices of each part, padded by repeating its first one."""
        cached = self.__dict__.get("_pp")
        if cached is None:
            K = max(int((self.part == j).sum()) for j in range(self.n_parts))
            cached = np.zeros((self.n_parts, K), dtype=np.int64)
            for j in range(self.n_parts):
                idx = np.flatnonzero(self.part == j)
                cached[j] = np.concatenate([idx, np.full(K - len(idx), idx[0])])
            object.__setattr__(self, "_pp", cached)
        return cached

    def match_tables(self, labels: np.ndarray) -> tuple:
        """What :meth:`match` looks up per point from ``labels`` alone (primitive indices, half
        extents, radii, row numbers): computed once when the labels stay fixed over many calls."""
        lab = np.asarray(labels, dtype=np.int64).reshape(-1)
        idx = self._part_primitives()[lab]                                 # (N, K)
        return idx, self.half_u_m[idx], self.half_v_m[idx], self.radius_m[idx], np.arange(len(lab))

    def match(self, state: KinematicState, points_m: np.ndarray, labels: np.ndarray,
              tables: tuple | None = None) -> SurfaceMatch:
        """Closest surface point of each data point on the part ``labels`` (N,) names (Sec. 5.2.3:
        correspondences restricted to the labelled body part); only the primitives of each point's
        own part are evaluated. ``tables``: :meth:`match_tables` of these labels (the same result)."""
        p = np.asarray(points_m, dtype=np.float64).reshape(-1, 3)
        idx, hu, hv, rad, n_idx = self.match_tables(labels) if tables is None else tables
        c, u, v = self.world(state)
        G = np.stack((c, u, v), axis=1)[idx]                               # one gather: (N, K, 3, 3)
        cI, uI, vI = G[:, :, 0], G[:, :, 1], G[:, :, 2]
        d = p[:, None, :] - cI
        su = np.minimum(np.maximum(np.einsum("nkc,nkc->nk", d, uI), -hu), hu)
        sv = np.minimum(np.maximum(np.einsum("nkc,nkc->nk", d, vI), -hv), hv)
        q = cI + su[..., None] * uI + sv[..., None] * vI
        r = p[:, None, :] - q
        dist = np.sqrt(np.einsum("nkc,nkc->nk", r, r))
        sd = dist - rad
        j = np.argmin(np.abs(sd), axis=1)
        k = idx[n_idx, j]
        qk, dk = q[n_idx, j], dist[n_idx, j]
        nrm = (p - qk) / np.maximum(dk, 1e-9)[:, None]
        # a data point on the rectangle itself: take the direction towards the camera
        deg = dk < 1e-9
        if deg.any():
            nrm[deg] = -p[deg] / np.maximum(np.linalg.norm(p[deg], axis=1, keepdims=True), 1e-12)
        surf = qk + self.radius_m[k][:, None] * nrm
        return SurfaceMatch(surf, nrm, sd[n_idx, j], self.body[k], k)
