#!/usr/bin/env bash
# Set up the dev environment and run the main job on sample_depth/: for now, import the sample
# clip into a new Blender scene (camera, animated point cloud, depth image sequence) and save it.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup_env.sh dev
.venv/dev/bin/depth-mocap info sample_depth/clip
.venv/dev/bin/depth-mocap import sample_depth/clip --save out/sample_depth.blend --overwrite
