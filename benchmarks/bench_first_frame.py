"""Milliseconds of a first frame: one real 640x480 Kinect v1 frame through a fresh detector.

Run: ``.venv/dev/bin/python benchmarks/bench_first_frame.py [--data DIR] [--repeat R]``

The cost every one-frame clip, the first frame of a take and a re-acquisition after a loss pay:
for each of the 12 real frames in ``../shared/data/sensors/kinect_v1_people`` a new
:class:`~depth_mocap.core.detect.KeypointDetector` processes the frame (full-body and upper-body
mode), ``--repeat`` times (default 7); the fastest run of each frame is kept (the least disturbed
by other jobs; its thread CPU time is printed too) and the median over the frames printed, with the slowest frame and each stage's
median share (``diagnostics["timing_s"]``). One thread (numpy, OpenCV). A warm-up run on the
first frame comes first, untimed: it pays the one-off imports and the compiled kernels' load,
which a batch conversion pays once per process, not per clip.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import statistics  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import cv2  # noqa: E402

cv2.setNumThreads(1)

from depth_mocap.core.clip import open_clip  # noqa: E402
from depth_mocap.core.detect import DetectConfig, KeypointDetector, accel  # noqa: E402

STAGES = ("segment", "template", "skeleton", "occlusion", "export")
ROOT = Path(__file__).resolve().parents[1]


def first_frame_ms(intr, depth, cfg: DetectConfig, repeat: int) -> tuple[float, dict]:
    """Fastest of ``repeat`` fresh-detector runs on one frame: (total ms, stage ms of that run)."""
    best, stages = float("inf"), {}
    for _ in range(repeat):
        det = KeypointDetector(intr, cfg)
        t0, c0 = time.perf_counter(), time.thread_time()
        fk = det.process(depth, 0.0, 0)
        dt = 1e3 * (time.perf_counter() - t0)
        if dt < best:
            best = dt
            cpu = 1e3 * (time.thread_time() - c0)
            stages = {k: 1e3 * float(v) for k, v in fk.diagnostics.get("timing_s", {}).items() if k in STAGES}
            found = int(fk.visible.sum())
            stages["found"] = found
            stages["cpu"] = cpu
    return best, stages


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "sensors" / "kinect_v1_people"))
    ap.add_argument("--repeat", type=int, default=7)
    a = ap.parse_args(argv)
    clips = sorted(p for p in Path(a.data).iterdir() if (p / "camera.json").is_file())
    if not clips:
        print(f"error: no clip folders in {a.data}", file=sys.stderr)
        return 2
    frames = []
    for c in clips:
        with open_clip(c) as clip:
            frames.append((c.name, clip.intrinsics, clip.depth_m(0)))
    print(f"compiled kernels: {accel.backend()}; {len(frames)} real frames, "
          f"fastest of {a.repeat} fresh-detector runs each")
    for body in ("full", "upper"):
        cfg = DetectConfig(body=body)
        KeypointDetector(frames[0][1], cfg).process(frames[0][2], 0.0, 0)   # warm-up, untimed
        rows = [(name, *first_frame_ms(intr, d, cfg, a.repeat)) for name, intr, d in frames]
        tot = [r[1] for r in rows]
        print(f"\n{body}-body: median {statistics.median(tot):.2f} ms, slowest {max(tot):.2f} ms "
              f"({max(rows, key=lambda r: r[1])[0]}), fastest {min(tot):.2f} ms; CPU time of the thread "
              f"median {statistics.median(r[2]['cpu'] for r in rows):.2f} ms")
        print("  stage medians (ms): " + ", ".join(
            f"{s} {statistics.median(r[2].get(s, 0.0) for r in rows):.2f}" for s in STAGES))
        for name, ms, st in rows:
            print(f"  {name:24s} {ms:6.2f} ms  key-points found {st.get('found', 0):2d}  " +
                  " ".join(f"{s[:4]} {st.get(s, 0.0):5.2f}" for s in STAGES))
    return 0


if __name__ == "__main__":
    sys.exit(main())
