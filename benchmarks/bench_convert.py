"""End-to-end frames per second of ``depth-mocap convert`` on the sample clip, per stage, one core.

Run: ``.venv/dev/bin/python benchmarks/bench_convert.py [--repeat 3] [--method features]``

Each repetition converts ``sample_depth/clip`` in this process (pip ``bpy``) into a temporary
folder, the way the command does, and times the stages: tracking (detection + solve), the
Blender scene (new file, the human rig, the bake into a new action, the key-point markers), the
BVH export and the .blend save. It prints clip frames per second end to end and per stage (best
and median over the repetitions) and the peak resident memory.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--method", default="fused", choices=("features", "lpicp", "icp", "fused"))
    ap.add_argument("--clip", default=str(ROOT / "sample_depth" / "clip"))
    args = ap.parse_args()

    import bpy

    import depth_mocap
    from depth_mocap.addon import api
    from depth_mocap.core.anim.cleanup import CleanupConfig
    from depth_mocap.core.pipeline import TrackConfig, track_job
    from depth_mocap.core.progress import drain

    bpy.ops.wm.read_factory_settings(use_empty=True)
    depth_mocap.register()
    rows = []
    n = 0
    for _ in range(args.repeat):
        with tempfile.TemporaryDirectory() as tmp:
            out = Path(tmp)
            t0 = time.perf_counter()
            outputs = drain(track_job(args.clip, TrackConfig(method=args.method)))
            outputs.write(out)
            t1 = time.perf_counter()
            bpy.ops.wm.read_factory_settings(use_empty=True)
            arm = api.create_human_rig(bpy.context, outputs)
            api.bake(bpy.context, arm, outputs, cleanup=CleanupConfig())
            api.show_keypoints(bpy.context, outputs)
            t2 = time.perf_counter()
            api.export_bvh(bpy.context, arm, out / "animation_rig.bvh")
            t3 = time.perf_counter()
            bpy.ops.wm.save_as_mainfile(filepath=str(out / "scene.blend"), check_existing=False)
            t4 = time.perf_counter()
            n = len(outputs.detections.frames)
            rows.append((t4 - t0, t1 - t0, t2 - t1, t3 - t2, t4 - t3))
    names = ("end to end", "track (detect + solve + files)", "scene (rig, bake, markers)", "BVH export", ".blend save")
    print(f"convert of {Path(args.clip).name} ({n} frames, method {args.method}), {args.repeat} runs, one core:")
    for k, name in enumerate(names):
        ts = [r[k] for r in rows]
        print(f"  {name:32s} best {min(ts):7.3f} s  median {statistics.median(ts):7.3f} s  "
              f"-> {n / min(ts):8.1f} clip frames/s (best)")
    print(f"  peak resident memory {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    from depth_mocap.addon import compat

    compat.exit_process(0)


if __name__ == "__main__":
    main()
