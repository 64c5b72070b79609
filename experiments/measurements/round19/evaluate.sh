#!/usr/bin/env bash
# Round 19's evaluations of one run: the default test split (`make eval`, one view and mirror-averaged),
# the network alone on the real frames (calibrate's self-test, +-20 and +-5, 30 trials per camera), and
# the structure of its real-frame error at +-20 (error_structure.py).
#   RUN=runs/r18_more LABEL=r18_more bash experiments/measurements/round19/evaluate.sh   (OUT=DIR: elsewhere;
#   MODELS="stage1_20deg stage1_10deg stage1_5deg": calibrate applies that cascade, default the 20 deg model)
set -euo pipefail
RUN=${RUN:?RUN=runs/NAME}
LABEL=${LABEL:?LABEL=name}
OUT=${OUT:-experiments/measurements/round19}
MODELS=${MODELS:-stage1_20deg}
mkdir -p "$OUT/$LABEL"
if [ -z "${SKIP_EVAL:-}" ]; then
  .venv/bin/mamv2xcalib eval --preset cpu --run-dir "$RUN" --figures 0 --stage 1 --no-progress | tail -4
  cp "$RUN/eval/test/results.json" "$OUT/$LABEL/eval_test.json"
  .venv/bin/mamv2xcalib eval --preset cpu --run-dir "$RUN" --figures 0 --stage 1 --no-progress --mirror-average | tail -4
  cp "$RUN/eval/test/results.json" "$OUT/$LABEL/eval_test_mirror.json"
fi
for deg in 20 5; do
  .venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir "$RUN" --restarts 0 --overlays 0 \
      --models $MODELS --no-refine --self-test $deg --trials 30 --out "$OUT/$LABEL/calibrate_$deg" --no-progress \
      > "$OUT/$LABEL/calibrate_$deg.log" 2>&1 || true  # its exit status is the verdict (EXIT_CODES); the copy below fails if it wrote nothing
  grep -v INFO "$OUT/$LABEL/calibrate_$deg.log" | tail -3
  cp "$OUT/$LABEL/calibrate_$deg/self_test.json" "$OUT/$LABEL/real_net${deg}_mirror_self_test.json"
done
.venv/bin/python experiments/measurements/round19/error_structure.py "$OUT/$LABEL/real_net20_mirror_self_test.json" --out "$OUT/$LABEL/error_structure_20.json"
