"""The one module that owns coordinate conventions.

- OpenCV camera frame (``cam``): x right, y down, z forward (the depth readers, key-points).
- Blender camera frame (``bcam``): x right, y up, looking down -z.
- World frame (``world``): Blender's, z up, metres.

Transforms are 4x4 float64 matrices named ``T_<to>_<from>``: ``p_world = T_world_cam @ p_cam``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["T_BCAM_CAM", "T_CAM_BCAM", "default_T_world_cam", "transform_points", "look_at_T_world_cam",
           "T_world_cam_from_floor"]

#: OpenCV camera -> Blender camera: flip y and z.
T_BCAM_CAM = np.diag([1.0, -1.0, -1.0, 1.0])
T_CAM_BCAM = T_BCAM_CAM.copy()


def transform_points(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply 4x4 ``T`` to points (..., 3); returns the same shape and dtype."""
    p = np.asarray(points)
    out = p @ T[:3, :3].T.astype(p.dtype, copy=False) + T[:3, 3].astype(p.dtype, copy=False)
    return out


def look_at_T_world_cam(eye_world: np.ndarray, target_world: np.ndarray, up_world=(0.0, 0.0, 1.0)) -> np.ndarray:
    """Pose of an OpenCV camera at ``eye_world`` looking at ``target_world`` (z up world)."""
    eye = np.asarray(eye_world, dtype=np.float64)
    z = np.asarray(target_world, dtype=np.float64) - eye
    n = np.linalg.norm(z)
    if n < 1e-9:
        raise ValueError("camera eye and target coincide")
    z /= n
    up = np.asarray(up_world, dtype=np.float64)
    x = np.cross(z, up)
    if np.linalg.norm(x) < 1e-9:  # looking straight up/down
        x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, eye
    return T


def default_T_world_cam(height_m: float = 1.0) -> np.ndarray:
    """Pose given to an imported camera whose extrinsics are unknown: at (0, 0, height_m),
    looking along world +Y with its image 'down' along world -Z."""
    T = np.eye(4)
    T[:3, 0] = (1.0, 0.0, 0.0)   # camera x (right)   -> world +X
    T[:3, 1] = (0.0, 0.0, -1.0)  # camera y (down)    -> world -Z
    T[:3, 2] = (0.0, 1.0, 0.0)   # camera z (forward) -> world +Y
    T[2, 3] = height_m
    return T


def T_world_cam_from_floor(up_cam: np.ndarray, offset_m: float) -> np.ndarray:
    """Camera pose in the world from a floor plane seen by the camera.

    up_cam: (3,) the floor's up vector in the OpenCV camera frame; offset_m: the camera's height
    above the floor (the plane is ``p . up_cam + offset_m = 0``). The world has z = up, the floor at
    z = 0, the camera above the origin and its viewing direction, levelled, along +y (as
    :func:`default_T_world_cam`, which is this for a level camera)."""
    up = np.asarray(up_cam, dtype=np.float64).reshape(3)
    n = np.linalg.norm(up)
    if not (np.isfinite(n) and n > 1e-9 and np.isfinite(offset_m)):
        raise ValueError("floor up vector and offset must be finite and non-zero")
    up = up / n
    fwd = np.array([0.0, 0.0, 1.0]) - up[2] * up  # camera z, levelled
    if np.linalg.norm(fwd) < 1e-6:  # looking straight down: keep the image's up as forward
        fwd = np.array([0.0, -1.0, 0.0]) - up[1] * up
    fwd /= np.linalg.norm(fwd)
    T = np.eye(4)
    T[0, :3] = np.cross(fwd, up)  # world x in camera coordinates
    T[1, :3] = fwd
    T[2, :3] = up
    T[2, 3] = float(offset_m)
    return T
