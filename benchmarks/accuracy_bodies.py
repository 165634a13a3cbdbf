"""Accuracy across bodies that are not the tracker's model: sensors x skinned bodies x motions.

Run: ``.venv/dev/bin/python benchmarks/accuracy_bodies.py [--jobs 2] [--seconds 1.5] [--out FILE.md]``
(``--bodies``, ``--sensors``, ``--motions`` pick subsets; ``--method`` the tracking method,
default ``fused``).

Every clip: a CMU take rendered by the simulator with one of the skinned Anny bodies of
``core/sim/bodies`` (``docs/bodies.md``), the sensor's noise model with its artefacts
(``sensor_preset(name, artefacts=True)``, ``docs/sensors.md``), no T-pose: the motion
from ``start`` for ``--seconds``; tracked with the default ``track`` method (the dense tracker
of :mod:`core.fit`), its model key-points compared with the body's own skeleton
(``docs/keypoints.md``). Reported per body, per sensor and for the held-out bodies (never used
while tuning): the key-point error (median, p90, every frame after the first); each limb's
direction error (upper arm shoulder -> elbow, forearm elbow -> wrist, thigh hip -> knee, shin
knee -> ankle, median over frames and sides, degrees); each key-point's constant offset (the
mean error vector in the subject's trunk frame over a body's clips, its length) and the error
left once it is taken away.
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "NUMEXPR_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402

import numpy as np  # noqa: E402

#: (camera preset, image scale): each with its sensor's artefacts on (docs/sensors.md)
SENSORS = (("kinect_v1", 0.5), ("kinect_v2", 1.0), ("azure_nfov", 1.0), ("realsense_d435", 0.5))
#: (name, CMU take, start s): walking, punching and kicking, swordplay
MOTIONS = (("walk", "02_01", 0.5), ("punch", "02_05", 1.5), ("swordplay", "02_07", 1.5))
KP = ("head", "waist", "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist",
      "right_wrist", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle")
LIMBS = (("upper_arm", "shoulder", "elbow"), ("forearm", "elbow", "wrist"), ("thigh", "hip", "knee"),
         ("shin", "knee", "ankle"))


def _trunk_frames(gt: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotation camera <- subject trunk frame (columns left, forward-ish, up) from the
    ground-truth hips and shoulders."""
    i = {n: k for k, n in enumerate(KP)}
    left = gt[:, i["left_hip"]] - gt[:, i["right_hip"]] + gt[:, i["left_shoulder"]] - gt[:, i["right_shoulder"]]
    up = 0.5 * (gt[:, i["left_shoulder"]] + gt[:, i["right_shoulder"]]) - gt[:, i["waist"]]
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    left -= up * np.sum(left * up, axis=1, keepdims=True)
    left /= np.linalg.norm(left, axis=1, keepdims=True)
    return np.stack([left, np.cross(up, left), up], axis=-1)


def run_clip(body: str, sensor: str, scale: float, motion: str, take: str, start: float, seconds: float,
             method: str, seed: int, tpose_s: float = 0.0, capsules: bool = False) -> dict:
    import cv2

    cv2.setNumThreads(1)
    from depth_mocap.core.fit import DenseConfig, dense_track_clip
    from depth_mocap.core.progress import drain
    from depth_mocap.core.sim import SimulationConfig, simulate_in_memory
    from depth_mocap.core.sim.scenarios import cmu_motion
    from depth_mocap.core.sim.sensor import sensor_preset

    from depth_mocap.core.sim.mesh_body import load_body, mesh_body_shape

    mo = cmu_motion(take)
    who = {"subject": mesh_body_shape(load_body(body))} if capsules else {"body": body}
    cfg = SimulationConfig(camera=sensor, scale=scale, start_s=start, duration_s=seconds, tpose_hold_s=tpose_s,
                           seed=seed, sensor=sensor_preset(sensor, artefacts=True), **who)
    t0 = time.perf_counter()
    clip, res = simulate_in_memory(mo, cfg)
    t1 = time.perf_counter()
    est = drain(dense_track_clip(clip, DenseConfig(method=method))).solve.keypoints_m
    t2 = time.perf_counter()
    gt = res.keypoints_cam_m
    est, gt = est[res.n_tpose_frames:], gt[res.n_tpose_frames:]  # the motion's frames only
    return {"body": body, "sensor": sensor, "motion": motion, "est": est, "gt": gt,
            "frames": len(gt), "sim_s": t1 - t0, "track_s": t2 - t1}


def _limb_errors_deg(est, gt) -> dict[str, np.ndarray]:
    i = {n: k for k, n in enumerate(KP)}
    out = {}
    for name, a, b in LIMBS:
        errs = []
        for s in ("left", "right"):
            de = est[:, i[f"{s}_{b}"]] - est[:, i[f"{s}_{a}"]]
            dg = gt[:, i[f"{s}_{b}"]] - gt[:, i[f"{s}_{a}"]]
            c = np.sum(de * dg, axis=1) / (np.linalg.norm(de, axis=1) * np.linalg.norm(dg, axis=1))
            errs.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
        out[name] = np.concatenate(errs)
    return out


def summarise(rows: list[dict]) -> dict:
    """Figures of a group of clips (module notes)."""
    err, offs_err, limbs = [], [], {n: [] for n, _, _ in LIMBS}
    local_by_body: dict[str, list] = {}
    for r in rows:
        est, gt = r["est"][1:], r["gt"][1:]
        ok = np.all(np.isfinite(est), axis=2)
        e = np.where(ok, np.linalg.norm(est - gt, axis=2), np.nan)
        err.append(e)
        for k, v in _limb_errors_deg(est, gt).items():
            limbs[k].append(v)
        R = _trunk_frames(gt)
        local = np.einsum("nji,nkj->nki", R, est - gt)  # error in the trunk frame
        local_by_body.setdefault(r["body"], []).append(local)
    E = np.concatenate([e.ravel() for e in err])
    offsets = {}
    resid = []
    for body, parts in local_by_body.items():
        L = np.concatenate(parts)
        off = np.nanmean(L, axis=0)  # (14, 3)
        offsets[body] = off
        resid.append(np.linalg.norm(L - off, axis=2).ravel())
    off_len = np.stack([np.linalg.norm(o, axis=1) for o in offsets.values()])  # (bodies, 14)
    return {
        "median_cm": 100 * np.nanmedian(E), "p90_cm": 100 * np.nanpercentile(E, 90),
        "found": float(np.mean(np.isfinite(E))),
        "limb_median_deg": {k: float(np.nanmedian(np.concatenate(v))) for k, v in limbs.items()},
        "offset_cm": {KP[k]: 100 * float(np.max(off_len[:, k])) for k in range(len(KP))},
        "offset_median_cm": {KP[k]: 100 * float(np.median(off_len[:, k])) for k in range(len(KP))},
        "residual_median_cm": 100 * float(np.nanmedian(np.concatenate(resid))),
        "clips": len(rows), "frames": int(sum(r["frames"] for r in rows)),
    }


def _row(label, s) -> str:
    lm = s["limb_median_deg"]
    worst = max(s["offset_cm"].items(), key=lambda kv: kv[1])
    return (f"| {label} | {s['clips']} | {s['median_cm']:.1f} / {s['p90_cm']:.1f} cm | "
            f"{lm['upper_arm']:.1f} | {lm['forearm']:.1f} | {lm['thigh']:.1f} | {lm['shin']:.1f} | "
            f"{worst[1]:.1f} cm ({worst[0]}) | {s['residual_median_cm']:.1f} cm |")


def main(argv=None) -> int:
    from depth_mocap.core.sim.mesh_body import body_names, load_body

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--bodies", nargs="*", default=None)
    ap.add_argument("--sensors", nargs="*", default=None)
    ap.add_argument("--motions", nargs="*", default=None)
    ap.add_argument("--seconds", type=float, default=1.5)
    ap.add_argument("--method", default="fused")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--tpose", type=float, default=0.0, help="seconds of T-pose before each clip (default none)")
    ap.add_argument("--capsules", action="store_true",
                    help="render the tracker's own capsule body instead, at each mesh body's stature, limb lengths "
                         "and build (the same motions and cameras: what the bodies' shapes cost)")
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", default=None, help="also write the tables to this Markdown file")
    ap.add_argument("--save", default=None, help="also save every clip's estimates and truth to this .npz")
    args = ap.parse_args(argv)
    bodies = args.bodies or list(body_names())
    sensors = [s for s in SENSORS if not args.sensors or s[0] in args.sensors]
    motions = [m for m in MOTIONS if not args.motions or m[0] in args.motions]
    held = {b for b in bodies if load_body(b).held_out}
    jobs = [(b, s, sc, m, take, st, args.seconds, args.method, args.seed, args.tpose, args.capsules)
            for b in bodies for s, sc in sensors for m, take, st in motions]
    t0 = time.perf_counter()
    rows = []
    with ProcessPoolExecutor(max_workers=max(1, args.jobs)) as ex:
        for k, r in enumerate(ex.map(run_clip, *zip(*jobs))):
            rows.append(r)
            print(f"[{k + 1}/{len(jobs)}] {r['body']} {r['sensor']} {r['motion']}: "
                  f"{100 * np.nanmedian(np.linalg.norm(r['est'][1:] - r['gt'][1:], axis=2)):.1f} cm", file=sys.stderr)
    wall = time.perf_counter() - t0
    if args.save:
        np.savez_compressed(args.save, **{f"{r['body']}|{r['sensor']}|{r['motion']}|{k}": r[k]
                                          for r in rows for k in ("est", "gt")})
    head = ("| group | clips | key-points median / p90 | upper arm | forearm | thigh | shin | "
            "largest constant offset | error without the offsets |\n|---|---|---|---|---|---|---|---|---|")
    lines = [f"method `{args.method}`, {args.seconds:g} s per clip from the start times in "
             f"benchmarks/accuracy_bodies.py, seed {args.seed}; limb columns: median direction error, degrees", "",
             head]
    groups = [("held-out bodies", [r for r in rows if r["body"] in held]),
              ("tuning bodies", [r for r in rows if r["body"] not in held]),
              ("all", rows)]
    groups += [(f"sensor {s}", [r for r in rows if r["sensor"] == s]) for s, _ in sensors]
    groups += [(f"motion {m}", [r for r in rows if r["motion"] == m]) for m, _, _ in motions]
    groups += [(f"body {b}{' (held out)' if b in held else ''}", [r for r in rows if r["body"] == b]) for b in bodies]
    summaries = {}
    for label, rs in groups:
        if rs:
            summaries[label] = summarise(rs)
            lines.append(_row(label, summaries[label]))
    for label in ("held-out bodies", "tuning bodies"):
        if label in summaries:
            s = summaries[label]
            lines += ["", f"Constant offset per key-point, {label} (median over bodies / largest, cm):", "",
                      "| " + " | ".join(KP) + " |", "|" + "---|" * len(KP),
                      "| " + " | ".join(f"{s['offset_median_cm'][k]:.1f} / {s['offset_cm'][k]:.1f}" for k in KP) + " |"]
    frames = sum(r["frames"] for r in rows)
    track_s = sum(r["track_s"] for r in rows)
    lines += ["", f"{len(rows)} clips, {frames} frames, tracking {frames / track_s:.0f} frames/s per process, "
              f"wall time {wall / 60:.1f} min with {args.jobs} processes"]
    text = "\n".join(lines)
    print(text)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
