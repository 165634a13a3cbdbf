"""MJCF (MuJoCo XML) -> :class:`RobotModel`, through MuJoCo's own compiler.

The file goes to ``mujoco.MjSpec.from_file`` and ``spec.compile()``, so everything MuJoCo
accepts is read exactly as MuJoCo reads it: ``<include>``, ``<default>`` classes and
``childclass``, ``<compiler angle= meshdir= assetdir= eulerseq= autolimits=>``, ``<frame>``,
every orientation form, ``fromto``. The compiled model (radians, positions relative to the
parent body, limits resolved) is then turned into links and joints:

- One body becomes one link. A body with several joints becomes a chain: virtual links
  ``body/joint`` sit between its joints (no geometry, merged with the body for adjacency).
  A hinge rotates about its anchor (``jnt_pos``) in the body frame, as in ``mj_kinematics``;
  a joint ``ref`` is kept, so ``q`` is MuJoCo's ``qpos``.
- ``hinge`` -> revolute (continuous when unlimited), ``slide`` -> prismatic, ``ball`` -> three
  hinges about the body's x, y and z axes at the anchor (``<joint>_x``, ``_y``, ``_z``,
  each within the ball's range), ``free`` -> the floating base (the top body only).
- Several top-level bodies: the robot is the tree with a free joint (the largest such tree if
  several), else the largest tree; the others are ignored and named in ``model.notices``.
- Geoms are collision geometry when ``contype`` or ``conaffinity`` is non-zero and visual
  geometry when their ``group`` is 0-2 (the groups MuJoCo shows). Mesh geoms keep their file
  (scaled) with the pose MuJoCo's re-centring of the mesh implies. Ellipsoids become capsules
  along their longest axis. Planes, height fields and SDFs are ignored.
- Mesh files that do not exist: their geoms are dropped, the link keeps its primitive geoms,
  and ``model.notices`` names the files (:func:`load_mjcf` with ``missing_meshes="error"``
  raises instead).
- MJCF has no joint velocity limit; a ``<custom><numeric name="velocity_limit:JOINT"
  data="v"/>`` element (rad/s or m/s) gives one (our rigs use it), otherwise it is inf. The
  effort limit is the joint's ``actuatorfrcrange``.

MuJoCo (the ``mujoco`` package) must be importable; it is bundled with the extension on
Linux, Windows and macOS arm64 (MuJoCo publishes no macOS Intel wheels).
"""
from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from ..errors import RobotModelError
from ..kin.so3 import quat_wxyz_to_matrix
from .meshes import load_mesh_arrays
from .model import Geometry, Joint, Link, RobotModel, read_xml_root, rotation_about_axis

__all__ = ["load_mjcf", "mujoco_module"]

# mjtJoint and mjtGeom values (stable across MuJoCo 2.x-4.x)
_FREE, _BALL, _SLIDE, _HINGE = 0, 1, 2, 3
_PLANE, _HFIELD, _SPHERE, _CAPSULE, _ELLIPSOID, _CYLINDER, _BOX, _MESH = range(8)


def mujoco_module():
    """The ``mujoco`` module, or a RobotModelError that says how to get it."""
    try:
        import mujoco
    except ImportError:
        raise RobotModelError(
            "reading MJCF needs MuJoCo's compiler (the 'mujoco' Python package), which is not installed "
            "here; run: pip install mujoco (MuJoCo has no macOS Intel wheels: there, use the robot's URDF)"
        ) from None
    return mujoco


def _T(pos, quat_wxyz=None) -> np.ndarray:
    T = np.eye(4)
    if quat_wxyz is not None:
        T[:3, :3] = quat_wxyz_to_matrix(quat_wxyz)
    T[:3, 3] = pos
    return T


def _mesh_file(spec, mesh, model_dir: Path) -> Path:
    """Where MuJoCo looks for a mesh asset's file (meshdir, else assetdir, relative to the model)."""
    f = Path(mesh.file)
    if f.is_absolute():
        return f
    base = spec.meshdir or getattr(spec, "assetdir", "") or ""
    return (model_dir / base / f) if not Path(base).is_absolute() else Path(base) / f


def _readable(path: Path) -> bool:
    try:
        load_mesh_arrays(str(path))
    except RobotModelError:
        return False
    return True


def _drop_missing_meshes(mujoco, spec, model_dir: Path, mode: str) -> list[str]:
    """Delete mesh assets whose files are missing or unreadable (empty, truncated, a Git LFS
    pointer), and the geoms using them; their file names."""
    missing = {m.name: _mesh_file(spec, m, model_dir) for m in spec.meshes
               if m.file and not _readable(_mesh_file(spec, m, model_dir))}
    if not missing:
        return []
    if mode == "error":
        name, path = next(iter(missing.items()))
        raise RobotModelError(
            f"{len(missing)} mesh file(s) of the model are missing or unreadable, e.g. mesh {name!r}: {path}; "
            "put the robot's meshes where <compiler meshdir=...> points")
    for g in spec.worldbody.find_all(mujoco.mjtObj.mjOBJ_GEOM):
        if g.type == mujoco.mjtGeom.mjGEOM_MESH and g.meshname in missing:
            spec.delete(g)
    for m in list(spec.meshes):
        if m.name in missing:
            spec.delete(m)
    return [str(p) for p in missing.values()]


def _message(exc: Exception) -> str:
    return "; ".join(line.strip() for line in str(exc).splitlines() if line.strip())


def _compile(path: Path, missing_meshes: str):
    mujoco = mujoco_module()
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except Exception as exc:  # MuJoCo raises ValueError with its parser's message
        raise RobotModelError(f"{path}: MuJoCo cannot read this MJCF file: {_message(exc)}") from None
    dropped = _drop_missing_meshes(mujoco, spec, path.parent, missing_meshes)
    # kinematics only: a body without mass (a sensor frame, a test file) is no reason to refuse
    spec.compiler.boundmass = max(spec.compiler.boundmass, 1e-6)
    spec.compiler.boundinertia = max(spec.compiler.boundinertia, 1e-12)
    try:
        model = spec.compile()
    except Exception as exc:
        raise RobotModelError(f"{path}: MuJoCo cannot compile this MJCF file: {_message(exc)}") from None
    return spec, model, dropped


def _geometry(m, g: int, spec_mesh_of: dict) -> Geometry | None:
    t = int(m.geom_type[g])
    size = m.geom_size[g]
    rgba = tuple(float(v) for v in m.geom_rgba[g])
    T = _T(m.geom_pos[g], m.geom_quat[g])
    if t == _SPHERE:
        return Geometry("sphere", (float(size[0]),), T, rgba=rgba)
    if t in (_CAPSULE, _CYLINDER):
        return Geometry("capsule" if t == _CAPSULE else "cylinder", (float(size[0]), 2.0 * float(size[1])), T,
                        rgba=rgba)
    if t == _BOX:
        return Geometry("box", tuple(2.0 * float(s) for s in size[:3]), T, rgba=rgba)
    if t == _ELLIPSOID:
        k = int(np.argmax(size[:3]))
        r = float(np.sort(size[:3])[1])
        axes = [(k + 1) % 3, (k + 2) % 3, k]        # the longest axis becomes the capsule's z
        T = T.copy()
        T[:3, :3] = T[:3, :3][:, axes]
        if np.linalg.det(T[:3, :3]) < 0:
            T[:3, 0] *= -1
        return Geometry("capsule", (r, max(2.0 * (float(size[k]) - r), 1e-6)), T, rgba=rgba)
    if t == _MESH:
        mid = int(m.geom_dataid[g])
        file_path, scale = spec_mesh_of[m.mesh(mid).name]
        # MuJoCo moves a mesh into its inertial frame: compiled = R^T (scale * file - t)
        R = _T(np.zeros(3), m.mesh_quat[mid])[:3, :3]
        T_mesh_file = np.eye(4)
        T_mesh_file[:3, :3] = R.T
        T_mesh_file[:3, 3] = -R.T @ m.mesh_pos[mid]
        return Geometry("mesh", scale, T @ T_mesh_file, mesh_path=file_path, rgba=rgba)
    return None                                  # plane, height field, SDF


def _trees(m) -> dict[int, list[int]]:
    """Top-level body -> its bodies (depth-first, parents first)."""
    out: dict[int, list[int]] = {}
    for b in range(1, m.nbody):
        out.setdefault(int(m.body_rootid[b]), []).append(b)
    return out


def _pick_robot(m, trees: dict[int, list[int]]) -> tuple[int, list[str]]:
    def has_free(root):
        return any(int(m.jnt_type[j]) == _FREE for b in trees[root]
                   for j in range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]))
    free = [r for r in trees if has_free(r)]
    pool = free or list(trees)
    root = max(pool, key=lambda r: (len(trees[r]), -r))
    others = [m.body(r).name or f"body{r}" for r in trees if r != root]
    notes = []
    if others:
        why = "the tree with a free joint" if free and len(free) == 1 else "the largest tree"
        notes.append(f"the robot is body {m.body(root).name!r} ({why}); ignored other top-level bodies: "
                     + ", ".join(others))
    return root, notes


def load_mjcf(path: str | os.PathLike, missing_meshes: str = "drop") -> RobotModel:
    """Load an MJCF file into a :class:`RobotModel` (joint order: MuJoCo's, depth first).

    ``missing_meshes``: "drop" (default: geoms whose mesh file is missing are left out and
    ``model.notices`` names the files) or "error". Raises RobotModelError for a file MuJoCo
    cannot read or compile (its message is included), or a model without bodies.
    """
    if missing_meshes not in ("drop", "error"):
        raise RobotModelError(f"missing_meshes must be 'drop' or 'error', not {missing_meshes!r}")
    p, root_el = read_xml_root(path, "mujoco", "MJCF")
    spec, m, dropped = _compile(p, missing_meshes)
    trees = _trees(m)
    if not trees:
        raise RobotModelError(f"{p}: the worldbody holds no body; an MJCF robot is a <body> tree in <worldbody>")
    top, notices = _pick_robot(m, trees)
    if dropped:
        notices.append(f"{len(dropped)} mesh file(s) missing or unreadable, their geoms left out (collision falls back to "
                       f"the links' primitive geoms): " + ", ".join(sorted(set(dropped))))

    spec_mesh_of = {sm.name: (str(_mesh_file(spec, sm, p.parent)), tuple(float(s) for s in sm.scale))
                    for sm in spec.meshes}
    vel = {}
    for i in range(m.nnumeric):
        nm = m.numeric(i).name
        if nm.startswith("velocity_limit:"):
            vel[nm.split(":", 1)[1]] = float(m.numeric_data[m.numeric_adr[i]])
    link_name = {b: (m.body(b).name or f"body{b}") for b in trees[top]}
    geoms: dict[int, tuple[list, list]] = {b: ([], []) for b in trees[top]}
    for g in range(m.ngeom):
        b = int(m.geom_bodyid[g])
        if b not in geoms:
            continue
        geo = _geometry(m, g, spec_mesh_of)
        if geo is None:
            continue
        if int(m.geom_contype[g]) != 0 or int(m.geom_conaffinity[g]) != 0:
            geoms[b][1].append(geo)
        if int(m.geom_group[g]) <= 2:
            geoms[b][0].append(geo)

    links: list[Link] = []
    joints: list[Joint] = []
    floating, T_base, root_link = False, np.eye(4), link_name[top]

    def body_link(b):
        vis, col = geoms[b]
        return Link(link_name[b], tuple(vis), tuple(col), float(m.body_mass[b]))

    for b in trees[top]:
        T_pb = _T(m.body_pos[b], m.body_quat[b])
        jids = list(range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b]))
        free = [j for j in jids if int(m.jnt_type[j]) == _FREE]
        if free and (b != top or len(jids) != 1):
            raise RobotModelError(f"{p}: body {link_name[b]!r}: a free joint is only supported alone on the top body")
        if b == top:
            if free:
                floating, T_base = True, T_pb
                links.append(body_link(b))
                continue
            links.append(Link("world"))
            root_link = "world"
        parent = "world" if b == top else link_name[int(m.body_parentid[b])]
        steps = []                         # (joint name, type, axis, anchor, ref, lo, hi, effort)
        for k, j in enumerate(jids):
            jn = m.joint(j).name or f"{link_name[b]}_joint{k}"
            jt = int(m.jnt_type[j])
            limited = bool(m.jnt_limited[j])
            lo, hi = (float(m.jnt_range[j][0]), float(m.jnt_range[j][1])) if limited else (-math.inf, math.inf)
            eff = (max(abs(float(v)) for v in m.jnt_actfrcrange[j]) if bool(m.jnt_actfrclimited[j]) else math.inf)
            anchor = np.array(m.jnt_pos[j], dtype=np.float64)
            ref = float(m.qpos0[m.jnt_qposadr[j]]) if jt in (_HINGE, _SLIDE) else 0.0
            if jt == _BALL:
                r = float(m.jnt_range[j][1]) if limited else math.inf
                for ax, e in zip("xyz", np.eye(3)):
                    steps.append((f"{jn}_{ax}", "revolute" if limited else "continuous", e, anchor, 0.0,
                                  -r, r, eff))
            elif jt == _HINGE:
                steps.append((jn, "revolute" if limited else "continuous", np.array(m.jnt_axis[j]), anchor,
                              ref, lo, hi, eff))
            else:
                steps.append((jn, "prismatic", np.array(m.jnt_axis[j]), anchor, ref, lo, hi, eff))
        if not steps:
            links.append(body_link(b))
            joints.append(Joint(f"{link_name[b]}_fixed", "fixed", parent, link_name[b], T_pb))
            continue
        cur, T_cur = parent, T_pb
        for k, (jn, jt, axis, anchor, ref, lo, hi, eff) in enumerate(steps):
            last = k == len(steps) - 1
            child = link_name[b] if last else f"{link_name[b]}/{jn}"
            links.append(body_link(b) if last else Link(child, virtual=True))
            To, Tc = np.eye(4), np.eye(4)
            To[:3, 3] = anchor
            # MuJoCo moves by (q - ref): fold the reference into the child side of the joint
            if jt == "prismatic":
                Tc[:3, 3] = -anchor - ref * axis / np.linalg.norm(axis)
            else:
                Tc[:3, :3] = rotation_about_axis(axis / np.linalg.norm(axis), -ref)
                Tc[:3, 3] = -Tc[:3, :3] @ anchor
            joints.append(Joint(jn, jt, cur, child, T_cur @ To, axis, lo, hi, vel.get(jn, math.inf), eff, None, Tc))
            cur, T_cur = child, np.eye(4)
    unknown = sorted(set(vel) - {j.name for j in joints})
    if unknown:
        raise RobotModelError(f"{p}: velocity_limit numerics name unknown joints {unknown}")
    name = root_el.get("model") or p.stem
    return RobotModel(name=name, links=tuple(links), joints=tuple(joints), root_link=root_link,
                      floating_base=floating, T_world_base_default=T_base, source=str(p),
                      notices=tuple(notices))
