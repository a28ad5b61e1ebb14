#!/usr/bin/env bash
# Download the Debian packages whose photographs and cut-outs the bundled model trains and is
# evaluated on, and unpack each into DIR/<package>/ (no installation, no root needed).
#   tools/fetch_image_sources.sh [DIR]      (default: the project's cache, ~/.cache/dptracker/image_sources)
# Training: plasma-workspace-wallpapers, gnome-backgrounds, lomiri-wallpapers, ukui-wallpapers
# (backgrounds), tuxpaint-stamps-default (cut-outs, all categories but vehicles and people),
# gcompris-qt-data (photographs, and drawn cut-outs; its Qt resource bundles are unpacked into
# gcompris-qt-data/rcc/ by tools/unpack_qt_resources.py), wesnoth-1.16-data (painted portraits) and
# openclipart-png (drawn people and vehicles).
# Validation only (choosing settings and weights): lomiri-wallpapers-16.04 and -20.04 (photographs).
# Held out for evaluation only: mate-backgrounds (photographs) and tuxpaint's vehicles and people.
set -euo pipefail
DIR=${1:-${DPTRACKER_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/dptracker}/image_sources}
PACKAGES=(plasma-workspace-wallpapers gnome-backgrounds lomiri-wallpapers ukui-wallpapers
          tuxpaint-stamps-default gcompris-qt-data wesnoth-1.16-data openclipart-png
          mate-backgrounds lomiri-wallpapers-16.04 lomiri-wallpapers-20.04)
TOOLS=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
mkdir -p "$DIR/debs"
cd "$DIR/debs"
for package in "${PACKAGES[@]}"; do
    if [ -d "$DIR/$package" ]; then continue; fi
    if ! ls "${package}"_*.deb >/dev/null 2>&1; then
        apt-get download "$package" || { echo "error: apt-get download $package failed (apt-get update first?)" >&2; exit 1; }
    fi
    mkdir -p "$DIR/$package.partial"
    dpkg -x "${package}"_*.deb "$DIR/$package.partial"
    if [ "$package" = gcompris-qt-data ]; then
        python3 "$TOOLS/unpack_qt_resources.py" "$DIR/$package.partial/rcc" \
            "$DIR/$package.partial"/usr/share/gcompris-qt/rcc/*.rcc >/dev/null
    fi
    mv "$DIR/$package.partial" "$DIR/$package"
done
echo "$DIR"
