#!/usr/bin/env bash
# Round 25: make train-stage1 (the default, 30 minutes, seed 0) with the schedule following the time budget
# (train.schedule_follows_budget=true; it was the default while these runs trained) and without it (the default
# again since, Rounds 1-24's schedule), back to back, then Round 21's evaluations of each (the open test split, the
# network alone on the real frames at +-20 and +-5, the v1 world's fresh drives). The machine sped up between the two
# runs, so the second is stopped by SIGTERM at the first one's step count (its loop checkpoints and stops; it ran
# 6,660 and 6,680 steps) and is evaluated at that last checkpoint (a copy without its best/ folder, the step-6000 one).
#   RUNS=/work/runs bash experiments/measurements/round25/schedule_ab.sh   (CACHE=DIR: the benchmark cache, default data_cache)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUNS=${RUNS:?RUNS=folder of the runs}
common="--cache-dir ${CACHE:-data_cache} --no-progress"
make --no-print-directory train-stage1 RUN_DIR="$RUNS/r25_time" ARGS="$common --set train.schedule_follows_budget=true"
steps=$(.venv/bin/python -c "import json; print(json.load(open('$RUNS/r25_time/stage1_20deg/train_summary.json'))['step'])")
metrics=$RUNS/r25_steps/stage1_20deg/metrics.jsonl
( while ! { [ -f "$metrics" ] && grep '"loss"' "$metrics" | tail -1 | .venv/bin/python -c \
      "import json, sys; sys.exit(json.loads(sys.stdin.read())['step'] < $steps)" 2>/dev/null; }; do sleep 1; done
  pkill -TERM -f "mamv2xcalib train --stage 1 --preset cpu --run-dir $RUNS/r25_steps" ) &
make --no-print-directory train-stage1 RUN_DIR="$RUNS/r25_steps" ARGS="$common" || [ $? -eq 130 ]
mkdir -p "$RUNS/r25_steps_last" && cp -r "$RUNS/r25_steps/stage1_20deg" "$RUNS/r25_steps_last/"
rm -rf "$RUNS/r25_steps_last/stage1_20deg/checkpoints/best"
RUN=$RUNS/r25_time LABEL=schedule_time OUT=experiments/measurements/round25 bash experiments/measurements/round21/evaluate_default.sh
RUN=$RUNS/r25_steps_last LABEL=schedule_steps OUT=experiments/measurements/round25 bash experiments/measurements/round21/evaluate_default.sh
