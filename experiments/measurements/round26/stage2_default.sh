#!/usr/bin/env bash
# Round 26: the committed stage-2 default (`make train-stage2`: unfreeze at step 1,500) from one stage-1 model, seeds 0
# and 1, each evaluated on the default test split's sequences.
#   RUN=runs/cpu bash experiments/measurements/round26/stage2_default.sh   (RUN holds stage1_20deg; OUT=DIR)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME holding stage1_20deg}
OUT=${OUT:-experiments/measurements/round26}
for seed in 0 1; do
  dir=${RUN}_stage2_seed$seed
  mkdir -p "$dir"
  [ -e "$dir/stage1_20deg" ] || ln -s "$(realpath "$RUN/stage1_20deg")" "$dir/stage1_20deg"
  ( time make train-stage2 RUN_DIR="$dir" ARGS="--set train.seed=$seed --no-progress" ) > "$OUT/stage2_default_seed$seed.log" 2>&1
  .venv/bin/mamv2xcalib eval --preset cpu --run-dir "$dir" --figures 0 --stage 2 --no-progress > /dev/null 2>&1
  cp "$dir/eval/test/results.json" "$OUT/stage2_default_seed${seed}_eval.json"
  grep "stage 2" "$dir/eval/test/results.md" | grep -v "<=" | cut -d'|' -f2-4,11-12
done
