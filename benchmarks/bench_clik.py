"""Solver steps per second and frames per second of C-CLIK, single-threaded.

Run: ``.venv/dev/bin/python benchmarks/bench_clik.py [--seconds S]``

For whole-body (25 DOF) and upper-body (14 DOF), with and without self-collision avoidance, it
tracks a synthetic 30 fps clip (the model's own key-points along a smooth random joint-space
path, so limbs move near each other and the body) at the default 100 Hz solver rate, after an
untimed initialisation, and prints solver steps per second, input frames per second, the number
of collision pairs tested, the key-point residual (so a fast but broken run shows) and the
smallest capsule distance. Then the same for the whole ``depth-mocap track`` solve stage
(:func:`core.human.solve.solve_keypoints`: resampling, confidence gains, extrapolation, outlier
weights) on the sample clip's ground-truth key-points (``sample_depth/clip/
ground_truth_keypoints.json``), timing the tracking part (not the dimension fit and the
multi-start initialisation, reported separately). It also times the stages of one step (FK,
Jacobian, capsule distances).
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from depth_mocap.core.human import HumanModel, HumanPose, forward_keypoints, forward_kinematics, \
    keypoint_jacobian  # noqa: E402
from depth_mocap.core.human.clik import ClikConfig, ClikSolver  # noqa: E402
from depth_mocap.core.human.collision import capsule_distances  # noqa: E402
from depth_mocap.core.human.solve import SolveConfig, solve_keypoints  # noqa: E402
from depth_mocap.core.keypoints import read_keypoints_json  # noqa: E402
from depth_mocap.core.progress import drain  # noqa: E402


def synthetic_clip(model: HumanModel, seconds: float, fps: float = 30.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    n = int(seconds * fps) + 1
    keys = [model.random_pose(rng, margin=0.1, spread=0.5) for _ in range(int(seconds) + 2)]
    base = model.neutral_pose()
    keys[0] = base  # start from the rest pose (initialisation is not what is measured)
    t = np.arange(n) / fps
    P = np.empty((n, 14, 3))
    for i, ti in enumerate(t):
        k, u = int(ti), ti - int(ti)
        u = 0.5 - 0.5 * np.cos(np.pi * u)
        q = (1 - u) * keys[k].joint_angles_rad + u * keys[k + 1].joint_angles_rad
        P[i] = forward_keypoints(model, HumanPose(base.root_pos_m, base.root_quat_wxyz, model.clamp_joints(q)))
    return t, P


def time_it(f, n=2000) -> float:
    f()
    t0 = time.perf_counter()
    for _ in range(n):
        f()
    return (time.perf_counter() - t0) / n


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of the synthetic clip")
    args = ap.parse_args(argv)
    print(f"C-CLIK, 30 fps input, 100 Hz solver, {args.seconds:g} s synthetic clip, single thread")
    print(f"{'body':6s} {'collision':9s} {'steps/s':>9s} {'frames/s':>9s} {'pairs':>6s} "
          f"{'resid med mm':>12s} {'resid p90 mm':>12s} {'min dist mm':>11s}")
    for body in ("full", "upper"):
        model = HumanModel.build(body=body)
        ts, P = synthetic_clip(model, args.seconds)
        for coll in (True, False):
            solver = ClikSolver(model, ClikConfig(body=body, collision=coll))
            solver.initialize(P[0])
            t0 = time.perf_counter()
            tr = solver.track(ts, P, initialize=False)
            wall = time.perf_counter() - t0
            steps = int(tr.solver_steps.sum())
            print(f"{body:6s} {str(coll):9s} {steps / wall:9.0f} {(len(ts) - 1) / wall:9.1f} "
                  f"{len(model.collision_pairs):6d} {np.nanmedian(tr.residual_m) * 1000:12.2f} "
                  f"{np.nanpercentile(tr.residual_m, 90) * 1000:12.2f} "
                  f"{tr.min_distance_m.min() * 1000:11.1f}")
    gt_path = Path(__file__).resolve().parents[1] / "sample_depth" / "clip" / "ground_truth_keypoints.json"
    if gt_path.is_file():
        track = read_keypoints_json(gt_path)
        print(f"solve_keypoints on {gt_path.parent.name}/{gt_path.name} ({len(track.frames)} frames at {track.fps:g} fps)")
        print(f"{'body':6s} {'collision':9s} {'steps/s':>9s} {'frames/s':>9s} {'init s':>7s} {'resid med mm':>12s} "
              f"{'min dist mm':>11s}")
        for body in ("full", "upper"):
            for coll in (True, False):
                r = drain(solve_keypoints(track, SolveConfig(clik=ClikConfig(body=body, collision=coll), body=body)))
                print(f"{body:6s} {str(coll):9s} {r.steps / r.tracking_seconds:9.0f} "
                      f"{(len(r) - 1 - r.start_frame) / r.tracking_seconds:9.1f} {r.seconds - r.tracking_seconds:7.2f} "
                      f"{np.nanmedian(r.poses.residual_m) * 1000:12.2f} {r.poses.min_distance_m.min() * 1000:11.1f}")
    model = HumanModel.build()
    pose = model.random_pose(np.random.default_rng(1))
    st = forward_kinematics(model, pose)
    print("stages (whole body): FK %.0f us, key-point Jacobian %.0f us, capsule distances (%d pairs) %.0f us"
          % (time_it(lambda: forward_kinematics(model, pose)) * 1e6, time_it(lambda: keypoint_jacobian(model, st)) * 1e6,
             len(model.collision_pairs), time_it(lambda: capsule_distances(model, st)) * 1e6))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
