#!/bin/bash
# Round 13: the alignment gate scoring at the coarsest scale of the default RefineConfig (search 6 deg:
# decay length 1 deg) and of a 24 deg search (4 deg), mirror-averaged network, the same 90 trials.
cd "$(dirname "$0")/../../.."
for R in "$@"; do
for V in "6 0 coarse1" "24 0 coarse4"; do set -- $V
for DEG in 20 5; do
.venv/bin/python experiments/measurements/round13/gate_scale.py $1 $2 calibrate --data ../shared/data/real/pjlab_opencalib \
  --run-dir $R --restarts 0 --overlays 0 --models stage1_20deg --no-progress --alignment-gate --self-test $DEG --trials 30 \
  --out $R/real_net${DEG}_mirror_gate_$3 | grep overall
done; done; done
date
