#!/usr/bin/env bash
# Install the real file readers the exporter tests check our files with:
#   DIR/bpy-venv   Blender as a Python module (bpy==5.0.1; pins numpy<2, so it has its own venv)
#   DIR/node       the Khronos glTF validator (npm gltf-validator)
#   pyassimp       into the project's venv, with Debian's libassimp
# Usage: packaging/install_readers.sh DIR [PROJECT_PYTHON]
# Idempotent: each step is skipped when its result is already there.
set -euo pipefail

DIR=${1:?usage: install_readers.sh DIR [PROJECT_PYTHON]}
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PROJECT_PYTHON=${2:-$HERE/.venv/bin/python}
BPY_VERSION=5.0.1
mkdir -p "$DIR"
DIR=$(cd "$DIR" && pwd)

# Shared libraries bpy's bundled Blender links against that a minimal Debian lacks,
# and libassimp for pyassimp. Found by importing bpy on a fresh Debian 12 until it loaded.
APT_PACKAGES=(libxi6 libxxf86vm1 libxfixes3 libxrender1 libxkbcommon0 libsm6 libice6
              libgl1 libegl1 libglx-mesa0 libx11-6 libxext6 libgomp1 libassimp5)
missing=()
for p in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  echo "install_readers: apt-get install ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi

BPY_PY=$DIR/bpy-venv/bin/python
if ! "$BPY_PY" -c "import bpy, sys; sys.exit(0 if bpy.app.version_string.startswith('${BPY_VERSION%.*}') else 1)" \
     >/dev/null 2>&1; then
  echo "install_readers: creating $DIR/bpy-venv with bpy==$BPY_VERSION"
  python3.11 -m venv "$DIR/bpy-venv"
  "$BPY_PY" -m pip install -q --upgrade pip
  "$BPY_PY" -m pip install -q "bpy==$BPY_VERSION"
  "$BPY_PY" -c "import bpy; print('install_readers: bpy', bpy.app.version_string)"
fi

if [ ! -f "$DIR/node/node_modules/gltf-validator/package.json" ]; then
  echo "install_readers: npm install gltf-validator into $DIR/node"
  mkdir -p "$DIR/node"
  npm install --silent --no-audit --no-fund --prefix "$DIR/node" gltf-validator
fi

if ! "$PROJECT_PYTHON" -c "import pyassimp" >/dev/null 2>&1; then
  echo "install_readers: pip install pyassimp into $PROJECT_PYTHON"
  "$PROJECT_PYTHON" -m pip install -q pyassimp
fi
"$PROJECT_PYTHON" -c "import pyassimp" || {
  echo "install_readers: pyassimp is installed but cannot load libassimp" >&2; exit 1; }
echo "install_readers: readers ready in $DIR"
