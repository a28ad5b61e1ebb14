#!/usr/bin/env bash
# The exact commands that produce the bundled model dptracker_core/assets/dptracker_t_bundled.pth:
#   1. the image sources (Debian packages, unpacked, not installed): tools/fetch_image_sources.sh;
#   2. the starting point: the synthetic-city DPTracker-T (config/train_synthetic.yaml), taken from
#      git history where it shipped (commit 3edc18c), else trained again (~55 min on one CPU thread);
#   3. full training on real photographs/cut-outs + the synthetic city (config/train_bundled.yaml,
#      time-boxed, resumable: rerun this script to continue after an interruption);
#   4. the fp16 export without the training-only MINE network, with the tracker settings chosen on the
#      validation sets (size_update_rate 0.1, appearance_weight 3:
#      tools/eval_bundled_model.py --validation, docs/model-card.md).
# CPU threads: TRAIN_THREADS (default 1, as the shipped model was trained).
set -euo pipefail
cd "$(dirname "$0")/.."
OUT=${OUT:-/tmp/dptracker_bundled}
IMAGES=${IMAGES:-${DPTRACKER_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/dptracker}/image_sources}
START=${START:-/tmp/dptracker_t_synthetic.pth}
tools/fetch_image_sources.sh "$IMAGES"
if [ ! -f "$START" ]; then
    if ! git show 3edc18c:dptracker_core/assets/dptracker_t_synthetic.pth > "$START.partial" 2>/dev/null; then
        .venv/bin/python -m dptracker_core.train.cli --config config/train_synthetic.yaml --output /tmp/dptracker_synthetic --resume auto
        .venv/bin/python -c "import sys; from dptracker_core.train.trainer import export_inference_weights as e; print(e(*sys.argv[1:], variant='t'))" \
            /tmp/dptracker_synthetic/checkpoints/last.pth.tar "$START.partial"
    fi
    mv "$START.partial" "$START"
fi
.venv/bin/python -m dptracker_core.train.cli --config config/train_bundled.yaml --output "$OUT" --resume auto \
    --root real_scenes="$IMAGES" model.pretrained="$START" train.num_threads="${TRAIN_THREADS:-1}"
.venv/bin/python -c "import sys; from dptracker_core.train.trainer import export_inference_weights as e; print(e(*sys.argv[1:], variant='t', tracker={'size_update_rate': 0.1, 'appearance_weight': 3.0}))" \
    "$OUT/checkpoints/last.pth.tar" dptracker_core/assets/dptracker_t_bundled.pth
