#!/usr/bin/env bash
# Round 24: a 20 -> 10 -> 5 deg cascade inside make train-stage1's 30 training minutes: the cpu preset's 20 deg model
# shortened (its cosine schedule over STEPS20 steps, capped at MIN20 minutes), then the 10 and 5 deg models warm-started
# as make train-cascade does (STEPS10, STEPS5 steps, each capped at 9 minutes). On the cached default benchmark.
#   RUN=/work/runs/r24_s0 STEPS20=6400 MIN20=16 STEPS10=2000 STEPS5=3600 bash experiments/measurements/round24/train_recipe.sh
#   RUN=/work/runs/r24b_s0 STEPS20=11000 MIN20=24 STEPS10=1500 STEPS5=2500 bash experiments/measurements/round24/train_recipe.sh
#   (SEED=n: train.seed; CACHE=DIR: the benchmark cache, default data_cache)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME}
common=(--preset cpu --run-dir "$RUN" --cache-dir "${CACHE:-data_cache}" --no-progress --set "train.seed=${SEED:-0}")
date
.venv/bin/mamv2xcalib train --stage 1 --max-steps "${STEPS20:?}" --time-budget "${MIN20:?}" "${common[@]}"
date
.venv/bin/mamv2xcalib train --stage 1 --max-deg 10 --init-from "$RUN/stage1_20deg" --max-steps "${STEPS10:?}" --time-budget 9 "${common[@]}"
date
.venv/bin/mamv2xcalib train --stage 1 --max-deg 5 --init-from "$RUN/stage1_10deg" --max-steps "${STEPS5:?}" --time-budget 9 "${common[@]}"
date
