#!/usr/bin/env bash
# Round 23: a run's cascade (`make train-cascade` after `make train-stage1`: stage1_20deg -> stage1_10deg -> stage1_5deg)
# on the default test split (one view and mirror-averaged), on the v1 world's fresh drives (seed 1), and alone on the
# real frames (calibrate's self-test, the network mirror-averaged, 30 trials per camera: the whole cascade at +-20 and
# +-5, and the 5 deg model alone at +-5), with the error structure of each real self-test.
#   RUN=/work/runs/open_today bash experiments/measurements/round23/evaluate_cascade.sh   (OUT=DIR: elsewhere)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME}
OUT=${OUT:-experiments/measurements/round23/cascade}
mkdir -p "$OUT"
.venv/bin/mamv2xcalib eval --preset cpu --run-dir "$RUN" --figures 0 --stage 1 --no-progress | tail -6
cp "$RUN/eval/test/results.json" "$OUT/eval_test.json"
.venv/bin/mamv2xcalib eval --preset cpu --run-dir "$RUN" --figures 0 --stage 1 --no-progress --mirror-average | tail -6
cp "$RUN/eval/test/results.json" "$OUT/eval_test_mirror.json"
.venv/bin/mamv2xcalib eval --preset cpu --run-dir "$RUN" --figures 0 --stage 1 --no-progress \
    --benchmark v1 --benchmark-set seed=1 --split train | tail -6
cp "$RUN/eval/train/results.json" "$OUT/eval_v1_seed1.json"
real() {  # LABEL DEG MODELS...
  local label=$1 deg=$2; shift 2
  .venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir "$RUN" --restarts 0 --overlays 0 \
      --models "$@" --no-refine --self-test "$deg" --trials 30 --out "$OUT/calibrate_$label" --no-progress \
      > "$OUT/calibrate_$label.log" 2>&1 || true  # its exit status is the verdict; the copy below fails if it wrote nothing
  grep -v INFO "$OUT/calibrate_$label.log" | tail -3
  cp "$OUT/calibrate_$label/self_test.json" "$OUT/real_${label}_self_test.json"
  .venv/bin/python experiments/measurements/round19/error_structure.py "$OUT/real_${label}_self_test.json" \
      --out "$OUT/error_structure_$label.json" | tail -4
}
real cascade20 20 stage1_20deg stage1_10deg stage1_5deg
real cascade5 5 stage1_20deg stage1_10deg stage1_5deg
real only5 5 stage1_5deg
