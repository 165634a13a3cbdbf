"""Regenerate ``sample_depth/``: a short simulated depth clip of real CMU motion, with ground truth.

Run from the repository root: ``.venv/dev/bin/python tools/make_sample.py``
(deterministic: the same inputs give byte-identical frames, labels and key-point JSON). Options: ``--motion`` / ``--out``.
"""
from __future__ import annotations

import argparse
import shutil
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
CMU = REPO.parent / "shared" / "data" / "mocap" / "cmu"

# CMU subject 2, take 7 ("swordplay"): the right hand crosses in front of the torso in about
# 30 % of the frames between 3 and 6 s (measured from the standard joint positions).
MOTION = CMU / "02_07.amc"
START_S, DURATION_S, HOLD_S, BLEND_S, FPS, SEED = 3.0, 3.0, 1.0, 0.5, 30.0, 0

README = """# Sample depth clip

A simulated depth clip for trying DepthMocap without a camera, produced by
`core.sim` (`tools/make_sample.py`) from real motion capture. Regenerate it (deterministically)
from the repository root with:

    .venv/dev/bin/python tools/make_sample.py

## What it is

- `clip/`: a canonical clip (`depth_mocap.clip/1`: `camera.json` + `frames/000000.png` ...,
  16-bit PNGs in millimetres, 0 = no measurement), {n} frames at {fps:g} fps ({dur:.1f} s),
  {w}x{h} pixels (the Kinect v1 preset scaled by 0.5: fx = {fx:.1f}, fy = {fy:.1f} px).
- `clip/ground_truth.npz`, `clip/ground_truth_keypoints.json`: the ground truth (14 key-points
  in the camera frame with visibility, the 22 standard joints of the rendered body in the world
  frame, the source joint rotations, `T_world_cam`, the body shape); see the docstring of
  `core/sim/simulate.py` for every array and for the exact visibility rule.
- `clip/labels/000000.png` ...: 8-bit body-part / scene label images, value = label id + 1
  (0 = nothing hit); the names are `label_names` in `ground_truth.npz`.

## Source motion

CMU Graphics Lab Motion Capture Database, http://mocap.cs.cmu.edu : subject 2, trial 7
(`02_07.amc` with `02.asf`, "swordplay"), {start:g}-{end:g} s of the take, resampled from
120 to {fps:g} fps. In this window the right hand crosses in front of the torso (in about
30 % of the frames). The CMU data is free for any use; the database asks for the acknowledgement
"The data used in this project was obtained from mocap.cs.cmu.edu. The database was created
with funding from NSF EIA-0196217."

## Parameters

- {hold:g} s still T-pose (the tracker's initialisation: the thesis asks the subject for T-pose
  postures in the first few frames, Sec. 1.6), then {blend:g} s blending into the motion: frames 0-{tp_last} are the T-pose hold and blend.
- Subject: Drillis-Contini proportions at the CMU subject's own stature, {height:.2f} m
  (`BodyShape.from_height({height:.2f})`).
- Camera: {dist:.2f} m in front of the subject (facing it in the T-pose), 1.0 m above the floor,
  aimed at the middle of the body; Kinect v1 sensor model (noise 1.425e-3 z^2 m, disparity
  quantised to 1/8 px, edge dropouts, flying pixels, 0.5-8 m range); a floor; seed {seed}.
- Key-points visible over the clip: {vis:.0f} %.
"""


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--motion", type=Path, default=MOTION)
    ap.add_argument("--out", type=Path, default=REPO / "sample_depth")
    args = ap.parse_args(argv)
    from depth_mocap.core.motion import load_motion
    from depth_mocap.core.sim import SceneConfig, SimulationConfig, simulate_to_clip
    from depth_mocap.core.progress import drain

    motion = load_motion(args.motion)
    cfg = SimulationConfig(camera="kinect_v1", scale=0.5, fps=FPS, start_s=START_S, duration_s=DURATION_S,
                           tpose_hold_s=HOLD_S, tpose_blend_s=BLEND_S, noise=True,
                           scene=SceneConfig(floor=True), seed=SEED)
    out = args.out
    clip_dir = out / "clip"
    if clip_dir.exists():
        shutil.rmtree(clip_dir)
    out.mkdir(parents=True, exist_ok=True)
    def report(f):
        if f.index % 30 == 0 or f.index == f.n_frames - 1:
            print(f"  frame {f.index + 1}/{f.n_frames}", flush=True)

    res = drain(simulate_to_clip(motion, clip_dir, cfg, write_labels=True), report)
    intr = res.intrinsics
    text = README.format(
        n=res.n_frames, fps=res.fps, dur=res.n_frames / res.fps, w=intr.width, h=intr.height, fx=intr.fx, fy=intr.fy,
        start=START_S, end=START_S + DURATION_S, hold=HOLD_S, blend=BLEND_S, tp_last=res.n_tpose_frames - 1,
        height=res.body_shape.height_m, dist=res.camera_distance_m, seed=SEED,
        vis=100 * float(res.keypoints_visible.mean()),
    )
    (out / "README.md").write_text(text, encoding="utf-8")
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    print(res.summary())
    for w in res.warnings:
        print("warning:", w)
    print(f"{out}: {size / 2**20:.2f} MB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
