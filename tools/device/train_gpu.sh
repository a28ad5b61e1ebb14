#!/usr/bin/env bash
# Continue training the bundled DPTracker-T on one CUDA GPU for --minutes (default 8; the call ends
# under a minute later), from the bundled model or from --resume DIR (an earlier call's files).
# Leaves in $OUT (or --out): the fp16 inference file in parts, the resume state, the JSON-lines log
# and manifest.json, at most 8 files of at most 16 MiB. Images: tools/device/prepare_images.py.
#   bash tools/device/train_gpu.sh [--resume .device_data/state] [--batch 128] [--dry-run]
# Needs only torch, numpy, OpenCV and PyYAML; runs from the repository root with PYTHONPATH=. and
# ${PYTHON:-python3}. --dry-run: two steps of batch 2 on the CPU through the same code.
set -euo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH="${PYTHONPATH:+$PYTHONPATH:}." PYTHONUNBUFFERED=1
exec "${PYTHON:-python3}" tools/device/train_gpu.py ${OUT:+--out "$OUT"} "$@"
