#!/usr/bin/env bash
# Round 19: calibrate's default path with extra refinement starts turned about the camera's y axis
# (--pan-starts), on the trials of Round 18's calibrate_default.sh (+-20 deg, the first 10 per camera),
# then as an operator runs it on the correctly calibrated cameras (every default, 3 restarts).
#   RUN=runs/r18 PAN=12 bash experiments/measurements/round19/pan_starts.sh
cd "$(dirname "$0")/../../.."
R=${RUN:-runs/r18}
PAN=${PAN:-12}
OUT=experiments/measurements/round19/pan$PAN
mkdir -p $OUT
date
.venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir $R --restarts 0 --overlays 0 \
    --models stage1_20deg --pan-starts $PAN --no-progress --self-test 20 --trials 10 --out $R/real_netref20_pan$PAN 2>&1 | grep -v INFO | tail -8
cp $R/real_netref20_pan$PAN/self_test.json $OUT/real_netref20_self_test.json
date
.venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir $R --models stage1_20deg \
    --pan-starts $PAN --overlays 0 --no-progress --out $R/real_default_pan$PAN 2>&1 | grep -v INFO
cp $R/real_default_pan$PAN/calibration.json $OUT/operator_calibration.json
date
# +-5 deg, the first TRIALS5 (default 5) trials per camera (every trial should end where the refinement lands from the reference).
.venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir $R --restarts 0 --overlays 0 \
    --models stage1_20deg --pan-starts $PAN --no-progress --self-test 5 --trials ${TRIALS5:-5} --out $R/real_netref5_pan$PAN 2>&1 | grep -v INFO | tail -8
cp $R/real_netref5_pan$PAN/self_test.json $OUT/real_netref5_self_test.json
date
