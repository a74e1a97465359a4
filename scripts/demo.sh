#!/usr/bin/env bash
# The main job on a default input, in Blender (the bpy module): see scripts/demo.py.
# `bash scripts/demo.sh --quadruped [options]`: the quadruped demo, scripts/demo_quadruped.py.
set -euo pipefail
cd "$(dirname "$0")/.."
[ -x .venv/bin/python ] || { echo "run 'bash .ci/run' first (it creates .venv)"; exit 1; }
if [ "${1:-}" = "--quadruped" ]; then
    shift
    exec .venv/bin/python scripts/demo_quadruped.py "$@"
fi
exec .venv/bin/python scripts/demo.py "$@"
