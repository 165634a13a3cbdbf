#!/usr/bin/env python3
"""Blender side of the bake benchmark: writing F-curve arrays as an action (pip bpy).

    .venv/dev/bin/python benchmarks/bench_bake_blender.py [--frames 10000] [--bones 25] [--repeat 3]
    .venv/dev/bin/python benchmarks/bench_bake_blender.py --pipeline [--frames 10000]

Builds a chain armature of B bones with :func:`addon.armature.create_armature`, makes FCurveData
for N frames (4 quaternion curves per bone, 3 location curves on the root: 4 B + 3 curves) and
times :func:`addon.bake.write_action` (new action, bulk ``keyframe_points.add`` + ``foreach_set``,
``fcurve.update()``), then reads every curve back with ``foreach_get`` and checks it. Prints one
line per repeat and the best / median. The core stages (building and cleaning the animation,
``fcurve_data``) are timed by ``benchmarks/bench_bake.py``; ``--pipeline`` runs its stages
(build, clean-up, retarget onto a 25-bone Mixamo-named rig, fcurve_data) and then this write onto
that rig in Blender, and prints the whole bake's time.
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _isolate_user_folders() -> None:
    base = Path(tempfile.mkdtemp(prefix="depth_mocap_bench_user_"))
    for var, sub in (("BLENDER_USER_RESOURCES", "resources"), ("BLENDER_USER_CONFIG", "config"),
                     ("BLENDER_USER_SCRIPTS", "scripts"), ("BLENDER_USER_EXTENSIONS", "extensions"),
                     ("BLENDER_USER_DATAFILES", "datafiles")):
        os.environ.setdefault(var, str(base / sub))


def synthetic_curves(n_frames: int, n_bones: int, seed: int = 0):
    """(Skeleton, list[FCurveData]): a chain of bones and smooth random quaternion / root curves."""
    from depth_mocap.core.anim.types import FCurveData, Skeleton

    rest = np.tile(np.eye(4), (n_bones, 1, 1))
    rest[:, 2, 3] = 0.1 * np.arange(n_bones)
    names = tuple(f"bone_{i:02d}" for i in range(n_bones))
    skel = Skeleton(names, np.arange(n_bones) - 1, rest, np.full(n_bones, 0.1))
    rng = np.random.default_rng(seed)
    frames = 1.0 + np.arange(n_frames, dtype=np.float64)
    curves = []
    for name in names:
        q = np.cumsum(rng.normal(scale=0.01, size=(n_frames, 4)), axis=0) + (1.0, 0.0, 0.0, 0.0)
        q /= np.linalg.norm(q, axis=1, keepdims=True)
        for k in range(4):
            curves.append(FCurveData(f'pose.bones["{name}"].rotation_quaternion', k, name,
                                     np.column_stack([frames, q[:, k]])))
    loc = np.cumsum(rng.normal(scale=0.002, size=(n_frames, 3)), axis=0)
    for k in range(3):
        curves.append(FCurveData(f'pose.bones["{names[0]}"].location', k, names[0], np.column_stack([frames, loc[:, k]])))
    return skel, curves


def time_write(skel, curves) -> tuple[float, float]:
    """Seconds to write ``curves`` as a new action on a fresh armature of ``skel``, and the largest
    difference of the keys read back with foreach_get (a check, not a timing)."""
    import bpy

    from depth_mocap.addon import bake
    from depth_mocap.addon.armature import create_armature

    bpy.ops.wm.read_factory_settings(use_empty=True)
    obj = create_armature(bpy.context, skel, "bench")
    t0 = time.perf_counter()
    bake.write_action(obj, curves, "bench")
    dt = time.perf_counter() - t0
    got = bake.read_fcurves(obj)
    err = max(float(np.abs(got[(c.data_path, c.index)] - c.co).max()) for c in curves)
    return dt, err


def _pipeline(frames: int, repeat: int) -> None:
    """The core stages of bench_bake.py, then the Blender write, on the same 10,000-frame bake."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_bake as core_bench

    poses = core_bench.make_poses(frames)
    target = core_bench.target_rig()
    stages = []
    t0 = time.perf_counter()
    anim = core_bench.stage_build(poses)
    stages.append(("build", time.perf_counter() - t0))
    t0 = time.perf_counter()
    cleaned = core_bench.stage_cleanup(anim).animation
    stages.append(("cleanup", time.perf_counter() - t0))
    t0 = time.perf_counter()
    rt = core_bench.stage_retarget(cleaned, target)
    stages.append(("retarget", time.perf_counter() - t0))
    t0 = time.perf_counter()
    curves = core_bench.stage_fcurves(rt.animation)
    stages.append(("fcurve_data", time.perf_counter() - t0))
    writes = [time_write(target, curves) for _ in range(repeat)]
    best_write = min(w[0] for w in writes)
    stages.append((f"write_action (best of {repeat})", best_write))
    keys = sum(len(c.co) for c in curves)
    print(f"{frames} frames onto a {len(target)}-bone rig: {len(curves)} curves, {keys / 1e6:.2f} M keys")
    for name, dt in stages:
        print(f"  {name:28s} {dt:7.3f} s")
    print(f"  {'whole bake':28s} {sum(dt for _, dt in stages):7.3f} s (aim: under 2 s); "
          f"read-back max difference {max(w[1] for w in writes):.1e}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--bones", type=int, default=25)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--pipeline", action="store_true", help="core stages of bench_bake.py + the write")
    args = ap.parse_args(argv)
    _isolate_user_folders()
    import bpy

    from depth_mocap.addon import compat

    if args.pipeline:
        _pipeline(args.frames, args.repeat)
        compat.exit_process(0)
        return 0

    skel, curves = synthetic_curves(args.frames, args.bones)
    keys = sum(len(c.co) for c in curves)
    print(f"Blender {bpy.app.version_string}: write {len(curves)} curves x {args.frames} frames "
          f"({keys / 1e6:.2f} M keys, {args.bones} bones)")
    times = []
    for r in range(args.repeat):
        dt, err = time_write(skel, curves)
        times.append(dt)
        print(f"  run {r + 1}: {dt:.3f} s ({keys / dt / 1e6:.2f} M keys/s), read-back max difference {err:.1e}")
    print(f"write_action: best {min(times):.3f} s, median {statistics.median(times):.3f} s")
    compat.exit_process(0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
