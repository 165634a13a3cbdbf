"""Frames per second of dense tracking (LP-ICP, thesis Ch. 5, and the plain-ICP baseline), single-threaded.

Run: ``.venv/dev/bin/python benchmarks/bench_lpicp.py [--seconds S] [--take 02_07 --start 180]``

For 176x144 (sr3000) and 320x240 (kinect_v1 x 0.5) it simulates a clip (noise on, floor, 0.5 s
T-pose hold + 0.5 s blend, then ``--seconds`` of a CMU take) once, untimed, then runs
``DenseTracker.process`` over its frames and prints frames per second in total (frames / wall
time, detection included) and milliseconds per frame of each stage (detect = the Ch. 3 detector,
segments = recursive 2-means + graph, labeling = costs, constraints and the HiGHS LP through highspy,
fit = the damped least-squares fitting), the model key-point error against the simulator's ground truth
(median / p90) and how often the LP relaxation came out integral, plus peak resident memory.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import highspy  # noqa: E402
import numpy as np  # noqa: E402
import scipy  # noqa: E402

cv2.setNumThreads(1)

from depth_mocap.core.fit import DenseConfig, DenseTracker  # noqa: E402
from depth_mocap.core.sim import SimulationConfig, simulate_in_memory  # noqa: E402
from depth_mocap.core.sim.scenarios import cmu_window  # noqa: E402

STAGES = ("detect", "segments", "labeling", "hypotheses", "fit")
CAMERAS = (("176x144", "sr3000", 1.0), ("320x240", "kinect_v1", 0.5))


def _simulate(motion, camera: str, scale: float):
    cfg = SimulationConfig(camera=camera, scale=scale, fps=30.0, tpose_hold_s=0.5, tpose_blend_s=0.5, seed=0)
    clip, res = simulate_in_memory(motion, cfg)
    return [(i, float(clip.timestamps_s[i]), clip.depth_m(i)) for i in range(len(clip))], res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=3.0, help="seconds of motion after the T-pose")
    ap.add_argument("--take", default="02_07")
    ap.add_argument("--start", type=int, default=180, help="first frame of the take (120 Hz)")
    ap.add_argument("--methods", nargs="+", default=["lpicp", "icp", "fused"], choices=["lpicp", "icp", "fused"])
    args = ap.parse_args(argv)
    motion = cmu_window(args.take, args.start, args.start + int(round(args.seconds * 120)))
    print(f"dense tracking benchmark: {args.take} from frame {args.start}, {args.seconds:g} s + 1 s T-pose, "
          f"single thread, numpy {np.__version__}, scipy {scipy.__version__}, "
          f"HiGHS {highspy.HIGHS_VERSION_MAJOR}.{highspy.HIGHS_VERSION_MINOR}.{highspy.HIGHS_VERSION_PATCH} (highspy), "
          f"python {sys.version.split()[0]}")
    print(f"{'image':8s} {'method':6s} {'frames':>6s} {'total fps':>9s} "
          + " ".join(f"{s + ' ms':>11s}" for s in STAGES) + f" {'median cm':>9s} {'p90 cm':>6s} {'integral %':>10s}")
    for label, camera, scale in CAMERAS:
        frames, res = _simulate(motion, camera, scale)
        for method in args.methods:
            tr = DenseTracker(res.intrinsics, DenseConfig(method=method))
            stage = dict.fromkeys(STAGES, 0.0)
            errs, integral = [], []
            t0 = time.perf_counter()
            for index, time_s, depth in frames:
                f = tr.process(depth, time_s, index)
                for k in STAGES:
                    stage[k] += f.timing_s.get(k, 0.0)
                if f.pose is not None:
                    errs.append(np.linalg.norm(f.keypoints_m - res.keypoints_cam_m[index], axis=1))
                if f.labeling is not None:
                    integral.append(f.labeling.integral)
            wall = time.perf_counter() - t0
            n = len(frames)
            e = np.concatenate(errs) if errs else np.array([np.nan])
            integ = f"{100 * np.mean(integral):10.1f}" if integral else f"{'-':>10s}"
            print(f"{label:8s} {method:6s} {n:6d} {n / wall:9.1f} "
                  + " ".join(f"{1000 * stage[s] / n:11.2f}" for s in STAGES)
                  + f" {100 * np.median(e):9.1f} {100 * np.percentile(e, 90):6.1f} {integ}")
    print(f"peak resident memory of the process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
