#!/bin/bash
# Clouds thinned at random (experiments/degrade_frames.py --keep F --seed S): the refinement alone, +-5 deg,
# 3 self-test trials per camera (the prefix of round15/robustness.sh's seeded trials), on 7 copies
# (keep 0.5 and 0.25, several seeds). Run once from this checkout and once from a worktree of the code
# before (a gap read as empty space on every scan), as `bash thinned_ab.sh LABEL`; results in
# /tmp/thinned_ab/LABEL_<copy>/self_test.json, copied here to thinned/LABEL_<copy>.json (thinned_ab_table.py prints
# the tables: thinned_ab.txt). Labels: before (3aa0041, a worktree), noevidence (a gap in a scan that is not regular
# is never empty space: b7375fb without _empty_gaps, never committed), coherent (b7375fb, kept); the first two ran
# the same calibrate command from a scratch copy of this loop, two at a time.
# Run from a checkout that is not being edited (the working tree is imported).
cd "$(dirname "$0")/../../.."
D=${DEGRADED:-/tmp/degraded}
PY=${PYTHON:-.venv/bin/python}
for copy in ${COPIES:-keep50_seed0 keep50_seed1 keep50_seed2 keep25_seed0 keep25_seed1 keep25_seed2 keep25_seed3}; do
  keep=0.${copy:4:2}; seed=${copy##*seed}
  [ -d $D/$copy ] || $PY experiments/degrade_frames.py --data ../shared/data/real/pjlab_opencalib --out $D/$copy \
      --keep $keep --seed $seed > /dev/null
  echo "## $1 $copy (--keep $keep --seed $seed) $(date +%H:%M:%S)"
  $PY -m mamv2xcalib_jax calibrate --data $D/$copy --restarts 0 --overlays 0 --no-progress --self-test 5 --trials 3 \
      --out /tmp/thinned_ab/$1_$copy 2>&1 | grep -v INFO | tail -5
done
echo "end $(date +%H:%M:%S)"
