#!/usr/bin/env python3
"""Install a built extension zip into a pip ``bpy`` and prove it works there.

    .venv/bpy-5.0/bin/python tools/zip_smoke.py ZIP CLIP WORKDIR

Points Blender's user folders into WORKDIR *before* importing bpy (so ~/.config/blender is
never touched), adds a local extension repository, installs and enables the zip, imports
every bundled dependency inside that Blender (``fcl.fcl`` in particular: fcl only warns when
its compiled part is broken), runs ``mocap.import_clip`` on CLIP, and prints one JSON line
``SMOKE_RESULT {...}``. Exit status 0 only if everything worked.
"""
from __future__ import annotations

import json
import os
import sys
import traceback
from pathlib import Path


def main() -> int:
    zip_path, clip, work = (Path(a).resolve() for a in sys.argv[1:4])
    for var, sub in (("BLENDER_USER_RESOURCES", "resources"), ("BLENDER_USER_CONFIG", "config"),
                     ("BLENDER_USER_SCRIPTS", "scripts"), ("BLENDER_USER_EXTENSIONS", "extensions"),
                     ("BLENDER_USER_DATAFILES", "datafiles")):
        os.environ[var] = str(work / sub)
        (work / sub).mkdir(parents=True, exist_ok=True)
    import bpy  # noqa: E402

    result = {"blender": bpy.app.version_string, "python": sys.version.split()[0], "zip": zip_path.name}
    repo_dir = work / "repo"
    bpy.ops.preferences.extension_repo_add(name="smoke", type="LOCAL", use_custom_directory=True,
                                           custom_directory=str(repo_dir))
    repo = next(r for r in bpy.context.preferences.extensions.repos if r.name == "smoke")
    bpy.ops.extensions.package_install_files(filepath=str(zip_path), repo=repo.module, enable_on_install=True)
    pkg = f"bl_ext.{repo.module}.depth_mocap"
    result["enabled"] = pkg in bpy.context.preferences.addons.keys()
    mods = {}
    for name in ("fcl", "fcl.fcl", "cv2", "scipy", "scipy.spatial", "scipy.optimize", "trimesh",
                 "rosbags.rosbag1", "rosbags.typesys", "numpy"):
        try:
            m = __import__(name, fromlist=["_"])
            mods[name] = {"ok": True, "file": getattr(m, "__file__", None)}
        except Exception as exc:  # noqa: BLE001 - reported, not swallowed: the test fails on it
            mods[name] = {"ok": False, "error": f"{type(exc).__name__}: {exc}"}
    result["modules"] = mods
    import fcl
    import numpy as np

    box = fcl.CollisionObject(fcl.Box(1, 1, 1), fcl.Transform())
    ball = fcl.CollisionObject(fcl.Sphere(0.5), fcl.Transform(np.eye(3), np.array([2.0, 0, 0])))
    dist = fcl.distance(box, ball, fcl.DistanceRequest(), fcl.DistanceResult())
    result["fcl_distance"] = dist  # 2 - 0.5 - 0.5 = 1.0
    result["cv2_version"] = __import__("cv2").__version__
    result["bundled_from_extension"] = all(
        "extensions" in (mods[n]["file"] or "") for n in ("fcl", "cv2", "scipy", "trimesh") if mods[n]["ok"])
    ret = bpy.ops.mocap.import_clip(filepath=str(clip))
    result["import_operator"] = sorted(ret)
    clouds = [o for o in bpy.data.objects if "depth_mocap_clip" in o]
    result["cloud_objects"] = len(clouds)
    if clouds:
        o = clouds[0]
        counts = []
        for f in (bpy.context.scene.frame_start, bpy.context.scene.frame_start + 1):
            bpy.context.scene.frame_set(f)
            counts.append(len(o.data.vertices))
        result["cloud_vertices"] = counts
    result["cameras"] = len(bpy.data.cameras)
    result["images_sequence"] = [i.source for i in bpy.data.images]
    import importlib

    mod = importlib.import_module(pkg + ".addon.compat")
    result["compat"] = {"legacy_fcurves": mod.action_has_legacy_fcurves(), "slots": mod.action_has_slots(),
                        "cli_commands": mod.cli_commands_supported()}
    self_check = importlib.import_module(pkg + ".addon.selfcheck").run()
    result["selfcheck"] = self_check
    print("SMOKE_RESULT " + json.dumps(result), flush=True)
    ok = (result["enabled"] and all(m["ok"] for m in mods.values()) and abs(dist - 1.0) < 1e-6
          and result["import_operator"] == ["FINISHED"] and result["cloud_objects"] == 1 and self_check["ok"])
    return 0 if ok else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception:
        traceback.print_exc()
        sys.exit(3)
