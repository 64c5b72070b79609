#!/usr/bin/env bash
# Round 18's evaluations of one run: the default test split (`make eval`), the network alone on the
# real frames with view averaging (+-20 and +-5, 30 trials per camera), and view averaging on the
# default test split.   RUN=runs/zoom LABEL=zoom bash experiments/measurements/round18/evaluate.sh
set -euo pipefail
RUN=${RUN:?RUN=runs/NAME}
LABEL=${LABEL:?LABEL=name}
OUT=experiments/measurements/round18
.venv/bin/mamv2xcalib eval --preset cpu --run-dir "$RUN" --figures 0 --stage 1 --no-progress | tail -4
cp "$RUN/eval/test/results.json" "$OUT/eval_${LABEL}.json"
for deg in 20 5; do
  [ -f "$OUT/views_${LABEL}_${deg}.json" ] || .venv/bin/python $OUT/views_self_test.py --run-dir "$RUN" --max-deg $deg \
      --trials 30 --out "$OUT/views_${LABEL}_${deg}.json" 2>&1 | grep -v Warn
done
ROOT=$(ls -d data_cache/synthetic_v1_seed0_320x8_400x225_* | head -1)
.venv/bin/python $OUT/views_synthetic.py --run-dir "$RUN" --benchmark-root "$ROOT" --split test \
    --out "$OUT/views_synthetic_${LABEL}.json" 2>&1 | grep -v Warn
