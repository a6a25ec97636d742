#!/usr/bin/env bash
# Check the README's two set-up commands on a fresh machine: a minimal Debian bookworm made by
# debootstrap with nothing but Python 3.11 in it, a clone of this repository, the shared data
# bound read-only beside it, an empty pip cache, no display and no sound card.
#
#   bash packaging/fresh_machine_check.sh ROOT [SHARED]
#
# ROOT is a new folder for the chroot (several GB); SHARED is the folder holding data/
# (default: ../shared beside this checkout). Needs root, debootstrap and network access to the
# Debian mirror and PyPI. Logs go to ROOT/fresh-test.log and ROOT/fresh-run.log, and the app's
# screenshot from the run command to ROOT/fresh-run.png.
#
# Behind a TLS-intercepting proxy, set FRESH_CA_BUNDLE to the host's CA bundle: it is copied into
# the chroot and named by SSL_CERT_FILE, PIP_CERT and NODE_EXTRA_CA_CERTS, and nothing else of
# the host's is (no pip configuration, index or wheel folder).
set -euo pipefail

ROOT=${1:?usage: fresh_machine_check.sh ROOT [SHARED]}
HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
SHARED=$(cd "${2:-$HERE/../shared}" && pwd)
MIRROR=${DEBIAN_MIRROR:-http://deb.debian.org/debian}
command -v debootstrap >/dev/null || { echo "fresh: install debootstrap first" >&2; exit 2; }

if [ ! -x "$ROOT/usr/bin/python3.11" ]; then
  echo "fresh: debootstrap bookworm into $ROOT"
  debootstrap --variant=minbase --include=python3 bookworm "$ROOT" "$MIRROR" >"$ROOT.debootstrap.log"
fi
cp /etc/resolv.conf "$ROOT/etc/resolv.conf"
ca_env=""
if [ -n "${FRESH_CA_BUNDLE:-}" ]; then
  mkdir -p "$ROOT/etc/ssl/fresh"
  cp "$FRESH_CA_BUNDLE" "$ROOT/etc/ssl/fresh/ca.crt"
  ca_env="SSL_CERT_FILE=/etc/ssl/fresh/ca.crt PIP_CERT=/etc/ssl/fresh/ca.crt NODE_EXTRA_CA_CERTS=/etc/ssl/fresh/ca.crt"
fi

mounted=()
bind() {  # bind SRC DST [ro]
  mkdir -p "$2"
  mount --bind "$1" "$2"
  [ "${3:-}" = ro ] && mount -o remount,bind,ro "$2"
  mounted=("$2" "${mounted[@]}")
}
cleanup() { for m in "${mounted[@]}"; do umount -l "$m" || true; done; }
trap cleanup EXIT
mount -t proc proc "$ROOT/proc"; mounted=("$ROOT/proc" "${mounted[@]}")
bind /sys "$ROOT/sys" ro
bind /dev "$ROOT/dev"
bind /dev/pts "$ROOT/dev/pts"
mkdir -p "$ROOT/dev/shm" && mount -t tmpfs shm "$ROOT/dev/shm" && mounted=("$ROOT/dev/shm" "${mounted[@]}")

CHECKOUT=/srv/lipsync/main
rm -rf "$ROOT$CHECKOUT"
git clone -q "$HERE" "$ROOT$CHECKOUT"
bind "$SHARED" "$ROOT/srv/lipsync/shared" ro

in_root() {
  chroot "$ROOT" /usr/bin/env -i HOME=/root PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin \
    LANG=C.UTF-8 PIP_NO_CACHE_DIR=1 CI=true $ca_env /bin/bash -c "cd $CHECKOUT && $1"
}

echo "fresh: Python in the chroot: $(in_root 'python3.11 --version')"
echo "fresh: bash packaging/setup.sh test (log: $ROOT/fresh-test.log)"
start=$SECONDS
set +e
in_root "bash packaging/setup.sh test" >"$ROOT/fresh-test.log" 2>&1
test_rc=$?
echo "fresh: test command exit $test_rc after $((SECONDS - start)) s: $(tail -n 1 "$ROOT/fresh-test.log")"

# The run command on a second, separate venv: the app opens on its embedded defaults.
start=$SECONDS
in_root "LIPSYNC_VENV=.venv-run bash packaging/setup.sh run --screenshot /fresh-run.png --quit-after 40" \
  >"$ROOT/fresh-run.log" 2>&1
run_rc=$?
set -e
echo "fresh: run command exit $run_rc after $((SECONDS - start)) s; screenshot: $(ls -l "$ROOT/fresh-run.png" 2>&1)"
[ "$test_rc" -eq 0 ] && [ "$run_rc" -eq 0 ]
