#!/usr/bin/env bash
# Set up Lipsync Studio on a fresh Debian/Ubuntu machine (as root, with Python 3.11) and either
# launch the app on its bundled defaults or run the whole test suite.
#   bash packaging/setup.sh run    install, then launch the app (bundled model, head, demo audio)
#   bash packaging/setup.sh test   install, then run ruff, mypy, import-linter and pytest
# Each step is idempotent; a second run only checks what is already there.
set -euo pipefail

MODE=${1:-run}
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${LIPSYNC_VENV:-$HERE/.venv}
case "$VENV" in /*) ;; *) VENV=$PWD/$VENV ;; esac  # a relative LIPSYNC_VENV is from here
PY=${PYTHON:-python3.11}
export DEBIAN_FRONTEND=noninteractive
command -v "$PY" >/dev/null 2>&1 || { echo "setup: $PY not found; install Python 3.11 (or set PYTHON=/path/to/python3.11)" >&2; exit 2; }

APT_RUN=(libportaudio2 libsndfile1 libegl1 libgl1 libglx-mesa0 libgles2 libxkbcommon-x11-0
         libxcb-icccm4 libxcb-keysyms1 libxcb-image0 libxcb-render-util0 libxcb-shape0
         libxcb-xinerama0 libxcb-randr0 libxcb-cursor0 libxcb-xkb1 libdbus-1-3 libfontconfig1
         xvfb xauth)
APT_TEST=(espeak-ng sox pulseaudio pulseaudio-utils binutils)
# The packaged-app test builds with PyInstaller, which needs Python's shared library: Debian's
# python3.11 keeps it in a package of its own (libpython3.11).
HAS_LIBPYTHON='import ctypes.util, os, sys, sysconfig
lib = os.path.join(sysconfig.get_config_var("LIBDIR") or "", sysconfig.get_config_var("LDLIBRARY") or "")
found = lib.endswith(".so") and os.path.exists(lib)
sys.exit(0 if found or ctypes.util.find_library("python%d.%d" % sys.version_info[:2]) else 1)'
if ! "$PY" -c "$HAS_LIBPYTHON" 2>/dev/null; then
  APT_TEST+=("$("$PY" -c 'import sys; print("libpython%d.%d" % sys.version_info[:2])')")
fi
# The glTF validator comes from npm; a machine with its own Node.js keeps it.
command -v npm >/dev/null 2>&1 || APT_TEST+=(nodejs npm)

# Debian and Ubuntu ship the venv module (ensurepip) in a package of its own.
if ! "$PY" -c "import ensurepip, venv" >/dev/null 2>&1; then
  APT_RUN+=("$("$PY" -c 'import sys; print("python%d.%d-venv" % sys.version_info[:2])')")
fi

need=()
pkgs=("${APT_RUN[@]}")
[ "$MODE" = test ] && pkgs+=("${APT_TEST[@]}")
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "ok installed" || need+=("$p")
done
if ((${#need[@]})); then
  echo "setup: apt-get install ${need[*]}"
  apt-get update -qq
  apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi

if [ ! -x "$VENV/bin/python" ]; then
  echo "setup: creating $VENV"
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
if [ "$MODE" = test ]; then
  "$VENV/bin/python" -m pip install -q -e "$HERE[test]"
else
  "$VENV/bin/python" -m pip install -q "$HERE"
fi

# librosa compiles with numba on first use; keep its cache somewhere writable.
export NUMBA_CACHE_DIR=${NUMBA_CACHE_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/lipsync-studio/numba}
mkdir -p "$NUMBA_CACHE_DIR"

case "$MODE" in
  run)
    shift || true
    if [ -z "${DISPLAY:-}" ] && [ -z "${WAYLAND_DISPLAY:-}" ]; then
      echo "setup: no display; starting the app under Xvfb (set DISPLAY to use your screen)"
      exec xvfb-run -a -s "-screen 0 1600x1000x24" "$VENV/bin/lipsync-studio" "$@"
    fi
    exec "$VENV/bin/lipsync-studio" "$@"
    ;;
  test)
    export LIPSYNC_READERS=${LIPSYNC_READERS:-/opt/lipsync-readers}
    bash "$HERE/packaging/install_readers.sh" "$LIPSYNC_READERS" "$VENV/bin/python"
    cd "$HERE"
    echo "setup: ruff"; "$VENV/bin/ruff" check lipsync_studio tests packaging
    echo "setup: mypy"; "$VENV/bin/mypy"
    echo "setup: import-linter"; "$VENV/bin/lint-imports"
    echo "setup: pytest"
    set +e
    "$VENV/bin/python" -m pytest -p no:cacheprovider "${@:2}"
    rc=$?
    set -e
    if [ "$rc" -eq 5 ]; then
      echo "setup: pytest collected no tests; that is a failure" >&2
      exit 1
    fi
    exit "$rc"
    ;;
  *)
    echo "usage: bash packaging/setup.sh run|test" >&2
    exit 2
    ;;
esac
