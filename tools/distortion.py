"""Measure what undistortion gains near the image borders (docs/distortion.md).

Renders the ``subject_near_border`` scenario through the Azure Kinect factory lens for each seed,
tracks it (detector key-points) undistorted and on the pinhole model, and prints the error table
by angle off the optical axis (core.evaluate_lens). Run from the repository root:

    .venv/dev/bin/python tools/distortion.py --camera azure_wfov --distance 2.2 --seeds 0 1 2 3 4
    .venv/dev/bin/python tools/distortion.py --camera azure_nfov --distance 3.0 --seeds 0 1 2 3 4
"""
from __future__ import annotations

import argparse
import os
import sys
import time

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--camera", default="azure_wfov", choices=("azure_wfov", "azure_nfov"))
    ap.add_argument("--distance", type=float, default=None, help="metres (default: 2.2 WFOV, 3.0 NFOV)")
    ap.add_argument("--scale", type=float, default=0.5, help="camera preset scale (0.5: the 2x2-binned modes' size)")
    ap.add_argument("--side", default="right", choices=("left", "right"))
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4])
    args = ap.parse_args(argv)
    from depth_mocap.core.evaluate_lens import lens_errors, lens_table
    from depth_mocap.core.sim import scenarios as S, simulate_in_memory

    dist = args.distance if args.distance is not None else (2.2 if args.camera == "azure_wfov" else 3.0)
    sc = S.build_scenario("subject_near_border", camera=args.camera, distance_m=dist, scale=args.scale,
                          side=args.side)
    runs = []
    t0 = time.perf_counter()
    for seed in args.seeds:
        clip, res = simulate_in_memory(sc.motion, sc.config.replace(seed=seed))
        runs.append(lens_errors(clip, res, sc.config.lens_model, skip_frames=sc.n_tpose_frames))
    intr = sc.config.intrinsics
    print(f"subject_near_border: {args.camera} {intr.width}x{intr.height} (fx {intr.fx:g} px), Azure Kinect factory "
          f"lens, subject {dist:g} m away, camera panned {sc.config.pan_deg:g} deg, {sc.n_frames} frames "
          f"({sc.n_tpose_frames} T-pose frames not scored), seeds {' '.join(map(str, args.seeds))}; "
          f"{time.perf_counter() - t0:.0f} s\n")
    print("| off axis | key-points | pinhole error of the lens alone | undistorted: median / p90 / found "
          "| not undistorted: median / p90 / found |")
    print("|---|---|---|---|---|")
    for r in lens_table(runs):
        a, b = r["bin_deg"]
        print(f"| {a:g}-{b:g} deg | {r['n']} | {100 * r['geometric_median_m']:.1f} cm "
              f"| {100 * r['undistorted_median_m']:.1f} / {100 * r['undistorted_p90_m']:.1f} cm / "
              f"{100 * r['undistorted_found']:.0f} % | {100 * r['pinhole_median_m']:.1f} / "
              f"{100 * r['pinhole_p90_m']:.1f} cm / {100 * r['pinhole_found']:.0f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
