#!/usr/bin/env bash
# Set up the dev environment and run the main job on sample_depth/: convert the sample clip into
# out/sample/ (scene.blend with the human rig baked and the clip's depth camera + point cloud,
# animation.bvh, keypoints.json, detections.json, poses.npz).
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup_env.sh dev
.venv/dev/bin/depth-mocap info sample_depth/clip
.venv/dev/bin/depth-mocap convert sample_depth/clip --out out/sample --with-clip --overwrite
