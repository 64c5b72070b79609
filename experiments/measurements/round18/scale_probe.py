"""Does a network read the camera's height off the depth map? Its answer from the reference extrinsic
on each real frame with the camera-frame points scaled by s about the camera centre (a camera s times
as high in a world s times as large, the same image; s = 1 is the frame as recorded).

    .venv/bin/python experiments/measurements/round18/scale_probe.py --run-dir runs/r18
"""

import argparse
from pathlib import Path

import numpy as np

from mamv2xcalib_jax.calibration.camera import CameraData, Method, calibrate_camera, load_camera
from mamv2xcalib_jax.calibration.self_test import rotation_angle_deg
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.geometry import matrix_to_axis_angle
from mamv2xcalib_jax.inference import restore_stage
from mamv2xcalib_jax.readers import load_frames

parser = argparse.ArgumentParser()
parser.add_argument("--run-dir", type=Path, required=True)
parser.add_argument("--data", type=Path, default=Path("../shared/data/real/pjlab_opencalib"))
parser.add_argument("--scales", type=float, nargs="+", default=[0.6, 0.8, 1.0, 1.25, 1.6])
args = parser.parse_args()

mesh = data_mesh()
stage = restore_stage(args.run_dir / "stage1_20deg", experiment_preset("cpu", 1, ["train.stage=1"]), mirror=True)
method = Method((stage,), None)
frames = load_frames(args.data)
for camera in sorted({record.camera_name for record in frames}):
    records = [record for record in frames if record.camera_name == camera]
    data = load_camera(camera, records, stage.config, method, mesh)
    cells = []
    for scale in args.scales:
        batches = [dict(batch, points=batch["points"] * np.float32(scale)) for batch in data.batches]
        answer = calibrate_camera(CameraData(camera, records, batches, [], []), method, mesh).correction
        vector = np.rad2deg(np.asarray(matrix_to_axis_angle(answer.astype(np.float32)), np.float64))
        cells.append(f"s={scale:g}: {float(rotation_angle_deg(answer)):.2f} deg "
                     f"({vector[0]:+.1f}, {vector[1]:+.1f}, {vector[2]:+.1f})")
    print(f"{camera}: " + "; ".join(cells), flush=True)
