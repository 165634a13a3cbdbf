"""core/ and rigs/ must never import Blender modules (checked in a fresh interpreter)."""
import json
import subprocess
import sys

CHECK = r"""
import importlib, json, pkgutil, sys
import depth_mocap
mods = []
for pkg_name in ("depth_mocap.core", "depth_mocap.rigs"):
    pkg = importlib.import_module(pkg_name)
    mods.append(pkg_name)
    for info in pkgutil.walk_packages(pkg.__path__, pkg_name + "."):
        importlib.import_module(info.name)
        mods.append(info.name)
import depth_mocap.cli
banned = [m for m in ("bpy", "mathutils", "bmesh", "gpu", "bpy_extras") if m in sys.modules]
print(json.dumps({"imported": mods, "banned": banned}))
"""


def test_core_and_rigs_import_without_blender():
    out = subprocess.run([sys.executable, "-c", CHECK], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout.strip().splitlines()[-1])
    assert res["banned"] == [], f"Blender modules loaded by core/rigs: {res['banned']}"
    # the walk really covered the packages (not a vacuous pass)
    assert "depth_mocap.core.clip.canonical" in res["imported"]
    assert "depth_mocap.core.camera" in res["imported"]
    assert "depth_mocap.rigs" in res["imported"]
