"""Retargeting a bone animation of the human rig onto another armature (a user's character).

Method (world-space deltas with the rest directions matched):

1. *Armature alignment* ``G`` (3x3): the rotation from the source armature's axes to the target's,
   from each rig's body frame (up = pelvis -> head, left = right -> left shoulders and hips);
   snapped to the nearest axis permutation when within 30 deg of one (z-up and y-up rigs).
2. *Rest matching*: for a mapped pair (source bone s, target bone t) the target's rest orientation is
   first turned by the smallest rotation that lays its rest direction (head -> tail, armature space)
   onto the source's rest direction: ``A_t = rot(y_t -> G y_s) @ R_t_rest``. This absorbs T-pose vs
   A-pose rests and different proportions; rolls need nothing (the delta below is a world rotation).
3. *Delta*: the target bone's armature-space orientation is the source's world delta applied to
   the matched rest: ``R_t(t) = G R_s(t) R_s_rest^T G^T A_t``. Its direction then follows the
   source bone's, and its twist the source's twist.
4. *Positions*: every bone head follows its parent chain (target proportions); the bone mapped from
   the pelvis carries the root translation: its pose puts the target's hip-joint midpoint (the
   anchor, rigid on the pelvis; the pelvis head without mapped thighs) at
   ``anchor_rest + scale * G (anchor_s(t) - anchor_s_rest)``, with ``scale`` the target/source leg
   length (hip -> knee -> ankle) ratio unless given.
   Root motion 'root_bone' puts all of it on that bone; 'in_place' keeps only its vertical part;
   'object' keeps the vertical part on the bone and moves the armature object horizontally
   (``object_matrix``).
5. Unmapped target bones keep their rest basis (identity); mapped children compensate because
   their orientations are set in armature space.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ConfigError
from .bonemap import BoneMap, check_bone_map
from .skeleton import basis_from_pose, local_rest_matrices, world_pose_matrices
from .types import BoneAnimation, Skeleton

__all__ = ["RetargetConfig", "RetargetResult", "retarget", "ROOT_MOTION_MODES", "armature_alignment", "leg_length_m"]

ROOT_MOTION_MODES = ("root_bone", "in_place", "object")


@dataclass(frozen=True)
class RetargetConfig:
    """root_motion: 'root_bone' | 'in_place' | 'object' (module notes); scale: target/source size
    ratio applied to the root translation (None = from the leg lengths); T_world_armature: the
    target armature object's world matrix (4, 4, rigid) used for 'object' root motion (None = identity)."""

    root_motion: str = "root_bone"
    scale: float | None = None
    T_world_armature: np.ndarray | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.root_motion not in ROOT_MOTION_MODES:
            raise ConfigError(f"RetargetConfig.root_motion must be one of {ROOT_MOTION_MODES}, got {self.root_motion!r}")
        if self.scale is not None:
            if isinstance(self.scale, bool):
                raise ConfigError("RetargetConfig.scale must be a positive number or None")
            try:
                s = float(self.scale)
            except (TypeError, ValueError):
                raise ConfigError(f"RetargetConfig.scale must be a positive number or None, got {self.scale!r}") from None
            if not (np.isfinite(s) and 1e-3 <= s <= 1e3):
                raise ConfigError(f"RetargetConfig.scale = {self.scale!r} must be within 0.001-1000 (or None for auto)")
            object.__setattr__(self, "scale", s)
        if self.T_world_armature is not None:
            T = np.array(self.T_world_armature, dtype=np.float64)
            R = T[:3, :3] if T.shape == (4, 4) else None
            if R is None or not np.all(np.isfinite(T)) or np.abs(R @ R.T - np.eye(3)).max() > 1e-5 or np.linalg.det(R) < 0:
                raise ConfigError("RetargetConfig.T_world_armature must be a rigid 4x4 (apply the armature's scale first)")
            T.flags.writeable = False
            object.__setattr__(self, "T_world_armature", T)


@dataclass(frozen=True, eq=False)
class RetargetResult:
    """animation: the :class:`BoneAnimation` on the target skeleton; scale: root translation scale;
    diagnostics: mapped / unmapped bones, the armature alignment, direction errors (deg)."""

    animation: BoneAnimation
    scale: float
    diagnostics: dict


def _unit(v: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(v)
    if n < 1e-9:
        raise ConfigError("a skeleton's rest pose is degenerate (two key joints coincide)")
    return v / n


def _rotation_between(a: np.ndarray, b: np.ndarray, fallback_axis: np.ndarray) -> np.ndarray:
    """Smallest rotation taking unit ``a`` to unit ``b``; a half turn about ``fallback_axis`` (made
    perpendicular to ``a``) when they are opposite."""
    v = np.cross(a, b)
    c = float(a @ b)
    if c < -1.0 + 1e-9:
        ax = fallback_axis - (fallback_axis @ a) * a
        if np.linalg.norm(ax) < 1e-6:
            ax = np.cross(a, [1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.cross(a, [0.0, 1.0, 0.0])
        ax = ax / np.linalg.norm(ax)
        return 2.0 * np.outer(ax, ax) - np.eye(3)
    K = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + K + K @ K / (1.0 + c)


def _heads(skel: Skeleton, names: dict[str, str], key: str) -> np.ndarray | None:
    n = names.get(key)
    return None if n is None else skel.rest_matrix[skel.index(n), :3, 3]


def _body_frame(skel: Skeleton, names: dict[str, str]) -> np.ndarray:
    """(3, 3) columns left, back-ish (up x left), up of a rig's rest pose; ``names`` maps human-rig
    bone names to this skeleton's."""
    pel = _heads(skel, names, "pelvis")
    top = next((h for h in (_heads(skel, names, k) for k in ("head", "neck", "chest", "spine")) if h is not None), None)
    if pel is None or top is None:
        raise ConfigError("the bone map must name the pelvis and the head (or spine/chest) bones")
    up = _unit(top - pel)
    left = np.zeros(3)
    for a, b in (("upper_arm.L", "upper_arm.R"), ("thigh.L", "thigh.R"), ("shoulder.L", "shoulder.R")):
        ha, hb = _heads(skel, names, a), _heads(skel, names, b)
        if ha is not None and hb is not None:
            left += ha - hb
    left -= (left @ up) * up
    left = _unit(left)
    return np.column_stack([left, np.cross(up, left), up])


def armature_alignment(source: Skeleton, target: Skeleton, bone_map: BoneMap) -> tuple[np.ndarray, bool]:
    """(G (3, 3), snapped): rotation from the source's armature axes to the target's (module notes)."""
    src_names = {s: s for s in bone_map.sources}
    F_s = _body_frame(source, src_names)
    F_t = _body_frame(target, bone_map.as_dict())
    G = F_t @ F_s.T
    P = np.zeros((3, 3))
    for j in range(3):
        i = int(np.argmax(np.abs(G[:, j])))
        P[i, j] = np.sign(G[i, j])
    ok = np.allclose(np.abs(P).sum(0), 1) and np.allclose(np.abs(P).sum(1), 1) and np.linalg.det(P) > 0
    if ok:
        ang = np.degrees(np.arccos(np.clip((np.trace(P.T @ G) - 1) / 2, -1, 1)))
        if ang < 30.0:
            return P, True
    return G, False


def leg_length_m(skel: Skeleton, names: dict[str, str]) -> float | None:
    """Mean hip -> knee -> ankle length of the mapped legs of a rest pose (None without legs)."""
    out = []
    for side in ("L", "R"):
        th, sh, ft = names.get(f"thigh.{side}"), names.get(f"shin.{side}"), names.get(f"foot.{side}")
        if th is None or sh is None:
            continue
        hip = skel.rest_matrix[skel.index(th), :3, 3]
        knee = skel.rest_matrix[skel.index(sh), :3, 3]
        ankle = skel.rest_matrix[skel.index(ft), :3, 3] if ft is not None else skel.tails_m[skel.index(sh)]
        out.append(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee))
    return float(np.mean(out)) if out else None


def retarget(source: BoneAnimation, target: Skeleton, bone_map: BoneMap,
             config: RetargetConfig | None = None) -> RetargetResult:
    """``source`` (an animation of the human rig) on ``target`` through ``bone_map`` (module notes).

    Raises :class:`~depth_mocap.core.errors.MissingBonesError` when the target lacks a mapped bone or
    the map leaves out a required one."""
    cfg = RetargetConfig() if config is None else config
    if not isinstance(cfg, RetargetConfig):
        raise ConfigError(f"config must be a RetargetConfig, got {type(cfg).__name__}")
    if not isinstance(source, BoneAnimation):
        raise ConfigError(f"source must be a BoneAnimation, got {type(source).__name__}")
    if not isinstance(target, Skeleton):
        raise ConfigError(f"target must be a Skeleton, got {type(target).__name__}")
    check_bone_map(bone_map, target.names)
    src_skel = source.skeleton
    absent = [s for s in bone_map.sources if s not in src_skel.names]
    if absent:
        raise ConfigError(f"the source animation has no bone(s) {', '.join(absent)}: retarget an animation of the human rig")
    pairs = bone_map.as_dict()
    G, snapped = armature_alignment(src_skel, target, bone_map)

    if cfg.scale is not None:
        scale = cfg.scale
    else:
        ls, lt = leg_length_m(src_skel, {s: s for s in pairs}), leg_length_m(target, pairs)
        if ls is None or lt is None:
            raise ConfigError("cannot size the motion without mapped legs; give RetargetConfig(scale=...)")
        scale = lt / ls

    Ps = world_pose_matrices(source)                         # (N, Bs, 4, 4)
    n = len(source)
    Rs_rest = src_skel.rest_matrix[:, :3, :3]
    Rt_rest = target.rest_matrix[:, :3, :3]
    K: dict[int, np.ndarray] = {}                             # target index -> constant of step 3
    src_of: dict[int, int] = {}
    for s, t in pairs.items():
        si, ti = src_skel.index(s), target.index(t)
        d_s = G @ Rs_rest[si, :, 1]
        A = _rotation_between(Rt_rest[ti, :, 1], d_s, Rt_rest[ti, :, 0]) @ Rt_rest[ti]
        K[ti] = Rs_rest[si].T @ G.T @ A
        src_of[ti] = si

    # root translation (step 4)
    pel_s, pel_t = src_skel.index("pelvis"), target.index(pairs["pelvis"])
    # anchor: the hip-joint midpoint when both thighs are mapped (rigid on the pelvis in both rigs, and
    # where the legs hang from), else the pelvis bone's head
    thighs = [s for s in ("thigh.L", "thigh.R") if s in pairs]
    if len(thighs) == 2:
        anchor_s = np.mean([Ps[:, src_skel.index(s), :3, 3] for s in thighs], axis=0)
        anchor_s_rest = np.mean([src_skel.rest_matrix[src_skel.index(s), :3, 3] for s in thighs], axis=0)
        anchor_t_rest = np.mean([target.rest_matrix[target.index(pairs[s]), :3, 3] for s in thighs], axis=0)
    else:
        anchor_s, anchor_s_rest = Ps[:, pel_s, :3, 3], src_skel.rest_matrix[pel_s, :3, 3]
        anchor_t_rest = target.rest_matrix[pel_t, :3, 3]
    anchor_in_pelvis = Rt_rest[pel_t].T @ (anchor_t_rest - target.rest_matrix[pel_t, :3, 3])
    disp = scale * (anchor_s - anchor_s_rest) @ G.T          # (N, 3) in the target's armature axes
    up_t = G @ _body_frame(src_skel, {k: k for k in pairs})[:, 2]
    vertical = (disp @ up_t)[:, None] * up_t
    horizontal = disp - vertical
    object_matrix = None
    if cfg.root_motion == "root_bone":
        root_disp = disp
    else:
        root_disp = vertical
        if cfg.root_motion == "object":
            Twa = np.eye(4) if cfg.T_world_armature is None else cfg.T_world_armature
            object_matrix = np.broadcast_to(Twa, (n, 4, 4)).copy()
            object_matrix[:, :3, 3] += horizontal @ Twa[:3, :3].T

    L = local_rest_matrices(target)
    par = target.parents
    bt = len(target)
    Pt = np.empty((n, bt, 4, 4))
    for i in range(bt):
        ref = L[i] if par[i] < 0 else Pt[:, par[i]] @ L[i]
        Pt[:, i] = ref
        if i in K:
            Pt[:, i, :3, :3] = G @ Ps[:, src_of[i], :3, :3] @ K[i]
        if i == pel_t:          # the head that puts the anchor at its rest place plus the root motion
            Pt[:, i, :3, 3] = anchor_t_rest + root_disp - Pt[:, i, :3, :3] @ anchor_in_pelvis
    q, loc = basis_from_pose(target, Pt)
    keep_loc = np.zeros(bt, dtype=bool)
    keep_loc[pel_t] = True
    loc[:, ~keep_loc] = 0.0
    animated = np.zeros(bt, dtype=bool)
    animated[list(K)] = True
    anim = BoneAnimation(target, source.fps, q, loc, animated, source.valid, object_matrix)

    # diagnostics: direction error of every mapped bone over the valid frames
    Pchk = Pt                       # basis_from_pose reproduces these exactly (tests check pose_matrices(anim))
    v = source.valid
    errs = {}
    for ti, si in src_of.items():
        want = Ps[v, si, :3, 1] @ G.T
        got = Pchk[v, ti, :3, 1]
        cosang = np.clip(np.sum(want * got, axis=1), -1.0, 1.0)
        errs[target.names[ti]] = float(np.degrees(np.arccos(cosang)).max(initial=0.0))
    diag = {
        "preset": bone_map.preset, "mapped": len(K), "target_bones": bt,
        "unmapped_target_bones": [nm for i, nm in enumerate(target.names) if i not in K],
        "alignment": G.tolist(), "alignment_snapped": bool(snapped), "root_motion": cfg.root_motion,
        "scale": float(scale), "max_direction_error_deg": max(errs.values(), default=0.0),
        "direction_error_deg": errs,
    }
    return RetargetResult(anim, float(scale), diag)

