"""URDF loader: links, joints, limits, visual and collision geometry -> :class:`RobotModel`.

Mesh file names may be ``package://pkg/sub/path`` (resolved by :func:`resolve_mesh_uri`),
``file:///abs/path`` or relative to the URDF's folder. Every referenced mesh must exist; a
missing one is a :class:`RobotModelError` naming the file and the folders searched.

Only the ``<link>``, ``<joint>`` and ``<material>`` children of ``<robot>`` are read (the
``<joint>`` tags inside ``<transmission>`` or ``<gazebo>`` are not joints). A ``floating``
joint from a ``world`` link makes its child the floating base; a root link named ``world``
otherwise means the robot is bolted to the world. ``<capsule radius length>`` (an extension
some tools accept) is read like a cylinder with hemispherical caps.
"""
from __future__ import annotations

import math
import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from ..errors import RobotModelError
from .meshes import load_mesh_arrays
from .model import Geometry, Joint, Link, Mimic, RobotModel, read_xml_root, transform_from_xyz_rpy

__all__ = ["load_urdf", "load_xacro", "resolve_mesh_uri", "find_package", "example_robot_data_dir",
           "example_robot_path"]

_URDF_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed", "floating", "planar")


def example_robot_data_dir() -> Path | None:
    """The ``robots`` folder of the installed ``example-robot-data`` wheel, or None if absent."""
    rel = Path("cmeel.prefix") / "share" / "example-robot-data" / "robots"
    try:
        from importlib.metadata import PackageNotFoundError, distribution
        try:
            p = Path(distribution("example-robot-data").locate_file(rel))
            if p.is_dir():
                return p
        except PackageNotFoundError:
            pass
    except ImportError:  # pragma: no cover - stdlib since 3.8
        pass
    for entry in sys.path:
        p = Path(entry) / rel
        if p.is_dir():
            return p
    return None


def example_robot_path(relative: str) -> Path:
    """Absolute path of a file of ``example-robot-data``, e.g. ``g1_description/urdf/g1_29dof_rev_1_0.urdf``."""
    root = example_robot_data_dir()
    if root is None:
        raise RobotModelError("the robot models of 'example-robot-data' are not installed; "
                              "run: pip install --no-deps example-robot-data==6.0.0")
    p = root / relative
    if not p.exists():
        raise RobotModelError(f"{relative} is not in example-robot-data ({root}); robots there: "
                              f"{', '.join(sorted(d.name for d in root.iterdir() if d.is_dir()))}")
    return p


def _package_name(folder: Path) -> str | None:
    """The <name> a ROS ``package.xml`` in ``folder`` declares, or None."""
    f = folder / "package.xml"
    if not f.is_file():
        return None
    try:
        el = ET.parse(f).getroot().find("name")
    except (ET.ParseError, OSError):
        return None
    return el.text.strip() if el is not None and el.text else None


def find_package(pkg: str, start_dir: str | os.PathLike, package_dirs=None) -> Path | None:
    """The folder of ROS package ``pkg`` for a file in ``start_dir``, without ROS.

    Looked for, in order: ``start_dir`` or one of its four nearest ancestors, or a folder right
    inside one of them (a package beside the file's own), whose ``package.xml`` declares that
    name; then the same in ``package_dirs``; then, by folder name alone, such an ancestor named
    ``pkg`` or a folder ``pkg`` inside one.
    """
    key = (pkg, Path(start_dir).resolve(), tuple(Path(d).resolve() for d in package_dirs or ()))
    if key not in _FOUND_PACKAGES:          # every mesh of a model asks again; only finds are kept
        found = _find_package(*key)
        if found is None:
            return None
        _FOUND_PACKAGES[key] = found
    return _FOUND_PACKAGES[key]


_FOUND_PACKAGES: dict[tuple, Path] = {}


def _find_package(pkg: str, start: Path, package_dirs: tuple[Path, ...]) -> Path | None:
    bases = [start, *start.parents][:5] + list(package_dirs)
    for b in bases:
        if _package_name(b) == pkg:
            return b
        try:
            beside = sorted(c for c in b.iterdir() if c.is_dir()) if b.is_dir() else []
        except OSError:                     # a folder we may not list, or one that vanished
            beside = []
        for c in beside:
            if _package_name(c) == pkg:
                return c
    for b in bases:
        if b.name == pkg:
            return b
        if (b / pkg).is_dir():
            return b / pkg
    return None


def resolve_mesh_uri(uri: str, base_dir: str | os.PathLike, package_dirs=None) -> str:
    """Absolute path of a mesh reference of a URDF in folder ``base_dir``.

    ``package://pkg/sub``: the first existing ``X/sub`` where X is, in order, the package's
    folder found by :func:`find_package` (``package.xml`` declaring the name, above or beside
    the file), an ancestor of ``base_dir`` named ``pkg`` or a folder ``pkg`` inside one, then
    the same for each of ``package_dirs``, then ``pkg`` inside example-robot-data's ``robots``
    folder (and that wheel's root for ``pkg == example-robot-data``). ``file://`` and plain paths are taken
    as they are (relative to ``base_dir``).
    """
    base = Path(base_dir).resolve()
    if uri.startswith("package://"):
        rest = uri[len("package://"):].lstrip("/")
        pkg, _, sub = rest.partition("/")
        if not pkg or not sub:
            raise RobotModelError(f"mesh reference {uri!r} is not of the form package://<package>/<path>")
        roots: list[Path] = []
        found = find_package(pkg, base, package_dirs)
        if found is not None:
            roots.append(found)
        for a in (base, *base.parents):
            if a.name == pkg:
                roots.append(a)
            roots.append(a / pkg)
        for d in package_dirs or ():
            d = Path(d).resolve()
            roots += [d] if d.name == pkg else []
            roots.append(d / pkg)
        erd = example_robot_data_dir()
        if erd is not None:
            roots.append(erd / pkg)
            if pkg == "example-robot-data":
                roots.append(erd.parent)
        for r in roots:
            cand = r / sub
            if cand.is_file():
                return str(cand)
        searched = [str(r) for r in roots if r.is_dir()] or [str(base)]
        raise RobotModelError(
            f"mesh {uri!r} not found: no file {sub!r} under a package folder {pkg!r} (searched: "
            f"{'; '.join(searched)}, the URDF's ancestors{', package_dirs' if package_dirs else ''}"
            f"{', example-robot-data' if erd is not None else ''}); pass package_dirs= with the folder "
            f"that contains {pkg!r}")
    path = Path(uri[len("file://"):]) if uri.startswith("file://") else Path(uri)
    if not path.is_absolute():
        path = base / path
    if not path.is_file():
        raise RobotModelError(f"mesh file {uri!r} not found (looked for {path}); fix the path in the URDF")
    return str(path)


def _floats(text: str | None, n: int, what: str, default=None) -> tuple[float, ...]:
    if text is None:
        if default is None:
            raise RobotModelError(f"{what} is missing")
        return tuple(default)
    try:
        vals = tuple(float(v) for v in text.split())
    except ValueError:
        raise RobotModelError(f"{what}: {text!r} is not {n} number(s)") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise RobotModelError(f"{what}: {text!r} is not {n} finite number(s)")
    return vals


def _origin(el: ET.Element | None, what: str) -> np.ndarray:
    o = None if el is None else el.find("origin")
    if o is None:
        return np.eye(4)
    return transform_from_xyz_rpy(_floats(o.get("xyz"), 3, f"{what} origin xyz", (0, 0, 0)),
                                  _floats(o.get("rpy"), 3, f"{what} origin rpy", (0, 0, 0)))


def _rgba(mat: ET.Element | None, materials: dict, what: str):
    if mat is None:
        return None
    c = mat.find("color")
    if c is not None and c.get("rgba"):
        return _floats(c.get("rgba"), 4, f"{what} material colour")
    return materials.get(mat.get("name"))


def _geometry(el: ET.Element, what: str, base_dir: Path, package_dirs, materials: dict,
              missing: list | None = None) -> Geometry | None:
    """One <visual> / <collision>; a mesh whose file is missing is appended to ``missing`` and
    gives None when ``missing`` is a list (else it raises)."""
    g = el.find("geometry")
    if g is None or len(g) == 0:
        raise RobotModelError(f"{what} has no <geometry>")
    shape = g[0]
    T = _origin(el, what)
    rgba = _rgba(el.find("material"), materials, what)
    tag = shape.tag
    if tag == "box":
        return Geometry("box", _floats(shape.get("size"), 3, f"{what} box size"), T, rgba=rgba)
    if tag == "sphere":
        return Geometry("sphere", _floats(shape.get("radius"), 1, f"{what} sphere radius"), T, rgba=rgba)
    if tag in ("cylinder", "capsule"):
        r = _floats(shape.get("radius"), 1, f"{what} {tag} radius")[0]
        ln = _floats(shape.get("length"), 1, f"{what} {tag} length")[0]
        return Geometry(tag, (r, ln), T, rgba=rgba)
    if tag == "mesh":
        fn = shape.get("filename")
        if not fn:
            raise RobotModelError(f"{what}: <mesh> without filename")
        scale = _floats(shape.get("scale"), 3, f"{what} mesh scale", (1, 1, 1))
        if any(s == 0 for s in scale):
            raise RobotModelError(f"{what}: mesh scale {scale} has a zero factor")
        try:
            path = resolve_mesh_uri(fn, base_dir, package_dirs)
            if missing is not None:
                load_mesh_arrays(path)          # an empty, truncated or Git LFS pointer file counts as missing
        except RobotModelError:
            if missing is None:
                raise
            missing.append(fn)
            return None
        return Geometry("mesh", scale, T, mesh_path=path, rgba=rgba)
    raise RobotModelError(f"{what}: unknown geometry <{tag}>; use box, cylinder, sphere, capsule or mesh")


def load_urdf(path: str | os.PathLike, package_dirs=None, missing_meshes: str = "drop") -> RobotModel:
    """Load a URDF file into a :class:`RobotModel` (joint order: the file's).

    package_dirs: extra folders that contain (or are) the packages named in ``package://`` URIs.
    missing_meshes: "drop" (default: a mesh whose file is missing or unreadable is left out, the link
    keeps its other geometry, and ``model.notices`` names the files) or "error".
    Raises RobotModelError for an unreadable or malformed file, an unknown joint type, or links
    and joints that do not form a tree.
    """
    p, root = read_xml_root(path, "robot", "URDF")
    return _model_from_root(p, root, package_dirs, missing_meshes)


def load_xacro(path: str | os.PathLike, mappings: dict | None = None, package_dirs=None,
               missing_meshes: str = "drop") -> RobotModel:
    """Expand a xacro file with the ``xacro`` package (no ROS needed) and load the URDF.

    ``$(find pkg)`` is resolved by :func:`find_package` (the folder whose ``package.xml``
    declares ``pkg``, above or beside the file, or in ``package_dirs``); ``mappings`` are
    xacro arguments (``name:=value``). Raises RobotModelError with xacro's message when the
    expansion fails.
    """
    p = Path(path)
    if not p.is_file():
        raise RobotModelError(f"xacro file {p} does not exist")
    try:
        import xacro
        import xacro.substitution_args as subst
    except ImportError:
        raise RobotModelError("expanding xacro needs the 'xacro' package; run: pip install xacro") from None

    not_found: list[RobotModelError] = []

    def eval_find(pkg):
        found = find_package(pkg, p.parent, package_dirs)
        if found is None:
            not_found.append(RobotModelError(
                f"{p}: $(find {pkg}) names a package not found above or beside the file (no package.xml "
                f"declaring {pkg!r}); pass package_dirs= with its folder"))
            raise not_found[-1]
        return str(found)

    saved = subst._eval_find
    subst._eval_find = eval_find            # xacro's own lookup needs ROS's ament index
    try:
        doc = xacro.process_file(str(p), mappings=dict(mappings or {}))
        text = doc.toxml()
    except Exception as exc:                # xacro raises XacroException, NameError, ... with a message
        if not_found:                       # xacro wraps the lookup's own error: give that one
            raise not_found[0] from None
        raise RobotModelError(f"{p}: xacro cannot expand this file: {exc}") from None
    finally:
        subst._eval_find = saved
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise RobotModelError(f"{p}: the expanded xacro is not well-formed XML: {exc}") from None
    if root.tag != "robot":
        raise RobotModelError(f"{p}: the expanded xacro's root is <{root.tag}>, not <robot>")
    return _model_from_root(p, root, package_dirs, missing_meshes)


def _model_from_root(p: Path, root: ET.Element, package_dirs, missing_meshes: str) -> RobotModel:
    if missing_meshes not in ("drop", "error"):
        raise RobotModelError(f"missing_meshes must be 'drop' or 'error', not {missing_meshes!r}")
    missing: list | None = [] if missing_meshes == "drop" else None
    base_dir = p.parent
    name = root.get("name") or p.stem.replace(".urdf", "")
    materials: dict[str, tuple] = {}
    for m in root.findall("material"):
        c = m.find("color")
        if m.get("name") and c is not None and c.get("rgba"):
            materials[m.get("name")] = _floats(c.get("rgba"), 4, f"material {m.get('name')!r} colour")

    links: list[Link] = []
    for el in root.findall("link"):
        ln = el.get("name")
        if not ln:
            raise RobotModelError(f"{p}: a <link> has no name")
        vis = tuple(g for i, v in enumerate(el.findall("visual"))
                    if (g := _geometry(v, f"link {ln!r} visual {i}", base_dir, package_dirs, materials,
                                       missing)) is not None)
        col = tuple(g for i, c in enumerate(el.findall("collision"))
                    if (g := _geometry(c, f"link {ln!r} collision {i}", base_dir, package_dirs, materials,
                                       missing)) is not None)
        inertial = el.find("inertial")
        mass = 0.0
        if inertial is not None and inertial.find("mass") is not None:
            mass = _floats(inertial.find("mass").get("value"), 1, f"link {ln!r} mass")[0]
        links.append(Link(ln, vis, col, mass))

    joints: list[Joint] = []
    zero_velocity: list[str] = []
    floating: list[tuple[str, str, np.ndarray]] = []
    for el in root.findall("joint"):
        jn = el.get("name")
        jt = el.get("type")
        what = f"joint {jn!r}"
        if not jn:
            raise RobotModelError(f"{p}: a <joint> has no name")
        if jt not in _URDF_JOINT_TYPES:
            raise RobotModelError(f"{p}: {what} has unknown type {jt!r}; URDF joint types are "
                                  f"{', '.join(_URDF_JOINT_TYPES)}")
        par, chi = el.find("parent"), el.find("child")
        if par is None or chi is None or not par.get("link") or not chi.get("link"):
            raise RobotModelError(f"{p}: {what} needs <parent link=...> and <child link=...>")
        T = _origin(el, what)
        if jt == "floating":
            floating.append((par.get("link"), chi.get("link"), T))
            continue
        if jt == "planar":
            raise RobotModelError(f"{p}: {what} is planar, which is not supported; "
                                  "replace it with two prismatic joints and a revolute one")
        axis = _floats(el.find("axis").get("xyz") if el.find("axis") is not None else None,
                       3, f"{what} axis", (1, 0, 0))
        lower, upper, vel, eff = -math.inf, math.inf, math.inf, math.inf
        lim = el.find("limit")
        if lim is not None:
            if jt != "continuous":
                lower = _floats(lim.get("lower"), 1, f"{what} lower limit", (0.0,))[0]
                upper = _floats(lim.get("upper"), 1, f"{what} upper limit", (0.0,))[0]
            if lim.get("velocity") is not None:
                vel = _floats(lim.get("velocity"), 1, f"{what} velocity limit")[0]
                if vel == 0.0 and jt != "fixed":     # several published files write 0 for "not given"
                    vel = math.inf
                    zero_velocity.append(jn)
            if lim.get("effort") is not None:
                eff = _floats(lim.get("effort"), 1, f"{what} effort limit")[0]
        mim = el.find("mimic")
        mimic = None
        if mim is not None and jt != "fixed":
            if not mim.get("joint"):
                raise RobotModelError(f"{p}: {what} <mimic> has no joint")
            mimic = Mimic(mim.get("joint"),
                          _floats(mim.get("multiplier"), 1, f"{what} mimic multiplier", (1.0,))[0],
                          _floats(mim.get("offset"), 1, f"{what} mimic offset", (0.0,))[0])
        joints.append(Joint(jn, jt, par.get("link"), chi.get("link"), T, np.array(axis),
                            lower, upper, vel, eff, mimic))

    if not links:
        raise RobotModelError(f"{p} has no <link>")
    known = {lk.name for lk in links}
    for j in joints:
        for ln in (j.parent, j.child):
            if ln not in known:
                raise RobotModelError(f"{p}: joint {j.name!r} refers to unknown link {ln!r}")
    children = {j.child for j in joints}
    T_base = np.eye(4)
    if floating:
        if len(floating) > 1:
            raise RobotModelError(f"{p}: more than one floating joint")
        fpar, fchild, T_base = floating[0]
        if fpar in children or any(j.parent == fpar for j in joints):
            raise RobotModelError(f"{p}: a floating joint is only supported from the root link to the base")
        links = [lk for lk in links if lk.name != fpar]
        roots = [fchild]
        floating_base = True
    else:
        roots = [lk.name for lk in links if lk.name not in children]
        floating_base = bool(roots) and roots[0] != "world"
    if len(roots) != 1:
        raise RobotModelError(f"{p}: the links must form one tree; root candidates: {roots or 'none (a cycle)'}")
    notices = []
    if missing:
        uniq = sorted(set(missing))
        notices.append(f"{len(uniq)} mesh file(s) missing or unreadable, their geometry left out (collision uses "
                       f"the links' other geometry): {', '.join(uniq[:5])}{' ...' if len(uniq) > 5 else ''}")
    if zero_velocity:
        notices.append(f"velocity limit 0 read as 'not given' (no limit) for joints {', '.join(zero_velocity)}")
    return RobotModel(name=name, links=tuple(links), joints=tuple(joints), root_link=roots[0],
                      floating_base=floating_base, T_world_base_default=T_base, source=str(p),
                      notices=tuple(notices))
