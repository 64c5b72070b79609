#!/usr/bin/env bash
# Round 26: stage 2 with its unfreeze inside the run (train.unfreeze_epoch=5: step 1,530 of 3,000 at the default
# world's 306 steps per epoch; the preset's 18 epochs come after the run's end there), on the stage-1 model's own
# training drives and on fresh drives (the default world at seed 2), each evaluated on the default test split.
#   RUN=runs/cpu bash experiments/measurements/round26/stage2_unfreeze.sh   (RUN holds stage1_20deg; OUT=DIR)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME holding stage1_20deg}
SEED=${SEED:-2}
OUT=${OUT:-experiments/measurements/round26}
BIN=.venv/bin/mamv2xcalib
for drives in own fresh; do
  dir=${RUN}_unfreeze_$drives
  mkdir -p "$dir"
  [ -e "$dir/stage1_20deg" ] || ln -s "$(realpath "$RUN/stage1_20deg")" "$dir/stage1_20deg"
  extra=(); [ $drives = fresh ] && extra=(--benchmark-set seed=$SEED)
  ( time $BIN train --stage 2 --preset cpu --run-dir "$dir" --set train.unfreeze_epoch=5 "${extra[@]}" --no-progress ) \
      > "$OUT/stage2_unfreeze_${drives}_drives.log" 2>&1
  $BIN eval --preset cpu --run-dir "$dir" --figures 0 --stage 2 --no-progress > /dev/null 2>&1
  cp "$dir/eval/test/results.json" "$OUT/stage2_unfreeze_${drives}_drives_eval.json"
  grep "stage 2" "$dir/eval/test/results.md" | grep -v "<=" | cut -d'|' -f2-4,11-12
done
