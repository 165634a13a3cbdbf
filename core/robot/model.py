"""Kinematic model of a robot: links, joints, limits, geometry; vectorised FK and point Jacobians.

A :class:`RobotModel` is what :func:`~depth_mocap.core.robot.urdf.load_urdf` and
:func:`~depth_mocap.core.robot.mjcf.load_mjcf` return. It is a frozen value: arrays are
read-only, lists are tuples.

Frames and units: metres and radians (prismatic joints: metres). Every transform is a 4x4
homogeneous matrix named ``T_a_b`` (maps coordinates in frame ``b`` to frame ``a``).
A joint moves its child link relative to its parent link as

    T_parent_child(q) = T_parent_joint @ M(q) @ T_joint_child

where ``T_parent_joint`` is the joint's origin, ``M(q)`` a rotation by ``q`` about ``axis``
(revolute / continuous) or a translation by ``q * axis`` (prismatic) in the joint frame, and
``T_joint_child`` is the identity for URDF (MJCF hinges placed off the body origin need it).
The root link's world pose is the floating base ``T_world_base``.

The actuated joints are the movable joints that do not mimic another joint, in the model's
file order: ``q`` vectors (``(J,)`` or ``(N, J)``) follow :attr:`RobotModel.joint_names`.
Mimic joints follow ``q_mimic = multiplier * q_master + offset``.
"""
from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..errors import RobotModelError

__all__ = [
    "JOINT_TYPES", "MOVABLE_JOINT_TYPES", "GEOMETRY_KINDS",
    "Geometry", "Link", "Joint", "Mimic", "RobotModel",
    "transform_from_xyz_rpy", "rotation_about_axis",
]

#: Joint types of the model (URDF names; MJCF hinge -> revolute / continuous, slide -> prismatic).
JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")
MOVABLE_JOINT_TYPES = ("revolute", "continuous", "prismatic")
#: Geometry kinds. Sizes: box (x, y, z) full extents; sphere (r,); cylinder and capsule
#: (r, length) along the geometry frame's z axis, length of the cylindrical part (capsule caps
#: extend r beyond it); mesh: scale (sx, sy, sz) applied to the file's vertices (a negative
#: factor mirrors the mesh).
GEOMETRY_KINDS = ("box", "sphere", "cylinder", "capsule", "mesh")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=np.float64)
    a.setflags(write=False)
    return a


def rotation_about_axis(axis: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """Rotation matrices (..., 3, 3) about unit ``axis`` (3,) by ``angle`` (...) rad (Rodrigues)."""
    a = np.asarray(axis, dtype=np.float64)
    th = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(th)[..., None, None], np.sin(th)[..., None, None]
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + s * K + (1.0 - c) * (K @ K)


def transform_from_xyz_rpy(xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> np.ndarray:
    """4x4 transform of a URDF ``<origin xyz rpy>``: R = Rz(yaw) @ Ry(pitch) @ Rx(roll)."""
    r, p, y = (float(v) for v in rpy)
    T = np.eye(4)
    T[:3, :3] = (rotation_about_axis(np.array([0.0, 0.0, 1.0]), y)
                 @ rotation_about_axis(np.array([0.0, 1.0, 0.0]), p)
                 @ rotation_about_axis(np.array([1.0, 0.0, 0.0]), r))
    T[:3, 3] = [float(v) for v in xyz]
    return T


@dataclass(frozen=True, eq=False)
class Geometry:
    """One visual or collision shape of a link.

    kind: one of :data:`GEOMETRY_KINDS`; size: see there (metres; mesh: unitless scale).
    T_link_geom: (4, 4) pose of the shape in its link's frame.
    mesh_path: absolute path of the mesh file (kind == "mesh"), resolved and checked to exist.
    rgba: colour (r, g, b, a) in [0, 1] if the file gives one.
    """

    kind: str
    size: tuple[float, ...]
    T_link_geom: np.ndarray
    mesh_path: str | None = None
    rgba: tuple[float, float, float, float] | None = None

    def __post_init__(self):
        if self.kind not in GEOMETRY_KINDS:
            raise RobotModelError(f"unknown geometry kind {self.kind!r}; use one of {', '.join(GEOMETRY_KINDS)}")
        want = {"box": 3, "sphere": 1, "cylinder": 2, "capsule": 2, "mesh": 3}[self.kind]
        ok = all(math.isfinite(v) and (v != 0 if self.kind == "mesh" else v > 0) for v in self.size)
        if len(self.size) != want or not ok:
            what = "non-zero scale factors" if self.kind == "mesh" else "positive sizes"
            raise RobotModelError(f"{self.kind} geometry needs {want} {what}, got {self.size}")
        if self.kind == "mesh" and not self.mesh_path:
            raise RobotModelError("mesh geometry without a file name")
        object.__setattr__(self, "T_link_geom", _readonly(self.T_link_geom))

    def outline_points(self) -> np.ndarray:
        """(P, 3) points on the shape's convex hull in the geometry frame: a mesh's hull vertices
        (scaled), a box's corners, a sphere's six poles, a cylinder's or capsule's two rims of 12
        points (and a capsule's two tips)."""
        s = np.asarray(self.size, dtype=np.float64)
        if self.kind == "mesh":
            from .meshes import convex_hull_arrays
            return convex_hull_arrays(self.mesh_path, self.size)[0]
        if self.kind == "box":
            return 0.5 * s * np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        if self.kind == "sphere":
            return s[0] * np.vstack([np.eye(3), -np.eye(3)])
        h = 0.5 * s[1] + (s[0] if self.kind == "capsule" else 0.0)
        ring = np.array([[s[0] * math.cos(a), s[0] * math.sin(a)]
                         for a in np.linspace(0, 2 * math.pi, 12, endpoint=False)])
        ends = 0.5 * s[1]
        pts = [np.c_[ring, np.full(12, z)] for z in (-ends, ends)]
        if self.kind == "capsule":
            pts.append(np.array([[0.0, 0.0, -h], [0.0, 0.0, h]]))
        return np.vstack(pts)

    def mesh_arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """(vertices (V, 3) float64 in the geometry frame, scaled; faces (F, 3) int64) of a mesh."""
        if self.kind != "mesh":
            raise RobotModelError(f"{self.kind} geometry has no mesh file")
        from .meshes import load_mesh_arrays
        v, f = load_mesh_arrays(self.mesh_path)
        if np.prod(self.size) < 0:  # a mirroring scale flips the winding: keep normals outward
            f = f[:, ::-1]
        return v * np.asarray(self.size), f


@dataclass(frozen=True, eq=False)
class Link:
    """A rigid body. ``virtual`` links are inserted by the MJCF loader between the hinges of one body."""

    name: str
    visuals: tuple[Geometry, ...] = ()
    collisions: tuple[Geometry, ...] = ()
    mass_kg: float = 0.0
    virtual: bool = False


@dataclass(frozen=True)
class Mimic:
    """``q = multiplier * q[joint] + offset`` (URDF ``<mimic>``)."""

    joint: str
    multiplier: float = 1.0
    offset: float = 0.0


@dataclass(frozen=True, eq=False)
class Joint:
    """A joint between two links.

    T_parent_joint: (4, 4) joint frame in the parent link's frame (URDF ``<origin>``).
    axis: (3,) unit axis in the joint frame (ignored for fixed joints).
    lower, upper: position limits (rad or m); -inf / inf when unlimited (continuous joints).
    velocity: velocity limit (rad/s or m/s), inf if the file has none; effort (N m or N), inf if none.
    T_joint_child: (4, 4) child link frame in the moved joint frame (identity for URDF).
    """

    name: str
    type: str
    parent: str
    child: str
    T_parent_joint: np.ndarray
    axis: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0]))
    lower: float = -math.inf
    upper: float = math.inf
    velocity: float = math.inf
    effort: float = math.inf
    mimic: Mimic | None = None
    T_joint_child: np.ndarray = field(default_factory=lambda: np.eye(4))

    def __post_init__(self):
        if self.type not in JOINT_TYPES:
            raise RobotModelError(
                f"joint {self.name!r} has unsupported type {self.type!r}; supported: {', '.join(JOINT_TYPES)}")
        T = np.asarray(self.T_parent_joint, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise RobotModelError(f"joint {self.name!r}: origin must be a finite 4x4 transform")
        object.__setattr__(self, "T_parent_joint", _readonly(T))
        object.__setattr__(self, "T_joint_child", _readonly(self.T_joint_child))
        ax = np.asarray(self.axis, dtype=np.float64).reshape(-1)
        n = float(np.linalg.norm(ax)) if ax.shape == (3,) else 0.0
        if self.type != "fixed" and not (n > 1e-9 and math.isfinite(n)):
            raise RobotModelError(f"joint {self.name!r}: axis must be a non-zero 3-vector, got {self.axis}")
        object.__setattr__(self, "axis", _readonly(ax / n if n > 1e-9 else np.array([1.0, 0.0, 0.0])))
        if self.type in ("revolute", "prismatic") and not (self.lower <= self.upper):
            raise RobotModelError(f"joint {self.name!r}: lower limit {self.lower} is above upper limit {self.upper}")
        if self.velocity <= 0 or self.effort < 0:
            raise RobotModelError(f"joint {self.name!r}: velocity limit must be > 0 and effort >= 0")

    @property
    def movable(self) -> bool:
        return self.type in MOVABLE_JOINT_TYPES


@dataclass(frozen=True, eq=False)
class RobotModel:
    """A robot as a tree of links joined by joints, rooted at ``root_link``.

    links: every link; joints: every joint, both in file order.
    floating_base: True when the root moves freely in the world (a humanoid); False when it is
    bolted to the world (the file attaches it to a ``world`` link).
    T_world_base_default: (4, 4) root pose used when :meth:`fk` gets no ``base_T``
    (identity for URDF; an MJCF free body's initial pose).
    source: the file it was loaded from.
    notices: what the loader left out or guessed (ignored bodies, missing meshes), for the user.
    """

    name: str
    links: tuple[Link, ...]
    joints: tuple[Joint, ...]
    root_link: str
    floating_base: bool = True
    T_world_base_default: np.ndarray = field(default_factory=lambda: np.eye(4))
    source: str = ""
    notices: tuple[str, ...] = ()

    def __post_init__(self):
        object.__setattr__(self, "T_world_base_default", _readonly(self.T_world_base_default))
        names = [lk.name for lk in self.links]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise RobotModelError(f"{self._where()}: duplicate link names {dup}")
        jn = [j.name for j in self.joints]
        dup = sorted({n for n in jn if jn.count(n) > 1})
        if dup:
            raise RobotModelError(f"{self._where()}: duplicate joint names {dup}")
        if self.root_link not in names:
            raise RobotModelError(f"{self._where()}: root link {self.root_link!r} is not a link")
        known = set(names)
        parent_of: dict[str, str] = {}
        for j in self.joints:
            for ln in (j.parent, j.child):
                if ln not in known:
                    raise RobotModelError(f"{self._where()}: joint {j.name!r} refers to unknown link {ln!r}")
            if j.child in parent_of:
                raise RobotModelError(f"{self._where()}: link {j.child!r} is the child of two joints (not a tree)")
            parent_of[j.child] = j.name
        if self.root_link in parent_of:
            raise RobotModelError(f"{self._where()}: the root link {self.root_link!r} has a parent joint")
        orphans = sorted(known - set(parent_of) - {self.root_link})
        if orphans:
            raise RobotModelError(f"{self._where()}: links {orphans} are not connected to the root {self.root_link!r}")
        by_name = {j.name: j for j in self.joints}
        for j in self.joints:
            if j.mimic is not None:
                m = by_name.get(j.mimic.joint)
                if m is None or not m.movable or m.mimic is not None:
                    raise RobotModelError(f"{self._where()}: joint {j.name!r} mimics {j.mimic.joint!r}, "
                                          "which is not a movable, non-mimic joint of the model")
        # topological order of the joints (parents first): FK walks it once
        children: dict[str, list[Joint]] = {}
        for j in self.joints:
            children.setdefault(j.parent, []).append(j)
        order: list[Joint] = []
        stack = [self.root_link]
        while stack:
            ln = stack.pop()
            for j in reversed(children.get(ln, [])):
                order.append(j)
                stack.append(j.child)
        if len(order) != len(self.joints):
            raise RobotModelError(f"{self._where()}: the joints do not form a tree (a cycle?)")
        object.__setattr__(self, "_topo", tuple(order))

    def _where(self) -> str:
        return f"robot {self.name!r}" + (f" ({self.source})" if self.source else "")

    # -- names and indices ---------------------------------------------------------------------
    @cached_property
    def link_names(self) -> tuple[str, ...]:
        return tuple(lk.name for lk in self.links)

    @cached_property
    def link_index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.link_names)}

    @cached_property
    def actuated_joints(self) -> tuple[Joint, ...]:
        """Movable, non-mimic joints in file order: the columns of ``q``."""
        return tuple(j for j in self.joints if j.movable and j.mimic is None)

    @cached_property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.actuated_joints)

    @cached_property
    def joint_index(self) -> dict[str, int]:
        return {n: i for i, n in enumerate(self.joint_names)}

    @property
    def n_joints(self) -> int:
        """J, the number of actuated joints (length of ``q``)."""
        return len(self.actuated_joints)

    @property
    def n_links(self) -> int:
        return len(self.links)

    def link(self, name: str) -> Link:
        i = self.link_index.get(name)
        if i is None:
            raise RobotModelError(f"{self._where()} has no link {name!r}; links: {', '.join(self.link_names)}")
        return self.links[i]

    def joint(self, name: str) -> Joint:
        for j in self.joints:
            if j.name == name:
                return j
        raise RobotModelError(f"{self._where()} has no joint {name!r}; joints: {', '.join(j.name for j in self.joints)}")

    def parent_joint(self, link_name: str) -> Joint | None:
        for j in self.joints:
            if j.child == link_name:
                return j
        return None

    # -- limits ----------------------------------------------------------------------------------
    @cached_property
    def lower(self) -> np.ndarray:
        """(J,) lower position limits (rad or m; -inf if none)."""
        return _readonly([j.lower for j in self.actuated_joints])

    @cached_property
    def upper(self) -> np.ndarray:
        """(J,) upper position limits (rad or m; inf if none)."""
        return _readonly([j.upper for j in self.actuated_joints])

    @cached_property
    def velocity_limit(self) -> np.ndarray:
        """(J,) velocity limits (rad/s or m/s; inf if none)."""
        return _readonly([j.velocity for j in self.actuated_joints])

    @cached_property
    def effort_limit(self) -> np.ndarray:
        """(J,) effort limits (N m or N; inf if none)."""
        return _readonly([j.effort for j in self.actuated_joints])

    def neutral_q(self) -> np.ndarray:
        """(J,) the zero configuration clipped into the position limits."""
        return np.clip(np.zeros(self.n_joints), self.lower, self.upper)

    # -- forward kinematics ----------------------------------------------------------------------
    @cached_property
    def _plan(self):
        """FK plan: per joint in topological order (joint, parent idx, child idx, source column, mult, offset)."""
        li = self.link_index
        plan = []
        for j in self._topo:
            if not j.movable:
                col, mul, off = -1, 0.0, 0.0
            elif j.mimic is not None:
                col, mul, off = self.joint_index[j.mimic.joint], j.mimic.multiplier, j.mimic.offset
            else:
                col, mul, off = self.joint_index[j.name], 1.0, 0.0
            plan.append((j, li[j.parent], li[j.child], col, mul, off))
        return tuple(plan)

    def _check_q(self, q) -> tuple[np.ndarray, bool]:
        q = np.asarray(q, dtype=np.float64)
        single = q.ndim == 1
        q2 = q[None] if single else q
        if q2.ndim != 2 or q2.shape[1] != self.n_joints:
            raise RobotModelError(f"{self._where()}: q must have shape ({self.n_joints},) or (N, {self.n_joints}) "
                                  f"in the order of RobotModel.joint_names, got {q.shape}")
        if not np.all(np.isfinite(q2)):
            raise RobotModelError(f"{self._where()}: q contains NaN or infinite values")
        return q2, single

    def _base(self, base_T, n: int) -> np.ndarray:
        if base_T is None:
            return np.broadcast_to(self.T_world_base_default, (n, 4, 4))
        B = np.asarray(base_T, dtype=np.float64)
        if B.shape == (4, 4):
            return np.broadcast_to(B, (n, 4, 4))
        if B.shape != (n, 4, 4):
            raise RobotModelError(f"base_T must be (4, 4) or ({n}, 4, 4), got {B.shape}")
        return B

    def _fk_full(self, q2: np.ndarray, base_T) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World link poses (N, L, 4, 4), joint-frame poses (N, K, 4, 4) and joint values (N, K), topo order."""
        n = q2.shape[0]
        T = np.empty((n, self.n_links, 4, 4))
        T[:, self.link_index[self.root_link]] = self._base(base_T, n)
        TJ = np.empty((n, len(self._plan), 4, 4))
        QJ = np.zeros((n, len(self._plan)))
        for k, (j, ip, ic, col, mul, off) in enumerate(self._plan):
            Tj = T[:, ip] @ j.T_parent_joint                      # world pose of the joint frame
            TJ[:, k] = Tj
            if col < 0:
                T[:, ic] = Tj @ j.T_joint_child
                continue
            qj = mul * q2[:, col] + off
            QJ[:, k] = qj
            M = np.zeros((n, 4, 4))
            M[:, 3, 3] = 1.0
            if j.type == "prismatic":
                M[:, :3, :3] = np.eye(3)
                M[:, :3, 3] = qj[:, None] * j.axis
            else:
                M[:, :3, :3] = rotation_about_axis(j.axis, qj)
            T[:, ic] = Tj @ M @ j.T_joint_child
        return T, TJ, QJ

    def fk(self, q, base_T=None) -> np.ndarray:
        """World poses of every link, (N, L, 4, 4) in :attr:`links` order (N = 1 for ``q`` of shape (J,)).

        q: (J,) or (N, J) actuated joint positions (rad / m), :attr:`joint_names` order.
        base_T: T_world_base, (4, 4) or (N, 4, 4), the root link's world pose
        (default :attr:`T_world_base_default`).
        """
        q2, _ = self._check_q(q)
        return self._fk_full(q2, base_T)[0]

    def link_positions(self, q, base_T=None) -> np.ndarray:
        """(N, L, 3) world positions of the link frames' origins (metres)."""
        return self.fk(q, base_T)[..., :3, 3]

    # -- Jacobians -------------------------------------------------------------------------------
    @cached_property
    def _ancestors(self) -> dict[str, tuple[int, ...]]:
        """Per link, the plan indices of the movable joints between the root and it."""
        k_of_child = {p[0].child: k for k, p in enumerate(self._plan)}
        out: dict[str, tuple[int, ...]] = {}
        for lk in self.link_names:
            ks, cur = [], lk
            while cur in k_of_child:
                k = k_of_child[cur]
                if self._plan[k][3] >= 0:
                    ks.append(k)
                cur = self._plan[k][0].parent
            out[lk] = tuple(reversed(ks))
        return out

    def point_jacobian(self, q, link: str, point_link=(0.0, 0.0, 0.0), base_T=None,
                       with_base: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """World position of a point fixed on a link and its geometric Jacobian.

        q: (J,) or (N, J); link: link name; point_link: (3,) the point in the link's frame (m).
        with_base: prepend 6 columns for the floating base twist, world frame: linear velocity
        of the root origin (3, m/s) then angular velocity (3, rad/s).
        Returns (p_world (N, 3), J (N, 3, J) or (N, 3, 6 + J)): dp/dt = J @ qdot
        (revolute column: a_world x (p - o_joint); prismatic: a_world; a mimic joint adds
        ``multiplier`` times its column to its master's).
        """
        q2, _ = self._check_q(q)
        li = self.link_index.get(link)
        if li is None:
            raise RobotModelError(f"{self._where()} has no link {link!r}; links: {', '.join(self.link_names)}")
        T, TJ, _ = self._fk_full(q2, base_T)
        pl = np.asarray(point_link, dtype=np.float64).reshape(3)
        p = T[:, li, :3, :3] @ pl + T[:, li, :3, 3]
        n = q2.shape[0]
        off = 6 if with_base else 0
        Jac = np.zeros((n, 3, off + self.n_joints))
        for k in self._ancestors[link]:
            j, _, _, col, mul, _ = self._plan[k]
            # the axis is expressed in the moved joint frame; the rotation is about the axis, so
            # the world axis is the same before and after M(q)
            a = TJ[:, k, :3, :3] @ j.axis
            if j.type == "prismatic":
                Jac[:, :, off + col] += mul * a
            else:
                Jac[:, :, off + col] += mul * np.cross(a, p - TJ[:, k, :3, 3])
        if with_base:
            root = T[:, self.link_index[self.root_link], :3, 3]
            Jac[:, :, 0:3] = np.eye(3)
            r = p - root                                            # v = v_root + w x r
            Jac[:, 0, 4], Jac[:, 0, 5] = r[:, 2], -r[:, 1]
            Jac[:, 1, 3], Jac[:, 1, 5] = -r[:, 2], r[:, 0]
            Jac[:, 2, 3], Jac[:, 2, 4] = r[:, 1], -r[:, 0]
        return p, Jac

    # -- collision topology ------------------------------------------------------------------------
    def rigid_groups(self) -> dict[str, str]:
        """Per link, the name of its rigid body: links joined by fixed joints (and MJCF virtual links)
        are one body, named after the link nearest the root."""
        group = {n: n for n in self.link_names}

        def find(x):
            while group[x] != x:
                group[x] = group[group[x]]
                x = group[x]
            return x

        for j in self._topo:  # parents first, so the representative is nearest the root
            if j.type == "fixed" or self.link(j.child).virtual:
                group[find(j.child)] = find(j.parent)
        return {n: find(n) for n in self.link_names}

    def joints_on_path(self, a: str, b: str) -> tuple[Joint, ...]:
        """The movable joints on the tree path between links ``a`` and ``b`` (from ``a`` up to their
        common ancestor, then from ``b`` up to it)."""
        up = {p[0].child: p[0] for p in self._plan}

        def chain(x):
            out = [x]
            while x in up:
                x = up[x].parent
                out.append(x)
            return out

        ca, cb = chain(self.link(a).name), chain(self.link(b).name)
        common = next(x for x in ca if x in set(cb))
        return tuple(up[x] for c in (ca, cb) for x in c[:c.index(common)] if up[x].movable)

    def joints_between(self, a: str, b: str) -> int:
        """Number of movable joints on the tree path between links ``a`` and ``b``."""
        return len(self.joints_on_path(a, b))

    def adjacent_link_pairs(self) -> frozenset[tuple[str, str]]:
        """Pairs (a, b), a < b, of links that touch by construction: parent and child of any joint,
        with links joined only by fixed joints merged into one body (so every link of body A is
        adjacent to every link of body B when a joint joins A and B, and links of one body are
        adjacent to each other)."""
        g = self.rigid_groups()
        members: dict[str, list[str]] = {}
        for n, r in g.items():
            members.setdefault(r, []).append(n)
        body_pairs = set()
        for j in self.joints:
            a, b = g[j.parent], g[j.child]
            if a != b:
                body_pairs.add((a, b))
        out = set()
        for ms in members.values():
            for x in ms:
                for y in ms:
                    if x < y:
                        out.add((x, y))
        for a, b in body_pairs:
            for x in members[a]:
                for y in members[b]:
                    out.add((min(x, y), max(x, y)))
        return frozenset(out)


def read_xml_root(path: str | os.PathLike, root_tag: str, kind: str) -> tuple[Path, ET.Element]:
    """(path, root element) of a robot description file of ``kind`` ('URDF', 'MJCF') whose root
    element must be ``root_tag``; RobotModelError for a missing file, malformed XML or another root."""
    p = Path(path)
    if not p.is_file():
        raise RobotModelError(f"{kind} file {p} does not exist")
    try:
        root = ET.parse(p).getroot()
    except ET.ParseError as exc:
        line, col = getattr(exc, "position", (0, 0))
        raise RobotModelError(f"{p} is not well-formed XML (line {line}, column {col}): {exc}; fix the file") from None
    if root.tag != root_tag:
        article = "an" if kind[0] in "AEFHILMNORSX" else "a"  # spelled-out initialisms: an MJCF, a URDF
        raise RobotModelError(f"{p}: the root element is <{root.tag}>, not <{root_tag}>; "
                              f"is this {article} {kind} file?")
    return p, root
