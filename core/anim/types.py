"""Value types shared by the core animation code and the Blender bake (the contract between them).

Spaces and conventions (Blender's, so the Blender side copies arrays without converting):

- *Armature space*: the armature object's local frame, z up, metres; a character faces -y.
- A bone's *rest matrix* is ``Bone.matrix_local``: a 4x4 whose columns are the bone's x, y, z
  axes in armature space (y runs head -> tail) and whose translation is the head.
- A bone's *pose matrix* is ``PoseBone.matrix``: the same, posed, in armature space.
- A bone's *basis* is ``PoseBone.matrix_basis``: the channels a bake writes
  (``location``, ``rotation_quaternion``), relative to the rest pose, in the bone's own rest
  frame. With ``L = inv(rest[parent]) @ rest[b]`` (``L = rest[b]`` for a root):
  ``pose[b] = pose[parent] @ L @ basis[b]`` (``pose[b] = rest[b] @ basis[b]`` for a root).
- Quaternions are (w, x, y, z).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError

__all__ = ["Skeleton", "BoneAnimation", "FCurveData"]


@dataclass(frozen=True, eq=False)
class Skeleton:
    """An armature's rest pose.

    names: (B,) bone names; parents: (B,) int index of each bone's parent, -1 for roots, every
    parent before its children; rest_matrix: (B, 4, 4) armature-space rest matrices (see module
    notes; rotation part orthonormal, right-handed); length_m: (B,) head-to-tail lengths (> 0).
    """

    names: tuple[str, ...]
    parents: np.ndarray
    rest_matrix: np.ndarray
    length_m: np.ndarray

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        object.__setattr__(self, "names", names)
        b = len(names)
        par = np.asarray(self.parents, dtype=np.int64).reshape(-1)
        rest = np.asarray(self.rest_matrix, dtype=np.float64)
        length = np.asarray(self.length_m, dtype=np.float64).reshape(-1)
        if b == 0:
            raise ConfigError("a skeleton needs at least one bone")
        if len(set(names)) != b:
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ConfigError(f"bone names must be unique; repeated: {', '.join(dup)}")
        if par.shape != (b,) or rest.shape != (b, 4, 4) or length.shape != (b,):
            raise ConfigError(f"skeleton arrays must be (B,), (B, 4, 4), (B,) for B = {b} bones; got "
                              f"{par.shape}, {rest.shape}, {length.shape}")
        if np.any((par >= np.arange(b)) | (par < -1)):
            raise ConfigError("skeleton bones must be ordered parents before children (parent index < bone index)")
        if not (np.all(np.isfinite(rest)) and np.all(np.isfinite(length))) or np.any(length <= 0):
            raise ConfigError("skeleton rest matrices and lengths must be finite, lengths positive")
        R = rest[:, :3, :3]
        if np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max() > 1e-5 or np.any(np.linalg.det(R) < 0):
            raise ConfigError("skeleton rest matrices must be rotations (orthonormal, right-handed) plus a head "
                              "position; scaled or sheared armatures are not supported: apply the scale first")
        for name, arr in (("parents", par), ("rest_matrix", rest), ("length_m", length)):
            arr = np.array(arr)
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise ConfigError(f"no bone named {name!r}; the skeleton has: {', '.join(self.names)}") from None

    @property
    def heads_m(self) -> np.ndarray:
        """(B, 3) rest head positions, armature space."""
        return self.rest_matrix[:, :3, 3].copy()

    @property
    def tails_m(self) -> np.ndarray:
        """(B, 3) rest tail positions (head + length along the bone's y axis)."""
        return self.rest_matrix[:, :3, 3] + self.rest_matrix[:, :3, 1] * self.length_m[:, None]


@dataclass(frozen=True, eq=False)
class BoneAnimation:
    """Per-frame pose-bone channels of one skeleton: what a bake writes.

    skeleton: the armature it animates; fps: frames per second of the samples (> 0);
    quat_wxyz: (N, B, 4) ``rotation_quaternion`` (basis) of each bone, unit, consecutive frames
    on the same hemisphere; location_m: (N, B, 3) ``location`` (basis; usually zero except the
    root); animated: (B,) bool, bones that get curves; valid: (N,) bool, frames that hold a
    pose (invalid frames get no keys); object_matrix: (N, 4, 4) world-from-armature matrices
    when root motion goes on the object, else None.
    """

    skeleton: Skeleton
    fps: float
    quat_wxyz: np.ndarray
    location_m: np.ndarray
    animated: np.ndarray
    valid: np.ndarray
    object_matrix: np.ndarray | None = None

    def __post_init__(self) -> None:
        b = len(self.skeleton)
        q = np.asarray(self.quat_wxyz, dtype=np.float64)
        loc = np.asarray(self.location_m, dtype=np.float64)
        n = q.shape[0] if q.ndim == 3 else -1
        anim = np.asarray(self.animated, dtype=bool).reshape(-1)
        valid = np.asarray(self.valid, dtype=bool).reshape(-1)
        if q.shape != (n, b, 4) or loc.shape != (n, b, 3) or anim.shape != (b,) or valid.shape != (n,):
            raise ConfigError(f"bone animation arrays must be (N, B, 4), (N, B, 3), (B,), (N,) for B = {b}; got "
                              f"{q.shape}, {loc.shape}, {anim.shape}, {valid.shape}")
        fps = float(self.fps)
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"fps must be positive, got {self.fps!r}")
        if not (np.all(np.isfinite(q[valid])) and np.all(np.isfinite(loc[valid]))):
            raise ConfigError("bone animation holds NaN or infinite values in frames marked valid")
        om = None
        if self.object_matrix is not None:
            om = np.asarray(self.object_matrix, dtype=np.float64)
            if om.shape != (n, 4, 4) or not np.all(np.isfinite(om[valid])):
                raise ConfigError(f"object_matrix must be finite (N, 4, 4) = ({n}, 4, 4); got {om.shape}")
        object.__setattr__(self, "fps", fps)
        for name, arr in (("quat_wxyz", q), ("location_m", loc), ("animated", anim), ("valid", valid),
                          ("object_matrix", om)):
            if arr is not None:
                arr = np.array(arr)
                arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return self.quat_wxyz.shape[0]


@dataclass(frozen=True, eq=False)
class FCurveData:
    """One F-curve ready for ``keyframe_points.add(n)`` + ``foreach_set("co", co.ravel())``.

    data_path: e.g. ``'pose.bones["thigh.L"].rotation_quaternion'`` or ``'location'`` (object);
    index: array index; group: action group name (the bone, or 'Object Transforms');
    co: (n, 2) float (frame, value), frames strictly increasing.
    """

    data_path: str
    index: int
    group: str
    co: np.ndarray

    def __post_init__(self) -> None:
        co = np.ascontiguousarray(self.co, dtype=np.float64)
        if co.ndim != 2 or co.shape[1] != 2 or not np.all(np.isfinite(co)):
            raise ConfigError(f"F-curve {self.data_path}[{self.index}]: keys must be finite (n, 2); got {co.shape}")
        if co.shape[0] > 1 and np.any(np.diff(co[:, 0]) <= 0):
            raise ConfigError(f"F-curve {self.data_path}[{self.index}]: frames must increase")
        co.flags.writeable = False
        object.__setattr__(self, "co", co)
