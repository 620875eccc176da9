#!/usr/bin/env bash
# A Python venv with Blender's bpy module (PyPI) for scripts/gltf-render.py.
# Usage: scripts/setup-blender.sh [VENV]   (default: .venv-blender in the repository)
set -euo pipefail
cd "$(dirname "$0")/.."
VENV=${1:-.venv-blender}
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/pip" install -q bpy
"$VENV/bin/python" -c "import bpy; print('bpy', bpy.app.version_string, 'ready in $VENV')"
