"""Retargeted frames per second on Unitree G1, with and without self-collision avoidance (one core).

Run: ``.venv/dev/bin/python benchmarks/bench_robot_retarget.py [--seconds 4] [--repeat 2] [--robot g1]``

Source: CMU 02_01 walking (120 Hz), resampled to the 100 Hz solver rate; a frame is one solver
step (FK, Jacobians, fcl distances of the pairs within the influence distance, the DLS solve,
backtracking). Setup (model, collision geometry, scaling, first-frame convergence) is not
counted. Figures are printed, never asserted; the best of ``--repeat`` runs and all runs are shown.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from depth_mocap.core.robot.named import collision_for, load_robot  # noqa: E402
from depth_mocap.core.robot.retarget import RobotRetargetConfig, retarget  # noqa: E402
from depth_mocap.core.robot.source import load_source  # noqa: E402

CMU = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap" / "cmu"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--robot", default="g1")
    ap.add_argument("--motion", default=str(CMU / "02_01.amc"))
    a = ap.parse_args()
    m = load_robot(a.robot)
    c = collision_for(m)
    src = load_source(a.motion).window(0.0, a.seconds)
    print(f"{m.name}: {m.n_joints} joints, {c.n_pairs} checked pairs; {Path(a.motion).name} {src.duration_s:.1f} s")
    for on in (True, False):
        cfg = RobotRetargetConfig(collision=on, measure_distances=False)
        rates, r = [], None
        for _ in range(a.repeat):
            r = retarget(m, src, cfg, collision=c)
            rates.append(r.diagnostics["frames_per_second"])
        d = np.nanmin(r.min_link_distance_m) if on else float("nan")
        print(f"avoidance {'on ' if on else 'off'}: {max(rates):6.1f} frames/s best "
              f"(runs: {', '.join(f'{x:.1f}' for x in rates)}), {r.n_frames} frames, tracking error median "
              f"{np.median(r.tracking_error_m) * 100:.1f} cm, backtracks {r.diagnostics['backtracks']}, "
              f"refused {r.diagnostics['refused_steps']}" + (f", min link distance {d * 1000:.1f} mm" if on else ""))


if __name__ == "__main__":
    main()
