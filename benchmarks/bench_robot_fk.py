"""Robot FK, point Jacobians and self-collision distances per second on Unitree G1 (one core).

Run: ``.venv/dev/bin/python benchmarks/bench_robot_fk.py [--frames N] [--robot URDF]``

Loads G1 (example-robot-data, 29 DOF, mesh collision geometry as convex hulls) and times, on
random joint configurations within the limits: FK one frame at a time and batched, one
point Jacobian, and the fcl distances of every checked link pair per frame, exactly and with a
5 cm / 2 cm cutoff (pairs whose bounding capsules are farther apart report that gap). Prints the
smallest distance found so a fast but broken run shows.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from depth_mocap.core.robot import RobotCollision, example_robot_path, load_urdf  # noqa: E402


def _rate(fn, n):
    t = time.perf_counter()
    fn()
    return n / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--robot", default=None, help="URDF (default: example-robot-data's G1 29 DOF)")
    a = ap.parse_args()
    path = a.robot or example_robot_path("g1_description/urdf/g1_29dof_rev_1_0.urdf")
    t = time.perf_counter()
    m = load_urdf(path)
    t_load = time.perf_counter() - t
    t = time.perf_counter()
    c = RobotCollision(m)
    t_coll = time.perf_counter() - t
    print(f"{m.name}: {m.n_joints} joints, {m.n_links} links; load {t_load:.2f} s, collision setup {t_coll:.2f} s "
          f"({len(c.links)} links with geometry, {c.n_pairs} pairs checked, {len(c.excluded)} excluded)")
    rng = np.random.default_rng(0)
    # moderate random poses (normal around zero, clipped): limbs near each other and the body
    q = np.clip(rng.normal(0.0, 0.5, (a.frames, m.n_joints)), m.lower, m.upper)
    n = a.frames
    print(f"FK one frame at a time     {_rate(lambda: [m.fk(q[i]) for i in range(n)], n):9.0f} frames/s")
    print(f"FK batched ({n} frames)    {_rate(lambda: m.fk(q), n):9.0f} frames/s")
    link = "left_wrist_yaw_link"
    print(f"point Jacobian (with base) {_rate(lambda: [m.point_jacobian(q[i], link, with_base=True) for i in range(n)], n):9.0f} per s")
    T = m.fk(q)
    for cutoff in (None, 0.05, 0.02):
        t = time.perf_counter()
        r = c.query(T, cutoff_m=cutoff)
        dt = time.perf_counter() - t
        label = "exact, all pairs" if cutoff is None else f"cutoff {cutoff * 100:.0f} cm"
        print(f"distances ({label:16s}) {n / dt:9.0f} frames/s  exact pairs {r.exact.mean() * 100:5.1f} %  "
              f"min distance {r.distances_m.min() * 1000:7.1f} mm, frames in collision "
              f"{np.mean(r.min_distance_m < 0) * 100:.0f} %")


if __name__ == "__main__":
    main()
