"""The network on a synthetic split with test-time view averaging (``view_sets``): every
view of every sample through the model, the views' corrections averaged per sample (the same
stored perturbations as `make eval`).

    .venv/bin/python experiments/measurements/round18/views_synthetic.py --run-dir runs/r18 \
        --benchmark-root data_cache/synthetic_v1_seed0_320x8_400x225_b50ef409ed --split test
"""

import argparse
import contextlib
import dataclasses
import json
from pathlib import Path

import numpy as np
from view_sets import VIEW_SETS

from mamv2xcalib_jax.calibration.self_test import error_summary, rotation_angle_deg
from mamv2xcalib_jax.datasets import load_split_frames
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.geometry import matrix_to_quaternion, mean_quaternion, quaternion_to_matrix
from mamv2xcalib_jax.inference import restore_stage, run_cascade
from mamv2xcalib_jax.pipeline.loader import BatchLoader

parser = argparse.ArgumentParser()
parser.add_argument("--run-dir", type=Path, required=True)
parser.add_argument("--benchmark-root", type=Path, required=True)
parser.add_argument("--split", default="test")
parser.add_argument("--sets", nargs="+", default=sorted(VIEW_SETS))
parser.add_argument("--out", type=Path, default=None)
args = parser.parse_args()

mesh = data_mesh()
eval_config = experiment_preset("cpu", 1, ["train.stage=1"])
stage = restore_stage(args.run_dir / "stage1_20deg", eval_config, mirror=True)
frames = load_split_frames(args.benchmark_root, args.split)
per_view = {}
for view in sorted({v for name in args.sets for v in VIEW_SETS[name]}, key=str):
    data = dataclasses.replace(stage.config.data, view_crop=view)
    loader = BatchLoader(frames, data, args.split, eval_config.train.seed, 20.0,
                         perturbation_dir=args.benchmark_root / "perturbations", one_pass=True)
    with contextlib.closing(loader):
        result = run_cascade([stage], loader, mesh)
    per_view[view] = result
    print(f"view {view}: {len(result.sample_ids)} samples, mean {result.errors[stage.label]['total'].mean():.3f}", flush=True)
reference = per_view[None]
table = {}
for name in args.sets:
    for view in VIEW_SETS[name]:
        if not np.array_equal(per_view[view].sample_ids, reference.sample_ids):
            raise RuntimeError(f"view {view} saw other samples")
    q = np.stack([np.asarray(matrix_to_quaternion(per_view[v].corrections.astype(np.float32))) for v in VIEW_SETS[name]])
    mean = np.asarray(quaternion_to_matrix(mean_quaternion(q, axis=0)), np.float64)
    errors = rotation_angle_deg(mean @ reference.perturbations.astype(np.float64))
    table[name] = error_summary(errors)
    print(f"{name:>10}: mean {errors.mean():.3f} median {np.median(errors):.3f} p95 {np.percentile(errors, 95):.3f}"
          f" (initial {rotation_angle_deg(reference.perturbations.astype(np.float64)).mean():.3f})", flush=True)
if args.out:
    args.out.write_text(json.dumps({"run_dir": str(args.run_dir), "root": str(args.benchmark_root), "split": args.split,
                                    "sets": table}, indent=1))
