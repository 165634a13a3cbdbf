"""A robot as an armature (Blender-free): RobotModel -> :class:`~..anim.types.Skeleton`, robot motion
arrays -> :class:`~..anim.types.BoneAnimation`, and the triangle meshes of its visual geometry.

Bones. One bone per *moving link*: the root link and every link whose parent joint is movable
(revolute, continuous, prismatic, mimic joints included). A link joined to its parent by a fixed
joint rides on the bone of its nearest moving ancestor. Bone names are link names; bones are
ordered parents first (the model's topological order).

Rest pose. The armature's rest pose is the model's zero pose (every joint at 0, the root at
``T_world_base_default``), in the Blender world (z up, metres): robot files are z up, so armature
space = the robot's world frame with no axis change. Bone ``b`` of link ``l`` has its head at the
link origin and the rest matrix ``rest[b] = T0_world_link @ T_link_bone`` with ``T_link_bone`` a
constant rotation that puts the bone's y axis (head -> tail) on the joint axis expressed in the
link frame (x: the link's x axis made perpendicular, or its z when x runs along the axis); the
root bone's axes are the link's. So a hinge turns its bone about the bone's own y axis: for a
joint at angle ``q`` the bone's basis is a rotation by ``q`` about y (a translation ``q`` along y
for a prismatic joint) when the joint frame sits on the link origin (URDF always; MJCF hinges placed
off the body origin add a location).

Animation. Link frames come from :meth:`RobotModel.fk` (mimic joints included) with the root link's
world pose from ``root_pos`` / ``root_quat_wxyz``; pose matrices ``pose[b] = T_world_link @ T_link_bone``
go through :func:`~..anim.skeleton.basis_from_pose`, so ``PoseBone.matrix`` of the armature at the
world origin equals the FK link frame times the constant ``T_link_bone``.
"""
from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from ..anim.skeleton import basis_from_pose, rigid_inverse
from ..anim.types import BoneAnimation, Skeleton
from ..errors import ConfigError, RobotModelError
from .model import Geometry, RobotModel

__all__ = ["RobotSkeleton", "RobotMotion", "robot_skeleton", "moving_links", "link_frames", "robot_animation",
           "geometry_mesh_arrays", "MAX_BONE_NAME_BYTES"]

#: Blender's bone names hold at most 63 bytes (UTF-8).
MAX_BONE_NAME_BYTES = 63


def moving_links(model: RobotModel) -> tuple[str, ...]:
    """Names of the links that get a bone: the root, then every link with a movable parent joint,
    parents before children."""
    out = [model.root_link]
    for j in model._topo:
        if j.movable:
            out.append(j.child)
    return tuple(out)


@dataclass(frozen=True, eq=False)
class RobotSkeleton:
    """The armature of a robot (see the module notes).

    skeleton: the bones (names = link names), rest = zero pose, armature space = world (z up, m).
    bone_links: (B,) link of each bone (= skeleton.names); link_bone: per link name, the index of the
    bone it rides on; T_link_bone: (B, 4, 4) pose of each bone's rest frame in its link's frame
    (constant rotation); T_bone_link: (L, 4, 4) pose of every link's frame in its bone's frame, in
    ``model.links`` order (fixed-joint links included); robot: the model's name; source: its file.
    """

    skeleton: Skeleton
    bone_links: tuple[str, ...]
    link_bone: dict
    T_link_bone: np.ndarray
    T_bone_link: np.ndarray
    robot: str = ""
    source: str = ""

    def __len__(self) -> int:
        return len(self.skeleton)


def _bone_axes(a_link: np.ndarray | None) -> np.ndarray:
    """(3, 3) rotation T_link_bone: columns = bone x, y, z in the link frame, y on ``a_link``."""
    if a_link is None:
        return np.eye(3)
    y = a_link / np.linalg.norm(a_link)
    x = np.array([1.0, 0.0, 0.0])
    if abs(float(x @ y)) > 0.9:
        x = np.array([0.0, 0.0, 1.0])
    x = x - (x @ y) * y
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    return np.column_stack([x, y, z])


def robot_skeleton(model: RobotModel) -> RobotSkeleton:
    """The armature of ``model`` (see the module notes). Raises RobotModelError for link names too long
    for Blender (more than :data:`MAX_BONE_NAME_BYTES` bytes)."""
    if not isinstance(model, RobotModel):
        raise RobotModelError(f"robot_skeleton needs a RobotModel (load_urdf / load_mjcf), got {type(model).__name__}")
    names = moving_links(model)
    long_names = [n for n in names if len(n.encode("utf-8")) > MAX_BONE_NAME_BYTES]
    if long_names:
        raise RobotModelError(f"link names longer than Blender's {MAX_BONE_NAME_BYTES}-byte bone names: "
                              f"{', '.join(long_names)}; shorten them in the robot file")
    li = model.link_index
    T0 = model.fk(np.zeros(model.n_joints))[0]                        # (L, 4, 4) zero pose, world
    bone_of = {n: i for i, n in enumerate(names)}
    parent_joint = {j.child: j for j in model.joints}
    # the bone every link rides on: itself if moving, else its parent's (parents first in _topo)
    link_bone = {model.root_link: 0}
    for j in model._topo:
        link_bone[j.child] = bone_of[j.child] if j.movable else link_bone[j.parent]
    B = len(names)
    T_link_bone = np.tile(np.eye(4), (B, 1, 1))
    for b, n in enumerate(names):
        j = parent_joint.get(n)
        if j is not None:
            # the joint axis in the child link frame: the link is the moved joint frame @ T_joint_child
            T_link_bone[b, :3, :3] = _bone_axes(j.T_joint_child[:3, :3].T @ j.axis)
    rest = T0[[li[n] for n in names]] @ T_link_bone
    parents = np.array([-1] + [link_bone[parent_joint[n].parent] for n in names[1:]], dtype=np.int64)
    # bone lengths: display only (the pose does not depend on them): half the way to the nearest
    # child bone's head, 6 % of the robot's size for leaves, within 2-15 % of that size
    heads = rest[:, :3, 3]
    size = float(np.ptp(T0[:, :3, 3], axis=0).max()) if len(T0) > 1 else 1.0
    size = size if size > 1e-6 else 1.0
    nearest = np.full(B, np.inf)
    for b in range(1, B):
        d = float(np.linalg.norm(heads[b] - heads[parents[b]]))
        if d > 1e-6:
            nearest[parents[b]] = min(nearest[parents[b]], d)
    length = np.clip(np.where(np.isfinite(nearest), 0.5 * nearest, 0.06 * size), 0.02 * size, 0.15 * size)
    skeleton = Skeleton(names, parents, rest, length)
    T_bone_link = np.empty((model.n_links, 4, 4))
    for k, lk in enumerate(model.link_names):
        T_bone_link[k] = rigid_inverse(rest[link_bone[lk]]) @ T0[k]
    for a in (T_link_bone, T_bone_link):
        a.flags.writeable = False
    return RobotSkeleton(skeleton, names, dict(link_bone), T_link_bone, T_bone_link, model.name, model.source)


# --- motion ------------------------------------------------------------------------------------------

def _arr(x, what: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise ConfigError(f"robot motion: {what} is not numeric") from None
    return a


@dataclass(frozen=True, eq=False)
class RobotMotion:
    """A robot motion as ``robot_motion.npz`` stores it (:mod:`.export`).

    fps: frames per second (> 0); joint_names: (J,); joint_pos_rad: (N, J) joint positions (rad;
    prismatic joints m) in ``joint_names`` order; root_pos: (N, 3) m and root_quat_wxyz: (N, 4) the root
    link's world pose (z up); robot: the model's name; report: per-frame figures when present
    (``min_link_distance_m``, ``limit_margin``, ``tracking_error_m``: (N,) arrays).
    """

    fps: float
    joint_names: tuple[str, ...]
    joint_pos_rad: np.ndarray
    root_pos: np.ndarray
    root_quat_wxyz: np.ndarray
    robot: str = ""
    report: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.joint_names)
        q = _arr(self.joint_pos_rad, "joint_pos_rad")
        p = _arr(self.root_pos, "root_pos")
        r = _arr(self.root_quat_wxyz, "root_quat_wxyz")
        n = q.shape[0] if q.ndim == 2 else -1
        if q.shape != (n, len(names)) or p.shape != (n, 3) or r.shape != (n, 4) or n < 1:
            raise ConfigError(f"robot motion arrays must be joint_pos_rad (N, J), root_pos (N, 3), root_quat_wxyz "
                              f"(N, 4) with N >= 1 and J = {len(names)} joint names; got {q.shape}, {p.shape}, {r.shape}")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(p)) and np.all(np.isfinite(r))):
            raise ConfigError("robot motion holds NaN or infinite values; retarget again")
        norm = np.linalg.norm(r, axis=1)
        if np.any(norm < 1e-6):
            raise ConfigError("robot motion: root_quat_wxyz has zero-length quaternions")
        fps = float(self.fps)
        if not (math.isfinite(fps) and fps > 0):
            raise ConfigError(f"robot motion: fps must be positive, got {self.fps!r}")
        if len(set(names)) != len(names):
            raise ConfigError("robot motion: joint_names repeats a name")
        object.__setattr__(self, "joint_names", names)
        object.__setattr__(self, "fps", fps)
        for k, v in (("joint_pos_rad", q), ("root_pos", p), ("root_quat_wxyz", r / norm[:, None])):
            v = np.array(v)
            v.flags.writeable = False
            object.__setattr__(self, k, v)

    def __len__(self) -> int:
        return self.joint_pos_rad.shape[0]

    @classmethod
    def from_arrays(cls, arrays: Mapping) -> "RobotMotion":
        """From the arrays of a ``robot_motion.npz`` (:func:`.export.read_robot_motion`) or any mapping
        with the keys ``fps``, ``joint_names``, ``joint_pos_rad``, ``root_pos``, ``root_quat_wxyz``."""
        need = ("fps", "joint_names", "joint_pos_rad", "root_pos", "root_quat_wxyz")
        missing = [k for k in need if k not in arrays]
        if missing:
            raise ConfigError(f"robot motion lacks {', '.join(missing)}; expected a robot_motion.npz "
                              "written by core.robot.motion_files.write_robot_outputs")
        report = {k: np.asarray(arrays[k], dtype=np.float64) for k in
                  ("min_link_distance_m", "limit_margin", "tracking_error_m") if k in arrays}
        return cls(float(np.asarray(arrays["fps"])), tuple(str(n) for n in np.asarray(arrays["joint_names"]).ravel()),
                   arrays["joint_pos_rad"], arrays["root_pos"], arrays["root_quat_wxyz"],
                   str(np.asarray(arrays.get("robot", ""))), report)

    @classmethod
    def from_result(cls, result) -> "RobotMotion":
        """From a :class:`.retarget.RobotRetargetResult`."""
        return cls(result.fps, tuple(result.joint_names), result.q, result.root_pos, result.root_quat_wxyz,
                   result.robot, {"min_link_distance_m": np.asarray(result.min_link_distance_m, dtype=np.float64),
                                  "limit_margin": np.asarray(result.limit_margin, dtype=np.float64),
                                  "tracking_error_m": np.asarray(result.tracking_error_m, dtype=np.float64)})

    def q_for(self, model: RobotModel) -> np.ndarray:
        """(N, J) joint positions in ``model.joint_names`` order. Raises ConfigError listing the joints the
        motion names that the model lacks and the model's joints the motion lacks."""
        have = set(self.joint_names)
        want = model.joint_names
        unknown = [n for n in self.joint_names if n not in model.joint_index]
        absent = [n for n in want if n not in have]
        if unknown or absent:
            parts = []
            if unknown:
                parts.append(f"joints the robot {model.name!r} does not have: {', '.join(unknown)}")
            if absent:
                parts.append(f"robot joints missing from the motion: {', '.join(absent)}")
            raise ConfigError("the motion was made for another robot (" + "; ".join(parts) +
                              "); retarget onto this robot, or pick the robot the motion was made for")
        col = {n: i for i, n in enumerate(self.joint_names)}
        return self.joint_pos_rad[:, [col[n] for n in want]]

    def base_matrices(self) -> np.ndarray:
        """(N, 4, 4) T_world_root of every frame."""
        from ..kin.so3 import quat_wxyz_to_matrix
        B = np.tile(np.eye(4), (len(self), 1, 1))
        B[:, :3, :3] = quat_wxyz_to_matrix(self.root_quat_wxyz)
        B[:, :3, 3] = self.root_pos
        return B


def link_frames(model: RobotModel, motion: RobotMotion) -> np.ndarray:
    """(N, L, 4, 4) world link frames of ``motion`` (model.links order), from the model's FK."""
    return model.fk(motion.q_for(model), motion.base_matrices())


def robot_animation(rskel: RobotSkeleton, model: RobotModel, motion: RobotMotion | Mapping) -> BoneAnimation:
    """The bone channels that replay ``motion`` on the robot armature ``rskel`` (of ``model``).

    ``pose[b] = T_world_link[b] @ T_link_bone[b]`` (armature at the world origin), converted with
    :func:`basis_from_pose`; every bone is animated (constant channels collapse to one key in the bake).
    Raises ConfigError when the motion's joints are not the model's (listing the differences).
    """
    if not isinstance(motion, RobotMotion):
        motion = RobotMotion.from_arrays(motion)
    if tuple(rskel.bone_links) != moving_links(model):
        raise ConfigError(f"the robot armature ({rskel.robot!r}) was not built from this model ({model.name!r}); "
                          "import the robot again")
    T = link_frames(model, motion)
    li = model.link_index
    pose = T[:, [li[n] for n in rskel.bone_links]] @ rskel.T_link_bone
    quat, loc = basis_from_pose(rskel.skeleton, pose)
    b = len(rskel.skeleton)
    return BoneAnimation(rskel.skeleton, motion.fps, quat, loc, np.ones(b, bool), np.ones(len(motion), bool))


# --- visual meshes -----------------------------------------------------------------------------------

def _uv_sphere(r: float, seg: int, rings: int, z_top: float = 0.0, z_bottom: float = 0.0):
    """A UV sphere of radius r; the upper hemisphere shifted up by z_top and the lower down by z_bottom
    (a capsule when both are half its length). Vertices (V, 3), triangles (F, 3)."""
    th = np.linspace(0.0, np.pi, rings + 1)[1:-1]                  # polar angles of the inner rings
    ph = np.linspace(0.0, 2 * np.pi, seg, endpoint=False)
    z = r * np.cos(th)
    rr = r * np.sin(th)
    ring_v = np.stack([np.outer(rr, np.cos(ph)), np.outer(rr, np.sin(ph)),
                       np.repeat(z[:, None], seg, axis=1)], axis=-1)   # (rings-1, seg, 3)
    # split the rings at the equator for a capsule: rings with z >= 0 go up, the others down
    ring_v[..., 2] += np.where(ring_v[..., 2] >= 0, z_top, -z_bottom)
    if rings % 2 == 0 and z_top + z_bottom > 0:  # the equator ring: duplicate it for the lower half
        k = rings // 2 - 1
        low = ring_v[k].copy()
        low[:, 2] -= z_top + z_bottom
        ring_v = np.concatenate([ring_v[:k + 1], low[None], ring_v[k + 1:]])
    n_ring = ring_v.shape[0]
    top = np.array([[0.0, 0.0, r + z_top]])
    bottom = np.array([[0.0, 0.0, -r - z_bottom]])
    V = np.concatenate([top, ring_v.reshape(-1, 3), bottom])
    idx = 1 + np.arange(n_ring * seg).reshape(n_ring, seg)
    nxt = np.roll(idx, -1, axis=1)
    faces = [np.column_stack([np.zeros(seg, np.int64), idx[0], nxt[0]])]
    for i in range(n_ring - 1):
        a, b, c, d = idx[i], nxt[i], idx[i + 1], nxt[i + 1]
        faces += [np.column_stack([a, c, d]), np.column_stack([a, d, b])]
    last = len(V) - 1
    faces.append(np.column_stack([np.full(seg, last), nxt[-1], idx[-1]]))
    return V, np.concatenate(faces).astype(np.int64)


def _cylinder(r: float, length: float, seg: int):
    ph = np.linspace(0.0, 2 * np.pi, seg, endpoint=False)
    ring = np.column_stack([r * np.cos(ph), r * np.sin(ph)])
    h = 0.5 * length
    V = np.concatenate([np.column_stack([ring, np.full(seg, -h)]), np.column_stack([ring, np.full(seg, h)]),
                        [[0.0, 0.0, -h], [0.0, 0.0, h]]])
    i = np.arange(seg)
    j = (i + 1) % seg
    cb, ct = 2 * seg, 2 * seg + 1
    F = np.concatenate([np.column_stack([i, j, seg + j]), np.column_stack([i, seg + j, seg + i]),
                        np.column_stack([np.full(seg, cb), j, i]), np.column_stack([np.full(seg, ct), seg + i, seg + j])])
    return V, F.astype(np.int64)


def _box(size) -> tuple[np.ndarray, np.ndarray]:
    s = 0.5 * np.asarray(size, dtype=np.float64)
    V = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * s
    # vertex index = 4 * (x > 0) + 2 * (y > 0) + (z > 0); two outward triangles per face
    F = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5],      # -x, +x
                  [0, 4, 5], [0, 5, 1], [2, 3, 7], [2, 7, 6],      # -y, +y
                  [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]],     # -z, +z
                 dtype=np.int64)
    return V, F


def geometry_mesh_arrays(geom: Geometry, segments: int = 24, merge: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Triangle mesh of one visual geometry in its own frame (metres): (vertices (V, 3) float64,
    triangles (F, 3) int64, counter-clockwise seen from outside).

    Primitives follow :data:`~.model.GEOMETRY_KINDS` (cylinders and capsules along z, capsule caps
    beyond the cylindrical length); meshes are the file's triangles scaled (trimesh, see
    :mod:`.meshes`; RobotModelError when the file cannot be read), with ``merge`` the vertices at
    identical positions joined (STL files repeat every vertex per triangle) and the triangles left
    without area dropped.
    """
    seg = max(8, int(segments))
    if geom.kind == "box":
        return _box(geom.size)
    if geom.kind == "sphere":
        return _uv_sphere(geom.size[0], seg, max(4, seg // 2))
    if geom.kind == "cylinder":
        return _cylinder(geom.size[0], geom.size[1], seg)
    if geom.kind == "capsule":
        h = 0.5 * geom.size[1]
        return _uv_sphere(geom.size[0], seg, max(4, seg // 2) // 2 * 2, h, h)
    v, f = geom.mesh_arrays()
    if merge:
        v, inv = np.unique(v, axis=0, return_inverse=True)
        f = inv.reshape(-1)[f]
        # triangles whose corners merged into fewer than three vertices have no area: drop them
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    return np.asarray(v, dtype=np.float64), np.asarray(f, dtype=np.int64)
