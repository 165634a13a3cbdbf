"""Mesh files of robot models (STL, OBJ, DAE, PLY through trimesh), loaded once per path.

COLLADA files are brought to metres and z up (their ``<unit>`` and ``<up_axis>``), as assimp and
rviz read them; trimesh itself leaves both to the caller.

Arrays come back read-only and are cached per absolute path, so a model whose links share a
mesh file (or a test that loads the same robot twice) reads it once.
"""
from __future__ import annotations

import os
from functools import lru_cache

import numpy as np

from ..errors import RobotModelError

__all__ = ["MESH_SUFFIXES", "load_mesh_arrays", "convex_hull_arrays"]

MESH_SUFFIXES = (".stl", ".obj", ".dae", ".ply", ".off", ".glb", ".gltf")


@lru_cache(maxsize=1024)
def _load(path: str) -> tuple[np.ndarray, np.ndarray]:
    import trimesh
    if not os.path.isfile(path):
        raise RobotModelError(f"mesh file {path} does not exist")
    if os.path.splitext(path)[1].lower() not in MESH_SUFFIXES:
        raise RobotModelError(f"mesh file {path}: unsupported format; use one of {', '.join(MESH_SUFFIXES)}")
    try:
        m = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # trimesh raises many kinds (missing optional readers, parse errors)
        hint = " (DAE files need the optional 'pycollada' package; or convert the mesh to STL/OBJ)" \
            if path.lower().endswith(".dae") else ""
        raise RobotModelError(f"cannot read mesh file {path}: {exc}{hint}") from exc
    v = np.asarray(getattr(m, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if path.lower().endswith(".dae"):
        v = _collada_to_z_up_metres(path, v)
    f = np.asarray(getattr(m, "faces", np.zeros((0, 3))), dtype=np.int64)
    if len(v) < 4 or len(f) < 1 or not np.all(np.isfinite(v)):
        raise RobotModelError(f"mesh file {path} holds no usable triangles ({len(v)} vertices, {len(f)} faces)")
    v.setflags(write=False)
    f.setflags(write=False)
    return v, f


_UP = {"X_UP": np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]),
       "Y_UP": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])}


def _collada_to_z_up_metres(path: str, v: np.ndarray) -> np.ndarray:
    """A COLLADA file's vertices in metres with z up, as robot tools read them (assimp, rviz):
    the ``<unit meter=...>`` scale and the ``<up_axis>`` turned to Z_UP (trimesh applies neither)."""
    import re
    with open(path, "rb") as f:
        head = f.read(16384).decode("utf-8", "replace")
    up = re.search(r"<up_axis>\s*([XYZ]_UP)\s*</up_axis>", head)
    unit = re.search(r"<unit[^>]*\bmeter\s*=\s*\"([0-9.eE+-]+)\"", head)
    if unit is not None:
        scale = float(unit.group(1))
        if np.isfinite(scale) and scale > 0 and scale != 1.0:
            v = v * scale
    if up is not None and up.group(1) in _UP:
        v = v @ _UP[up.group(1)].T
    return v


def load_mesh_arrays(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3) float64 in the file's units, faces (F, 3) int64) of a mesh file, unscaled."""
    return _load(os.path.abspath(path))


@lru_cache(maxsize=1024)
def _hull(path: str, scale: tuple[float, float, float]) -> tuple[np.ndarray, np.ndarray]:
    import trimesh
    v, f = _load(path)
    try:
        h = trimesh.Trimesh(v * np.asarray(scale), f, process=False).convex_hull
    except Exception as exc:  # qhull fails on flat or degenerate meshes
        raise RobotModelError(f"cannot build the convex hull of mesh {path}: {exc}") from exc
    hv = np.asarray(h.vertices, dtype=np.float64)
    hf = np.asarray(h.faces, dtype=np.int64)
    hv.setflags(write=False)
    hf.setflags(write=False)
    return hv, hf


def convex_hull_arrays(path: str, scale=(1.0, 1.0, 1.0)) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull (vertices (H, 3), faces (G, 3)) of a mesh file after scaling."""
    return _hull(os.path.abspath(path), tuple(float(s) for s in scale))
