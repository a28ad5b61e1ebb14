#!/usr/bin/env bash
# The exact commands that produce the bundled model dptracker_core/assets/dptracker_t_bundled.pth:
#   1. the image sources (Debian packages, unpacked, not installed): tools/fetch_image_sources.sh;
#   2. the starting point: the synthetic-city DPTracker-T (config/train_synthetic.yaml), taken from
#      git history where it shipped (commit 3edc18c), else trained again (~55 min on one CPU thread);
#   3. full training on real photographs/cut-outs + the synthetic city (config/train_bundled.yaml):
#      the real-scene model, taken from git history where it shipped (commit 3639cbd), else trained;
#   4. two continuations of it at lr 3e-4 (config/train_high_lr.yaml: the region look-alike mixture,
#      and its cut-out twin), about 70 min of one CPU thread each; they run side by side;
#   5. the fp16 export of the two final weights averaged, without the training-only MINE network, with
#      the tracker settings chosen on the validation sets (size damping, appearance prior, gated scale
#      search, size bounds, centre refinement: tools/eval_bundled_model.py --validation, docs/model-card.md).
# Every training step is time-boxed and resumable: rerun this script to continue after an interruption.
# CPU threads per run: TRAIN_THREADS (default 1, as the shipped model was trained).
# The result goes to $OUT/dptracker_t_bundled.pth; --replace-shipped writes it over the shipped
# dptracker_core/assets/dptracker_t_bundled.pth instead (then rerun tools/ship_traced_graphs.py).
set -euo pipefail
cd "$(dirname "$0")/.."
SHIPPED=dptracker_core/assets/dptracker_t_bundled.pth
case "${1:-}" in
    "") ;;
    --replace-shipped) REPLACE_SHIPPED=1 ;;
    *) echo "usage: $0 [--replace-shipped]" >&2; exit 2 ;;
esac
OUT=${OUT:-/tmp/dptracker_bundled}
IMAGES=${IMAGES:-${DPTRACKER_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/dptracker}/image_sources}
START=${START:-/tmp/dptracker_t_synthetic.pth}
REAL=${REAL:-/tmp/dptracker_t_real_scenes.pth}
THREADS=${TRAIN_THREADS:-1}
export_weights() {   # OUTPUT TRACKER_SETTINGS_PYTHON_DICT CHECKPOINT...
    .venv/bin/python -c "import ast, sys; from dptracker_core.train.trainer import export_inference_weights as e; print(e(sys.argv[3:], sys.argv[1], variant='t', tracker=ast.literal_eval(sys.argv[2])))" "$@"
}
tools/fetch_image_sources.sh "$IMAGES"
if [ ! -f "$START" ]; then
    if ! git show 3edc18c:dptracker_core/assets/dptracker_t_synthetic.pth > "$START.partial" 2>/dev/null; then
        .venv/bin/python -m dptracker_core.train.cli --config config/train_synthetic.yaml --output /tmp/dptracker_synthetic --resume auto
        export_weights "$START.partial" "{}" /tmp/dptracker_synthetic/checkpoints/last.pth.tar
    fi
    mv "$START.partial" "$START"
fi
if [ ! -f "$REAL" ]; then
    if ! git show 3639cbd:dptracker_core/assets/dptracker_t_bundled.pth > "$REAL.partial" 2>/dev/null; then
        .venv/bin/python -m dptracker_core.train.cli --config config/train_bundled.yaml --output "$OUT/real_scenes" --resume auto \
            --root real_scenes="$IMAGES" model.pretrained="$START" train.num_threads="$THREADS"
        export_weights "$REAL.partial" "{}" "$OUT/real_scenes/checkpoints/last.pth.tar"
    fi
    mv "$REAL.partial" "$REAL"
fi
continue_at_high_lr() {   # OUTPUT [KEY=VALUE ...]
    local output=$1; shift
    .venv/bin/python -m dptracker_core.train.cli --config config/train_high_lr.yaml --output "$output" --resume auto \
        --root real_scenes="$IMAGES" model.pretrained="$REAL" train.num_threads="$THREADS" "$@"
}
continue_at_high_lr "$OUT/mixture" &
mixture=$!
continue_at_high_lr "$OUT/cutouts" seed=52 data.datasets.0.options.seed=1820000 data.datasets.0.options.scene.paste_probability=1.0 &
cutouts=$!
wait "$mixture"
wait "$cutouts"
RESULT="$OUT/dptracker_t_bundled.pth"
[ "${REPLACE_SHIPPED:-0}" = 1 ] && RESULT="$SHIPPED"
export_weights "$RESULT" \
    "{'size_update_rate': 0.1, 'appearance_weight': 3.0, 'appearance_scale_step': 0.03, 'appearance_scale_min_match': 0.5, 'max_size_change': 2.0, 'appearance_centre_rate': 1.0, 'appearance_centre_min_match': 0.7, 'on_target_weights': [1.17554, 1.79978, -0.887699, 1.55886, 3.59015, -0.923044, -0.725248], 'on_target_bias': -2.26875, 'lost_score': 0.5, 'found_score': 0.7, 'redetection': True}" \
    "$OUT/mixture/checkpoints/last.pth.tar" "$OUT/cutouts/checkpoints/last.pth.tar"
echo "$RESULT"
