#!/bin/bash
# Round 18: calibrate's default path for the model in $RUN: the network (mirror-averaged, two passes) then the
# refinement, from +-20 deg (the first 10 seeded trials per camera), then as an operator runs it on the
# correctly calibrated cameras (every default, 3 restarts).   RUN=runs/r18 bash experiments/measurements/round18/calibrate_default.sh
cd "$(dirname "$0")/../../.."
R=${RUN:-runs/cpu}
date
.venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir $R --restarts 0 --overlays 0 \
    --models stage1_20deg --no-progress --self-test 20 --trials 10 --out $R/real_netref20 2>&1 | grep -v INFO | tail -8
date
.venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir $R --models stage1_20deg \
    --overlays 0 --no-progress --out $R/real_default 2>&1 | grep -v INFO
date
