"""`mamv2xcalib calibrate`: estimate a camera's rotation drift from recordings with a trained model."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
from pathlib import Path

HELP = "estimate the rotation drift of the cameras in a data folder and write corrected extrinsics"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mamv2xcalib_jax.commands.common import add_common_arguments

    add_common_arguments(parser)
    parser.add_argument("--models", nargs="+", required=True, metavar="RUN_SUBDIR",
                        help="the cascade to apply, in order, e.g. stage1_20deg stage1_5deg (under --run-dir)")
    parser.add_argument("--split", default=None, help="only this split of the data (default: all frames)")
    parser.add_argument("--checkpoint", default="best", choices=("best", "last"))
    parser.add_argument("--out", type=Path, default=None, help="where to write the result JSON")


def run(args: argparse.Namespace) -> int:
    from mamv2xcalib_jax.readers import load_frames
    from mamv2xcalib_jax.pipeline.loader import BatchLoader
    from mamv2xcalib_jax.devices import data_mesh, initialize_distributed
    from mamv2xcalib_jax.calibration.network_estimate import calibrate
    from mamv2xcalib_jax.inference import restore_stage
    from mamv2xcalib_jax.commands.common import config_from_args, configure_logging

    configure_logging()
    initialize_distributed()
    if args.data is None:
        raise SystemExit("calibrate needs --data: the recordings of the camera to calibrate")
    mesh = data_mesh()
    stages = [restore_stage(args.run_dir / name, config_from_args(args, stage=1), args.checkpoint)
              for name in args.models]
    config = stages[0].config
    frames = load_frames(args.data, args.split)
    cameras = sorted({record.camera_name for record in frames})
    report = {}
    for camera in cameras:
        records = [record for record in frames if record.camera_name == camera]
        # Calibration uses every frame it is given: no distance bound, no stored perturbations.
        data = dataclasses.replace(config.data, eval_max_distance=None)
        loader = BatchLoader(records, data, "test", 0, config.train.max_deg, pad_to_multiple=mesh.devices.size)
        with contextlib.closing(loader):
            result = calibrate(stages, loader, mesh, total=len(loader), progress=not args.no_progress)
        summary = result.summary()
        summary["corrected_lidar_to_camera_of_first_frame"] = result.correct(records[0].lidar_to_camera).tolist()
        report[camera] = summary
        print(f"{camera}: estimated drift {summary['correction_deg']:.3f} deg (roll {summary['roll_deg']:.3f}, "
              f"pitch {summary['pitch_deg']:.3f}, yaw {summary['yaw_deg']:.3f}) from {summary['samples']} samples; "
              f"per-sample spread median {summary['spread_deg_median']:.3f} deg")
    out = args.out or args.run_dir / "calibration.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(report, indent=2))
    print(f"wrote {out}")
    return 0
