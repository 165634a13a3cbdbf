"""Retargeted frames per second on every real humanoid model here, with and without self-collision
avoidance (one core).

Run: ``.venv/dev/bin/python benchmarks/bench_robot_retarget.py [--seconds 2.5] [--repeat 2] [--robot ID ...]``

The robots: ``tests/real_robots.py`` (example-robot-data's, and the makers' own files from the
shared robot sets when present), plus ``asimo_like``. Source: CMU 02_01 walking (120 Hz),
resampled to the 100 Hz solver rate; a frame is one solver step (FK, Jacobians, fcl distances of
the pairs within the influence distance, the solve, backtracking). Setup (model, collision
geometry, scaling) and the first frame's convergence from several starting poses are not counted
in the rate (that convergence's seconds are printed beside it). Figures are printed, never
asserted; the best of ``--repeat`` runs is shown.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from depth_mocap.core.robot import load_correspondence  # noqa: E402
from depth_mocap.core.robot.named import collision_for, load_robot  # noqa: E402
from depth_mocap.core.robot.retarget import RobotRetargetConfig, retarget  # noqa: E402
from depth_mocap.core.robot.source import load_source  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
CMU = ROOT.parent / "shared" / "data" / "mocap" / "cmu"
sys.path.insert(0, str(ROOT / "tests"))
from real_robots import MISSING, REAL_ROBOTS  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=2.5)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--robot", action="append", default=None,
                    help=f"ids of tests/real_robots.py or asimo_like (default: all present): {', '.join(REAL_ROBOTS)}")
    ap.add_argument("--motion", default=str(CMU / "02_01.amc"))
    a = ap.parse_args()
    ids = a.robot or ["asimo_like"] + [k for k in REAL_ROBOTS if k not in MISSING]
    for k in sorted(set(REAL_ROBOTS) - set(ids)):
        if k in MISSING:
            print(f"{k}: not here ({MISSING[k]})")
    src = load_source(a.motion).window(0.0, a.seconds)
    print(f"source {Path(a.motion).name}, {src.duration_s:.1f} s; best of {a.repeat} runs; frames/s with avoidance on / off\n")
    print(f"{'robot':24s} {'joints':>6s} {'pairs':>6s} {'on':>8s} {'off':>8s}  first frame (on)  tracking median (on)  "
          "closest links (on)")
    rates_on = []
    for rid in ids:
        spec = "asimo_like" if rid == "asimo_like" else str(REAL_ROBOTS[rid][0])
        m = load_robot(spec)
        corr = load_correspondence(m)
        c = collision_for(m)
        best, res = {}, {}
        for on in (True, False):
            cfg = RobotRetargetConfig(collision=on, measure_distances=False)
            runs = []
            for _ in range(a.repeat):
                r = retarget(m, src, cfg, corr, c)
                runs.append(r.diagnostics["frames_per_second"])
            best[on], res[on] = max(runs), r
        rates_on.append(best[True])
        d = np.nanmin(res[True].min_link_distance_m)
        print(f"{rid:24s} {m.n_joints:6d} {c.n_pairs:6d} {best[True]:8.1f} {best[False]:8.1f}  "
              f"{res[True].diagnostics['init_seconds']:8.2f} s        "
              f"{100 * np.nanmedian(res[True].tracking_error_m):6.1f} cm             {1000 * d:6.1f} mm", flush=True)
    print(f"\nslowest with avoidance: {min(rates_on):.1f} frames/s; median {np.median(rates_on):.1f}")


if __name__ == "__main__":
    main()
