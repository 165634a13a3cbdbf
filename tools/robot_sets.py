#!/usr/bin/env python3
"""Prepare real humanoid robot model sets for the shared data folder the robot tests read.

    .venv/dev/bin/python tools/robot_sets.py --out ../shared/data/robots             # every set, then --check
    .venv/dev/bin/python tools/robot_sets.py --out DIR --set unitree_ros              # one set
    .venv/dev/bin/python tools/robot_sets.py --out DIR --mirrors DIR --max-vertices 120 --no-check

The makers' files are data from their own repositories: the project does not commit them. The
tests (``tests/real_robots.py``) read them from ``../shared/data/robots/<set>/`` or
``$DEPTH_MOCAP_ROBOT_SETS/<set>/`` and say so when they are absent. This tool makes such a
folder from local bare git mirrors (``<mirrors>/<owner>+<name>/repo``, default /work/.mirror)
at their HEAD, writing ``<out>/<set>/``:

* the model files (URDF, xacro, MJCF .xml, package.xml, CMakeLists.txt) BYTE FOR BYTE, each at
  its path inside its repository, so relative mesh paths, ``package://`` URIs (resolved by an
  ancestor folder named like the package), ``$(find pkg)`` and ``<compiler meshdir>`` still
  resolve;
* only the mesh files those model files reference, each replaced by a decimated version with
  the same name and format: the convex hull of the mesh, its vertices reduced to at most
  --max-vertices by farthest-point sampling (deterministic: it starts at the hull vertex
  farthest from the hull's centroid), and the convex hull of those (binary STL for .stl/.STL;
  .obj stays .obj). The robots' collision geometry is convex hulls anyway, so collisions stay
  nearly the same; visuals become coarse convex blobs;
* ``LICENSE``: the repository's own licence file, verbatim; ``SOURCE.md``: repository, commit,
  what was copied, what was missing, how meshes were decimated.

A mirror may list a file whose blob it does not hold (its snapshots lack files of 4 MiB and
more): such meshes are reported and skipped, and listed in SOURCE.md. The set folder is
deleted and rewritten on every run (nothing else is touched), and ``<out>/README.md`` is
regenerated. --check then compiles every vendored MJCF with MuJoCo and loads every URDF
with depth_mocap.core.robot.load_urdf (xacro files are only vendored, not expanded).
"""
from __future__ import annotations

import argparse
import io
import posixpath
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
MIRRORS = Path("/work/.mirror")


@dataclass(frozen=True)
class RobotSet:
    name: str
    repo: str  # owner/name on GitHub; the mirror folder is owner+name
    licence: str  # SPDX id, for the README
    models: tuple[str, ...]  # model files (globs allowed); their mesh references are followed
    extra: tuple[str, ...] = ()  # other files copied verbatim (package.xml, CMakeLists.txt)
    robots: str = ""  # what the set holds, for the README
    note: str = ""  # a line for SOURCE.md / README


SETS = (
    RobotSet(
        "unitree_mujoco", "unitreerobotics/unitree_mujoco", "BSD-3-Clause",
        ("unitree_robots/h1/h1.xml", "unitree_robots/h1_2/h1_2_handless.xml",
         "unitree_robots/g1/g1_29dof.xml"),
        robots="Unitree H1, H1-2 (handless), G1 29-DoF (MJCF)"),
    RobotSet(
        "unitree_ros", "unitreerobotics/unitree_ros", "BSD-3-Clause",
        ("robots/h1_description/urdf/h1.urdf", "robots/h2_description/H2.urdf"),
        extra=("robots/h1_description/package.xml", "robots/h1_description/CMakeLists.txt"),
        robots="Unitree H1 (URDF, package://h1_description), H2 (URDF, relative mesh paths)",
        note="H2.urdf is a full humanoid: 6-DoF legs, 3-DoF waist, 2-DoF head, 7-DoF arms "
             "and fixed hand links; robots/h2_description has no package.xml."),
    RobotSet(
        "booster_assets", "BoosterRobotics/booster_assets", "BSD-3-Clause",
        ("robots/T1/T1_23dof.urdf", "robots/T1/T1_23dof.xml"),
        robots="Booster T1 23-DoF (URDF and MJCF)"),
    RobotSet(
        "robotis_op3", "ROBOTIS-GIT/ROBOTIS-OP3-Common", "Apache-2.0",
        ("op3_description/urdf/*.xacro",),
        extra=("op3_description/package.xml",),
        robots="ROBOTIS OP3 (xacro; robotis_op3.urdf.xacro is the top file)",
        note="Only vendored, not expanded: expanding robotis_op3.urdf.xacro needs xacro (it "
             "uses $(find op3_description)). Its visuals reference meshes the mirror lacks "
             "(see its SOURCE.md), so a URDF expanded from it names mesh files that are not here."),
)

MESH_EXTS = {".stl", ".obj", ".dae", ".ply", ".off", ".glb", ".gltf"}


# ----------------------------------------------------------------------------- git
class Mirror:
    def __init__(self, path: Path):
        self.path = path
        self.commit = self._git("rev-parse", "HEAD").decode().strip()
        self.date = self._git("log", "-1", "--format=%cI", "HEAD").decode().strip()
        # path -> size (None: listed in the tree but the blob is absent from the mirror)
        self.files: dict[str, int | None] = {}
        for line in self._git("ls-tree", "-r", "-l", "-z", "HEAD").split(b"\0"):
            if not line:
                continue
            meta, p = line.split(b"\t", 1)
            mode, kind, _sha, size = meta.split()
            if kind != b"blob":
                continue
            self.files[p.decode()] = int(size) if size.isdigit() else None

    def _git(self, *args: str) -> bytes:
        return subprocess.run(["git", "-C", str(self.path), *args], check=True,
                              capture_output=True).stdout

    def read(self, p: str) -> bytes | None:
        """The blob at HEAD:p, or None when the mirror lacks it."""
        if p not in self.files:
            return None
        r = subprocess.run(["git", "-C", str(self.path), "cat-file", "blob", f"HEAD:{p}"],
                           capture_output=True)
        return r.stdout if r.returncode == 0 else None

    def glob(self, pattern: str) -> list[str]:
        rx = re.compile("^" + re.escape(pattern).replace(r"\*", "[^/]*") + "$")
        return sorted(p for p in self.files if rx.match(p))

    def dirs(self) -> set[str]:
        out = set()
        for p in self.files:
            d = posixpath.dirname(p)
            while d:
                out.add(d)
                d = posixpath.dirname(d)
        return out


# ----------------------------------------------------------------------------- references
_URDF_MESH = re.compile(r"<mesh\b[^>]*?\bfilename\s*=\s*[\"']([^\"']+)[\"']", re.S)
_XACRO_INCLUDE = re.compile(r"<xacro:include\b[^>]*?\bfilename\s*=\s*[\"']([^\"']+)[\"']", re.S)


def _package_dir(mirror: Mirror, model: str, pkg: str) -> str | None:
    d = posixpath.dirname(model)
    while d:
        if posixpath.basename(d) == pkg:
            return d
        d = posixpath.dirname(d)
    cands = sorted(d for d in mirror.dirs() if posixpath.basename(d) == pkg)
    with_xml = [d for d in cands if f"{d}/package.xml" in mirror.files]
    return (with_xml or cands or [None])[0]


def _resolve(mirror: Mirror, model: str, uri: str) -> str | None:
    """A URDF/xacro file reference -> repository path (None when it cannot be resolved)."""
    m = re.match(r"^(?:package://([^/]+)/|\$\(find ([^)\s]+)\)/)(.*)$", uri)
    if m:
        pkg = m.group(1) or m.group(2)
        base = _package_dir(mirror, model, pkg)
        return None if base is None else posixpath.normpath(posixpath.join(base, m.group(3)))
    if "$" in uri or "://" in uri or uri.startswith("/"):
        return None
    return posixpath.normpath(posixpath.join(posixpath.dirname(model), uri))


def references(mirror: Mirror, model: str, text: bytes) -> tuple[set[str], set[str], list[str]]:
    """(mesh paths, other model files to copy verbatim, unresolved references) of one file."""
    meshes: set[str] = set()
    others: set[str] = set()
    unresolved: list[str] = []
    s = text.decode("utf-8", "replace")
    root = None
    if model.endswith(".xml"):
        try:
            root = ET.fromstring(text)
        except ET.ParseError:
            root = None
    if root is not None and root.tag == "mujoco":
        mdir = posixpath.dirname(model)
        comp = root.find(".//compiler")
        assetdir = comp.get("assetdir", "") if comp is not None else ""
        meshdir = comp.get("meshdir", assetdir) if comp is not None else ""
        texdir = comp.get("texturedir", assetdir) if comp is not None else ""
        for el in root.iter():
            f = el.get("file")
            if not f:
                continue
            if el.tag == "mesh":
                meshes.add(posixpath.normpath(posixpath.join(mdir, meshdir, f)))
            elif el.tag in ("texture", "hfield", "skin"):
                others.add(posixpath.normpath(posixpath.join(mdir, texdir if el.tag == "texture"
                                                             else assetdir, f)))
            elif el.tag in ("include", "model"):
                others.add(posixpath.normpath(posixpath.join(mdir, f)))
        return meshes, others, unresolved
    for uri in _URDF_MESH.findall(s):
        p = _resolve(mirror, model, uri)
        (meshes.add(p) if p else unresolved.append(uri))
    for uri in _XACRO_INCLUDE.findall(s):
        p = _resolve(mirror, model, uri)
        (others.add(p) if p else unresolved.append(uri))
    return meshes, others, unresolved


# ----------------------------------------------------------------------------- decimation
def _fps(points: np.ndarray, k: int) -> np.ndarray:
    """Indices of k farthest-point samples (first: the point farthest from the centroid)."""
    first = int(np.argmax(np.linalg.norm(points - points.mean(axis=0), axis=1)))
    idx = [first]
    d = np.linalg.norm(points - points[first], axis=1)
    for _ in range(k - 1):
        i = int(np.argmax(d))
        idx.append(i)
        d = np.minimum(d, np.linalg.norm(points - points[i], axis=1))
    return np.array(idx)


def decimate(data: bytes, ext: str, max_vertices: int):
    """(decimated bytes, written format, original vertex count, hull vertex count, kept vertex
    count, kept / full hull volume)."""
    import trimesh

    ext = ext.lower().lstrip(".")
    mesh = trimesh.load(io.BytesIO(data), file_type=ext, force="mesh", process=True)
    pts = np.unique(np.asarray(mesh.vertices, dtype=np.float64), axis=0)
    try:
        full = trimesh.convex.convex_hull(pts)
    except Exception:  # flat or degenerate point set: let qhull joggle it
        full = trimesh.convex.convex_hull(pts, qhull_options="QbB Pp Qt QJ")
    hv = np.asarray(full.vertices)
    hull = full
    if len(hv) > max_vertices:
        sel = hv[_fps(hv, max_vertices)]
        try:
            hull = trimesh.convex.convex_hull(sel)
        except Exception:
            hull = trimesh.convex.convex_hull(sel, qhull_options="QbB Pp Qt QJ")
    ratio = float(hull.volume / full.volume) if full.volume > 0 else 1.0
    fmt = ext
    if ext == "dae":
        try:
            out = hull.export(file_type="dae")
        except Exception:
            fmt, out = "stl", hull.export(file_type="stl")
    else:
        fmt = "stl" if ext == "stl" else ext
        out = hull.export(file_type=fmt)
    if isinstance(out, str):
        out = out.encode()
    return out, fmt, len(mesh.vertices), len(hv), len(hull.vertices), ratio


# ----------------------------------------------------------------------------- one set
@dataclass
class Result:
    files: list[str] = field(default_factory=list)  # verbatim
    meshes: list[tuple[str, int, int, int, float, int, int, str]] = field(default_factory=list)
    missing: list[str] = field(default_factory=list)  # listed, blob absent
    absent: list[str] = field(default_factory=list)  # referenced, not in the repository
    unresolved: list[str] = field(default_factory=list)
    models: list[str] = field(default_factory=list)


def vendor_set(rs: RobotSet, mirrors: Path, out_root: Path, max_vertices: int) -> Result:
    mirror_path = mirrors / rs.repo.replace("/", "+") / "repo"
    if not mirror_path.is_dir():
        raise SystemExit(f"{rs.name}: no mirror at {mirror_path}")
    mirror = Mirror(mirror_path)
    dest = out_root / rs.name
    if dest.exists():
        shutil.rmtree(dest)
    dest.mkdir(parents=True)
    res = Result()

    def write(p: str, data: bytes) -> None:
        q = dest / p
        q.parent.mkdir(parents=True, exist_ok=True)
        q.write_bytes(data)

    models: list[str] = []
    for pat in rs.models:
        hits = mirror.glob(pat) if "*" in pat else [pat]
        if not hits:
            print(f"  {rs.name}: no file matches {pat}")
        models += hits
    res.models = list(models)
    queue = list(models) + list(rs.extra)
    seen: set[str] = set()
    meshes: set[str] = set()
    while queue:
        p = queue.pop(0)
        if p in seen:
            continue
        seen.add(p)
        data = mirror.read(p)
        if data is None:
            (res.missing if p in mirror.files else res.absent).append(p)
            print(f"  {rs.name}: SKIPPED {p} ({'blob absent from the mirror' if p in mirror.files else 'not in the repository'})")
            continue
        write(p, data)
        res.files.append(p)
        if p in rs.extra or posixpath.splitext(p)[1].lower() not in (".urdf", ".xacro", ".xml"):
            continue
        m, others, unresolved = references(mirror, p, data)
        meshes |= m
        queue += sorted(o for o in others if posixpath.splitext(o)[1].lower() not in MESH_EXTS)
        res.unresolved += [f"{p}: {u}" for u in unresolved]
        for u in unresolved:
            print(f"  {rs.name}: unresolved reference {u!r} in {p}")

    for p in sorted(meshes):
        data = mirror.read(p)
        if data is None:
            (res.missing if p in mirror.files else res.absent).append(p)
            why = "blob absent from the mirror (file of 4 MiB or more?)" if p in mirror.files \
                else "not in the repository"
            print(f"  {rs.name}: SKIPPED mesh {p} ({why})")
            continue
        out, fmt, nv, nh, nk, ratio = decimate(data, posixpath.splitext(p)[1], max_vertices)
        write(p, out)
        res.meshes.append((p, len(data), len(out), nv, ratio, nh, nk, fmt))

    lic = mirror.read("LICENSE")
    if lic is None:
        raise SystemExit(f"{rs.name}: the mirror has no LICENSE at HEAD")
    (dest / "LICENSE").write_bytes(lic)
    (dest / "SOURCE.md").write_text(source_md(rs, mirror, res, max_vertices))
    return res


def source_md(rs: RobotSet, mirror: Mirror, res: Result, max_vertices: int) -> str:
    url = f"https://github.com/{rs.repo}"
    orig = sum(m[1] for m in res.meshes)
    new = sum(m[2] for m in res.meshes)
    worst = min((m[4] for m in res.meshes), default=1.0)
    fmts = sorted({(posixpath.splitext(m[0])[1], m[7]) for m in res.meshes})
    L = [f"# {rs.name}", "",
         f"- Repository: {url}",
         f"- Commit: `{mirror.commit}` ({mirror.date})",
         f"- Licence: {rs.licence}; `LICENSE` here is the repository's own `LICENSE`, verbatim.",
         f"- Robots: {rs.robots}", ""]
    if rs.note:
        L += [rs.note, ""]
    L += ["## Copied byte for byte (unchanged), at their paths in the repository", ""]
    L += [f"- `{p}`" for p in res.files]
    L += ["", "## Meshes: decimated (NOT the original meshes)", "",
          f"{len(res.meshes)} mesh files referenced by the model files above, at their paths in "
          f"the repository and with their original names, each replaced by the convex hull of "
          f"the original mesh reduced to at most {max_vertices} vertices (farthest-point "
          f"sampling of the hull's vertices, then the convex hull of those; trimesh), written "
          f"as " + ", ".join(f"`{a}` -> {b.upper()}{' (binary)' if b == 'stl' else ''}"
                              for a, b in fmts) + ". "
          f"Original meshes {orig / 1e6:.1f} MB, decimated {new / 1e6:.2f} MB; the reduced "
          f"hulls keep at least {100 * worst:.1f}% of each full hull's volume. Meshes not "
          f"referenced by these model files were not copied.",
          ""]
    if res.missing or res.absent or res.unresolved:
        L += ["## Missing", ""]
        L += [f"- `{p}`: listed at this commit but absent from the mirror it was copied from "
              f"(large file), so not copied" for p in res.missing]
        L += [f"- `{p}`: referenced but not in the repository" for p in res.absent]
        L += [f"- unresolved reference {u}" for u in res.unresolved]
        L += [""]
    L += ["Regenerate: `.venv/dev/bin/python tools/robot_sets.py --out DIR --set " + rs.name + "`", ""]
    return "\n".join(L)


def readme_md(results: dict[str, Result]) -> str:
    L = ["# Robot model sets", "",
         "Real humanoid robot models, as their makers ship them, for tests that run without "
         "network. Model files (URDF, xacro, MJCF, package.xml) are byte-for-byte copies at "
         "their paths inside their repositories; the meshes they reference are DECIMATED "
         "stand-ins (convex hull, at most ~120 vertices, same file name and format), so visuals "
         "are coarse and collisions nearly unchanged. Each set has its repository's `LICENSE` "
         "and a `SOURCE.md` (commit, files, what was missing).", "",
         "Regenerate (reads the local git mirrors under /work/.mirror):", "",
         "    .venv/dev/bin/python tools/robot_sets.py --out DIR", "",
         "| set | robots | model files | meshes | licence |",
         "| --- | --- | --- | --- | --- |"]
    for rs in SETS:
        if rs.name not in results:
            continue
        r = results[rs.name]
        models = "<br>".join(f"`{m}`" for m in r.models)
        miss = f" ({len([p for p in r.missing if posixpath.splitext(p)[1].lower() in MESH_EXTS])} missing)" \
            if r.missing else ""
        L.append(f"| `{rs.name}` | {rs.robots} | {models} | {len(r.meshes)}{miss} | {rs.licence} |")
    L.append("")
    for rs in SETS:
        r = results.get(rs.name)
        if r and r.missing:
            L.append(f"- `{rs.name}`: not vendored (absent from the mirror): "
                     + ", ".join(f"`{posixpath.basename(p)}`" for p in r.missing) + ".")
        if r and rs.note:
            L.append(f"- `{rs.name}`: {rs.note}")
    L.append("")
    return "\n".join(L)


# ----------------------------------------------------------------------------- check
def check(out_root: Path, names: list[str]) -> bool:
    ok = True
    try:
        import mujoco
    except ImportError:
        mujoco = None
        print("check: mujoco not installed, MJCF not compiled")
    try:
        from depth_mocap.core.robot import load_urdf
    except ImportError as e:
        load_urdf = None
        print(f"check: depth_mocap not importable ({e}), URDF not loaded")
    for name in names:
        for p in sorted((out_root / name).rglob("*")):
            rel = p.relative_to(out_root)
            try:
                if p.suffix == ".xml" and mujoco and b"<mujoco" in p.read_bytes()[:4096]:
                    m = mujoco.MjSpec.from_file(str(p)).compile()
                    print(f"check: {rel}: MuJoCo compiles, nq={m.nq} nu={m.nu} nmesh={m.nmesh}")
                elif p.suffix == ".urdf" and load_urdf:
                    r = load_urdf(p)
                    print(f"check: {rel}: load_urdf ok, {len(r.joints)} joints, {len(r.links)} links")
            except Exception as e:  # noqa: BLE001 - report every failure
                ok = False
                print(f"check: {rel}: FAILED: {type(e).__name__}: {e}")
    return ok


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", action="append", choices=[s.name for s in SETS],
                    help="only this set (repeatable); default: every set")
    ap.add_argument("--mirrors", type=Path, default=MIRRORS,
                    help="folder of mirrors <owner>+<name>/repo (default %(default)s)")
    ap.add_argument("--out", type=Path, required=True, help="the robot sets' folder, e.g. ../shared/data/robots")
    ap.add_argument("--max-vertices", type=int, default=120)
    ap.add_argument("--no-check", action="store_true", help="skip the MuJoCo / load_urdf check")
    a = ap.parse_args(argv)
    chosen = [s for s in SETS if not a.set or s.name in a.set]
    results: dict[str, Result] = {}
    for rs in chosen:
        print(f"{rs.name}: {rs.repo}")
        results[rs.name] = r = vendor_set(rs, a.mirrors, a.out, a.max_vertices)
        size = sum(f.stat().st_size for f in (a.out / rs.name).rglob("*") if f.is_file())
        print(f"  {len(r.files)} files verbatim, {len(r.meshes)} meshes decimated "
              f"({sum(m[1] for m in r.meshes) / 1e6:.1f} MB -> {sum(m[2] for m in r.meshes) / 1e6:.2f} MB), "
              f"{len(r.missing)} missing; set total {size / 1e6:.2f} MB")
    if not a.set:
        (a.out / "README.md").write_text(readme_md(results))
    total = sum(f.stat().st_size for f in a.out.rglob("*") if f.is_file())
    print(f"total {a.out}: {total / 1e6:.2f} MB")
    if not a.no_check and not check(a.out, [s.name for s in chosen]):
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
