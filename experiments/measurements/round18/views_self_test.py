"""The network alone on the real frames with test-time view averaging: the self-test of
`calibrate --no-refine` (the same seeded trials) for several sets of crop windows (``view_sets``):
every view of the frame through the network (mirror-averaged), all the estimates averaged.

    .venv/bin/python experiments/measurements/round18/views_self_test.py --run-dir runs/r18 --max-deg 20 --trials 30 \
        --out experiments/measurements/round18/views_r18_20.json
"""

import argparse
import dataclasses
import json
from pathlib import Path

import numpy as np

from view_sets import VIEW_SETS

from mamv2xcalib_jax.calibration.camera import CameraData, Method, calibrate_camera, load_camera
from mamv2xcalib_jax.calibration.self_test import run_self_test
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.inference import restore_stage
from mamv2xcalib_jax.readers import load_frames

parser = argparse.ArgumentParser()
parser.add_argument("--run-dir", type=Path, required=True)
parser.add_argument("--data", type=Path, default=Path("../shared/data/real/pjlab_opencalib"))
parser.add_argument("--max-deg", type=float, default=20.0)
parser.add_argument("--trials", type=int, default=30)
parser.add_argument("--sets", nargs="+", default=sorted(VIEW_SETS))
parser.add_argument("--passes", type=int, default=1)
parser.add_argument("--out", type=Path, required=True)
args = parser.parse_args()

mesh = data_mesh()
stage = restore_stage(args.run_dir / "stage1_20deg", experiment_preset("cpu", 1, ["train.stage=1"]), mirror=True)
frames = load_frames(args.data)
results = {}
for name in args.sets:
    method = Method((stage,), None, network_passes=args.passes)
    per_camera = {}
    for camera in sorted({record.camera_name for record in frames}):
        records = [record for record in frames if record.camera_name == camera]
        batches = []
        for view in VIEW_SETS[name]:
            config = dataclasses.replace(stage.config, data=dataclasses.replace(stage.config.data, view_crop=view))
            batches += load_camera(camera, records, config, method, mesh).batches
        data = CameraData(camera, records, batches, [], [])
        test = run_self_test(lambda start: (lambda r: (r.correction, r.seconds))(calibrate_camera(data, method, mesh, start)),
                             args.max_deg, args.trials)
        per_camera[camera] = {"errors_deg": test.errors_deg.tolist(), "initial_deg": test.initial_errors_deg.tolist(),
                              "reference_drift_deg": float(np.degrees(np.arccos(np.clip((np.trace(test.reference_answer) - 1) / 2, -1, 1))))}
    every = np.concatenate([c["errors_deg"] for c in per_camera.values()])
    results[name] = {"views": [list(v) if v else None for v in VIEW_SETS[name]], "cameras": per_camera,
                     "mean_deg": float(every.mean()), "median_deg": float(np.median(every))}
    print(f"{name:>10}: mean {every.mean():.2f} median {np.median(every):.2f} | "
          + " / ".join(f"{np.mean(c['errors_deg']):.2f}" for c in per_camera.values())
          + " | from the references " + " / ".join(f"{c['reference_drift_deg']:.2f}" for c in per_camera.values()),
          flush=True)
args.out.write_text(json.dumps({"run_dir": str(args.run_dir), "max_deg": args.max_deg, "trials": args.trials,
                                "passes": args.passes, "sets": results}, indent=1))
