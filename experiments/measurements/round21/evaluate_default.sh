#!/usr/bin/env bash
# Round 21: the evaluations of a run of the new default (`make train-stage1` on the open world): round19/evaluate.sh
# (the default test split, now the open world's, one view and mirror-averaged; the network alone on the real frames
# at +-20 and +-5; the error structure), then the v1 world's fresh drives, one view (seed 1, the 56 training drives of that
# seed, which no 320-drive model saw).
#   RUN=runs/cpu LABEL=default bash experiments/measurements/round21/evaluate_default.sh   (OUT=DIR: elsewhere)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME}
LABEL=${LABEL:?LABEL=name}
OUT=${OUT:-experiments/measurements/round21}
RUN=$RUN LABEL=$LABEL OUT=$OUT bash experiments/measurements/round19/evaluate.sh
.venv/bin/mamv2xcalib eval --preset cpu --run-dir "$RUN" --figures 0 --stage 1 --no-progress \
    --benchmark v1 --benchmark-set seed=1 --split train | tail -4
cp "$RUN/eval/train/results.json" "$OUT/$LABEL/eval_v1_seed1.json"
