#!/usr/bin/env bash
# Create and populate the project venv (.venv): the system packages, pinned requirements, the CMake
# include-path fix, the dptracker_interfaces build, `pip install -e .`, and the bundled model's graphs.
# Idempotent: each step records a hash of its inputs in .venv/.stamps/ and is
# skipped when the inputs are unchanged, so a second run takes a second or two.
#
# Environment: PYTHON (default python3.11), VENV (default <repo>/.venv),
#              BUILD_DIR (default <repo>/build/dptracker_interfaces),
#              DEV=1 also installs requirements-dev.txt (tests, lint, browser tests, colcon, NNCF) and chromium.
set -euo pipefail

REPO="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
PYTHON="${PYTHON:-python3.11}"
VENV="${VENV:-$REPO/.venv}"
BUILD_DIR="${BUILD_DIR:-$REPO/build/dptracker_interfaces}"
STAMPS="$VENV/.stamps"
VPY="$VENV/bin/python"

log() { echo "[setup] $*"; }

# Hash of a list of files (path + content), stable across runs.
hash_files() {
    local f
    for f in "$@"; do
        echo "$f"
        cat "$f"
    done | sha256sum | cut -d' ' -f1
}
# step_needed NAME HASH -> 0 if the step must run
step_needed() { [ "$(cat "$STAMPS/$1" 2>/dev/null || true)" != "$2" ]; }
step_done() { mkdir -p "$STAMPS"; echo "$2" > "$STAMPS/$1"; }

# 0. system packages (fast when present; installed as root, else named); chromium for the browser tests
"$REPO/tools/install_system_packages.sh" $([ "${DEV:-0}" = 1 ] && echo --browser) "$PYTHON"

cd "$REPO"

# 1. the venv
if ! "$VPY" -c 'import sys; assert sys.version_info[:2] == (3, 11)' >/dev/null 2>&1; then
    log "creating $VENV with $PYTHON"
    "$PYTHON" -m venv "$VENV"
    rm -rf "$STAMPS"
fi

pip_install() {
    # (drop pip's noise about a machine's empty file:// extra indexes)
    # --no-compile: Python compiles what it imports on first use (the Makefile lets it write that
    # bytecode); compiling every installed module (torch's thousands) up front costs a fresh set-up
    # tens of seconds.
    "$VPY" -m pip install --disable-pip-version-check --no-compile -q "$@" 2>&1 \
        | { grep -v "is ignored: it is neither a file nor a directory" || true; }
    [ "${PIPESTATUS[0]}" -eq 0 ]
}

# 2. pinned requirements + CMake include-path fix
req_hash="$( (echo "requirements-recipe-2"; hash_files requirements.txt tools/fix_cmake_includes.py) | sha256sum | cut -d' ' -f1)"
if step_needed requirements "$req_hash"; then
    log "pip install -r requirements.txt"
    pip_install -r requirements.txt
    "$VPY" tools/fix_cmake_includes.py "$VENV"
    # ament_index_python needs AMENT_PREFIX_PATH; default it to the venv so that
    # nothing has to be exported by hand (an explicit value still wins).
    site="$("$VPY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
    echo 'import os, sys; os.environ.setdefault("AMENT_PREFIX_PATH", sys.prefix)' \
        > "$site/dptracker_ament_prefix.pth"
    step_done requirements "$req_hash"
    rm -f "$STAMPS/interfaces"   # rebuild against the (possibly) new ROS wheels
fi

# 2b. development tools (make test)
if [ "${DEV:-0}" = 1 ]; then
    dev_hash="$( (echo "dev-recipe-1"; hash_files requirements.txt requirements-dev.txt) | sha256sum | cut -d' ' -f1)"
    if step_needed requirements-dev "$dev_hash"; then
        log "pip install -r requirements-dev.txt"
        pip_install -r requirements-dev.txt
        step_done requirements-dev "$dev_hash"
    fi
fi

# 3. dptracker_interfaces: cmake build, installed into the venv prefix
mapfile -t iface_files < <(find dptracker_interfaces -type f -not -name '*~' | LC_ALL=C sort)
# bump the step's recipe version when its commands below change
iface_hash="$( (echo "interfaces-recipe-1"; hash_files "${iface_files[@]}") | sha256sum | cut -d' ' -f1)"
if step_needed interfaces "$iface_hash"; then
    log "building dptracker_interfaces in $BUILD_DIR"
    rm -rf "$BUILD_DIR"; mkdir -p "$BUILD_DIR"
    export AMENT_PREFIX_PATH="$VENV"
    cmake -S dptracker_interfaces -B "$BUILD_DIR" -G Ninja \
        -DCMAKE_INSTALL_PREFIX="$VENV" -DCMAKE_PREFIX_PATH="$VENV" \
        -DPython3_EXECUTABLE="$VPY" -DBUILD_TESTING=OFF -DCMAKE_BUILD_TYPE=Release \
        > "$BUILD_DIR/configure.log" 2>&1 || { cat "$BUILD_DIR/configure.log"; exit 1; }
    cmake --build "$BUILD_DIR" -j "$(nproc)" > "$BUILD_DIR/build.log" 2>&1 \
        || { tail -n 60 "$BUILD_DIR/build.log"; exit 1; }
    cmake --install "$BUILD_DIR" > "$BUILD_DIR/install.log" 2>&1 \
        || { cat "$BUILD_DIR/install.log"; exit 1; }
    # The generated Python package must be importable without PYTHONPATH.
    if ! "$VPY" -c 'import dptracker_interfaces.msg' >/dev/null 2>&1; then
        pkg_init="$(find "$VENV" -path '*/dptracker_interfaces/__init__.py' -not -path "$BUILD_DIR/*" | head -n1)"
        [ -n "$pkg_init" ] || { echo "error: generated dptracker_interfaces python package not found under $VENV" >&2; exit 1; }
        site="$("$VPY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
        dirname "$(dirname "$pkg_init")" > "$site/dptracker_interfaces.pth"
        log "added $site/dptracker_interfaces.pth"
    fi
    "$VPY" -c 'import dptracker_interfaces.msg, dptracker_interfaces.srv'
    step_done interfaces "$iface_hash"
fi

# 4. the root package (dptracker_core, dptracker_ros), editable
mapfile -t root_files < <(ls setup.py setup.cfg package.xml resource/* 2>/dev/null)
root_hash="$( (echo "editable-recipe-2"; hash_files "${root_files[@]}") | sha256sum | cut -d' ' -f1)"
if step_needed editable "$root_hash"; then
    log "pip install -e ."
    "$VPY" -m pip install --disable-pip-version-check -q --no-deps --no-build-isolation -e .
    # An editable install skips setup.py's data_files: link them into the venv's
    # ament index by hand so get_package_share_directory('dptracker_ros') works
    # (directories are linked, so new launch/config files show up at once).
    share="$VENV/share/dptracker_ros"
    mkdir -p "$share" "$VENV/share/ament_index/resource_index/packages"
    ln -sfn "$REPO/resource/dptracker_ros" "$VENV/share/ament_index/resource_index/packages/dptracker_ros"
    ln -sfn "$REPO/package.xml" "$share/package.xml"
    ln -sfn "$REPO/launch" "$share/launch"
    ln -sfn "$REPO/config" "$share/config"
    step_done editable "$root_hash"
fi

# 5. the bundled model's default inference path, exported into the cache ($DPTRACKER_CACHE) unless it is
#    there, so that a first dptracker-node starts on it (with the graphs cached: a check of seconds)
"$VPY" -m dptracker_core.tracker.default_path

log "ok: $VENV is ready (run Python as $VPY)"
