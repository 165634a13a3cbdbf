"""Frames per second of the key-point detector per stage, single-threaded, with peak memory.

Run: ``.venv/dev/bin/python benchmarks/bench_detect.py [--seconds S] [--take 02_07 --start 180]
[--repeat R] [--sizes 176x144,320x240,640x480] [--profile [N]]``

For 176x144 (sr3000), 320x240 (kinect_v1 x 0.5) and 640x480 (kinect_v1), full-body and
upper-body mode, it simulates a clip (noise on, floor, 0.5 s T-pose hold + 0.5 s blend, then
``--seconds`` of a CMU take; default 02_07 swordplay from frame 180) once, untimed, then runs
``KeypointDetector.process`` over its frames in order (``--repeat`` passes, each with a fresh
detector; the fastest pass is reported and the median pass's total too) and prints, from each
frame's ``diagnostics["timing_s"]``, frames per second of every stage (segment, template, skeleton,
occlusion, export: frames / seconds spent in the stage) and in total (frames / wall time of
``process``), the CPU time per frame of the process (``time.process_time``: less sensitive than
wall time to other jobs on a shared machine, though not to hyper-threading or cache contention),
plus the median error and detection rate so a fast but broken run shows; then the same stages in
milliseconds per frame.
Peak memory: the peak traced Python allocation of one extra pass over 20 frames per
configuration (tracemalloc, not timed) and the process's maximum resident set (ru_maxrss).
``--profile`` adds a cProfile of one pass of the first size in full-body mode (top N functions by
own time, default 25).
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import io  # noqa: E402
import pstats  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import tracemalloc  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from depth_mocap.core.detect import DetectConfig, KeypointDetector, accel  # noqa: E402
from depth_mocap.core.evaluate import evaluate_keypoints  # noqa: E402
from depth_mocap.core.keypoints import KEYPOINT_NAMES, UPPER_BODY_KEYPOINTS  # noqa: E402
from depth_mocap.core.sim import SimulationConfig, simulate_in_memory  # noqa: E402
from depth_mocap.core.sim.scenarios import cmu_window  # noqa: E402

STAGES = ("segment", "template", "skeleton", "occlusion", "export")
CAMERAS = (("176x144", "sr3000", 1.0), ("320x240", "kinect_v1", 0.5), ("640x480", "kinect_v1", 1.0))


def _simulate(motion, camera: str, scale: float):
    cfg = SimulationConfig(camera=camera, scale=scale, fps=30.0, tpose_hold_s=0.5, tpose_blend_s=0.5, seed=0)
    clip, res = simulate_in_memory(motion, cfg)
    return [(i, float(clip.timestamps_s[i]), clip.depth_m(i)) for i in range(len(clip))], res


def _run(intr, cfg: DetectConfig, frames):
    """One pass of a fresh detector: (frame key-points, seconds per stage, wall seconds, CPU seconds)."""
    det = KeypointDetector(intr, cfg)
    stage_s = dict.fromkeys(STAGES, 0.0)
    total_s = 0.0
    out = []
    c0 = time.process_time()
    for index, time_s, depth in frames:
        t0 = time.perf_counter()
        fk = det.process(depth, time_s, index)
        total_s += time.perf_counter() - t0
        for k, v in fk.diagnostics.get("timing_s", {}).items():
            if k in stage_s:
                stage_s[k] += float(v)
        out.append(fk)
    return out, stage_s, total_s, time.process_time() - c0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds of motion after the T-pose")
    ap.add_argument("--take", default="02_07")
    ap.add_argument("--start", type=int, default=180, help="first frame of the take (120 Hz)")
    ap.add_argument("--repeat", type=int, default=1, help="timed passes per configuration (the fastest is shown)")
    ap.add_argument("--sizes", default=",".join(c[0] for c in CAMERAS),
                    help="comma-separated image sizes among " + ", ".join(c[0] for c in CAMERAS))
    ap.add_argument("--profile", type=int, nargs="?", const=25, default=0, metavar="N",
                    help="also print a cProfile (top N by own time) of one full-body pass of the first size")
    args = ap.parse_args(argv)
    known = {c[0]: c for c in CAMERAS}
    sizes = [s.strip() for s in args.sizes.split(",") if s.strip()]
    bad = [s for s in sizes if s not in known]
    if bad or not sizes:
        ap.error(f"unknown size(s) {', '.join(bad) or '(none)'}; use some of {', '.join(known)}")
    if args.repeat < 1:
        ap.error("--repeat must be at least 1")
    motion = cmu_window(args.take, args.start, args.start + int(round(args.seconds * 120)))
    print(f"key-point detector benchmark: {args.take} from frame {args.start}, {args.seconds:g} s + 1 s T-pose, "
          f"single thread, {args.repeat} timed pass(es) per configuration (fastest shown), numpy {np.__version__}, "
          f"opencv {cv2.__version__}, python {sys.version.split()[0]}, compiled kernels: {accel.backend()} "
          f"(DEPTH_MOCAP_NUMBA=0 selects numpy)")
    head = (f"{'image':8s} {'body':5s} {'frames':>6s} " + " ".join(f"{s + ' fps':>13s}" for s in STAGES)
            + f" {'total fps':>9s} {'ms/frame':>8s} {'median fps':>10s} {'cpu ms/fr':>9s} {'median cm':>9s}"
            f" {'found %':>7s} {'traced MB':>9s}")
    print(head)
    rows_ms = []
    profile_input = None
    for label in sizes:
        _, camera, scale = known[label]
        frames, res = _simulate(motion, camera, scale)
        if profile_input is None:
            profile_input = (label, res.intrinsics, frames)
        for body in ("full", "upper"):
            cfg = DetectConfig(body=body)
            _run(res.intrinsics, cfg, frames[:5])  # warm-up (imports, caches)
            passes = [_run(res.intrinsics, cfg, frames) for _ in range(args.repeat)]
            fks, stage_s, total_s, cpu_s = min(passes, key=lambda p: p[2])
            median_total = statistics.median(p[2] for p in passes)
            tracemalloc.start()
            _run(res.intrinsics, cfg, frames[:20])
            peak = tracemalloc.get_traced_memory()[1] / 2**20
            tracemalloc.stop()
            n = len(frames)
            pts = np.stack([f.points_cam_m for f in fks])
            vis = np.stack([f.visible for f in fks])
            found = np.array([f.person_found for f in fks])
            names = UPPER_BODY_KEYPOINTS if body == "upper" else KEYPOINT_NAMES
            e = evaluate_keypoints(pts, res.keypoints_cam_m, res.keypoints_visible, names=names, visible=vis,
                                   person_found=found)
            fps = " ".join(f"{(n / stage_s[s] if stage_s[s] > 0 else float('inf')):13.1f}" for s in STAGES)
            print(f"{label:8s} {body:5s} {n:6d} {fps} {n / total_s:9.1f} {1000 * total_s / n:8.2f} "
                  f"{n / median_total:10.1f} {1000 * cpu_s / n:9.2f} "
                  f"{100 * e.median_m:9.1f} {100 * e.detection_rate:7.1f} {peak:9.1f}")
            rows_ms.append((label, body, [1000 * stage_s[s] / n for s in STAGES], 1000 * total_s / n))
    print("milliseconds per frame (fastest pass):")
    print(f"{'image':8s} {'body':5s} " + " ".join(f"{s + ' ms':>12s}" for s in STAGES) + f" {'total ms':>9s}")
    for label, body, ms, tot in rows_ms:
        print(f"{label:8s} {body:5s} " + " ".join(f"{v:12.2f}" for v in ms) + f" {tot:9.2f}")
    print(f"peak resident memory of the process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    if args.profile and profile_input is not None:
        label, intr, frames = profile_input
        prof = cProfile.Profile()
        prof.enable()
        _run(intr, DetectConfig(body="full"), frames)
        prof.disable()
        buf = io.StringIO()
        pstats.Stats(prof, stream=buf).sort_stats("tottime").print_stats(args.profile)
        print(f"cProfile of one full-body pass at {label} (top {args.profile} by own time; profiling slows it down):")
        print(buf.getvalue().rstrip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
