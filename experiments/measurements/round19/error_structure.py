"""How a network's real-frame error depends on its start: a fixed point, or a partial correction?

The self-test of `calibrate --no-refine` (the same seeded trials, the network mirror-averaged, one
pass) on each real camera; each trial's residual rotation vector r (the answer C S, camera frame)
is fitted against its start's rotation vector s by least squares, r = M s + b. M = 0 means the
network lands on one answer whatever the start (its bias b, a fixed point); M = I means it does
not move (a start kept); M = (1 - a) I a share a of the start corrected. Printed per camera: b,
the singular values and diagonal of M, the residual's spread around the fit, and the same fit of
the network's own move (C alone) for the record.

    .venv/bin/python experiments/measurements/round19/error_structure.py --run-dir runs/r18 --max-deg 20 --trials 30
"""

import argparse
import json
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.calibration.camera import Method, calibrate_camera, load_camera
from mamv2xcalib_jax.calibration.self_test import run_self_test
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.geometry import matrix_to_axis_angle
from mamv2xcalib_jax.inference import restore_stage
from mamv2xcalib_jax.readers import load_frames

parser = argparse.ArgumentParser()
parser.add_argument("--run-dir", type=Path, required=True)
parser.add_argument("--data", type=Path, default=Path("../shared/data/real/pjlab_opencalib"))
parser.add_argument("--max-deg", type=float, default=20.0)
parser.add_argument("--trials", type=int, default=30)
parser.add_argument("--out", type=Path)
args = parser.parse_args()


def rotation_vectors_deg(R: np.ndarray) -> np.ndarray:
    return np.rad2deg(np.asarray(matrix_to_axis_angle(jnp.asarray(R, jnp.float64)), np.float64))


mesh = data_mesh()
stage = restore_stage(args.run_dir / "stage1_20deg", experiment_preset("cpu", 1, ["train.stage=1"]), mirror=True)
method = Method((stage,), None, network_passes=1)
frames = load_frames(args.data)
report = {}
for camera in sorted({record.camera_name for record in frames}):
    records = [record for record in frames if record.camera_name == camera]
    data = load_camera(camera, records, stage.config, method, mesh)
    test = run_self_test(lambda start: (lambda r: (r.correction, r.seconds))(calibrate_camera(data, method, mesh, start)),
                         args.max_deg, args.trials)
    s, r = rotation_vectors_deg(test.starts), rotation_vectors_deg(test.answers)
    design = np.concatenate([s, np.ones((len(s), 1))], axis=1)
    coefficients, *_ = np.linalg.lstsq(design, r, rcond=None)
    M, b = coefficients[:3].T, coefficients[3]
    spread = np.sqrt(np.mean(np.sum((r - design @ coefficients) ** 2, axis=1)))
    reference = rotation_vectors_deg(test.reference_answer)
    report[camera] = {"bias_deg": b.tolist(), "M": M.tolist(), "spread_deg": float(spread),
                      "reference_answer_deg": reference.tolist(), "mean_error_deg": float(test.errors_deg.mean())}
    print(f"{camera}: mean error {test.errors_deg.mean():.2f}; fit b = {np.round(b, 2)} (from the reference "
          f"{np.round(reference, 2)}), diag M = {np.round(np.diag(M), 2)}, singular values of M "
          f"{np.round(np.linalg.svd(M, compute_uv=False), 2)}, rms around the fit {spread:.2f} deg "
          f"(rms of r {np.sqrt(np.mean(np.sum(r ** 2, axis=1))):.2f})", flush=True)
if args.out:
    args.out.write_text(json.dumps({"run_dir": str(args.run_dir), "max_deg": args.max_deg, "trials": args.trials,
                                    "cameras": report}, indent=1))
