#!/usr/bin/env bash
# Round 23: a run's cascade (`make train-cascade` after `make train-stage1`: stage1_20deg -> stage1_10deg -> stage1_5deg)
# by Round 21's evaluations (round21/evaluate_default.sh: `make eval`'s cascade one view and mirror-averaged, the v1
# world's fresh drives, the network alone on the real frames at +-20 and +-5 with the whole cascade), then the 5 deg
# model alone on the real frames at +-5, and the error structure of the +-5 self-tests.
#   RUN=/work/runs/open_today LABEL=cascade bash experiments/measurements/round23/evaluate_cascade.sh   (OUT=DIR: elsewhere)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME}
LABEL=${LABEL:?LABEL=name}
OUT=${OUT:-experiments/measurements/round23}
MODELS="stage1_20deg stage1_10deg stage1_5deg" RUN=$RUN LABEL=$LABEL OUT=$OUT \
    bash experiments/measurements/round21/evaluate_default.sh
.venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir "$RUN" --restarts 0 --overlays 0 \
    --models stage1_5deg --no-refine --self-test 5 --trials 30 --out "$OUT/$LABEL/calibrate_only5" --no-progress \
    > "$OUT/$LABEL/calibrate_only5.log" 2>&1 || true  # its exit status is the verdict; the copy below fails if it wrote nothing
grep -v INFO "$OUT/$LABEL/calibrate_only5.log" | tail -3
cp "$OUT/$LABEL/calibrate_only5/self_test.json" "$OUT/$LABEL/real_only5_self_test.json"
for name in net5_mirror only5; do
  .venv/bin/python experiments/measurements/round19/error_structure.py "$OUT/$LABEL/real_${name}_self_test.json" \
      --out "$OUT/$LABEL/error_structure_${name}.json" | tail -3
done
