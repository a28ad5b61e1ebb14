#!/usr/bin/env bash
# The Debian packages that the set-up needs: checked on every set-up, installed with apt-get when
# missing and run as root; otherwise it stops with one line naming the command that installs them.
# Usage: tools/install_system_packages.sh [--browser] [--check] [python-interpreter]
#   --browser  also chromium and chromium-driver (the console's browser tests: make test)
#   --check    only name what is missing (exit 1), install nothing
#   python-interpreter: default $PYTHON, else python3.11
set -uo pipefail

browser=0 check=0 PY="${PYTHON:-python3.11}"
for arg in "$@"; do
    case "$arg" in
        --browser) browser=1 ;;
        --check) check=1 ;;
        -*) echo "usage: $0 [--browser] [--check] [python-interpreter]" >&2; exit 2 ;;
        *) PY="$arg" ;;
    esac
done

has() { command -v "$1" >/dev/null 2>&1; }
py() { "$PY" -c "$1" >/dev/null 2>&1; }

# The missing packages, in a stable order.
missing() {
    local need=()
    has "$PY" || need+=(python3.11)
    py 'import venv, ensurepip' || need+=(python3.11-venv)
    py 'import os, sys, sysconfig; sys.exit(not os.path.exists(os.path.join(sysconfig.get_paths()["include"], "Python.h")))' \
        || need+=(python3.11-dev)
    has cmake || need+=(cmake)
    has ninja || need+=(ninja-build)
    has make || need+=(make)
    { has cc && has c++; } || need+=(build-essential)
    has ip || need+=(iproute2)
    has unshare || need+=(util-linux)
    if [ "$browser" = 1 ]; then
        [ -x /usr/bin/chromium ] || need+=(chromium)
        [ -x /usr/bin/chromedriver ] || need+=(chromium-driver)
    fi
    echo "${need[*]}"
}

if has "$PY" && ! py 'import sys; assert sys.version_info[:2] == (3, 11)'; then
    echo "error: $PY is not Python 3.11 (the ROS 2 Jazzy wheels are cp311): set PYTHON=python3.11" >&2
    exit 1
fi
need="$(missing)"
[ -z "$need" ] && exit 0
if [ "$check" = 1 ] || [ "$EUID" -ne 0 ] || ! has apt-get; then
    sudo=""; [ "$EUID" -eq 0 ] || sudo="sudo "
    echo "error: missing system packages: $need; run: ${sudo}apt-get install $need" >&2
    exit 1
fi
echo "[setup] installing system packages: $need"
export DEBIAN_FRONTEND=noninteractive
# shellcheck disable=SC2086  # $need: one word per package
apt-get update -q && apt-get install -y -q --no-install-recommends $need || exit 1
need="$(missing)"
[ -z "$need" ] || { echo "error: still missing after apt-get install: $need" >&2; exit 1; }
