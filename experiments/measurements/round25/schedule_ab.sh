#!/usr/bin/env bash
# Round 25: make train-stage1 (the default, 30 minutes) with the schedule following the time budget (the new default)
# and without it (train.schedule_follows_budget=false, the schedule of Rounds 1-24), back to back on the same slow
# machine, then Round 21's evaluations of each (the open test split, the network alone on the real frames at +-20 and
# +-5, the v1 world's fresh drives).
#   RUNS=/work/runs bash experiments/measurements/round25/schedule_ab.sh   (CACHE=DIR: the benchmark cache, default data_cache)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUNS=${RUNS:?RUNS=folder of the two runs}
common="--cache-dir ${CACHE:-data_cache} --no-progress"
make --no-print-directory train-stage1 RUN_DIR="$RUNS/r25_time" ARGS="$common"
make --no-print-directory train-stage1 RUN_DIR="$RUNS/r25_steps" ARGS="$common --set train.schedule_follows_budget=false"
for name in time steps; do
  RUN=$RUNS/r25_$name LABEL=schedule_$name OUT=experiments/measurements/round25 \
      bash experiments/measurements/round21/evaluate_default.sh
done
