"""Refinement from starts around the reference: where does it end, with what score?"""
import pathlib, sys, numpy as np, jax.numpy as jnp
from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.refinement import RefineConfig, frame_from_record, prepare_refinement, refine_rotation
from mamv2xcalib_jax.readers.calibration import corrected_extrinsic
from mamv2xcalib_jax.geometry.rotations import axis_angle_to_matrix
from mamv2xcalib_jax.calibration.self_test import rotation_angle_deg
root = "../shared/data/real/pjlab_opencalib/lidar2camera/"
rng = np.random.default_rng(1)
cfg = RefineConfig()
for sub in sys.argv[1:]:
    frames = [frame_from_record(r) for r in load_frames(pathlib.Path(root + sub))]
    scene = prepare_refinement(frames, cfg)
    starts = [np.zeros(3)] + [v / np.linalg.norm(v) * np.deg2rad(a) for a, v in zip([4, 6, 8, 10, 12, 8], rng.normal(size=(6, 3)))]
    for w in starts:
        S = np.asarray(axis_angle_to_matrix(jnp.asarray(w, jnp.float32)), np.float64)
        fr = [f._replace(lidar_to_camera=corrected_extrinsic(S, f.lidar_to_camera)) for f in frames]
        r = refine_rotation(fr, cfg, scene)
        total = r.correction @ S
        print(sub, "start %.1f" % np.rad2deg(np.linalg.norm(w)), "end %.2f deg" % rotation_angle_deg(total),
              "score %.4f before %.4f runner-up %.4f" % (r.score_after, r.score_before, r.runner_up_score), flush=True)
