"""A :class:`BoneAnimation` as F-curve key arrays (:class:`FCurveData`), ready for a bulk write
(``keyframe_points.add(n)`` + ``foreach_set('co', ...)``) on the Blender side.

Frame of sample ``i``: ``frame_start + i * scene_fps / anim.fps``; when the scene's frame rate
differs from the animation's, the animation is first resampled to ``scene_fps``
(:func:`.cleanup.resample`), so keys land on whole frames ``frame_start + i``. Invalid frames get no
keys. Quaternion signs are made continuous over the keyed frames (so Blender's interpolation takes
the short way); a channel that does not change over the clip (within 1e-9) is written as one key.
"""
from __future__ import annotations

import numpy as np

from ..errors import ConfigError
from .types import BoneAnimation, FCurveData

__all__ = ["fcurve_data", "OBJECT_GROUP", "CONSTANT_TOLERANCE"]

OBJECT_GROUP = "Object Transforms"
CONSTANT_TOLERANCE = 1e-9


def _continuous(q: np.ndarray) -> np.ndarray:
    """Sign-continuous quaternions over axis 0 (the keyed frames), first sample w >= 0."""
    q = q.copy()
    first = np.where(q[:1, ..., :1] < 0, -1.0, 1.0)
    q[:1] *= first
    if len(q) > 1:
        dots = np.sum(q[1:] * q[:-1], axis=-1)
        q[1:] *= np.cumprod(np.where(dots < 0, -1.0, 1.0), axis=0)[..., None]
    return q


def _curves(frames: np.ndarray, values: np.ndarray, path: str, group: str, out: list[FCurveData]) -> None:
    """Append one FCurveData per column of ``values`` (n, k)."""
    for k in range(values.shape[1]):
        v = values[:, k]
        if v.max() - v.min() <= CONSTANT_TOLERANCE:
            co = np.array([[frames[0], v[0]]])
        else:
            co = np.column_stack([frames, v])
        out.append(FCurveData(path, k, group, co))


def fcurve_data(anim: BoneAnimation, frame_start: int = 1, scene_fps: float | None = None, *,
                all_locations: bool = False) -> list[FCurveData]:
    """F-curves of ``anim``: for every animated bone ``pose.bones["NAME"].rotation_quaternion`` (4
    curves) and, for bones whose ``location`` is not zero in every valid frame (or all animated bones
    with ``all_locations``), ``pose.bones["NAME"].location`` (3); group = bone name. With an
    ``object_matrix``, the object's ``location`` / ``rotation_quaternion`` (group 'Object Transforms').

    frame_start: scene frame of the first sample; scene_fps: the scene's frame rate (None = the
    animation's; otherwise the animation is resampled to it first).
    """
    if not isinstance(anim, BoneAnimation):
        raise ConfigError(f"fcurve_data needs a BoneAnimation, got {type(anim).__name__}")
    if isinstance(frame_start, bool) or not isinstance(frame_start, (int, np.integer)):
        raise ConfigError(f"frame_start must be a whole frame number, got {frame_start!r}")
    if scene_fps is not None:
        fps = float(scene_fps)
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"scene_fps must be positive, got {scene_fps!r}")
        if abs(fps - anim.fps) > 1e-9 * fps:
            from .cleanup import resample
            anim = resample(anim, fps)
    valid = anim.valid
    if not valid.any():
        raise ConfigError("the animation has no valid frame: nothing to bake")
    idx = np.flatnonzero(valid)
    frames = float(frame_start) + idx.astype(np.float64)
    out: list[FCurveData] = []
    if anim.object_matrix is not None:
        from ..kin.so3 import matrix_to_quat_wxyz
        om = anim.object_matrix[idx]
        _curves(frames, om[:, :3, 3], "location", OBJECT_GROUP, out)
        _curves(frames, _continuous(matrix_to_quat_wxyz(om[:, :3, :3])), "rotation_quaternion", OBJECT_GROUP, out)
    names = anim.skeleton.names
    q = _continuous(anim.quat_wxyz[idx])
    loc = anim.location_m[idx]
    moves = np.any(np.abs(loc) > CONSTANT_TOLERANCE, axis=(0, 2))
    for b in np.flatnonzero(anim.animated):
        name = names[b]
        base = f'pose.bones["{_escape(name)}"]'
        if all_locations or moves[b]:
            _curves(frames, loc[:, b], base + ".location", name, out)
        _curves(frames, q[:, b], base + ".rotation_quaternion", name, out)
    return out


def _escape(name: str) -> str:
    """A bone name inside a data path's double quotes (Blender escapes backslash and quote)."""
    return name.replace("\\", "\\\\").replace('"', '\\"')
