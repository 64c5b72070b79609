"""How many of the refinement's 32 candidates are still distinct after each scale's ascent, on the
real frames from seeded +-DEG starts: a candidate within ``--radius`` of that scale's sigma of a
better-scoring one lands where it does (the speed question of a pruned ascent).

    .venv/bin/python experiments/measurements/round18/candidate_clusters.py --trials 3 --max-deg 5
"""

import argparse

import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.calibration.self_test import draw_start_rotations
from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.readers.calibration import corrected_extrinsic
from mamv2xcalib_jax.refinement import RefineConfig, frame_from_record, prepare_refinement
from mamv2xcalib_jax.refinement import optimize

parser = argparse.ArgumentParser()
parser.add_argument("--data", default="../shared/data/real/pjlab_opencalib")
parser.add_argument("--trials", type=int, default=3)
parser.add_argument("--max-deg", type=float, default=5.0)
parser.add_argument("--radius", type=float, default=0.25)
args = parser.parse_args()

config = RefineConfig()
records = load_frames(args.data)
for camera in sorted({r.camera_name for r in records}):
    frames = [frame_from_record(r) for r in records if r.camera_name == camera]
    scene = prepare_refinement(frames, config)
    for trial, start in enumerate(draw_start_rotations(args.max_deg, args.trials)):
        at = [f._replace(lidar_to_camera=corrected_extrinsic(start, f.lidar_to_camera)) for f in frames]
        targets = optimize._targets(at, config, scene)
        edges = targets.edges
        _, starts = optimize.search_starts(targets, config)
        rotvecs = jnp.asarray(starts)
        bound = float(np.deg2rad(config.search_deg) + targets.sigmas[0])
        line, clusters_by_scale = [], []
        for s, sigma in enumerate(targets.sigmas):
            rotvecs = optimize.ascend(rotvecs, edges, targets.maps[s], targets.map_scales[s],
                                      float(config.learning_rate * sigma), bound, config.steps)
            w = np.asarray(rotvecs, np.float64)
            at_scale = np.asarray(optimize.score_candidates(rotvecs, edges, targets.maps[s], targets.map_scales[s], config.batch))
            order = np.argsort(-at_scale)
            leaders = []
            member = np.empty(len(w), int)
            for i in order:
                near = [k for k, l in enumerate(leaders) if np.linalg.norm(w[i] - w[l]) < args.radius * sigma]
                if near:
                    member[i] = leaders[near[0]]
                else:
                    leaders.append(i)
                    member[i] = i
            clusters_by_scale.append(member)
            line.append(f"scale {s} (sigma {np.rad2deg(sigma):.2f}): {len(leaders)} distinct")
        final = np.asarray(optimize.score_candidates(rotvecs, edges, targets.maps[-1], targets.map_scales[-1], config.batch))
        best = int(np.argmax(final))
        print(f"{camera} trial {trial}: " + "; ".join(line)
              + f" | winner was candidate {best}, its leader at each scale: "
              + ", ".join(str(int(m[best])) for m in clusters_by_scale), flush=True)
