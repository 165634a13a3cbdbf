"""Body dimensions, the human model as arrays, and poses (thesis Sec. 4.1: n = 25 DOF).

The tree, axes, limits and ratios are data in :mod:`depth_mocap.rigs.human`; this module scales
them to one subject (:class:`BodyDimensions`) and lays them out as arrays for the vectorised
kinematics (:class:`HumanModel`). A :class:`HumanPose` is the configuration: root position and
orientation in the camera (or world) frame plus the 19 joint angles.

Tangent space (used by every Jacobian and velocity, 25 columns, :data:`DOF_NAMES` order): root
linear velocity (3, m/s, observation frame), root angular velocity (3, rad/s, observation frame,
so the root rotation never meets a gimbal lock), then the 19 joint rates (rad/s).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from ...rigs import human as rig
from ..errors import ConfigError
from ..keypoints import KEYPOINT_INDEX, KEYPOINT_NAMES, UPPER_BODY_KEYPOINTS
from ..kin.so3 import exp_so3, log_so3, matrix_to_quat_wxyz, quat_wxyz_to_matrix

__all__ = [
    "BodyDimensions", "HumanModel", "HumanPose", "BODY_MODES",
    "DOF_NAMES", "JOINT_DOF_NAMES", "N_DOF", "N_JOINTS",
    "fit_body_dimensions", "R_CAM_BODY_FACING",
]

DOF_NAMES = rig.DOF_NAMES
JOINT_DOF_NAMES = rig.JOINT_DOF_NAMES
N_DOF = rig.N_DOF
N_JOINTS = len(JOINT_DOF_NAMES)
BODY_MODES = ("full", "upper")

#: Orientation of the body frame (x left, y up, z forward) of a subject standing upright and
#: facing an OpenCV camera (x right, y down, z forward): body x -> cam +x, y -> -y, z -> -z.
R_CAM_BODY_FACING = np.diag([1.0, -1.0, -1.0])

_HEIGHT_RANGE_M = (0.8, 2.5)


# -- body dimensions --------------------------------------------------------------------------
@dataclass(frozen=True)
class BodyDimensions:
    """Segment lengths and collision radii of one subject, metres.

    Lengths between joint centres: ``shoulder_width_m`` / ``hip_width_m`` between the left and
    right shoulder / hip centres; ``hip_drop_m`` how far the hip centres hang below the waist (pelvis
    centre) in the pelvis frame; ``torso_m`` waist -> middle of the shoulder centres; ``head_m`` that middle -> head centre; ``upper_arm_m`` shoulder ->
    elbow, ``forearm_m`` elbow -> wrist, ``hand_m`` wrist -> finger tip (collision only),
    ``thigh_m`` hip -> knee, ``shin_m`` knee -> ankle. ``*_r_m``: collision-capsule radii.
    Build with :meth:`from_height` (Drillis & Contini ratios, :mod:`depth_mocap.rigs.human`),
    :meth:`from_lengths` (radii from the implied stature) or :func:`fit_body_dimensions`.
    """

    shoulder_width_m: float
    hip_width_m: float
    hip_drop_m: float
    torso_m: float
    head_m: float
    upper_arm_m: float
    forearm_m: float
    hand_m: float
    thigh_m: float
    shin_m: float
    pelvis_r_m: float
    torso_r_m: float
    head_r_m: float
    upper_arm_r_m: float
    forearm_r_m: float
    thigh_r_m: float
    shin_r_m: float

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool):
                raise ConfigError(f"body dimension {f.name} must be a number of metres, got {v!r}")
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise ConfigError(f"body dimension {f.name} must be a number of metres, got {v!r}") from None
            if not (math.isfinite(fv) and 0.005 <= fv <= 1.5):
                raise ConfigError(f"body dimension {f.name} = {v!r} m is outside 0.005-1.5 m; give metres")
            object.__setattr__(self, f.name, fv)
        h = self.implied_height_m
        for name, ratio in {**rig.LENGTH_RATIOS, **rig.RADIUS_RATIOS}.items():
            v, nominal = getattr(self, name), ratio * h
            if not 0.4 * nominal <= v <= 2.5 * nominal:
                raise ConfigError(f"body dimension {name} = {v:.3g} m is absurd for a subject about {h:.3g} m "
                                  f"tall; expected {0.4 * nominal:.3g}-{2.5 * nominal:.3g} m")

    @property
    def implied_height_m(self) -> float:
        """Stature implied by the vertical chain (Winter's ratios: ankle 0.039 H, top 1.0 H)."""
        names = ("shin_m", "thigh_m", "hip_drop_m", "torso_m", "head_m")
        chain = sum(getattr(self, n) for n in names)
        ratio = sum(rig.LENGTH_RATIOS[n] for n in names)
        return chain / ratio

    @classmethod
    def from_height(cls, height_m: float = 1.75, **overrides) -> "BodyDimensions":
        """Dimensions of a ``height_m`` tall adult; ``overrides`` set fields (metres) directly."""
        try:
            h = float(height_m)
        except (TypeError, ValueError):
            raise ConfigError(f"height_m must be a number of metres, got {height_m!r}") from None
        if not (math.isfinite(h) and _HEIGHT_RANGE_M[0] <= h <= _HEIGHT_RANGE_M[1]):
            raise ConfigError(f"subject height {height_m!r} m is outside {_HEIGHT_RANGE_M[0]}-{_HEIGHT_RANGE_M[1]} m")
        vals = {n: r * h for n, r in {**rig.LENGTH_RATIOS, **rig.RADIUS_RATIOS}.items()}
        return cls._with(vals, overrides)

    @classmethod
    def from_lengths(cls, **lengths) -> "BodyDimensions":
        """Dimensions from explicit lengths (any of the length fields); missing lengths and all radii
        follow the ratios at the stature implied by the given lengths."""
        valid = set(rig.LENGTH_RATIOS) | set(rig.RADIUS_RATIOS)
        bad = sorted(set(lengths) - valid)
        if bad:
            raise ConfigError(f"unknown body dimension(s) {bad}; valid: {sorted(valid)}")
        est = [float(v) / rig.LENGTH_RATIOS[n] for n, v in lengths.items() if n in rig.LENGTH_RATIOS]
        h = float(np.median(est)) if est else 1.75
        h = min(max(h, _HEIGHT_RANGE_M[0]), _HEIGHT_RANGE_M[1])
        vals = {n: r * h for n, r in {**rig.LENGTH_RATIOS, **rig.RADIUS_RATIOS}.items()}
        return cls._with(vals, lengths)

    @classmethod
    def _with(cls, vals: dict, overrides: dict) -> "BodyDimensions":
        valid = {f.name for f in fields(cls)}
        bad = sorted(set(overrides) - valid)
        if bad:
            raise ConfigError(f"unknown body dimension(s) {bad}; valid: {sorted(valid)}")
        vals.update(overrides)
        return cls(**vals)

    def scaled(self, factor: float) -> "BodyDimensions":
        return BodyDimensions(**{f.name: getattr(self, f.name) * float(factor) for f in fields(self)})


def _kp(name: str) -> int:
    return KEYPOINT_INDEX[name]


def fit_body_dimensions(points_m: np.ndarray, visible: np.ndarray | None = None,
                        min_frames: int = 3) -> BodyDimensions:
    """Segment lengths from key-points, e.g. the first frames of a T-pose (median over frames).

    points_m: (N, 14, 3) or (14, 3) metres, any frame; visible: (N, 14) bool (default: finite).
    Each length is the median of its end-to-end distances over the frames where both ends are
    visible (left and right pooled); a length seen in fewer than ``min_frames`` frames, and the
    radii, follow the Drillis & Contini ratios at the stature implied by the measured lengths.
    """
    P = np.asarray(points_m, dtype=np.float64)
    if P.ndim == 2:
        P = P[None]
    if P.ndim != 3 or P.shape[1:] != (len(KEYPOINT_NAMES), 3):
        raise ConfigError(f"key-points must be (N, 14, 3) metres, got shape {P.shape}")
    V = np.isfinite(P).all(axis=2) if visible is None else (np.asarray(visible, bool).reshape(P.shape[:2])
                                                           & np.isfinite(P).all(axis=2))

    def dist(a: str, b: str) -> np.ndarray:
        ia, ib = _kp(a), _kp(b)
        ok = V[:, ia] & V[:, ib]
        return np.linalg.norm(P[ok, ia] - P[ok, ib], axis=1)

    def mid_dist(a: str, b1: str, b2: str) -> np.ndarray:
        ia, i1, i2 = _kp(a), _kp(b1), _kp(b2)
        ok = V[:, ia] & V[:, i1] & V[:, i2]
        return np.linalg.norm(P[ok, ia] - 0.5 * (P[ok, i1] + P[ok, i2]), axis=1)

    samples = {
        "shoulder_width_m": dist("left_shoulder", "right_shoulder"),
        "hip_width_m": dist("left_hip", "right_hip"),
        "torso_m": mid_dist("waist", "left_shoulder", "right_shoulder"),
        "hip_drop_m": mid_dist("waist", "left_hip", "right_hip"),
        "head_m": mid_dist("head", "left_shoulder", "right_shoulder"),
        "upper_arm_m": np.concatenate([dist("left_shoulder", "left_elbow"), dist("right_shoulder", "right_elbow")]),
        "forearm_m": np.concatenate([dist("left_elbow", "left_wrist"), dist("right_elbow", "right_wrist")]),
        "thigh_m": np.concatenate([dist("left_hip", "left_knee"), dist("right_hip", "right_knee")]),
        "shin_m": np.concatenate([dist("left_knee", "left_ankle"), dist("right_knee", "right_ankle")]),
    }
    lengths = {n: float(np.median(s)) for n, s in samples.items() if len(s) >= min_frames}
    if not lengths:
        raise ConfigError("no segment is visible in enough frames to fit body dimensions; "
                          "give BodyDimensions.from_height(...) instead")
    # clamp each measured length into the plausible band of the implied stature (robust to outliers)
    est = np.median([v / rig.LENGTH_RATIOS[n] for n, v in lengths.items()])
    est = min(max(est, _HEIGHT_RANGE_M[0]), _HEIGHT_RANGE_M[1])
    lengths = {n: float(np.clip(v, 0.5 * rig.LENGTH_RATIOS[n] * est, 2.0 * rig.LENGTH_RATIOS[n] * est))
               for n, v in lengths.items()}
    return BodyDimensions.from_lengths(**lengths)


# -- the model as arrays ----------------------------------------------------------------------
def _offset(expr: tuple, dims: BodyDimensions) -> np.ndarray:
    out = np.zeros(3)
    for name, factor in expr:
        out += getattr(dims, name) * np.asarray(factor, dtype=np.float64)
    return out


@dataclass(frozen=True, eq=False)
class HumanModel:
    """The kinematic tree scaled to one subject, as arrays (see :mod:`depth_mocap.rigs.human`).

    Bodies (frames) in :data:`rig.BODY_NAMES` order, 0 = pelvis (the root); every other body hangs
    on ``body_parent`` through a joint of 1 or 3 hinges at ``joint_offset_m`` (in the parent frame).
    body_levels: tuple of index arrays, bodies grouped by tree depth (for batched FK).
    hinge_body: (19,) body each hinge belongs to; hinge_slot: (19,) its place 0-2 in the joint;
    hinge_axis: (19, 3) unit axis in the frame left by the previous hinge of its joint.
    keypoint_body: (14,) int; keypoint_offset_m: (14, 3) site in that body frame.
    body_dof_mask: (10, 25) bool, DOF that move each body; keypoint_dof_mask: (14, 25).
    capsule_body: (C,) int; capsule_ends_m: (C, 2, 3) in the body frame; capsule_radius_m: (C,).
    collision_pairs: (P, 2) int capsule indices of the non-adjacent pairs tested (App. A).
    limits_rad: (19, 2) lower, upper. active_dof: (25,) bool (upper body: legs and waist locked).
    keypoint_active: (14,) bool key-points of the body mode.
    """

    dims: BodyDimensions
    body: str
    body_parent: np.ndarray
    joint_offset_m: np.ndarray
    body_levels: tuple
    hinge_body: np.ndarray
    hinge_slot: np.ndarray
    hinge_axis: np.ndarray
    hinge_skew: np.ndarray
    hinge_outer: np.ndarray
    keypoint_body: np.ndarray
    keypoint_offset_m: np.ndarray
    keypoint_dof_mask: np.ndarray
    body_dof_mask: np.ndarray
    capsule_names: tuple
    capsule_body: np.ndarray
    capsule_ends_m: np.ndarray
    capsule_radius_m: np.ndarray
    collision_pairs: np.ndarray
    limits_rad: np.ndarray
    active_dof: np.ndarray
    keypoint_active: np.ndarray

    @classmethod
    def build(cls, dims: BodyDimensions | None = None, body: str = "full") -> "HumanModel":
        """Scale the rig to ``dims`` (default: a 1.75 m adult); ``body`` is 'full' or 'upper'."""
        if body not in BODY_MODES:
            raise ConfigError(f"body must be one of {BODY_MODES}, got {body!r}")
        dims = BodyDimensions.from_height() if dims is None else dims
        if not isinstance(dims, BodyDimensions):
            raise ConfigError(f"dims must be a BodyDimensions, got {type(dims).__name__}")
        bidx = {b: i for i, b in enumerate(rig.BODY_NAMES)}
        nb, nh = len(rig.BODY_NAMES), len(rig.HINGES)
        body_parent = np.full(nb, -1, dtype=np.int64)
        joint_off = np.zeros((nb, 3))
        hinge_body = np.zeros(nh, dtype=np.int64)
        hinge_slot = np.zeros(nh, dtype=np.int64)
        axis = np.zeros((nh, 3))
        bmask = np.zeros((nb, N_DOF), dtype=bool)
        bmask[0, :6] = True
        # walk the hinge table: a joint starts at a hinge whose parent is a body and ends at the
        # hinge that names its child body
        pending: list[int] = []
        for k, (name, par, off, ax, body_name) in enumerate(rig.HINGES):
            if par in bidx:
                if pending:
                    raise ConfigError(f"rig: hinge {name!r} starts a joint before the previous one ends")
                start_parent, start_off = bidx[par], _offset(off, dims)
            elif off:
                raise ConfigError(f"rig: inner hinge {name!r} of a joint must have no offset")
            pending.append(k)
            a = np.asarray(ax, dtype=np.float64)
            axis[k] = a / np.linalg.norm(a)
            if body_name is not None:
                b = bidx[body_name]
                body_parent[b], joint_off[b] = start_parent, start_off
                bmask[b] = bmask[start_parent]
                for slot, h in enumerate(pending):
                    hinge_body[h], hinge_slot[h] = b, slot
                    bmask[b, 6 + h] = True
                pending = []
        depth = np.zeros(nb, dtype=np.int64)
        for b in range(1, nb):
            depth[b] = depth[body_parent[b]] + 1
        levels = tuple(np.flatnonzero(depth == d) for d in range(1, int(depth.max()) + 1))
        x, y, z = axis[:, 0], axis[:, 1], axis[:, 2]
        zero = np.zeros(nh)
        skew = np.stack([np.stack([zero, -z, y], -1), np.stack([z, zero, -x], -1), np.stack([-y, x, zero], -1)], 1)
        outer = axis[:, :, None] * axis[:, None, :]

        assert tuple(s[0] for s in rig.KEYPOINT_SITES) == KEYPOINT_NAMES
        kp_body = np.array([bidx[s[1]] for s in rig.KEYPOINT_SITES])
        kp_off = np.stack([_offset(s[2], dims) for s in rig.KEYPOINT_SITES])
        caps = rig.CAPSULES
        cap_body = np.array([bidx[c[1]] for c in caps])
        cap_ends = np.stack([np.stack([_offset(c[2], dims), _offset(c[3], dims)]) for c in caps])
        cap_r = np.array([getattr(dims, c[4]) for c in caps])

        active_bodies = {bidx[b] for b in (rig.BODY_NAMES if body == "full" else rig.UPPER_BODY_BODIES)}
        excluded = {frozenset((bidx[a], bidx[b])) for a, b in rig.EXCLUDED_PAIRS}
        pairs = []
        for i in range(len(caps)):
            for j in range(i + 1, len(caps)):
                bi, bj = cap_body[i], cap_body[j]
                if bi not in active_bodies or bj not in active_bodies:
                    continue
                if bi == bj or body_parent[bi] == bj or body_parent[bj] == bi:
                    continue
                if frozenset((bi, bj)) in excluded:
                    continue
                pairs.append((i, j))
        limits = np.radians(np.array([rig.JOINT_LIMITS_DEG[n] for n in JOINT_DOF_NAMES]))
        active = np.array([n in (rig.DOF_NAMES if body == "full" else rig.UPPER_BODY_DOF_NAMES)
                           for n in DOF_NAMES])
        kp_active = np.array([n in (KEYPOINT_NAMES if body == "full" else UPPER_BODY_KEYPOINTS)
                              for n in KEYPOINT_NAMES])
        arrays = dict(body_parent=body_parent, joint_offset_m=joint_off, hinge_body=hinge_body,
                      hinge_slot=hinge_slot, hinge_axis=axis, hinge_skew=skew, hinge_outer=outer,
                      keypoint_body=kp_body, keypoint_offset_m=kp_off, keypoint_dof_mask=bmask[kp_body],
                      body_dof_mask=bmask, capsule_body=cap_body, capsule_ends_m=cap_ends,
                      capsule_radius_m=cap_r, collision_pairs=np.array(pairs, dtype=np.int64).reshape(-1, 2),
                      limits_rad=limits, active_dof=active, keypoint_active=kp_active)
        for a in (*arrays.values(), *levels):
            a.setflags(write=False)
        return cls(dims=dims, body=body, body_levels=levels, capsule_names=tuple(c[0] for c in caps), **arrays)

    @property
    def n_dof(self) -> int:
        return N_DOF

    @property
    def n_active_dof(self) -> int:
        return int(self.active_dof.sum())

    def dof_index(self, name: str) -> int:
        try:
            return DOF_NAMES.index(name)
        except ValueError:
            raise ConfigError(f"unknown DOF {name!r}; valid: {list(DOF_NAMES)}") from None

    def clamp_joints(self, joint_angles_rad: np.ndarray) -> np.ndarray:
        """Joint angles projected into the limits (and locked DOF set to 0)."""
        q = np.clip(np.asarray(joint_angles_rad, dtype=np.float64), self.limits_rad[:, 0], self.limits_rad[:, 1])
        return np.where(self.active_dof[6:], q, 0.0)

    def neutral_pose(self, root_pos_m=(0.0, 0.0, 3.0), R_world_pelvis: np.ndarray | None = None) -> "HumanPose":
        """Standing straight, arms hanging, at ``root_pos_m`` (default: 3 m in front of an OpenCV
        camera, facing it). Zero is inside every limit except where a limit starts at zero."""
        R = R_CAM_BODY_FACING if R_world_pelvis is None else R_world_pelvis
        return HumanPose(np.asarray(root_pos_m, float), matrix_to_quat_wxyz(R), self.clamp_joints(np.zeros(N_JOINTS)))

    def random_pose(self, rng: np.random.Generator, root_pos_m=(0.0, 0.0, 3.0), margin: float = 0.0,
                    spread: float = 1.0) -> "HumanPose":
        """Uniform joint angles inside the limits (shrunk by ``margin`` rad; ``spread`` <= 1 narrows the
        range about its middle), a random root rotation within ~30 deg of facing the camera."""
        lo, hi = self.limits_rad[:, 0] + margin, self.limits_rad[:, 1] - margin
        mid, half = 0.5 * (lo + hi), 0.5 * (hi - lo) * spread
        q = rng.uniform(mid - half, mid + half)
        R = exp_so3(rng.normal(scale=0.3, size=3)) @ R_CAM_BODY_FACING
        return HumanPose(np.asarray(root_pos_m, float) + rng.normal(scale=0.1, size=3), matrix_to_quat_wxyz(R),
                         self.clamp_joints(q))


@dataclass(frozen=True)
class HumanPose:
    """A configuration of the model.

    root_pos_m: (3,) waist (pelvis centre) in the observation frame (OpenCV camera), metres.
    root_quat_wxyz: (4,) orientation of the pelvis frame (x left, y up, z forward) in that frame.
    joint_angles_rad: (19,) in :data:`JOINT_DOF_NAMES` order.
    """

    root_pos_m: np.ndarray
    root_quat_wxyz: np.ndarray
    joint_angles_rad: np.ndarray
    _R: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        p = np.asarray(self.root_pos_m, dtype=np.float64).reshape(3).copy()
        q = np.asarray(self.root_quat_wxyz, dtype=np.float64).reshape(4).copy()
        j = np.asarray(self.joint_angles_rad, dtype=np.float64).reshape(N_JOINTS).copy()
        n = np.linalg.norm(q)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(j)) and np.isfinite(n) and n > 1e-9):
            raise ConfigError("a pose needs a finite root position, a non-zero quaternion and finite joint angles")
        q /= n
        for name, a in (("root_pos_m", p), ("root_quat_wxyz", q), ("joint_angles_rad", j)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)
        R = quat_wxyz_to_matrix(q)
        R.setflags(write=False)
        object.__setattr__(self, "_R", R)

    @property
    def R_world_pelvis(self) -> np.ndarray:
        """(3, 3) pelvis orientation in the observation frame."""
        return self._R

    @property
    def q(self) -> np.ndarray:
        """(25,) root position (3), root rotation vector (3, rad), joint angles (19)."""
        return np.concatenate([self.root_pos_m, log_so3(self.R_world_pelvis), self.joint_angles_rad])

    @classmethod
    def from_q(cls, q: np.ndarray) -> "HumanPose":
        q = np.asarray(q, dtype=np.float64).reshape(N_DOF)
        return cls(q[:3], matrix_to_quat_wxyz(exp_so3(q[3:6])), q[6:])

    def retract(self, v: np.ndarray, dt: float = 1.0) -> "HumanPose":
        """The pose moved by tangent velocity ``v`` (25,) for ``dt`` seconds (root rotation by the
        exponential map of the observation-frame angular velocity)."""
        v = np.asarray(v, dtype=np.float64).reshape(N_DOF) * dt
        R = exp_so3(v[3:6]) @ self.R_world_pelvis
        return HumanPose(self.root_pos_m + v[:3], matrix_to_quat_wxyz(R), self.joint_angles_rad + v[6:])
