"""Detector accuracy on whole CMU takes, including the ones no test or bound was tuned on.

Run: ``.venv/dev/bin/python benchmarks/accuracy_takes.py [--camera kinect_v2] [--seconds 4] [TAKE ...]``
(default: every take of ``../shared/data/mocap/cmu``; ``$DEPTH_MOCAP_CMU_DIR`` overrides the folder).

Each take is simulated from 0.5 s in, for up to ``--seconds`` seconds (no T-pose, noise on, a
fixed seed), and tracked by :class:`core.detect.KeypointDetector`. Printed per take: the share
of visible key-points found, the median error of those found, the 90th percentile of the head's
and the waist's errors (every frame's estimate, found or predicted), and the frames whose waist
is more than 12 cm off: a lost trunk, which the medians hide. The tests' accuracy matrix uses
02_05 and 02_07 only; the other takes are held out.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import cv2  # noqa: E402
import numpy as np  # noqa: E402

cv2.setNumThreads(1)

from depth_mocap.core.detect import DetectConfig, KeypointDetector  # noqa: E402
from depth_mocap.core.sim import SimulationConfig, simulate_in_memory  # noqa: E402
from depth_mocap.core.sim.scenarios import cmu_dir, cmu_motion  # noqa: E402

LOST_WAIST_M = 0.12


def evaluate_take(take: str, camera: str, seconds: float) -> dict:
    """Figures of one take (see the module notes)."""
    motion = cmu_motion(take)
    duration = min(seconds, motion.n_frames / motion.fps - 1.0)
    clip, res = simulate_in_memory(motion, SimulationConfig(camera=camera, start_s=0.5, duration_s=duration,
                                                            seed=2, noise=True))
    det = KeypointDetector(res.intrinsics, DetectConfig())
    err = np.full((len(clip), 14), np.nan)
    found = np.zeros((len(clip), 14), bool)
    t0 = time.perf_counter()
    for i in range(len(clip)):
        fk = det.process(clip.depth_m(i), float(clip.timestamps_s[i]), i)
        err[i] = np.linalg.norm(fk.points_cam_m - res.keypoints_cam_m[i], axis=1)
        found[i] = fk.visible
    gv = res.keypoints_visible
    lost = np.flatnonzero(err[:, 1] > LOST_WAIST_M)
    return {"frames": len(clip), "found": float(np.mean(found[gv])), "median": float(np.nanmedian(err[gv & found])),
            "head_p90": float(np.nanpercentile(err[:, 0], 90)), "waist_p90": float(np.nanpercentile(err[:, 1], 90)),
            "lost": lost, "fps": len(clip) / max(time.perf_counter() - t0, 1e-9)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("takes", nargs="*", help="CMU takes (02_06 ...); default: all in the CMU folder")
    ap.add_argument("--camera", default="kinect_v2")
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    takes = args.takes or sorted(p.stem for p in cmu_dir().iterdir() if p.suffix in (".amc", ".bvh"))
    print(f"{'take':6s} {'frames':>6s} {'found':>7s} {'median':>7s} {'head p90':>9s} {'waist p90':>10s}  "
          f"frames with the waist over {100 * LOST_WAIST_M:.0f} cm off")
    for take in takes:
        r = evaluate_take(take, args.camera, args.seconds)
        lost = r["lost"]
        where = f"{lost.size} ({lost[0]}-{lost[-1]})" if lost.size else "0"
        print(f"{take:6s} {r['frames']:6d} {100 * r['found']:6.1f}% {100 * r['median']:5.1f}cm "
              f"{100 * r['head_p90']:7.1f}cm {100 * r['waist_p90']:8.1f}cm  {where}", flush=True)


if __name__ == "__main__":
    main()
