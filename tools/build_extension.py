#!/usr/bin/env python3
"""Build the DepthMocap extension zips, one per Blender line and platform.

    .venv/dev/bin/python tools/build_extension.py                 # every line, every platform
    .venv/dev/bin/python tools/build_extension.py --platform linux-x64 --line blender-4.2

Lines (one zip per line: Blender 4.2.0's installer ignores a wheel's Python tag, so cp311 and
cp313 builds of a package never share a zip):
  blender-4.2   Blender 4.2 LTS - 5.0  (Python 3.11, numpy 1.26)  requirements/extension-py311.txt
  blender-5.1   Blender 5.1 and later  (Python 3.13, numpy 2.x)   requirements/extension-py313.txt
Every dependency except numpy (Blender ships it) is bundled as wheels downloaded with pip
(``--no-deps``: the requirements file is the full pinned closure). Each zip is built and then
validated with Blender's own packager (``bl_pkg/cli/blender_ext.py`` from the pip bpy module).
Wheels are cached in build/wheels/ (or --wheel-cache); zips land in dist/<line>/ (or --out).
"""
from __future__ import annotations

import argparse
import glob
import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


@dataclass(frozen=True)
class Line:
    name: str
    python_version: str  # pip --python-version
    requirements: str
    version_min: str
    version_max: str | None  # exclusive
    packager_env: str  # .venv whose bpy provides blender_ext.py for validation


LINES = {
    "blender-4.2": Line("blender-4.2", "3.11", "requirements/extension-py311.txt", "4.2.0", "5.1.0", "dev"),
    "blender-5.1": Line("blender-5.1", "3.13", "requirements/extension-py313.txt", "5.1.0", None, "bpy-5.3"),
}

# Blender platform -> pip platform tags, most compatible (oldest OS) first: pip prefers the
# earlier tags, so a wheel built for an older OS wins over one needing a newer OS.
PLATFORMS = {
    "linux-x64": ["manylinux2014_x86_64", "manylinux_2_17_x86_64", "manylinux_2_24_x86_64",
                  "manylinux_2_27_x86_64", "manylinux_2_28_x86_64"],
    "windows-x64": ["win_amd64"],
    "macos-arm64": ["macosx_11_0_arm64", "macosx_12_0_arm64", "macosx_13_0_arm64"],
    "macos-x64": ["macosx_10_9_x86_64", "macosx_10_13_x86_64", "macosx_10_14_x86_64", "macosx_10_15_x86_64",
                  "macosx_11_0_x86_64", "macosx_12_0_x86_64", "macosx_13_0_x86_64"],
}

# Requirements a platform has no wheels for (the code runs without them: numba only compiles the
# detector's kernels, core/detect/accel.py falls back to their numpy forms with the same results;
# without MuJoCo, MJCF robot files are refused with a message to use the robot's URDF).
SKIP_ON_PLATFORM = {"macos-x64": ("numba", "llvmlite", "mujoco-core")}

# What goes into the zip (everything else of the checkout stays out).
PACKAGE_ITEMS = ["__init__.py", "cli.py", "blender_manifest.toml", "LICENSE", "README.md",
                 "addon", "core", "operators", "rigs", "sample_depth"]


def blender_ext(env: str) -> tuple[str, str]:
    """(python, blender_ext.py) of the pip bpy in .venv/<env> (falls back to the dev env)."""
    for e in (env, "dev"):
        py = ROOT / ".venv" / e / "bin" / "python"
        hits = sorted(glob.glob(str(ROOT / ".venv" / e / "lib" / "python3.*" / "site-packages" / "bpy" / "*"
                                    / "scripts" / "addons_core" / "bl_pkg" / "cli" / "blender_ext.py")))
        if py.exists() and hits:
            return str(py), hits[-1]
    sys.exit("error: no pip bpy found for Blender's packager; run tools/setup_env.sh first")


def download_wheels(line: Line, platform: str, cache: Path) -> list[Path]:
    out = cache / line.name / platform
    skip = SKIP_ON_PLATFORM.get(platform, ())
    lines = (ROOT / line.requirements).read_text().splitlines(keepends=True)
    want = "".join(ln for ln in lines if re.split(r"[=<>!~ ;]", ln.strip(), maxsplit=1)[0].lower() not in skip)
    stamp = out / ".stamp"
    if stamp.exists() and stamp.read_text() == want:
        return sorted(out.glob("*.whl"))
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    req = out / "requirements.txt"  # the line's pins less what this platform has no wheels for
    req.write_text(want)
    cmd = [sys.executable, "-m", "pip", "download", "--quiet", "--no-deps", "--only-binary=:all:",
           "--python-version", line.python_version, "--implementation", "cp", "-d", str(out), "-r", str(req)]
    for tag in PLATFORMS[platform]:
        cmd += ["--platform", tag]
    print(f"[build] downloading wheels for {line.name} {platform}", flush=True)
    subprocess.run(cmd, check=True)
    wheels = sorted(out.glob("*.whl"))
    if any(w.name.startswith("numpy-") for w in wheels):
        sys.exit("error: numpy must not be bundled (Blender ships it)")
    stamp.write_text(want)
    return wheels


def stage(line: Line, platforms: list[str], wheels: dict[str, list[Path]], stage_dir: Path) -> Path:
    shutil.rmtree(stage_dir, ignore_errors=True)
    stage_dir.mkdir(parents=True)
    for item in PACKAGE_ITEMS:
        src = ROOT / item
        if src.is_dir():
            shutil.copytree(src, stage_dir / item, ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        elif src.exists():
            shutil.copy2(src, stage_dir / item)
    (stage_dir / "wheels").mkdir()
    names = []
    for plat in platforms:
        for w in wheels[plat]:
            if not (stage_dir / "wheels" / w.name).exists():
                shutil.copy2(w, stage_dir / "wheels" / w.name)
                names.append(w.name)
    manifest = (ROOT / "blender_manifest.toml").read_text()
    manifest = re.sub(r'^blender_version_min = .*$', f'blender_version_min = "{line.version_min}"', manifest, flags=re.M)
    extra = []
    if line.version_max:
        extra.append(f'blender_version_max = "{line.version_max}"')
    extra.append("platforms = [" + ", ".join(f'"{p}"' for p in platforms) + "]")
    extra.append("wheels = [\n" + "".join(f'  "./wheels/{n}",\n' for n in sorted(names)) + "]")
    manifest = manifest.replace("[permissions]", "\n".join(extra) + "\n\n[permissions]", 1)
    (stage_dir / "blender_manifest.toml").write_text(manifest)
    return stage_dir


def build_line(line: Line, platforms: list[str], out_dir: Path, cache: Path) -> list[Path]:
    wheels = {p: download_wheels(line, p, cache) for p in platforms}
    sdir = stage(line, platforms, wheels, out_dir / ".stage" / line.name)
    py, tool = blender_ext(line.packager_env)
    out = out_dir / line.name
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    subprocess.run([py, tool, "validate", str(sdir)], check=True)
    cmd = [py, tool, "build", "--source-dir", str(sdir)]
    if len(platforms) > 1:
        cmd += ["--output-dir", str(out), "--split-platforms"]
    else:
        cmd += ["--output-filepath", str(out / f"depth_mocap-{_version()}-{platforms[0].replace('-', '_')}.zip")]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    shutil.rmtree(out_dir / ".stage", ignore_errors=True)
    zips = sorted(out.glob("*.zip"))
    for z in zips:
        subprocess.run([py, tool, "validate", str(z)], check=True)
        print(f"[build] {z.relative_to(out_dir.parent) if out_dir.parent in z.parents else z} "
              f"({z.stat().st_size / 1e6:.1f} MB)", flush=True)
    return zips


def _version() -> str:
    m = re.search(r'^version = "([^"]+)"', (ROOT / "blender_manifest.toml").read_text(), re.M)
    return m.group(1)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--line", action="append", choices=sorted(LINES), help="default: all")
    ap.add_argument("--platform", action="append", choices=sorted(PLATFORMS), help="default: all")
    ap.add_argument("--out", default=str(ROOT / "dist"))
    ap.add_argument("--wheel-cache", default=str(ROOT / "build" / "wheels"))
    args = ap.parse_args(argv)
    out = Path(args.out).resolve()
    for name in args.line or sorted(LINES):
        build_line(LINES[name], args.platform or list(PLATFORMS), out, Path(args.wheel_cache))
    return 0


if __name__ == "__main__":
    sys.exit(main())
