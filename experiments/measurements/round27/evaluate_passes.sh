#!/usr/bin/env bash
# Round 27: a 20 deg model (or the cascade MODELS) applied PASSES times in a row (each pass from the previous estimate), as Round 21's
# evaluations of the default: the open test split one view and mirror-averaged (`eval --network-passes`, every pass's
# row printed), the v1 world's fresh drives, and the network alone on the real frames at +-20 and +-5 (calibrate's
# self-test, mirror-averaged, 30 trials per camera) for 1 pass and for PASSES.
#   RUN=/work/runs/r27_mix LABEL=mix PASSES=3 bash experiments/measurements/round27/evaluate_passes.sh   (OUT=DIR: elsewhere;
#   MODELS="stage1_20deg stage1_10deg stage1_5deg": that cascade instead of the 20 deg model alone)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME}
LABEL=${LABEL:?LABEL=name}
PASSES=${PASSES:-3}
OUT=${OUT:-experiments/measurements/round27}
MODELS=${MODELS:-stage1_20deg}
mkdir -p "$OUT/$LABEL"
eval_args=(--preset cpu --run-dir "$RUN" --figures 0 --models $MODELS --no-progress --network-passes "$PASSES")
rows() { grep -E "^\| [a-z]" | grep -v "<= "; }  # the table's rows, not the near-camera ones
.venv/bin/mamv2xcalib eval "${eval_args[@]}" | rows
cp "$RUN/eval/test/results.json" "$OUT/$LABEL/eval_test.json"
.venv/bin/mamv2xcalib eval "${eval_args[@]}" --mirror-average | rows
cp "$RUN/eval/test/results.json" "$OUT/$LABEL/eval_test_mirror.json"
.venv/bin/mamv2xcalib eval "${eval_args[@]}" --benchmark v1 --benchmark-set seed=1 --split train | rows
cp "$RUN/eval/train/results.json" "$OUT/$LABEL/eval_v1_seed1.json"
for passes in 1 "$PASSES"; do
  for deg in 20 5; do
    name=real_net${deg}_passes${passes}
    .venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir "$RUN" --restarts 0 --overlays 0 \
        --models $MODELS --no-refine --network-passes "$passes" --self-test $deg --trials 30 \
        --out "$OUT/$LABEL/calibrate_$name" --no-progress > "$OUT/$LABEL/$name.log" 2>&1 || true  # exit status: the verdict
    grep "| overall" "$OUT/$LABEL/$name.log"
    cp "$OUT/$LABEL/calibrate_$name/self_test.json" "$OUT/$LABEL/${name}_self_test.json"
    rm -r "$OUT/$LABEL/calibrate_$name"
  done
done
