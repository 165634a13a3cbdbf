#!/usr/bin/env bash
# Set up the pinned environments (tools/setup_env.sh) and run the whole test suite:
# core tests (no bpy), Blender tests under pip bpy 4.2 LTS, and the built-zip smoke tests in
# clean Blender 4.2, 5.0 (Python 3.11) and 5.3 (Python 3.13). Extra arguments go to pytest.
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/setup_env.sh all
exec .venv/dev/bin/python -m pytest "$@"
