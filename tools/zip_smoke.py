#!/usr/bin/env python3
"""Install a built extension zip into a pip ``bpy`` and prove it works there.

    .venv/bpy-5.0/bin/python tools/zip_smoke.py ZIP CLIP WORKDIR

Points Blender's user folders into WORKDIR *before* importing bpy (so ~/.config/blender is
never touched), adds a local extension repository, installs and enables the zip, imports
every bundled dependency inside that Blender (``fcl.fcl`` in particular: fcl only warns when
its compiled part is broken), solves one LP-ICP labeling LP through the bundled highspy, runs
``mocap.import_clip`` on CLIP, then the animation workflow on the first 30 frames of CLIP through
the operators (``mocap.track``, ``mocap.create_rig``,
``mocap.bake``, ``mocap.show_keypoints``, ``mocap.export_bvh``), reading the baked keys back with
``foreach_get`` and comparing them with core's F-curve arrays: this is where the compat shims for
actions (legacy F-curves, slots, channelbags) run on every Blender line. Prints one JSON line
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
    for name in ("fcl", "fcl.fcl", "cv2", "scipy", "scipy.spatial", "scipy.optimize", "highspy", "trimesh",
                 "rosbags.rosbag1", "rosbags.typesys", "numba", "mujoco", "xacro", "yaml", "collada", "numpy"):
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
        "extensions" in (mods[n]["file"] or "") for n in ("fcl", "cv2", "scipy", "highspy", "trimesh", "numba")
        if mods[n]["ok"])
    # the detector's compiled kernels (core/detect/accel.py: numba) load inside this Blender
    result["kernel_backend"] = __import__(pkg + ".core.detect.accel", fromlist=["_"]).backend()
    result["labeling"] = _labeling_lp(pkg)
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
    try:
        result["anim"] = _animation_workflow(pkg, clip, work)
    except Exception as exc:  # noqa: BLE001 - reported in the result; the test fails on it
        result["anim"] = {"ok": False, "error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc()[-2000:]}
    print("SMOKE_RESULT " + json.dumps(result), flush=True)
    ok = (result["enabled"] and all(m["ok"] for m in mods.values()) and abs(dist - 1.0) < 1e-6
          and result["import_operator"] == ["FINISHED"] and result["cloud_objects"] == 1 and self_check["ok"]
          and result["anim"]["ok"] and result["labeling"]["ok"])
    return 0 if ok else 1


def _labeling_lp(pkg: str) -> dict:
    """One LP-ICP labeling LP (Eq. 5.1-5.6) through the bundled highspy: a chain of 4 segments where
    smoothing overrules segment 1's slight preference for label 1."""
    import importlib

    import numpy as np

    try:
        fit = importlib.import_module(pkg + ".core.fit")
        segments = importlib.import_module(pkg + ".core.fit.segments")
        seg = segments.Segments(np.arange(4), 4, np.zeros((4, 3)), np.ones(4, np.int64),
                                np.array([[0, 1], [1, 2], [2, 3]]), np.zeros(3), np.ones(3), 1)
        costs = np.array([[0.0, 1.0], [0.003, 0.0], [0.0, 1.0], [1.0, 0.0]])
        res = fit.label_segments(seg, costs, config=fit.LabelingConfig(smoothness_m2=0.01))
        labels = res.segment_label.tolist()
        return {"ok": labels == [0, 0, 0, 1] and res.integral, "labels": labels, "objective": res.objective}
    except Exception as exc:  # noqa: BLE001 - reported in the result; the test fails on it
        return {"ok": False, "error": f"{type(exc).__name__}: {exc}", "trace": traceback.format_exc()[-2000:]}


def _animation_workflow(pkg: str, clip: Path, work: Path) -> dict:
    """Track a 30-frame cut of ``clip``, create the rig and bake through the operators; compare the
    baked keys (foreach_get) with core's FCurveData. Returns figures and ``ok``."""
    import importlib

    import bpy
    import numpy as np

    canonical = importlib.import_module(pkg + ".core.clip.canonical")
    compat = importlib.import_module(pkg + ".addon.compat")
    anim_bake = importlib.import_module(pkg + ".core.anim.bake")
    human = importlib.import_module(pkg + ".core.anim.human")
    pipeline = importlib.import_module(pkg + ".core.pipeline")

    src = canonical.CanonicalClip(clip)
    short = work / "short_clip"
    canonical.write_canonical_clip(short, (src.depth_m(i) for i in range(min(30, len(src)))), src.intrinsics,
                                   src.fps, overwrite=True)
    bpy.ops.wm.read_homefile(use_empty=True)  # a clean file; the preferences (the enabled extension) stay
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = int(round(src.fps)), 1.0
    s = scene.depth_mocap
    s.cleanup.smoothing, s.cleanup.foot_lock = False, False  # compare the raw solve with core's curves
    out: dict = {}
    out["track"] = sorted(bpy.ops.mocap.track(filepath=str(short), out_dir=str(work / "short_track")))
    out["create_rig"] = sorted(bpy.ops.mocap.create_rig())
    out["bake"] = sorted(bpy.ops.mocap.bake())
    rig = s.rig
    got = {}
    for fc in compat.action_fcurves_of(rig):
        co = np.zeros(2 * len(fc.keyframe_points), np.float32)
        fc.keyframe_points.foreach_get("co", co)
        got[(fc.data_path, fc.array_index)] = co.reshape(-1, 2)
    arrays = pipeline.load_outputs(s.track_dir).arrays
    want = {(c.data_path, c.index): c.co
            for c in anim_bake.fcurve_data(human.human_animation(arrays), 1, scene.render.fps)}
    out["fcurves"] = [len(got), len(want)]
    out["max_key_difference"] = (max(float(np.abs(got[k] - want[k]).max()) for k in want)
                                 if got.keys() == want.keys() else None)
    out["slot"] = (rig.animation_data.action_slot.name_display if compat.action_has_slots() else None)
    out["show_keypoints"] = sorted(bpy.ops.mocap.show_keypoints())
    out["markers"] = sum(1 for o in bpy.data.objects if "depth_mocap_keypoint" in o)
    bvh = work / "short.bvh"
    bpy.context.view_layer.objects.active = rig
    out["export_bvh"] = sorted(bpy.ops.mocap.export_bvh(filepath=str(bvh)))
    out["bvh_bytes"] = bvh.stat().st_size if bvh.exists() else 0
    out["ok"] = (out["track"] == out["create_rig"] == out["bake"] == out["show_keypoints"] == out["export_bvh"]
                 == ["FINISHED"] and out["max_key_difference"] is not None and out["max_key_difference"] < 1e-5
                 and len(want) > 20 and out["markers"] == 14 and out["bvh_bytes"] > 1000)
    return out


if __name__ == "__main__":
    try:
        sys.exit(main())
    except Exception:
        traceback.print_exc()
        sys.exit(3)
