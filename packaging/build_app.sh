#!/usr/bin/env bash
# Build the one-folder app with PyInstaller:
#   bash packaging/build_app.sh            -> dist/lipsync-studio/{lipsync-studio,lipsync,_internal/}
# Everything it writes stays under the repo: build/pyinstaller (work files) and dist/ (the app).
# Installs PyInstaller into the project venv if it is missing. Prints the build time and size.
# Environment: LIPSYNC_VENV (default <repo>/.venv), LIPSYNC_DIST (default <repo>/dist; must be
# inside the repo or a folder the caller owns, e.g. a test's temporary folder).
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${LIPSYNC_VENV:-$HERE/.venv}
DIST=${LIPSYNC_DIST:-$HERE/dist}
WORK=${LIPSYNC_BUILD:-$HERE/build/pyinstaller}
PY=$VENV/bin/python

if [ ! -x "$PY" ]; then
  echo "build_app: no Python at $PY; run 'bash packaging/setup.sh test' first or set LIPSYNC_VENV" >&2
  exit 2
fi
# PyInstaller reads ELF dependencies with objdump (Debian: binutils).
if ! command -v objdump >/dev/null 2>&1; then
  echo "build_app: objdump is missing; install it (Debian: apt-get install binutils)" >&2
  exit 2
fi
if ! "$PY" -c "import PyInstaller" 2>/dev/null; then
  echo "build_app: installing pyinstaller into $VENV"
  "$PY" -m pip install -q "pyinstaller>=6.10"
fi
if [ ! -f "$HERE/assets/icons/lipsync-studio.png" ]; then
  "$PY" "$HERE/packaging/make_icon.py"
fi

start=$(date +%s)
"$PY" -m PyInstaller --noconfirm --clean --log-level WARN \
  --distpath "$DIST" --workpath "$WORK" "$HERE/packaging/lipsync-studio.spec"
APP=$DIST/lipsync-studio
install -m 644 "$HERE/packaging/lipsync-studio.desktop" "$APP/lipsync-studio.desktop"
install -m 644 "$HERE/assets/icons/lipsync-studio.png" "$APP/lipsync-studio.png"
end=$(date +%s)

echo "build_app: built $APP in $((end - start)) s, $(du -sh "$APP" | cut -f1)"
echo "build_app: run $APP/lipsync-studio (desktop app) or $APP/lipsync --help (command line)"
