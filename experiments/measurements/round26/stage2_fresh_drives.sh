#!/usr/bin/env bash
# Round 26: stage 2 trained on the stage-1 model's own training drives (the default) against stage 2 trained on
# drives no stage-1 model saw (the default world at another seed), both from one stage-1 model, each evaluated on
# the default test split's sequences beside the training-free fusions.
#   RUN=runs/cpu bash experiments/measurements/round26/stage2_fresh_drives.sh   (RUN holds stage1_20deg; OUT=DIR)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME holding stage1_20deg}
FRESH=${FRESH:-${RUN}_fresh_stage2}
SEED=${SEED:-2}
OUT=${OUT:-experiments/measurements/round26}
mkdir -p "$FRESH" "$OUT"
[ -e "$FRESH/stage1_20deg" ] || ln -s "$(realpath "$RUN/stage1_20deg")" "$FRESH/stage1_20deg"
BIN=.venv/bin/mamv2xcalib
( time $BIN train --stage 2 --preset cpu --run-dir "$RUN" --no-progress ) > "$OUT/stage2_own_drives.log" 2>&1
( time $BIN train --stage 2 --preset cpu --run-dir "$FRESH" --benchmark-set seed=$SEED --no-progress ) \
    > "$OUT/stage2_fresh_drives.log" 2>&1
for run in "$RUN" "$FRESH"; do
  $BIN eval --preset cpu --run-dir "$run" --figures 0 --stage 2 --no-progress | tail -8
done > "$OUT/stage2_eval.txt" 2>&1
cp "$RUN/eval/test/results.json" "$OUT/stage2_own_drives_eval.json"
cp "$FRESH/eval/test/results.json" "$OUT/stage2_fresh_drives_eval.json"
