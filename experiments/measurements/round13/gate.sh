#!/bin/bash
# Round 13: calibrate's alignment gate on the real frames (network alone, mirror-averaged, the gate;
# the same 90 trials as every real-frame row), for each run directory given.
cd "$(dirname "$0")/../../.."
for R in "$@"; do
M=".venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir $R --restarts 0 --overlays 0 --models stage1_20deg --no-progress"
for DEG in 20 5; do
$M --alignment-gate --self-test $DEG --trials 30 --out $R/real_net${DEG}_mirror_gate | tail -7
$M --no-mirror-average --alignment-gate --self-test $DEG --trials 30 --out $R/real_net${DEG}_gate | tail -7
done
done
date
