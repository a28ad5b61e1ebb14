#!/usr/bin/env bash
# Per-frame speed of DPTracker-T and -B on one CUDA GPU (fp32, bf16, fp16, CUDA graphs, torch.compile)
# and their box deviation from the CPU fp32 tracker; JSON to $OUT/bench_gpu.json. About 5 minutes.
#   bash tools/device/bench_gpu.sh [--budget-s 270] [--configs t:eager:fp16 ...] [--dry-run]
# Needs only torch, numpy, OpenCV and PyYAML; runs from the repository root with PYTHONPATH=. and
# ${PYTHON:-python3}. --dry-run: the same on the CPU, two frames per configuration.
set -euo pipefail
cd "$(dirname "$0")/../.."
export PYTHONPATH="${PYTHONPATH:+$PYTHONPATH:}." PYTHONUNBUFFERED=1
exec "${PYTHON:-python3}" tools/device/bench_gpu.py ${OUT:+--out "$OUT"} "$@"
