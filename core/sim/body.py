"""A parameterised human body: segment lengths and girths, retargeting and primitive geometry.

The body is built on the 22-joint *standard skeleton* of :mod:`core.motion`
(``STANDARD_JOINTS`` / ``STANDARD_PARENTS``). A :class:`BodyShape` fixes every bone length and
girth; :func:`retarget_positions` moves a motion's standard joint positions onto that body (each
bone keeps its per-frame direction from the motion and takes its length from the shape);
:func:`body_geometry` turns joint positions into capsules and ellipsoids that
:mod:`.render` ray-casts.

Frames and units: world frame (Z up, metres) everywhere in this module.
"""
from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, fields, replace

import numpy as np

from ...rigs.anthropometry import STATURE_RATIOS as _S
from ..errors import ConfigError
from ..motion import STANDARD_JOINTS, STANDARD_PARENTS

__all__ = [
    "BodyShape",
    "BODY_PART_NAMES",
    "BODY_PART_INDEX",
    "BodyGeometry",
    "body_geometry",
    "retarget_positions",
    "estimate_source_height_m",
    "tpose_standard_positions",
    "DEFAULT_HEIGHT_M",
]

DEFAULT_HEIGHT_M = 1.75

#: Body-part labels (index = label id in the renderer's label image).
BODY_PART_NAMES: tuple[str, ...] = (
    "head", "neck", "chest", "abdomen", "pelvis",
    "left_upper_arm", "left_forearm", "left_hand",
    "right_upper_arm", "right_forearm", "right_hand",
    "left_thigh", "left_shin", "left_foot",
    "right_thigh", "right_shin", "right_foot",
)
BODY_PART_INDEX: dict[str, int] = {n: i for i, n in enumerate(BODY_PART_NAMES)}

# Anthropometric ratios (fractions of stature H) from the one table of body proportions
# (rigs.anthropometry, with its sources). The capsule body's own quantities: ``torso_m`` hip-joint
# line -> shoulder line, ``neck_m`` shoulder line -> chin, ``head_m`` chin -> vertex, ``foot_m``
# ankle centre -> toe tip. A capsule's radius is its segment's mean radius.
_LENGTH_RATIOS = {
    **{k: _S[k] for k in ("upper_arm_m", "forearm_m", "hand_m", "thigh_m", "shin_m", "ankle_height_m",
                          "shoulder_width_m", "hip_width_m", "neck_m", "head_m")},
    "foot_m": _S["ankle_to_toe_m"], "torso_m": _S["hip_to_shoulder_top_m"],
}
_GIRTH_RATIOS = {k: _S[k] for k in (
    "upper_arm_r_m", "forearm_r_m", "hand_r_m", "thigh_r_m", "shin_r_m", "foot_r_m", "neck_r_m",
    "chest_half_width_m", "chest_half_depth_m", "waist_half_width_m", "waist_half_depth_m",
    "pelvis_half_width_m", "pelvis_half_depth_m")}
# Head size barely follows girth (obesity does not widen the skull): not scaled by girth_scale.
_HEAD_RATIOS = {k: _S[k] for k in ("head_half_width_m", "head_half_depth_m")}

_ALL_RATIOS = {**_LENGTH_RATIOS, **_GIRTH_RATIOS, **_HEAD_RATIOS}
#: each value may lie within [lo, hi] times its nominal ratio * height_m
_RATIO_RANGE = (0.4, 2.5)
_HEIGHT_RANGE_M = (0.8, 2.5)
_GIRTH_SCALE_RANGE = (0.5, 2.5)


@dataclass(frozen=True)
class BodyShape:
    """Segment lengths and girths of a simulated subject, metres.

    Lengths are between joint centres of the standard skeleton: ``upper_arm_m`` shoulder (gleno-
    humeral) -> elbow, ``forearm_m`` elbow -> wrist, ``hand_m`` wrist -> hand tip, ``thigh_m`` hip
    joint -> knee, ``shin_m`` knee -> ankle, ``foot_m`` ankle -> toe tip, ``ankle_height_m`` ankle
    centre above the sole, ``shoulder_width_m`` / ``hip_width_m`` between the left and right
    joint centres, ``torso_m`` hip-joint level -> neck base (along the spine), ``neck_m`` neck base ->
    chin level, ``head_m`` chin -> skull top.

    Girths: capsule radii ``*_r_m``; the torso is three ellipsoids (chest, waist = abdomen,
    pelvis) with half widths (left-right) and half depths (front-back); the head is an ellipsoid
    with ``head_half_width_m``, ``head_half_depth_m`` and half height ``head_m / 2``.

    ``height_m`` is the stature the defaults were derived from; :attr:`standing_height_m` is the
    sum of the vertical chain (it differs when a length was overridden).
    Build with :meth:`from_height` or :meth:`from_spec`; every value is range-checked.
    """

    height_m: float
    upper_arm_m: float
    forearm_m: float
    hand_m: float
    thigh_m: float
    shin_m: float
    foot_m: float
    ankle_height_m: float
    shoulder_width_m: float
    hip_width_m: float
    torso_m: float
    neck_m: float
    head_m: float
    upper_arm_r_m: float
    forearm_r_m: float
    hand_r_m: float
    thigh_r_m: float
    shin_r_m: float
    foot_r_m: float
    neck_r_m: float
    chest_half_width_m: float
    chest_half_depth_m: float
    waist_half_width_m: float
    waist_half_depth_m: float
    pelvis_half_width_m: float
    pelvis_half_depth_m: float
    head_half_width_m: float
    head_half_depth_m: float

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            try:
                fv = float(v)
            except (TypeError, ValueError):
                raise ConfigError(f"body shape {f.name} must be a number of metres, got {v!r}") from None
            if isinstance(v, bool) or not math.isfinite(fv):
                raise ConfigError(f"body shape {f.name} must be a finite number of metres, got {v!r}")
            object.__setattr__(self, f.name, fv)
        lo, hi = _HEIGHT_RANGE_M
        if not lo <= self.height_m <= hi:
            raise ConfigError(
                f"subject height {self.height_m:g} m is outside {lo:g}-{hi:g} m; give the height in metres"
            )
        rlo, rhi = _RATIO_RANGE
        for name, ratio in _ALL_RATIOS.items():
            v = getattr(self, name)
            nominal = ratio * self.height_m
            if not rlo * nominal <= v <= rhi * nominal:
                raise ConfigError(
                    f"body shape {name} = {v:g} m is absurd for a {self.height_m:g} m subject; expected "
                    f"{rlo * nominal:.3g}-{rhi * nominal:.3g} m (nominal {nominal:.3g} m)"
                )
        for r_name, l_name in (("upper_arm_r_m", "upper_arm_m"), ("forearm_r_m", "forearm_m"),
                               ("thigh_r_m", "thigh_m"), ("shin_r_m", "shin_m")):
            if getattr(self, r_name) * 1.5 > getattr(self, l_name):
                raise ConfigError(
                    f"body shape {r_name} = {getattr(self, r_name):g} m is too thick for "
                    f"{l_name} = {getattr(self, l_name):g} m (radius must stay below 2/3 of the length)"
                )
        if self.hand_r_m * 2 > self.hand_m or self.foot_r_m * 2 > self.foot_m:
            raise ConfigError("body shape hand_r_m / foot_r_m must stay below half the hand / foot length")
        if self.foot_r_m > self.ankle_height_m:
            raise ConfigError(
                f"body shape foot_r_m = {self.foot_r_m:g} m exceeds ankle_height_m = {self.ankle_height_m:g} m; "
                "the sole would sink below the ankle"
            )
        if abs(self.standing_height_m - self.height_m) > 0.25 * self.height_m:
            raise ConfigError(
                f"the overridden segment lengths stand {self.standing_height_m:.3g} m tall but height_m is "
                f"{self.height_m:g} m; give a matching height or fewer overrides"
            )

    # ---------------------------------------------------------------------------------------
    @property
    def standing_height_m(self) -> float:
        """Sole-to-vertex height of the straight standing body."""
        return self.ankle_height_m + self.shin_m + self.thigh_m + self.torso_m + self.neck_m + self.head_m

    @classmethod
    def from_height(cls, height_m: float = DEFAULT_HEIGHT_M, girth_scale: float = 1.0, **overrides) -> "BodyShape":
        """Shape of a ``height_m`` tall subject from Drillis-Contini ratios (see module notes).

        ``girth_scale`` multiplies every girth except the head's; ``overrides`` set any field
        (metres) directly, e.g. ``upper_arm_m=0.30``. Unknown names raise :class:`ConfigError`.
        """
        try:
            h = float(height_m)
            g = float(girth_scale)
        except (TypeError, ValueError):
            raise ConfigError(f"height_m and girth_scale must be numbers, got {height_m!r}, {girth_scale!r}") from None
        if not (math.isfinite(h) and _HEIGHT_RANGE_M[0] <= h <= _HEIGHT_RANGE_M[1]):
            raise ConfigError(
                f"subject height {height_m!r} m is outside {_HEIGHT_RANGE_M[0]:g}-{_HEIGHT_RANGE_M[1]:g} m"
            )
        if not (math.isfinite(g) and _GIRTH_SCALE_RANGE[0] <= g <= _GIRTH_SCALE_RANGE[1]):
            raise ConfigError(
                f"girth scale {girth_scale!r} is outside {_GIRTH_SCALE_RANGE[0]:g}-{_GIRTH_SCALE_RANGE[1]:g}"
            )
        values = {"height_m": h}
        values.update({k: r * h for k, r in _LENGTH_RATIOS.items()})
        values.update({k: r * h * g for k, r in _GIRTH_RATIOS.items()})
        values.update({k: r * h for k, r in _HEAD_RATIOS.items()})
        unknown = sorted(set(overrides) - set(values))
        if unknown:
            raise ConfigError(
                f"unknown body shape field(s) {', '.join(unknown)}; valid: {', '.join(sorted(values))}"
            )
        values.update(overrides)
        return cls(**values)

    @classmethod
    def spec_keys(cls) -> tuple[str, ...]:
        """Keys :meth:`from_spec` accepts (field names without ``_m``, plus ``height`` and ``girth``)."""
        return ("height", "girth") + tuple(f.name[:-2] for f in fields(cls) if f.name != "height_m")

    @classmethod
    def from_spec(cls, spec: str | None, default_height_m: float = DEFAULT_HEIGHT_M) -> "BodyShape":
        """Parse the CLI's ``--subject`` text, e.g. ``"height=1.8,girth=1.2,upper_arm=0.3"``.

        Keys: ``height`` (m), ``girth`` (scale factor) and any field name with or without its
        ``_m`` suffix (metres). An empty spec gives ``from_height(default_height_m)``.
        """
        valid = cls.spec_keys()
        height, girth, overrides = float(default_height_m), 1.0, {}
        for item in (spec or "").replace(";", ",").split(","):
            item = item.strip()
            if not item:
                continue
            key, sep, value = item.partition("=")
            key = key.strip().lower().replace("-", "_")
            if not sep:
                raise ConfigError(f"subject spec item {item!r} needs the form key=value, e.g. height=1.8")
            try:
                num = float(value)
            except ValueError:
                raise ConfigError(f"subject spec {key}={value.strip()!r} is not a number") from None
            base = key[:-2] if key.endswith("_m") else key
            if base in ("height", "height_m"):
                height = num
            elif base in ("girth", "girth_scale"):
                girth = num
            elif base in valid:
                overrides[base + "_m"] = num
            else:
                raise ConfigError(f"unknown subject spec key {key!r}; valid keys: {', '.join(valid)}")
        return cls.from_height(height, girth, **overrides)

    def to_json(self) -> str:
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str) -> "BodyShape":
        try:
            return cls(**json.loads(text))
        except (TypeError, json.JSONDecodeError) as exc:
            raise ConfigError(f"not a body shape JSON object: {exc}") from None

    def replace(self, **changes) -> "BodyShape":
        return replace(self, **changes)

    # Standard-skeleton bone lengths the shape fixes directly, child joint -> metres.
    def limb_lengths_m(self) -> dict[str, float]:
        out = {}
        for side in ("left", "right"):
            out[f"{side}_elbow"] = self.upper_arm_m
            out[f"{side}_wrist"] = self.forearm_m
            out[f"{side}_hand"] = self.hand_m
            out[f"{side}_knee"] = self.thigh_m
            out[f"{side}_ankle"] = self.shin_m
            out[f"{side}_toe"] = self.foot_m
        out["head"] = self.neck_m + 0.5 * self.head_m  # neck base -> head centre
        out["head_top"] = 0.5 * self.head_m
        return out


# --------------------------------------------------------------------------------------------
_J = {n: i for i, n in enumerate(STANDARD_JOINTS)}
_TORSO_CHAIN = ("pelvis", "spine", "chest", "neck")


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """Rows of ``v`` (..., 3) normalised; rows shorter than 1e-9 replaced by ``fallback``."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    fb = np.broadcast_to(np.asarray(fallback, dtype=v.dtype), v.shape)
    return np.where(n > 1e-9, v / np.maximum(n, 1e-12), fb)


def _median_length(P: np.ndarray, a: str, b: str) -> float:
    return float(np.median(np.linalg.norm(P[:, _J[b]] - P[:, _J[a]], axis=-1)))


def _hip_drop_m(P: np.ndarray) -> float:
    """Median drop of the hip joints below the pelvis along the trunk axis (pelvis -> neck)."""
    up = _unit(P[:, _J["neck"]] - P[:, _J["pelvis"]], _Z)
    mid = 0.5 * (P[:, _J["left_hip"]] + P[:, _J["right_hip"]])
    return float(max(0.0, np.median(np.sum((P[:, _J["pelvis"]] - mid) * up, axis=-1))))


def estimate_source_height_m(standard_positions_m: np.ndarray) -> float:
    """Stature of the motion's own subject, metres, from median bone lengths.

    Sum of shin and thigh (averaged sides), the hips' drop below the pelvis, the pelvis -> neck
    chain and neck -> head -> head_top, divided by 0.961 (the Drillis-Contini share of stature
    above the ankle). Clamped to 1.0-2.3 m.
    """
    P = np.asarray(standard_positions_m, dtype=np.float64)
    leg = 0.5 * sum(_median_length(P, a.format(s), b.format(s)) for s in ("left", "right")
                    for a, b in (("{}_hip", "{}_knee"), ("{}_knee", "{}_ankle")))
    torso = sum(_median_length(P, a, b) for a, b in zip(_TORSO_CHAIN[:-1], _TORSO_CHAIN[1:]))
    head = _median_length(P, "neck", "head") + _median_length(P, "head", "head_top")
    total = leg + _hip_drop_m(P) + torso + head
    return float(np.clip(total / (1.0 - _LENGTH_RATIOS["ankle_height_m"]), 1.0, 2.3))


def retarget_positions(standard_positions_m: np.ndarray, shape: BodyShape,
                       source_height_m: float | None = None, floor_z_m: float = 0.0) -> np.ndarray:
    """Move a motion's standard joint positions onto ``shape``; returns (N, 22, 3) world metres.

    standard_positions_m: (N, 22, 3) in ``STANDARD_JOINTS`` order, world Z up.
    Walking ``STANDARD_PARENTS`` from the pelvis, each bone keeps its per-frame direction from
    the motion and takes its length from the shape: limbs, neck and head directly; the pelvis ->
    neck chain is split in the motion's own proportions so that, with the hips' drop below the
    pelvis, hip level -> neck base is ``torso_m``; the
    shoulder and hip offsets are scaled so the joint-centre widths equal ``shoulder_width_m`` and
    ``hip_width_m``. The pelvis trajectory is scaled by ``shape.height_m / source_height_m``
    about the first frame's ground point. Finally the whole clip is shifted vertically so the
    soles (see :func:`body_geometry`) touch ``floor_z_m`` (2nd percentile over frames of the
    lowest foot point, so a few penetrating frames do not lift the whole clip).
    """
    P = np.asarray(standard_positions_m, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (len(STANDARD_JOINTS), 3):
        raise ConfigError(
            f"standard positions must have shape (N, {len(STANDARD_JOINTS)}, 3), got {P.shape}"
        )
    if P.shape[0] == 0 or not np.all(np.isfinite(P)):
        raise ConfigError("standard positions are empty or hold NaN/inf; check the motion file")
    h_src = estimate_source_height_m(P) if source_height_m is None else float(source_height_m)
    ratio = shape.height_m / h_src

    lengths = shape.limb_lengths_m()
    hip_scale = 1.0
    for pair, width in ((("left_shoulder", "right_shoulder"), shape.shoulder_width_m),
                        (("left_hip", "right_hip"), shape.hip_width_m)):
        w_src = _median_length(P, *pair)
        k = width / w_src if w_src > 1e-6 else ratio
        hip_scale = k
        for name in pair:
            lengths[name] = k * _median_length(P, STANDARD_JOINTS[STANDARD_PARENTS[_J[name]]], name)
    # torso_m runs from hip-joint level to the neck base: the pelvis -> neck chain gets what the
    # (scaled) drop of the hips below the pelvis leaves of it
    chain = max(0.5 * shape.torso_m, shape.torso_m - hip_scale * _hip_drop_m(P))
    src_torso = [_median_length(P, a, b) for a, b in zip(_TORSO_CHAIN[:-1], _TORSO_CHAIN[1:])]
    total = sum(src_torso)
    for name, l_src in zip(_TORSO_CHAIN[1:], src_torso):
        lengths[name] = chain * (l_src / total if total > 1e-6 else 1.0 / 3.0)

    out = np.empty_like(P)
    root = _J["pelvis"]
    ground0 = np.array([P[0, root, 0], P[0, root, 1], 0.0])
    out[:, root] = ground0 + (P[:, root] - ground0) * ratio
    for j, p in enumerate(STANDARD_PARENTS):  # parents come before their children
        if p < 0:
            continue
        bone = P[:, j] - P[:, p]
        d = _unit(bone, _unit(np.median(bone, axis=0), _Z))  # a zero-length source bone: its median direction
        out[:, j] = out[:, p] + lengths[STANDARD_JOINTS[j]] * d
    lowest = _lowest_body_z(out, shape)
    out[..., 2] += floor_z_m - float(np.percentile(lowest, 2.0))
    return out


def tpose_standard_positions(shape: BodyShape, pelvis_xy_m=(0.0, 0.0), facing_deg: float = 90.0) -> np.ndarray:
    """(22, 3) world standard joint positions of ``shape`` standing in a T-pose on z = 0.

    The subject faces the horizontal direction ``facing_deg`` (degrees from world +X towards +Y;
    90 = facing +Y, so the subject's left is -X), arms horizontal, legs straight.
    """
    s = shape
    a = math.radians(facing_deg)
    fwd = np.array([math.cos(a), math.sin(a), 0.0])
    left = np.cross(_Z, fwd)  # up x forward = left (forward = left x up)
    P = np.zeros((len(STANDARD_JOINTS), 3))
    hip_z = s.ankle_height_m + s.shin_m + s.thigh_m
    base = np.array([pelvis_xy_m[0], pelvis_xy_m[1], hip_z])
    pos = {
        "pelvis": base, "spine": base + _Z * 0.35 * s.torso_m, "chest": base + _Z * 0.70 * s.torso_m,
        "neck": base + _Z * s.torso_m,
    }
    pos["head"] = pos["neck"] + _Z * (s.neck_m + 0.5 * s.head_m)
    pos["head_top"] = pos["head"] + _Z * 0.5 * s.head_m
    toe_dz = s.ankle_height_m - s.foot_r_m
    toe_fwd = math.sqrt(max(s.foot_m ** 2 - toe_dz ** 2, 1e-6))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        sh = pos["neck"] - _Z * 0.025 * s.height_m + sign * left * 0.5 * s.shoulder_width_m
        pos[f"{side}_shoulder"] = sh
        pos[f"{side}_elbow"] = sh + sign * left * s.upper_arm_m
        pos[f"{side}_wrist"] = pos[f"{side}_elbow"] + sign * left * s.forearm_m
        pos[f"{side}_hand"] = pos[f"{side}_wrist"] + sign * left * s.hand_m
        hip = base + sign * left * 0.5 * s.hip_width_m
        pos[f"{side}_hip"] = hip
        pos[f"{side}_knee"] = hip - _Z * s.thigh_m
        pos[f"{side}_ankle"] = pos[f"{side}_knee"] - _Z * s.shin_m
        pos[f"{side}_toe"] = pos[f"{side}_ankle"] + fwd * toe_fwd - _Z * toe_dz
    for name, p in pos.items():
        P[_J[name]] = p
    return P


# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class BodyGeometry:
    """Per-frame primitives of the body, world metres.

    capsule_p0_m, capsule_p1_m: (N, Kc, 3) segment end points; capsule_radius_m: (Kc,);
    capsule_label: (Kc,) int8 body-part ids (:data:`BODY_PART_NAMES`).
    ellipsoid_centre_m: (N, Ke, 3); ellipsoid_axes: (N, Ke, 3, 3) unit axes as *columns*
    (left, forward, up of the part); ellipsoid_semi_axes_m: (Ke, 3); ellipsoid_label: (Ke,) int8.
    """

    capsule_p0_m: np.ndarray
    capsule_p1_m: np.ndarray
    capsule_radius_m: np.ndarray
    capsule_label: np.ndarray
    ellipsoid_centre_m: np.ndarray
    ellipsoid_axes: np.ndarray
    ellipsoid_semi_axes_m: np.ndarray
    ellipsoid_label: np.ndarray

    def __post_init__(self) -> None:
        n, kc = self.capsule_p0_m.shape[:2]
        ke = self.ellipsoid_centre_m.shape[1]
        ok = (self.capsule_p1_m.shape == (n, kc, 3) and self.capsule_radius_m.shape == (kc,)
              and self.capsule_label.shape == (kc,) and self.ellipsoid_centre_m.shape == (n, ke, 3)
              and self.ellipsoid_axes.shape == (n, ke, 3, 3) and self.ellipsoid_semi_axes_m.shape == (ke, 3)
              and self.ellipsoid_label.shape == (ke,))
        if not ok:
            raise ConfigError("inconsistent body geometry array shapes")

    @property
    def n_frames(self) -> int:
        return int(self.capsule_p0_m.shape[0])

    def primitives(self, i: int) -> list:
        """Frame ``i`` as renderer primitive groups (world frame): [Capsules, Ellipsoids]."""
        from .render import Capsules, Ellipsoids

        return [
            Capsules(self.capsule_p0_m[i], self.capsule_p1_m[i], self.capsule_radius_m, self.capsule_label),
            Ellipsoids(self.ellipsoid_centre_m[i], self.ellipsoid_axes[i], self.ellipsoid_semi_axes_m,
                       self.ellipsoid_label),
        ]


# Torso ellipsoids: (part, centre as a fraction of the pelvis->neck chain, half height / torso_m)
_TORSO_PARTS = (("chest", 0.70, 0.33), ("abdomen", 0.40, 0.24), ("pelvis", 0.07, 0.21))
_Z = np.array([0.0, 0.0, 1.0])
_X = np.array([1.0, 0.0, 0.0])


def _frames_from(up: np.ndarray, left: np.ndarray) -> np.ndarray:
    """(N, 3, 3) orthonormal axes with columns (left, forward, up); forward = left x up."""
    u = _unit(up, _Z)
    l = left - np.sum(left * u, axis=-1, keepdims=True) * u
    l = _unit(l, _unit(np.cross(u, _X), _X))
    f = np.cross(l, u)
    return np.stack((l, f, u), axis=-1)


def _chain_point(P: np.ndarray, frac: float) -> np.ndarray:
    """Point at ``frac`` of the pelvis->spine->chest->neck polyline's length, (N, 3)."""
    pts = np.stack([P[:, _J[n]] for n in _TORSO_CHAIN], axis=1)  # (N, 4, 3)
    seg = np.linalg.norm(np.diff(pts, axis=1), axis=-1)  # (N, 3)
    cum = np.concatenate((np.zeros((len(P), 1)), np.cumsum(seg, axis=1)), axis=1)
    target = frac * cum[:, -1]
    idx = np.clip(np.sum(cum[:, 1:-1] < target[:, None], axis=1), 0, 2)
    rows = np.arange(len(P))
    s = (target - cum[rows, idx]) / np.maximum(seg[rows, idx], 1e-9)
    return pts[rows, idx] + s[:, None] * (pts[rows, idx + 1] - pts[rows, idx])


def _foot_points(P: np.ndarray, shape: BodyShape, side: str) -> tuple[np.ndarray, np.ndarray]:
    """Heel and toe capsule centres (N, 3) of one foot."""
    ankle, toe, knee = P[:, _J[f"{side}_ankle"]], P[:, _J[f"{side}_toe"]], P[:, _J[f"{side}_knee"]]
    u = _unit(knee - ankle, _Z)  # shin axis, up
    fwd = toe - ankle
    fwd = _unit(fwd - np.sum(fwd * u, axis=-1, keepdims=True) * u, _unit(fwd, _X))
    heel = ankle - u * (shape.ankle_height_m - shape.foot_r_m) - fwd * (0.3 * shape.foot_m)
    tip = toe - _unit(toe - heel, fwd) * shape.foot_r_m
    return heel, tip


def _lowest_body_z(P: np.ndarray, shape: BodyShape) -> np.ndarray:
    """Per-frame lowest z of the feet and shins (N,)."""
    lows = []
    for side in ("left", "right"):
        heel, tip = _foot_points(P, shape, side)
        lows += [heel[:, 2] - shape.foot_r_m, tip[:, 2] - shape.foot_r_m,
                 P[:, _J[f"{side}_ankle"], 2] - shape.shin_r_m]
    return np.min(np.stack(lows, axis=1), axis=1)


def body_geometry(standard_positions_m: np.ndarray, shape: BodyShape) -> BodyGeometry:
    """Capsules and ellipsoids of the body for every frame of (N, 22, 3) standard positions.

    Limbs, hands, feet and neck are capsules; a capsule between the shoulders rounds them
    (labelled chest); chest, abdomen, pelvis and head are ellipsoids oriented by the spine
    (up) and the shoulder / hip line (left), so the torso is wider than deep. All vectorised
    over frames; nothing is evaluated per pixel here.
    """
    P = np.asarray(standard_positions_m, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] != (len(STANDARD_JOINTS), 3):
        raise ConfigError(f"standard positions must have shape (N, {len(STANDARD_JOINTS)}, 3), got {P.shape}")
    j = lambda name: P[:, _J[name]]  # noqa: E731
    s = shape
    caps: list[tuple[np.ndarray, np.ndarray, float, str]] = []
    for side in ("left", "right"):
        sh, el, wr, ha = j(f"{side}_shoulder"), j(f"{side}_elbow"), j(f"{side}_wrist"), j(f"{side}_hand")
        caps.append((sh, el, s.upper_arm_r_m, f"{side}_upper_arm"))
        caps.append((el, wr, s.forearm_r_m, f"{side}_forearm"))
        caps.append((wr, ha - _unit(ha - wr, _X) * s.hand_r_m, s.hand_r_m, f"{side}_hand"))
        hip, kn, an = j(f"{side}_hip"), j(f"{side}_knee"), j(f"{side}_ankle")
        caps.append((hip, kn, s.thigh_r_m, f"{side}_thigh"))
        caps.append((kn, an, s.shin_r_m, f"{side}_shin"))
        heel, tip = _foot_points(P, s, side)
        caps.append((heel, tip, s.foot_r_m, f"{side}_foot"))
    neck, head, head_top = j("neck"), j("head"), j("head_top")
    neck_dir = _unit(head - neck, _Z)
    caps.append((neck, neck + neck_dir * s.neck_m, s.neck_r_m, "neck"))
    caps.append((j("left_shoulder"), j("right_shoulder"), 1.1 * s.upper_arm_r_m, "chest"))

    left_sh = j("left_shoulder") - j("right_shoulder")
    left_hip = j("left_hip") - j("right_hip")
    left_mid = _unit(left_sh, _X) + _unit(left_hip, _X)
    cen, axes, semi, elab = [], [], [], []
    ups = {"chest": j("neck") - j("spine"), "abdomen": j("chest") - j("pelvis"), "pelvis": j("spine") - j("pelvis")}
    lefts = {"chest": left_sh, "abdomen": left_mid, "pelvis": left_hip}
    halfs = {"chest": (s.chest_half_width_m, s.chest_half_depth_m),
             "abdomen": (s.waist_half_width_m, s.waist_half_depth_m),
             "pelvis": (s.pelvis_half_width_m, s.pelvis_half_depth_m)}
    for part, frac, hh in _TORSO_PARTS:
        cen.append(_chain_point(P, frac))
        axes.append(_frames_from(ups[part], lefts[part]))
        semi.append((*halfs[part], hh * s.torso_m))
        elab.append(part)
    cen.append(head)
    axes.append(_frames_from(head_top - head, left_sh))
    semi.append((s.head_half_width_m, s.head_half_depth_m, 0.5 * s.head_m))
    elab.append("head")

    return BodyGeometry(
        capsule_p0_m=np.stack([c[0] for c in caps], axis=1),
        capsule_p1_m=np.stack([c[1] for c in caps], axis=1),
        capsule_radius_m=np.array([c[2] for c in caps], dtype=np.float64),
        capsule_label=np.array([BODY_PART_INDEX[c[3]] for c in caps], dtype=np.int8),
        ellipsoid_centre_m=np.stack(cen, axis=1),
        ellipsoid_axes=np.stack(axes, axis=1),
        ellipsoid_semi_axes_m=np.array(semi, dtype=np.float64),
        ellipsoid_label=np.array([BODY_PART_INDEX[n] for n in elab], dtype=np.int8),
    )
