#!/usr/bin/env bash
# docs/blender_ict_bake.png: the demo baked onto ICT-FaceKit in Blender by the add-on that
# `lipsync blender-addon` writes, rendered (Cycles on the CPU) at the frame where the jaw opens
# widest. Needs the readers (bash packaging/install_readers.sh DIR) and $LIPSYNC_DATA/ict_facekit.
# Usage: bash packaging/make_blender_still.sh [OUT.png]
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${LIPSYNC_VENV:-$HERE/.venv}
READERS=${LIPSYNC_READERS:-/opt/lipsync-readers}
OUT=${1:-$HERE/docs/blender_ict_bake.png}
BPY=$READERS/bpy-venv/bin/python
[ -x "$BPY" ] || { echo "make_blender_still: no Blender at $BPY; run bash packaging/install_readers.sh $READERS" >&2; exit 2; }
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
export BLENDER_USER_RESOURCES=$WORK/blender-user  # leave the user's own Blender settings alone
DEMO=$("$VENV/bin/python" -c "from lipsync_studio.resources import demo_audio_path as d; print(d())")
"$VENV/bin/lipsync" blender-addon -o "$WORK/addon.zip" 2>/dev/null
"$VENV/bin/lipsync" convert "$DEMO" --head ict --fps 25 -o "$WORK/ict.json" --gltf "$WORK/ict.glb" >/dev/null
"$BPY" "$HERE/packaging/blender_still.py" "$WORK/addon.zip" "$WORK/ict.glb" "$DEMO" "$VENV/bin/lipsync" "$OUT" \
  | grep '^blender_still:'
