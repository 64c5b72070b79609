#!/usr/bin/env bash
# Round 20: calibrate's default path with the pan starts turned about the ground's normal (--pan-axis ground, the
# default since this round) on the real frames: as an operator runs it on the correctly calibrated cameras (every
# default, 3 restarts), then the first TRIALS (default 5) of Round 18's +-20 deg trials per camera.
#   RUN=runs/r18 bash experiments/measurements/round20/pan_axis_real.sh
cd "$(dirname "$0")/../../.."
R=${RUN:-runs/r18}
OUT=experiments/measurements/round20/pan_axis_ground
mkdir -p $OUT
date
.venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir $R --models stage1_20deg \
    --pan-axis ground --overlays 0 --no-progress --out $R/real_default_ground 2>&1 | grep -v INFO
cp $R/real_default_ground/calibration.json $OUT/operator_calibration.json
date
.venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir $R --restarts 0 --overlays 0 \
    --models stage1_20deg --pan-axis ground --no-progress --self-test 20 --trials ${TRIALS:-5} \
    --out $R/real_netref20_ground 2>&1 | grep -v INFO | tail -8
cp $R/real_netref20_ground/self_test.json $OUT/real_netref20_self_test.json
date
