#!/usr/bin/env bash
# Set up the dev environment and run the main job on sample_depth/: track the sample clip
# (key-points, then the human model: out/track/{keypoints.json,detections.json,poses.npz,animation.bvh})
# and import it into a new Blender scene (camera, animated point cloud, depth image sequence).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup_env.sh dev
.venv/dev/bin/depth-mocap info sample_depth/clip
.venv/dev/bin/depth-mocap track sample_depth/clip --out out/track --overwrite
.venv/dev/bin/depth-mocap import sample_depth/clip --save out/sample_depth.blend --overwrite
