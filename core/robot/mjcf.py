"""MJCF (MuJoCo XML) loader: bodies, joints, geoms, default classes -> :class:`RobotModel`.

Read: ``<compiler angle= meshdir= assetdir= eulerseq=>``, ``<default>`` classes (nested
classes inherit; an element takes its ``class``, else the nearest ancestor body's
``childclass``, else the top class ``main``) for joint, geom and mesh attributes, ``<asset>``
meshes (file, scale), bodies with ``pos`` and one of ``quat`` (w x y z) / ``euler`` /
``axisangle`` / ``xyaxes`` / ``zaxis``, joints (``hinge`` -> revolute or continuous when it
has no range, ``slide`` -> prismatic, ``free`` / ``<freejoint>`` -> the floating base),
joint ``range`` (limited when given; ``limited="false"`` turns it off), ``actuatorfrcrange``
(the effort limit), geoms (box, sphere, capsule, cylinder, mesh; ``size`` or ``fromto``).

MJCF has no joint velocity limit; a ``<custom><numeric name="velocity_limit:JOINT" data="v"/>``
element (rad/s or m/s) gives one (our rigs use it), otherwise it is inf.

One body becomes one link. A body with several joints becomes a chain: virtual links
``body/joint`` sit between its joints (no geometry, merged with the body for adjacency).
Geoms are collision geometry when ``contype`` or ``conaffinity`` is non-zero (MuJoCo's
default) and visual geometry when their ``group`` is 0-2 (the groups MuJoCo shows).
Geoms of the world body itself (floor planes) are ignored.
"""
from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import RobotModelError
from .model import Geometry, Joint, Link, RobotModel, read_xml_root, rotation_about_axis

__all__ = ["load_mjcf"]

_GEOM_KINDS = {"box", "sphere", "capsule", "cylinder", "mesh", "plane", "ellipsoid", "hfield", "sdf"}


def _floats(text, n, what):
    try:
        vals = [float(v) for v in text.split()]
    except (ValueError, AttributeError):
        raise RobotModelError(f"{what}: {text!r} is not a list of numbers") from None
    if (n is not None and len(vals) != n) or not all(math.isfinite(v) for v in vals):
        raise RobotModelError(f"{what}: {text!r} is not {n} finite number(s)")
    return vals


class _Ctx:
    def __init__(self, path: Path, root: ET.Element):
        self.path = path
        comp = root.find("compiler")
        get = (comp.get if comp is not None else (lambda k, d=None: d))
        angle = get("angle", "degree")
        if angle not in ("degree", "radian"):
            raise RobotModelError(f"{path}: <compiler angle={angle!r}> must be 'degree' or 'radian'")
        self.deg = angle == "degree"
        self.eulerseq = get("eulerseq", "xyz")
        if len(self.eulerseq) != 3 or any(c not in "xyzXYZ" for c in self.eulerseq):
            raise RobotModelError(f"{path}: <compiler eulerseq={self.eulerseq!r}> must be 3 of x y z X Y Z")
        assetdir = get("assetdir")
        self.meshdir = path.parent / (get("meshdir") or assetdir or "")
        self.autolimits = get("autolimits", "true") == "true"
        self.defaults: dict[str, dict[str, dict[str, str]]] = {}
        for d in root.findall("default"):
            self._read_default(d, None)
        if "main" not in self.defaults:
            self.defaults["main"] = {}

    def _read_default(self, el: ET.Element, parent: str | None):
        name = el.get("class", "main" if parent is None else None)
        if name is None:
            raise RobotModelError(f"{self.path}: a nested <default> needs a class name")
        base = {k: dict(v) for k, v in self.defaults.get(parent, {}).items()} if parent else {}
        for child in el:
            if child.tag == "default":
                continue
            base.setdefault(child.tag, {}).update(child.attrib)
        self.defaults[name] = base
        for child in el.findall("default"):
            self._read_default(child, name)

    def attrs(self, el: ET.Element, cls: str, tag: str | None = None) -> dict[str, str]:
        c = el.get("class", cls)
        if c not in self.defaults:
            raise RobotModelError(f"{self.path}: <{el.tag}> uses unknown default class {c!r}; "
                                  f"classes: {', '.join(sorted(self.defaults))}")
        out = dict(self.defaults[c].get(tag or el.tag, {}))
        out.update(el.attrib)
        return out

    def angle(self, v: float) -> float:
        return math.radians(v) if self.deg else v

    def rotation(self, a: dict[str, str], what: str) -> np.ndarray:
        given = [k for k in ("quat", "euler", "axisangle", "xyaxes", "zaxis") if k in a]
        if len(given) > 1:
            raise RobotModelError(f"{self.path}: {what} has more than one orientation ({', '.join(given)})")
        if not given:
            return np.eye(3)
        k = given[0]
        if k == "quat":
            w, x, y, z = _floats(a[k], 4, f"{what} quat")
            n = math.sqrt(w * w + x * x + y * y + z * z)
            if n < 1e-12:
                raise RobotModelError(f"{self.path}: {what} quat is zero")
            w, x, y, z = w / n, x / n, y / n, z / n
            return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                             [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                             [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        if k == "axisangle":
            x, y, z, ang = _floats(a[k], 4, f"{what} axisangle")
            ax = np.array([x, y, z])
            if np.linalg.norm(ax) < 1e-12:
                raise RobotModelError(f"{self.path}: {what} axisangle has a zero axis")
            return rotation_about_axis(ax / np.linalg.norm(ax), self.angle(ang))
        if k == "euler":
            R = np.eye(3)
            for ch, ang in zip(self.eulerseq, _floats(a[k], 3, f"{what} euler")):
                Ri = rotation_about_axis(np.eye(3)["xyz".index(ch.lower())], self.angle(ang))
                # lower case: axes that rotate with the frame (post-multiply); upper case: fixed axes
                R = R @ Ri if ch.islower() else Ri @ R
            return R
        if k == "xyaxes":
            v = np.array(_floats(a[k], 6, f"{what} xyaxes"))
            x = v[:3] / np.linalg.norm(v[:3])
            y = v[3:] - (v[3:] @ x) * x
            y /= np.linalg.norm(y)
            return np.column_stack([x, y, np.cross(x, y)])
        z = np.array(_floats(a[k], 3, f"{what} zaxis"))
        z /= np.linalg.norm(z)
        # the smallest rotation taking (0, 0, 1) to z
        c = float(z[2])
        axis = np.cross([0.0, 0.0, 1.0], z)
        s = float(np.linalg.norm(axis))
        if s < 1e-12:
            return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
        return rotation_about_axis(axis / s, math.atan2(s, c))

    def frame(self, a: dict[str, str], what: str) -> np.ndarray:
        T = np.eye(4)
        T[:3, :3] = self.rotation(a, what)
        if "pos" in a:
            T[:3, 3] = _floats(a["pos"], 3, f"{what} pos")
        return T


def _geom(ctx: _Ctx, a: dict[str, str], meshes: dict, what: str) -> Geometry | None:
    kind = a.get("type", "sphere")
    if kind not in _GEOM_KINDS:
        raise RobotModelError(f"{ctx.path}: {what} has unknown type {kind!r}")
    if kind in ("plane", "hfield", "sdf"):
        return None
    if kind == "ellipsoid":
        raise RobotModelError(f"{ctx.path}: {what} is an ellipsoid, which is not supported; use a capsule or box")
    size = _floats(a["size"], None, f"{what} size") if "size" in a else []
    rgba = tuple(_floats(a["rgba"], 4, f"{what} rgba")) if "rgba" in a else None
    if "fromto" in a and kind in ("capsule", "cylinder", "box"):
        p = np.array(_floats(a["fromto"], 6, f"{what} fromto"))
        p0, p1 = p[:3], p[3:]
        L = float(np.linalg.norm(p1 - p0))
        if L < 1e-12:
            raise RobotModelError(f"{ctx.path}: {what} fromto has zero length")
        T = ctx.frame({"zaxis": " ".join(map(str, (p1 - p0) / L)), "pos": " ".join(map(str, 0.5 * (p0 + p1)))}, what)
        if kind == "box":
            if len(size) < 2:
                raise RobotModelError(f"{ctx.path}: {what} box with fromto needs 2 sizes")
            return Geometry("box", (2 * size[0], 2 * size[1], L), T, rgba=rgba)
        if len(size) < 1:
            raise RobotModelError(f"{ctx.path}: {what} needs a radius in size")
        return Geometry(kind, (size[0], L), T, rgba=rgba)
    T = ctx.frame(a, what)
    if kind == "box":
        if len(size) < 3:
            raise RobotModelError(f"{ctx.path}: {what} box needs 3 half-sizes")
        return Geometry("box", tuple(2 * s for s in size[:3]), T, rgba=rgba)
    if kind == "sphere":
        if len(size) < 1:
            raise RobotModelError(f"{ctx.path}: {what} sphere needs a radius")
        return Geometry("sphere", (size[0],), T, rgba=rgba)
    if kind in ("capsule", "cylinder"):
        if len(size) < 2:
            raise RobotModelError(f"{ctx.path}: {what} {kind} needs radius and half-length (or fromto)")
        return Geometry(kind, (size[0], 2 * size[1]), T, rgba=rgba)
    mname = a.get("mesh")
    if mname not in meshes:
        raise RobotModelError(f"{ctx.path}: {what} uses mesh {mname!r}, not in <asset>; meshes: "
                              f"{', '.join(sorted(meshes)) or 'none'}")
    path, scale = meshes[mname]
    return Geometry("mesh", scale, T, mesh_path=path, rgba=rgba)


def load_mjcf(path: str | os.PathLike) -> RobotModel:
    """Load an MJCF file into a :class:`RobotModel` (joint order: the file's, depth first).

    Raises RobotModelError for a malformed file, an unknown or unsupported joint type (ball),
    a missing mesh file or unknown default class.
    """
    p, root = read_xml_root(path, "mujoco", "MJCF")
    if root.find(".//include") is not None:
        raise RobotModelError(f"{p}: <include> is not supported; merge the included file into one MJCF file")
    ctx = _Ctx(p, root)

    meshes: dict[str, tuple[str, tuple[float, float, float]]] = {}
    for asset in root.findall("asset"):
        for m in asset.findall("mesh"):
            a = ctx.attrs(m, "main", "mesh")
            f = a.get("file")
            if not f:
                raise RobotModelError(f"{p}: <mesh name={a.get('name')!r}> has no file (inline meshes are not supported)")
            name = a.get("name") or Path(f).stem
            mp = Path(f) if Path(f).is_absolute() else ctx.meshdir / f
            if not mp.is_file():
                raise RobotModelError(f"{p}: mesh {name!r} file {f!r} not found (looked in {ctx.meshdir}); "
                                      "fix <compiler meshdir=...> or the file name")
            scale = tuple(_floats(a["scale"], 3, f"mesh {name!r} scale")) if "scale" in a else (1.0, 1.0, 1.0)
            meshes[name] = (str(mp), scale)

    vel: dict[str, float] = {}
    for custom in root.findall("custom"):
        for num in custom.findall("numeric"):
            nm = num.get("name", "")
            if nm.startswith("velocity_limit:"):
                v = _floats(num.get("data"), 1, f"custom numeric {nm!r}")[0]
                vel[nm.split(":", 1)[1]] = v

    world = root.find("worldbody")
    if world is None:
        raise RobotModelError(f"{p} has no <worldbody>")
    tops = world.findall("body")
    if len(tops) != 1:
        raise RobotModelError(f"{p}: the worldbody must hold exactly one robot body, found {len(tops)}")

    links: list[Link] = []
    joints: list[Joint] = []
    state = {"floating": False, "T_base": np.eye(4), "root": None, "n": 0}

    def body(el: ET.Element, parent_link: str | None, T_parent_body: np.ndarray, cls: str):
        state["n"] += 1
        bname = el.get("name") or f"body{state['n']}"
        what = f"body {bname!r}"
        bcls = el.get("childclass", cls)
        if bcls not in ctx.defaults:
            raise RobotModelError(f"{p}: {what} childclass {bcls!r} is not a default class")
        T_pb = T_parent_body @ ctx.frame(el.attrib, what)
        jels = [j for j in el if j.tag in ("joint", "freejoint")]
        free = [j for j in jels if j.tag == "freejoint" or ctx.attrs(j, bcls, "joint").get("type", "hinge") == "free"]
        if free:
            if parent_link is not None or len(jels) != 1:
                raise RobotModelError(f"{p}: {what}: a free joint is only supported alone on the top body")
            state["floating"], state["T_base"] = True, T_pb
        vis, col = [], []
        for gi, g in enumerate(el.findall("geom")):
            a = ctx.attrs(g, bcls, "geom")
            geo = _geom(ctx, a, meshes, f"{what} geom {g.get('name') or gi}")
            if geo is None:
                continue
            if int(a.get("contype", "1")) != 0 or int(a.get("conaffinity", "1")) != 0:
                col.append(geo)
            if int(a.get("group", "0")) <= 2:
                vis.append(geo)
        mass = 0.0
        inertial = el.find("inertial")
        if inertial is not None and "mass" in inertial.attrib:
            mass = _floats(inertial.get("mass"), 1, f"{what} inertial mass")[0]
        if parent_link is None:
            # the top body: its pose relative to the world is the base pose (free) or a fixed mount
            if free:
                links.append(Link(bname, tuple(vis), tuple(col), mass))
                state["root"] = bname
            else:
                links.append(Link("world"))
                state["root"] = "world"
                parent_link = "world"
        hinge = [j for j in jels if j not in free]
        cur_parent, T_cur = parent_link, T_pb
        if parent_link is not None:
            if not hinge:
                links.append(Link(bname, tuple(vis), tuple(col), mass))
                joints.append(Joint(f"{bname}_fixed", "fixed", cur_parent, bname, T_cur))
            for k, j in enumerate(hinge):
                a = ctx.attrs(j, bcls, "joint")
                jt = a.get("type", "hinge")
                jn = a.get("name") or f"{bname}_joint{k}"
                jw = f"joint {jn!r}"
                if jt == "ball":
                    raise RobotModelError(f"{p}: {jw} is a ball joint, which is not supported; "
                                          "use three hinges")
                if jt not in ("hinge", "slide"):
                    raise RobotModelError(f"{p}: {jw} has unknown type {jt!r}; MJCF joint types: hinge, slide, ball, free")
                pos = np.array(_floats(a["pos"], 3, f"{jw} pos")) if "pos" in a else np.zeros(3)
                axis = np.array(_floats(a.get("axis", "0 0 1"), 3, f"{jw} axis"))
                limited = a.get("limited", "auto")
                has_range = "range" in a
                if limited == "auto":
                    limited = "true" if (has_range and ctx.autolimits) else "false"
                lo, hi = -math.inf, math.inf
                if limited == "true":
                    if not has_range:
                        raise RobotModelError(f"{p}: {jw} is limited but has no range")
                    lo, hi = _floats(a["range"], 2, f"{jw} range")
                    if jt == "hinge":
                        lo, hi = ctx.angle(lo), ctx.angle(hi)
                eff = math.inf
                if "actuatorfrcrange" in a:
                    f0, f1 = _floats(a["actuatorfrcrange"], 2, f"{jw} actuatorfrcrange")
                    eff = max(abs(f0), abs(f1))
                mtype = "prismatic" if jt == "slide" else ("revolute" if limited == "true" else "continuous")
                last = k == len(hinge) - 1
                child = bname if last else f"{bname}/{jn}"
                links.append(Link(bname, tuple(vis), tuple(col), mass) if last else Link(child, virtual=True))
                To, Tc = np.eye(4), np.eye(4)
                To[:3, 3], Tc[:3, 3] = pos, -pos     # rotate about the joint's anchor in the body frame
                joints.append(Joint(jn, mtype, cur_parent, child, T_cur @ To, axis, lo, hi,
                                    vel.get(jn, math.inf), eff, None, Tc))
                cur_parent, T_cur = child, np.eye(4)
        for c in el.findall("body"):
            body(c, bname, np.eye(4), bcls)

    body(tops[0], None, np.eye(4), "main")
    unknown = sorted(set(vel) - {j.name for j in joints})
    if unknown:
        raise RobotModelError(f"{p}: velocity_limit numerics name unknown joints {unknown}")
    return RobotModel(name=root.get("model") or p.stem, links=tuple(links), joints=tuple(joints),
                      root_link=state["root"], floating_base=state["floating"],
                      T_world_base_default=state["T_base"], source=str(p))
