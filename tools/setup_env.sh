#!/usr/bin/env bash
# Create the pinned Python environments under .venv/ from requirements/*.txt.
#   .venv/dev      Python 3.11: core + bpy 4.2 LTS + every bundled dependency + pytest
#   .venv/bpy-4.2  Python 3.11: bpy 4.2 LTS only   (built-zip smoke test)
#   .venv/bpy-5.0  Python 3.11: bpy 5.0 only       (built-zip smoke test)
#   .venv/bpy-5.3  Python 3.13: bpy 5.3 only       (built-zip smoke test, Blender 5.1+ line)
# Usage: tools/setup_env.sh [dev|all]   (default: all). Idempotent: an environment whose
# requirements file did not change since it was built is left alone.
set -euo pipefail
cd "$(dirname "$0")/.."
which_envs=${1:-all}

find_python() {  # $1 = 3.11 or 3.13
  local want=$1 cand
  for cand in "python$want" "$HOME/.pyenv/versions/$want"*/bin/python"$want" "/root/.pyenv/versions/$want"*/bin/python"$want"; do
    if command -v "$cand" >/dev/null 2>&1 && "$cand" -c "import sys; assert sys.version.startswith('$want')" 2>/dev/null; then
      command -v "$cand"; return 0
    fi
  done
  if command -v pyenv >/dev/null 2>&1; then
    local v; v=$(pyenv versions --bare | grep -E "^$want(\.|$)" | sort -V | tail -n1 || true)
    if [ -n "$v" ]; then echo "$(pyenv root)/versions/$v/bin/python$want"; return 0; fi
  fi
  echo "error: Python $want not found (install it, e.g. 'pyenv install $want')" >&2
  return 1
}

make_env() {  # $1 name, $2 python version, $3 requirements file
  local name=$1 pyver=$2 req=$3 dir=.venv/$1
  local stamp; stamp=$(cat "$req" $(sed -n 's|^-r |requirements/|p' "$req") | sha256sum | cut -c1-16)
  if [ -f "$dir/.stamp" ] && [ "$(cat "$dir/.stamp")" = "$stamp-$req" ]; then
    echo "[setup] $dir is up to date"; return 0
  fi
  local py; py=$(find_python "$pyver")
  echo "[setup] creating $dir with $py from $req"
  rm -rf "$dir"
  "$py" -m venv "$dir"
  "$dir/bin/python" -m pip install -q --upgrade pip==24.3.1
  "$dir/bin/python" -m pip install -q --only-binary=:all: -r "$req"
  echo "$stamp-$req" > "$dir/.stamp"
}

make_env dev 3.11 requirements/dev-py311.txt
# Make the checkout importable as the package `depth_mocap` (the repository root *is* the
# extension package) and put the `depth-mocap` command into the environment.
site=$(.venv/dev/bin/python -c "import sysconfig; print(sysconfig.get_paths()['purelib'])")
ln -sfn "$PWD" "$site/depth_mocap"
cat > .venv/dev/bin/depth-mocap <<LAUNCH
#!$PWD/.venv/dev/bin/python
import sys
from depth_mocap.cli import main
sys.exit(main())
LAUNCH
chmod +x .venv/dev/bin/depth-mocap
if [ "$which_envs" = all ]; then
  make_env bpy-4.2 3.11 requirements/bpy-4.2.txt
  make_env bpy-5.0 3.11 requirements/bpy-5.0.txt
  make_env bpy-5.3 3.13 requirements/bpy-5.3.txt
fi
