"""The motion clip every motion-capture reader returns, and the 22-joint standard skeleton.

Frames and units
----------------
- *Source frame* (``source``): the mocap file's own axes, y up (BVH and Acclaim ASF/AMC).
  Joint offsets and local rotations stay in it.
- *World frame* (``world``): Blender's, z up, metres (see :mod:`depth_mocap.core.frames`).
  ``R_WORLD_MOCAP`` maps y-up mocap axes to it, ``(x, y, z) -> (x, -z, y)``: the same choice
  as Blender's own BVH importer (file -Z forward, Y up), so a subject facing the file's +z
  faces world -y and its left is world +x. Readers never convert axes themselves: the root's
  rotation is converted in :func:`forward_kinematics`, its path in :func:`clip_from_rotations`,
  both with ``Skeleton.R_world_source``.

Forward kinematics (both BVH and ASF reduce to it)
---------------------------------------------------
Each source joint ``j`` has a rest offset ``o_j`` (its start relative to its parent's start,
in the parent's rest frame) and a local rotation ``L_j`` relative to the rest pose
(identity = rest). With ``W_root = R_world_source @ L_root`` and
``W_j = W_parent @ L_j``::

    p_root = root_position_m                   (world)
    p_j    = p_parent + W_parent @ o_j         (world, metres)
    end_j  = p_j + W_j @ e_j                   (bone end; or the single child's p)

Standard joints
---------------
Anatomical points (``STANDARD_JOINTS``) derived from the source joints by a
:class:`NamingConvention`: a table from standard joint to :class:`PointRef` alternatives
(the start, end or middle of a named source bone, or an extrapolation beyond it). The
readers own their tables (``bvh.CMU_BVH``, ``asf_amc.CMU_ASF``).

T-pose
------
Each :class:`Skeleton` carries a T-pose (``tpose_local_quat_wxyz``): the rest pose with the
upper arm, forearm and hand turned (smallest rotation) to point horizontally sideways along
the body's left/right axis and the thigh and shin turned to point straight down; the spine,
neck, head, clavicles and feet keep their rest pose. The body's left/right axis is the
horizontal part of ``(left_hip - right_hip) + (left_shoulder - right_shoulder)`` in the rest
pose; the rest pose is assumed upright (true for CMU BVH and ASF).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from ..errors import ConfigError, MotionFormatError
from ..kin.so3 import (
    matrix_to_quat_wxyz,
    quat_wxyz_continuous,
    quat_wxyz_slerp,
    quat_wxyz_to_matrix,
    rotation_about_z,
)

__all__ = [
    "STANDARD_JOINTS",
    "STANDARD_PARENTS",
    "STANDARD_INDEX",
    "KEYPOINT_STANDARD_JOINTS",
    "FOOT_JOINTS",
    "R_WORLD_MOCAP",
    "DEFAULT_STANDING_HEIGHT_M",
    "SOLE_OFFSET_M",
    "PointRef",
    "NamingConvention",
    "Skeleton",
    "MotionClip",
    "forward_kinematics",
    "standard_positions",
    "clip_from_rotations",
    "heading_yaw_rad",
]

#: The 22 anatomical points every clip provides (``standard_positions_m``), subject's left/right.
STANDARD_JOINTS: tuple[str, ...] = (
    "pelvis", "spine", "chest", "neck", "head", "head_top",
    "left_shoulder", "left_elbow", "left_wrist", "left_hand",
    "right_shoulder", "right_elbow", "right_wrist", "right_hand",
    "left_hip", "left_knee", "left_ankle", "left_toe",
    "right_hip", "right_knee", "right_ankle", "right_toe",
)

#: Index of each standard joint.
STANDARD_INDEX: dict[str, int] = {name: i for i, name in enumerate(STANDARD_JOINTS)}

#: Standard joint of each of the 14 key-points (thesis Table 6.1; waist = pelvis centre, hips = hip
#: joints), keyed by ``core.keypoints.KEYPOINT_NAMES``: how motion capture becomes key-points.
KEYPOINT_STANDARD_JOINTS: dict[str, str] = {
    "head": "head", "waist": "pelvis",
    "left_shoulder": "left_shoulder", "right_shoulder": "right_shoulder",
    "left_elbow": "left_elbow", "right_elbow": "right_elbow",
    "left_wrist": "left_wrist", "right_wrist": "right_wrist",
    "left_hip": "left_hip", "right_hip": "right_hip",
    "left_knee": "left_knee", "right_knee": "right_knee",
    "left_ankle": "left_ankle", "right_ankle": "right_ankle",
}


def _standard_parents() -> tuple[int, ...]:
    parent_of = {
        "pelvis": None, "spine": "pelvis", "chest": "spine", "neck": "chest", "head": "neck",
        "head_top": "head",
        "left_shoulder": "chest", "left_elbow": "left_shoulder", "left_wrist": "left_elbow",
        "left_hand": "left_wrist",
        "right_shoulder": "chest", "right_elbow": "right_shoulder", "right_wrist": "right_elbow",
        "right_hand": "right_wrist",
        "left_hip": "pelvis", "left_knee": "left_hip", "left_ankle": "left_knee", "left_toe": "left_ankle",
        "right_hip": "pelvis", "right_knee": "right_hip", "right_ankle": "right_knee",
        "right_toe": "right_ankle",
    }
    return tuple(-1 if parent_of[n] is None else STANDARD_INDEX[parent_of[n]] for n in STANDARD_JOINTS)


#: Parent index of each standard joint (-1 for the pelvis).
STANDARD_PARENTS: tuple[int, ...] = _standard_parents()

#: The standard joints that can touch the floor.
FOOT_JOINTS: tuple[str, ...] = ("left_ankle", "left_toe", "right_ankle", "right_toe")

#: Y-up mocap axes -> z-up world axes: ``v_world = R_WORLD_MOCAP @ v_source``.
R_WORLD_MOCAP = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
R_WORLD_MOCAP.setflags(write=False)

#: Standing height a BVH skeleton is scaled to when its file units are unknown (top of skull
#: to the floor in the T-pose).
DEFAULT_STANDING_HEIGHT_M = 1.7

#: Height of the lowest foot joint (ankle or toe-end centre) above the floor where the foot
#: touches it. The CMU toe-end joint sits on top of the toes: standing, it is 3-5 cm above the
#: capture floor (02_04..02_10), but walking takes dip lower, and floor alignment uses the
#: lowest frame, so 2 cm is the compromise. Used by :meth:`MotionClip.floor_aligned` and when
#: scaling a BVH skeleton to its standing height.
SOLE_OFFSET_M = 0.02

_KIND_CODES = {"start": 0, "end": 1, "mid": 2, "extrapolate": 3}


# --------------------------------------------------------------------------------------------
# naming conventions
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PointRef:
    """A point of a source skeleton, named by a source joint (BVH joint / ASF bone).

    ``kind``: ``"start"`` (the joint itself), ``"end"`` (the bone's end: its End Site, its
    single child, or for ASF ``direction * length``), ``"mid"`` (halfway between the two) or
    ``"extrapolate"`` (``p + factor * (p - p_parent)``: continue the parent->joint direction).
    """

    kind: str
    joint: str
    factor: float = 1.0

    def __post_init__(self) -> None:
        if self.kind not in _KIND_CODES:
            raise ValueError(f"PointRef kind must be one of {sorted(_KIND_CODES)}, got {self.kind!r}")

    @classmethod
    def start(cls, joint: str) -> "PointRef":
        return cls("start", joint)

    @classmethod
    def end(cls, joint: str) -> "PointRef":
        return cls("end", joint)

    @classmethod
    def mid(cls, joint: str) -> "PointRef":
        return cls("mid", joint)

    @classmethod
    def extrapolate(cls, joint: str, factor: float) -> "PointRef":
        return cls("extrapolate", joint, float(factor))


@dataclass(frozen=True)
class NamingConvention:
    """How one family of source skeletons maps onto ``STANDARD_JOINTS``.

    ``points[standard_name]`` lists alternatives, best first; the first one whose source
    joint exists (and, for ``end``/``mid``, has a bone end) is used. Names match
    case-insensitively, ignoring a ``namespace:`` prefix.
    """

    name: str
    points: Mapping[str, tuple[PointRef, ...]]

    def __post_init__(self) -> None:
        missing = [n for n in STANDARD_JOINTS if n not in self.points]
        extra = [n for n in self.points if n not in STANDARD_INDEX]
        if missing or extra:
            raise ValueError(f"convention {self.name!r}: missing {missing}, unknown {extra}")


def _normalise_name(name: str) -> str:
    return name.rsplit(":", 1)[-1].strip().lower()


def _resolve(
    convention: NamingConvention, joint_names: Sequence[str], parents: Sequence[int], has_end: Sequence[bool]
) -> tuple[list[tuple[int, int, float]], list[str]]:
    """Resolve a convention: ``(kind_code, joint_index, factor)`` per standard joint, and the
    standard joints that could not be resolved."""
    lookup: dict[str, int] = {}
    for i, n in enumerate(joint_names):
        lookup.setdefault(_normalise_name(n), i)
    resolved: list[tuple[int, int, float]] = []
    missing: list[str] = []
    for std in STANDARD_JOINTS:
        for ref in convention.points[std]:
            j = lookup.get(_normalise_name(ref.joint))
            if j is None:
                continue
            if ref.kind in ("end", "mid") and not has_end[j]:
                continue
            if ref.kind == "extrapolate" and parents[j] < 0:
                continue
            resolved.append((_KIND_CODES[ref.kind], j, ref.factor))
            break
        else:
            missing.append(std)
    return resolved, missing


# --------------------------------------------------------------------------------------------
# skeleton and forward kinematics
# --------------------------------------------------------------------------------------------


def _frozen_array(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=np.float64, copy=True, order="C")
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Skeleton:
    """The rest skeleton of a source file, in metres, plus its standard-joint mapping and T-pose.

    - ``offsets_m`` (J, 3): each joint's start relative to its parent's start, in the parent's
      rest frame (source axes); the root's row is its rest position (used by nothing but the
      rest pose).
    - ``end_offsets_m`` (J, 3): the bone end relative to the joint start in the joint's own
      frame; NaN where ``end_child`` names the end or the bone has no end.
    - ``end_child`` (J,): index of the single child whose start is the bone's end, else -1.
    - ``R_world_source`` (3, 3): source axes -> world axes.
    - ``convention``: the :class:`NamingConvention` used; ``standard_points``: per standard
      joint ``(kind_code, joint_index, factor)``.
    - ``tpose_local_quat_wxyz`` (J, 4): local rotations of the T-pose (module docstring).
    """

    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets_m: np.ndarray
    end_offsets_m: np.ndarray
    end_child: tuple[int, ...]
    R_world_source: np.ndarray
    convention: str
    standard_points: tuple[tuple[int, int, float], ...]
    tpose_local_quat_wxyz: np.ndarray

    def __post_init__(self) -> None:
        for name in ("offsets_m", "end_offsets_m", "R_world_source", "tpose_local_quat_wxyz"):
            object.__setattr__(self, name, _frozen_array(getattr(self, name)))

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def root_index(self) -> int:
        return self.parents.index(-1)

    def scaled(self, factor: float) -> "Skeleton":
        """The same skeleton with every length multiplied by ``factor``."""
        return dataclasses.replace(
            self, offsets_m=self.offsets_m * factor, end_offsets_m=self.end_offsets_m * factor
        )

    def tpose_standard_positions_m(self) -> np.ndarray:
        """(22, 3) standard joints of the T-pose with the root at the world origin."""
        L = quat_wxyz_to_matrix(self.tpose_local_quat_wxyz)[None]
        _, starts, ends = forward_kinematics(self, L, np.zeros((1, 3)))
        return standard_positions(self, starts, ends)[0]

    def standing_height(self) -> float:
        """``head_top`` above the lowest foot joint in the T-pose, in this skeleton's length unit.

        The standing height (skull top to floor) is this plus ``SOLE_OFFSET_M``.
        """
        std = self.tpose_standard_positions_m()
        foot = min(std[STANDARD_INDEX[n], 2] for n in FOOT_JOINTS)
        return float(std[STANDARD_INDEX["head_top"], 2] - foot)


def forward_kinematics(
    skeleton: Skeleton,
    R_local: np.ndarray,
    root_position_m: np.ndarray,
    joint_translation_m: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """World rotations and points of every joint for N frames (module docstring formulae).

    ``R_local`` (N, J, 3, 3) local rotations; ``root_position_m`` (N, 3) world; optional
    ``joint_translation_m`` (N, J, 3) per-frame offsets replacing ``skeleton.offsets_m``
    (source axes, metres; the root's row is ignored). Returns ``W_world_joint`` (N, J, 3, 3),
    ``starts_m`` (N, J, 3) and ``ends_m`` (N, J, 3) (NaN for bones without an end).
    Loops over joints only.
    """
    R_local = np.asarray(R_local, dtype=np.float64)
    n, J = R_local.shape[:2]
    root_position_m = np.asarray(root_position_m, dtype=np.float64).reshape(n, 3)
    W = np.empty((n, J, 3, 3))
    P = np.empty((n, J, 3))
    for j, p in enumerate(skeleton.parents):
        if p < 0:
            W[:, j] = skeleton.R_world_source @ R_local[:, j]
            P[:, j] = root_position_m
            continue
        W[:, j] = W[:, p] @ R_local[:, j]
        if joint_translation_m is None:
            P[:, j] = P[:, p] + W[:, p] @ skeleton.offsets_m[j]
        else:
            P[:, j] = P[:, p] + np.einsum("nab,nb->na", W[:, p], joint_translation_m[:, j])
    E = np.full((n, J, 3), np.nan)
    for j in range(J):
        c = skeleton.end_child[j]
        if c >= 0:
            E[:, j] = P[:, c]
        elif np.all(np.isfinite(skeleton.end_offsets_m[j])):
            E[:, j] = P[:, j] + W[:, j] @ skeleton.end_offsets_m[j]
    return W, P, E


def standard_positions(skeleton: Skeleton, starts_m: np.ndarray, ends_m: np.ndarray) -> np.ndarray:
    """(N, 22, 3) standard joints from the source joints' starts and ends (N, J, 3)."""
    out = np.empty(starts_m.shape[:1] + (len(STANDARD_JOINTS), 3))
    for s, (kind, j, factor) in enumerate(skeleton.standard_points):
        if kind == 0:
            out[:, s] = starts_m[:, j]
        elif kind == 1:
            out[:, s] = ends_m[:, j]
        elif kind == 2:
            out[:, s] = 0.5 * (starts_m[:, j] + ends_m[:, j])
        else:
            p = skeleton.parents[j]
            out[:, s] = starts_m[:, j] + factor * (starts_m[:, j] - starts_m[:, p])
    return out


def heading_yaw_rad(standard_positions_m: np.ndarray) -> np.ndarray:
    """Facing direction (yaw about world +z, radians, 0 = facing +x) of standard poses (..., 22, 3).

    The body's left axis is the horizontal part of ``(left_hip - right_hip) +
    (left_shoulder - right_shoulder)``; forward is ``left x up``.
    """
    s = np.asarray(standard_positions_m)
    i = STANDARD_INDEX
    left = (s[..., i["left_hip"], :] - s[..., i["right_hip"], :]) + (
        s[..., i["left_shoulder"], :] - s[..., i["right_shoulder"], :]
    )
    forward_x, forward_y = left[..., 1], -left[..., 0]  # cross(left, z), horizontal
    return np.arctan2(forward_y, forward_x)


# --------------------------------------------------------------------------------------------
# the clip
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class MotionClip:
    """A motion-capture take: source joint angles plus world positions of source and standard joints.

    - ``fps``: frames per second; frame ``k`` is at ``k / fps`` seconds.
    - ``joint_names`` / ``parents``: the source file's joints (BVH joints, or ASF ``root`` and
      bones), parents before children, -1 for the root.
    - ``local_quat_wxyz`` (N, J, 4): each joint's rotation relative to its parent, relative to
      the rest pose (identity = rest), in source axes; signs continuous over time. For ASF
      bones this is ``C @ M(dof) @ C^-1`` (the rotation in the rest-aligned frame). The root's
      rotation is relative to the source axes; its world rotation is
      ``R_WORLD_MOCAP @ R(local_quat_wxyz[:, root])``.
    - ``root_position_m`` (N, 3), ``positions_m`` (N, J, 3), ``standard_positions_m``
      (N, 22, 3): world (z up), metres. ``positions_m`` are joint starts (BVH joint
      positions, ASF bone starts).

    Beyond the contract: ``skeleton`` (rest skeleton, mapping and T-pose; needed by
    :meth:`with_tpose_hold` and for exact forward kinematics in :meth:`resample`),
    ``joint_translation_m`` (N, J, 3; only for BVH files with position channels below the
    root: per-frame offsets in source axes, metres) and ``warnings`` (e.g. a truncated file
    that was accepted). Arrays are read-only.
    """

    name: str
    fps: float
    joint_names: tuple[str, ...]
    parents: tuple[int, ...]
    local_quat_wxyz: np.ndarray
    root_position_m: np.ndarray
    positions_m: np.ndarray
    standard_positions_m: np.ndarray
    skeleton: Skeleton | None = field(default=None, repr=False)
    joint_translation_m: np.ndarray | None = field(default=None, repr=False)
    warnings: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        where = f"motion clip {self.name!r}"
        object.__setattr__(self, "joint_names", tuple(self.joint_names))
        object.__setattr__(self, "parents", tuple(int(p) for p in self.parents))
        object.__setattr__(self, "warnings", tuple(self.warnings))
        fps = float(self.fps)
        if not math.isfinite(fps) or fps <= 0:
            raise MotionFormatError(f"{where}: fps must be a positive number, got {self.fps!r}")
        object.__setattr__(self, "fps", fps)
        J = len(self.joint_names)
        if len(self.parents) != J:
            raise MotionFormatError(f"{where}: {J} joint names but {len(self.parents)} parents")
        if self.parents.count(-1) != 1 or any(not (-1 <= p < j) for j, p in enumerate(self.parents)):
            raise MotionFormatError(
                f"{where}: parents {self.parents} must list exactly one root (-1) and every parent "
                "before its children"
            )
        fields = ["local_quat_wxyz", "root_position_m", "positions_m", "standard_positions_m"]
        if self.joint_translation_m is not None:
            fields.append("joint_translation_m")
        for name in fields:
            object.__setattr__(self, name, _frozen_array(getattr(self, name)))
        n = self.local_quat_wxyz.shape[0] if self.local_quat_wxyz.ndim else 0
        expected = {
            "local_quat_wxyz": (n, J, 4),
            "root_position_m": (n, 3),
            "positions_m": (n, J, 3),
            "standard_positions_m": (n, len(STANDARD_JOINTS), 3),
            "joint_translation_m": (n, J, 3),
        }
        for name in fields:
            arr = getattr(self, name)
            if arr.shape != expected[name]:
                raise MotionFormatError(f"{where}: {name} has shape {arr.shape}, expected {expected[name]}")
            if not np.all(np.isfinite(arr)):
                raise MotionFormatError(f"{where}: {name} holds NaN or infinite values")
        if n < 1:
            raise MotionFormatError(f"{where}: a motion clip needs at least one frame")
        if self.skeleton is not None and (
            self.skeleton.joint_names != self.joint_names or self.skeleton.parents != self.parents
        ):
            raise MotionFormatError(f"{where}: the skeleton's joints differ from the clip's joints")

    # -- basic properties ------------------------------------------------------------------

    @property
    def n_frames(self) -> int:
        """Number of frames N."""
        return int(self.local_quat_wxyz.shape[0])

    @property
    def duration_s(self) -> float:
        """Time from the first to the last frame, seconds."""
        return (self.n_frames - 1) / self.fps

    def joint_index(self, name: str) -> int:
        """Index of a source joint; :class:`ConfigError` listing the valid names otherwise."""
        try:
            return self.joint_names.index(name)
        except ValueError:
            raise ConfigError(
                f"clip {self.name!r} has no joint {name!r}; its joints are {list(self.joint_names)}"
            ) from None

    # -- derived clips ---------------------------------------------------------------------

    def _rebuilt(
        self,
        quat_wxyz: np.ndarray,
        root_position_m: np.ndarray,
        joint_translation_m: np.ndarray | None,
        *,
        fps: float | None = None,
        positions_m: np.ndarray | None = None,
        standard_positions_m: np.ndarray | None = None,
    ) -> "MotionClip":
        """A clip with new rotations/root path; positions by FK unless given."""
        if positions_m is None or standard_positions_m is None:
            assert self.skeleton is not None
            _, starts, ends = forward_kinematics(
                self.skeleton, quat_wxyz_to_matrix(quat_wxyz), root_position_m, joint_translation_m
            )
            positions_m, standard_positions_m = starts, standard_positions(self.skeleton, starts, ends)
        return dataclasses.replace(
            self,
            fps=self.fps if fps is None else fps,
            local_quat_wxyz=quat_wxyz_continuous(quat_wxyz, axis=0),
            root_position_m=root_position_m,
            positions_m=positions_m,
            standard_positions_m=standard_positions_m,
            joint_translation_m=joint_translation_m,
        )

    def resample(self, fps: float) -> "MotionClip":
        """The clip at ``fps`` frames per second, over the same time span (0 .. duration_s).

        Rotations are slerped, the root position (and any per-frame offsets) interpolated
        linearly; joint positions then follow by forward kinematics, so bone lengths stay
        exact (linear interpolation of positions when the clip has no skeleton).
        """
        fps_new = float(fps)
        if not math.isfinite(fps_new) or fps_new <= 0:
            raise ConfigError(f"resample: fps must be a positive number, got {fps!r}")
        n = self.n_frames
        if n == 1:
            return dataclasses.replace(self, fps=fps_new)
        m = int(math.floor(self.duration_s * fps_new + 1e-9)) + 1
        u = np.arange(m) * (self.fps / fps_new)
        i0 = np.clip(np.floor(u).astype(int), 0, n - 2)
        a = u - i0

        def lerp(x: np.ndarray) -> np.ndarray:
            w = a.reshape((m,) + (1,) * (x.ndim - 1))
            return (1.0 - w) * x[i0] + w * x[i0 + 1]

        quat = quat_wxyz_slerp(self.local_quat_wxyz[i0], self.local_quat_wxyz[i0 + 1], a[:, None])
        root = lerp(self.root_position_m)
        trans = None if self.joint_translation_m is None else lerp(self.joint_translation_m)
        if self.skeleton is not None:
            return self._rebuilt(quat, root, trans, fps=fps_new)
        return self._rebuilt(
            quat, root, trans, fps=fps_new, positions_m=lerp(self.positions_m),
            standard_positions_m=lerp(self.standard_positions_m),
        )

    def slice(self, start: int, stop: int) -> "MotionClip":
        """Frames ``start .. stop-1`` (Python slice rules, negative indices allowed); never empty."""
        frames = range(self.n_frames)[start:stop]
        if len(frames) == 0:
            raise ConfigError(
                f"slice({start}, {stop}) of clip {self.name!r} is empty; it has frames 0..{self.n_frames - 1}"
            )
        s = slice(frames.start, frames.stop)
        return dataclasses.replace(
            self,
            local_quat_wxyz=self.local_quat_wxyz[s],
            root_position_m=self.root_position_m[s],
            positions_m=self.positions_m[s],
            standard_positions_m=self.standard_positions_m[s],
            joint_translation_m=None if self.joint_translation_m is None else self.joint_translation_m[s],
        )

    def with_tpose_hold(self, hold_s: float = 1.0, blend_s: float = 0.5) -> "MotionClip":
        """Prepend ``hold_s`` seconds of a still T-pose, then ``blend_s`` seconds blending into frame 0.

        The T-pose (:class:`Skeleton`, module docstring) stands at frame 0's root x, y and
        heading (:func:`heading_yaw_rad`), its lowest foot joint at the height of frame 0's
        lowest foot joint (on the floor when frame 0 stands on it). The blend slerps the local
        rotations and interpolates the root position with a smoothstep weight (zero velocity
        at both ends), then runs forward kinematics. The result has
        ``round(hold_s * fps) + round(blend_s * fps) + N`` frames; the original frames follow
        unchanged.
        """
        if self.skeleton is None:
            raise ConfigError(
                f"clip {self.name!r} has no skeleton, so no T-pose can be built; load it with load_motion()"
            )
        if not (math.isfinite(hold_s) and math.isfinite(blend_s)) or hold_s < 0 or blend_s < 0:
            raise ConfigError(f"with_tpose_hold: hold_s and blend_s must be >= 0 seconds, got {hold_s}, {blend_s}")
        n_hold, n_blend = int(round(hold_s * self.fps)), int(round(blend_s * self.fps))
        if n_hold + n_blend == 0:
            return self
        sk = self.skeleton
        r = sk.root_index
        L_t = quat_wxyz_to_matrix(sk.tpose_local_quat_wxyz)
        yaw_t = float(heading_yaw_rad(sk.tpose_standard_positions_m()))
        yaw_0 = float(heading_yaw_rad(self.standard_positions_m[0]))
        R_ws = sk.R_world_source
        L_t[r] = R_ws.T @ rotation_about_z(yaw_0 - yaw_t) @ R_ws @ L_t[r]
        _, starts, ends = forward_kinematics(sk, L_t[None], np.zeros((1, 3)))
        std_t = standard_positions(sk, starts, ends)[0]
        foot = [STANDARD_INDEX[nm] for nm in FOOT_JOINTS]
        root_0 = self.root_position_m[0]
        root_t = np.array([root_0[0], root_0[1], self.standard_positions_m[0, foot, 2].min() - std_t[foot, 2].min()])
        q_t = matrix_to_quat_wxyz(L_t)

        k = np.arange(1, n_blend + 1) / (n_blend + 1)
        w = np.concatenate([np.zeros(n_hold), k * k * (3.0 - 2.0 * k)])  # smoothstep
        quat_pre = quat_wxyz_slerp(q_t[None], self.local_quat_wxyz[:1], w[:, None])
        root_pre = (1.0 - w)[:, None] * root_t + w[:, None] * root_0
        trans_pre = None
        if self.joint_translation_m is not None:
            trans_pre = (1.0 - w)[:, None, None] * sk.offsets_m + w[:, None, None] * self.joint_translation_m[:1]
        _, starts, ends = forward_kinematics(sk, quat_wxyz_to_matrix(quat_pre), root_pre, trans_pre)
        std_pre = standard_positions(sk, starts, ends)
        return self._rebuilt(
            np.concatenate([quat_pre, self.local_quat_wxyz]),
            np.concatenate([root_pre, self.root_position_m]),
            None if trans_pre is None else np.concatenate([trans_pre, self.joint_translation_m]),
            positions_m=np.concatenate([starts, self.positions_m]),
            standard_positions_m=np.concatenate([std_pre, self.standard_positions_m]),
        )

    def floor_aligned(self, sole_offset_m: float = SOLE_OFFSET_M) -> "MotionClip":
        """The clip moved vertically so its lowest foot joint over the whole clip is at ``sole_offset_m``.

        Foot joints are the standard ankles and toe ends. Joint centres sit above the sole, so
        with the default ``SOLE_OFFSET_M`` (2 cm) the sole of the lowest foot touches z = 0;
        pass 0 to put the joint itself on the floor. Only a vertical translation: x, y and all
        rotations are unchanged.
        """
        foot = [STANDARD_INDEX[nm] for nm in FOOT_JOINTS]
        dz = float(sole_offset_m) - float(self.standard_positions_m[:, foot, 2].min())
        shift = np.array([0.0, 0.0, dz])
        return dataclasses.replace(
            self,
            root_position_m=self.root_position_m + shift,
            positions_m=self.positions_m + shift,
            standard_positions_m=self.standard_positions_m + shift,
        )


def clip_from_rotations(
    *,
    name: str,
    fps: float,
    skeleton: Skeleton,
    R_local: np.ndarray,
    root_position_source_m: np.ndarray,
    joint_translation_m: np.ndarray | None = None,
    warnings: Sequence[str] = (),
) -> MotionClip:
    """Build a clip by FK from local rotations (N, J, 3, 3) and the root path (N, 3) in source
    axes, metres (converted to the world with ``skeleton.R_world_source``)."""
    root_position_m = np.asarray(root_position_source_m, dtype=np.float64) @ skeleton.R_world_source.T
    _, starts, ends = forward_kinematics(skeleton, R_local, root_position_m, joint_translation_m)
    quat = quat_wxyz_continuous(matrix_to_quat_wxyz(R_local), axis=0)
    return MotionClip(
        name=name,
        fps=fps,
        joint_names=skeleton.joint_names,
        parents=skeleton.parents,
        local_quat_wxyz=quat,
        root_position_m=root_position_m,
        positions_m=starts,
        standard_positions_m=standard_positions(skeleton, starts, ends),
        skeleton=skeleton,
        joint_translation_m=joint_translation_m,
        warnings=tuple(warnings),
    )
