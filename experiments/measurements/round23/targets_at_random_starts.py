"""The refinement's edge points and alignment score at random starts on every frame of a benchmark split.

For each frame: the extrinsic-independent preparation once, then ``alignment_score`` (which selects the
frame's edge points around the given extrinsic, as every refinement start does) at 3 starts turned
by rotations uniform in +-20 deg per axis (seeded). Any exception is printed with the frame's id; the
last line counts the frames and the failures. Round 23 found with it the draw that raised on 23 of
the open world's 384 test frames (RESULTS.md, Round 23).

Run (from the project root): ``.venv/bin/python experiments/measurements/round23/targets_at_random_starts.py
data_cache/BENCHMARK [split]``.
"""

from __future__ import annotations

import pathlib
import sys
import traceback

import cv2
import numpy as np

from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.refinement import RefineConfig, alignment_score, prepare_refinement
from mamv2xcalib_jax.refinement.targets import frame_from_record


def main() -> None:
    benchmark = pathlib.Path(sys.argv[1])
    split = sys.argv[2] if len(sys.argv) > 2 else "test"
    rng = np.random.default_rng(0)
    config = RefineConfig()
    records = load_frames(benchmark, split)
    failures = 0
    for record in records:
        try:
            frame = frame_from_record(record)
            scene = prepare_refinement([frame], config)
            for _ in range(3):
                T = np.asarray(frame.lidar_to_camera, np.float64).copy()
                T[:3] = cv2.Rodrigues(np.deg2rad(rng.uniform(-20.0, 20.0, 3)))[0] @ T[:3]
                score, _ = alignment_score([frame._replace(lidar_to_camera=T)], config, scene)
                if not np.isfinite(score):
                    raise ValueError(f"score {score}")
        except Exception as error:  # every failure is counted and shown, none stops the sweep
            failures += 1
            print(f"FAIL {record.frame_id}: {type(error).__name__}: {error}", flush=True)
            traceback.print_exc(limit=2)
    print(f"done: {len(records)} frames of {benchmark.name} ({split}), {failures} failures")


if __name__ == "__main__":
    main()
