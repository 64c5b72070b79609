#!/usr/bin/env bash
# Round 25: make train-cascade with the three encoders frozen (train.frozen_modules), from Round 23's seed-0 20 deg
# model (OPEN_TODAY, 12,817 steps), then Round 23's evaluations; and the two kinds of step side by side (600 steps of
# the 10 deg model each, steps 300-600 timed from metrics.jsonl).
#   RUN=/work/runs/r25_frozen FROM=/work/runs/open_today/stage1_20deg bash experiments/measurements/round25/frozen_cascade.sh
#   (CACHE=DIR: the benchmark cache, default data_cache)
set -euo pipefail
cd "$(dirname "$0")/../../.."
RUN=${RUN:?RUN=runs/NAME}
FROM=${FROM:?FROM=the 20 deg model}
ENCODERS="train.frozen_modules=rgb_encoder,context_encoder,depth_encoder"
mkdir -p "$RUN" && ln -sfn "$FROM" "$RUN/stage1_20deg"
make --no-print-directory train-cascade RUN_DIR="$RUN" CASCADE="10 5" CASCADE_STEPS="2500 5000" CASCADE_MINUTES=15 \
    ARGS="--cache-dir ${CACHE:-data_cache} --no-progress --set $ENCODERS"
RUN=$RUN LABEL=frozen_cascade OUT=experiments/measurements/round25 bash experiments/measurements/round23/evaluate_cascade.sh
for mode in frozen full; do
  extra=""; [ $mode = frozen ] && extra=$ENCODERS
  rm -rf "/tmp/rate_$mode"
  .venv/bin/mamv2xcalib train --stage 1 --max-deg 10 --init-from "$FROM" --max-steps 600 --preset cpu \
      --run-dir "/tmp/rate_$mode" --cache-dir "${CACHE:-data_cache}" --no-progress --set train.eval_batches=1 $extra > /dev/null 2>&1
  .venv/bin/python -c "
import json; rows = {r['step']: r for r in map(json.loads, open('/tmp/rate_$mode/stage1_10deg/metrics.jsonl')) if 'loss' in r}
print('$mode', 'steps 300-600: %.2f steps/s' % (300 / (rows[600]['train_seconds'] - rows[300]['train_seconds'])))"
done
