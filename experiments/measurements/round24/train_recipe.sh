#!/usr/bin/env bash
# Round 24: a 20 -> 10 -> 5 deg cascade inside make train-stage1's 30 training minutes: make train-stage1 with the
# 20 deg model's cosine schedule shortened to STEPS20 steps (capped at MIN20 minutes), then make train-cascade with
# STEPS10 and STEPS5 steps (each capped at 9 minutes). On the cached default benchmark.
#   RUN=/work/runs/r24_s0 STEPS20=6400 MIN20=16 STEPS10=2000 STEPS5=3600 bash experiments/measurements/round24/train_recipe.sh
#   RUN=/work/runs/r24b_s0 STEPS20=11000 MIN20=24 STEPS10=1500 STEPS5=2500 bash experiments/measurements/round24/train_recipe.sh
#   (SEED=n: train.seed; CACHE=DIR: the benchmark cache, default data_cache)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME}
common="--cache-dir ${CACHE:-data_cache} --no-progress --set train.seed=${SEED:-0}"
date
make --no-print-directory train-stage1 RUN_DIR="$RUN" ARGS="--max-steps ${STEPS20:?} --time-budget ${MIN20:?} $common"
date
make --no-print-directory train-cascade RUN_DIR="$RUN" CASCADE="10 5" CASCADE_STEPS="${STEPS10:?} ${STEPS5:?}" \
    CASCADE_MINUTES=9 ARGS="$common"
date
