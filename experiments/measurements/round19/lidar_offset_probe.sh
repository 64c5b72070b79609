#!/usr/bin/env bash
# Does a network trained on the default world read the vehicle LiDAR's place on the car?
# Two synthetic worlds of the same 24 unseen drives (seed 3), every camera on the vehicle roof and
# every LiDAR on the vehicle, identical but for where the LiDAR sits along the car: the default
# world's 1.0-1.2 m ahead of the reference (1.05-1.4 m behind the camera) and 1.9-2.2 m (0.05-0.5 m
# behind it, as on most real rigs). Each network evaluated on the same frames of both (the train
# split of seed 3, drives no seed-0 network saw).
# Usage: RUNS="runs/r18 runs/zoom" bash experiments/measurements/round19/lidar_offset_probe.sh
set -euo pipefail
OUT=experiments/measurements/round19
COMMON="seed=3 scenes=24 domain.vehicle_camera_fraction=1.0 domain.roadside_lidar_fraction=0.0"
for run in ${RUNS:-runs/r18}; do
  for world in base near; do
    extra=""
    [ "$world" = near ] && extra="domain.vehicle_lidar_forward=1.9,2.2"
    echo "== $run $world"
    .venv/bin/mamv2xcalib eval --run-dir "$run" --benchmark randomised --benchmark-set $COMMON $extra \
      --split train --figures 0 --stage 1 --no-progress 2>&1 | tee "$OUT/lidar_offset_$(basename "$run")_$world.txt"
  done
done
