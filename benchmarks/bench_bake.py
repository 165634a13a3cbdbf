"""Time to bake 10,000 frames x 25 bones: the core stages (issue 6 aim for the whole bake: under 2 s).

Run: ``.venv/dev/bin/python benchmarks/bench_bake.py [--frames N] [--repeat R]``

Stages, one function each (the Blender write is added after them by the Blender side):

1. ``make_poses``: synthetic solved poses (``poses.npz`` arrays): a smooth random joint-space path
   inside the joint limits, walking forwards (not timed as part of the bake);
2. ``build``: :func:`core.anim.human.human_animation` (batched FK, basis channels of the 19-bone rig);
3. ``cleanup``: :func:`core.anim.cleanup.run_cleanup` (smoothing 0.5, foot lock, heading face_-y);
4. ``retarget``: onto a 25-bone Mixamo-named rig (T-pose, random rolls);
5. ``fcurves``: :func:`core.anim.bake.fcurve_data` of the retargeted animation (25 bones, 7 channels).

Prints each stage's best and median time over ``--repeat`` runs and the total of the bests.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from dataclasses import fields  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from depth_mocap.core.anim.bake import fcurve_data  # noqa: E402
from depth_mocap.core.anim.bonemap import detect_bone_map  # noqa: E402
from depth_mocap.core.anim.cleanup import CleanupConfig, run_cleanup  # noqa: E402
from depth_mocap.core.anim.human import human_animation  # noqa: E402
from depth_mocap.core.anim.retarget import RetargetConfig, retarget  # noqa: E402
from depth_mocap.core.human.model import R_CAM_BODY_FACING, BodyDimensions, HumanModel  # noqa: E402
from depth_mocap.core.kin.so3 import matrix_to_quat_wxyz  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from anim_rigs import mixamo_skeleton  # noqa: E402


def make_poses(n_frames: int, fps: float = 30.0, seed: int = 0) -> dict:
    """poses.npz-like arrays of ``n_frames`` synthetic poses (OpenCV camera frame, default camera)."""
    dims = BodyDimensions.from_height(1.75)
    model = HumanModel.build(dims)
    rng = np.random.default_rng(seed)
    lo, hi = model.limits_rad[:, 0], model.limits_rad[:, 1]
    t = np.arange(n_frames) / fps
    # sum of a few slow sines per joint, squashed into the limits
    freqs = rng.uniform(0.1, 1.5, size=(3, len(lo)))
    phase = rng.uniform(0, 2 * np.pi, size=(3, len(lo)))
    s = np.sin(2 * np.pi * freqs[None] * t[:, None, None] + phase[None]).mean(1)
    mid, half = 0.5 * (lo + hi), 0.35 * (hi - lo)
    joints = np.clip(mid + half * s, lo, hi)
    root = np.column_stack([0.3 * np.sin(0.2 * t), 0.02 * np.sin(4 * t), 3.0 + 0.2 * np.sin(0.13 * t)])
    q = np.tile(matrix_to_quat_wxyz(R_CAM_BODY_FACING), (n_frames, 1))
    names = [f.name for f in fields(BodyDimensions)]
    return {"root_pos_m": root, "root_quat_wxyz": q, "joint_angles_rad": joints, "fps": np.array(fps),
            "segment_names": np.array(names), "segment_lengths_m": np.array([getattr(dims, n) for n in names]),
            "pose_valid": np.ones(n_frames, bool), "body": np.array("full")}


def stage_build(poses: dict):
    return human_animation(poses)


def stage_cleanup(anim):
    return run_cleanup(anim, CleanupConfig(smoothing=True, smoothing_amount=0.5, foot_lock=True, heading="face_-y"))


def target_rig():
    return mixamo_skeleton(BodyDimensions.from_height(1.8, thigh_m=0.47), 90.0, np.random.default_rng(1))


def stage_retarget(anim, target):
    bm = detect_bone_map(target.names, target.parents).bone_map
    return retarget(anim, target, bm, RetargetConfig())


def stage_fcurves(anim):
    return fcurve_data(anim, frame_start=1)


def _timed(fn, *args, repeat: int):
    times, out = [], None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn(*args)
        times.append(time.perf_counter() - t0)
    return out, min(times), float(np.median(times))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=10_000)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    poses = make_poses(args.frames)
    target = target_rig()
    print(f"{args.frames} frames; human rig 19 bones -> {len(target)}-bone Mixamo-named rig; best / median of {args.repeat}")
    anim, b1, m1 = _timed(stage_build, poses, repeat=args.repeat)
    res, b2, m2 = _timed(stage_cleanup, anim, repeat=args.repeat)
    fl = res.stats["foot_lock"] or {}
    rt, b3, m3 = _timed(stage_retarget, res.animation, target, repeat=args.repeat)
    curves, b4, m4 = _timed(stage_fcurves, rt.animation, repeat=args.repeat)
    keys = sum(len(c.co) for c in curves)
    rows = [("build (human_animation)", b1, m1), ("cleanup (smooth + foot lock + heading)", b2, m2),
            (f"retarget ({rt.animation.animated.sum()} mapped bones)", b3, m3),
            (f"fcurve_data ({len(curves)} curves, {keys} keys)", b4, m4)]
    for name, b, m in rows:
        print(f"  {name:45s} {b:7.3f} s  (median {m:.3f} s)")
    print(f"  {'total core (best)':45s} {b1 + b2 + b3 + b4:7.3f} s")
    print(f"  foot lock: {fl.get('contacts', 0)} contacts, slide {fl.get('slide_before_m', 0):.2f} m -> "
          f"{fl.get('slide_after_m', 0):.3f} m; retarget max direction error "
          f"{rt.diagnostics['max_direction_error_deg']:.1e} deg")


if __name__ == "__main__":
    main()
