#!/bin/bash
# Rows from a PCD's ring field (refinement.lidar_features.rows_from_ring_field), on a copy of the real
# frames whose upper 32 beams fire from 0.2 m higher, stored in the recorded order (column after column,
# not ring after ring): with the ring field written (degrade_frames --rings) against without it (the rows
# by elevation merge, with a warning). The refinement alone, +-5 deg, 3 self-test trials per camera
# (the prefix of round15/robustness.sh's seeded trials). First: the recorded clouds' edges with and
# without their own ring fields, compared bit for bit. Result: ring_field_ab.txt.
# Run from a checkout that is not being edited (the working tree is imported).
cd "$(dirname "$0")/../../.."
D=${DEGRADED:-/tmp/degraded}
PY=${PYTHON:-.venv/bin/python}
$PY -c "
import numpy as np
from mamv2xcalib_jax.readers import load_frames, read_point_cloud_with_rings
from mamv2xcalib_jax.refinement import lidar_edges
for record in load_frames('../shared/data/real/pjlab_opencalib'):
    points, rings, _ = read_point_cloud_with_rings(record.pointcloud_path)
    a, b = lidar_edges(points), lidar_edges(points, rings=rings)
    same = all(np.array_equal(x, y) for x, y in zip(a[:-1], b[:-1])) and a.angular_step == b.angular_step
    print(record.camera_name, 'ring field' if rings is not None else 'no ring field', len(a.points), 'edges, identical:', same)
"
run() {  # name, degrade_frames options
  $PY experiments/degrade_frames.py --data ../shared/data/real/pjlab_opencalib --out $D/$1 $2 > /dev/null
  echo "## data=$1 ($2) $(date +%H:%M:%S)"
  $PY -m mamv2xcalib_jax calibrate --run-dir /tmp/ring_field_ab --overlays 0 --no-progress --data $D/$1 --restarts 0 \
      --self-test 5 --trials 3 --out /tmp/ring_field_ab/$1 2>&1 | grep -v INFO | tail -7
}
run offset20_rings "--laser-offset 0.2 --rings"
run offset20 "--laser-offset 0.2"
echo "end $(date +%H:%M:%S)"
