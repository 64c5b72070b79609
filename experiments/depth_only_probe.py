"""How much of a trained network's correction comes from the depth map alone.

The same perturbations are corrected twice: with the camera image, and with the image blanked
(zeros after normalisation, i.e. the ImageNet mean colour). Only the image tells where the
LiDAR should land; a network that still corrects with a blank image reads the perturbation
from the ground plane and the scan rings in the camera frame, against its training world's
prior of how cameras are mounted: a shortcut that gives a confident wrong answer on a camera
mounted otherwise. Reported per source: the start's mean error, the mean and median after the
network with the image and blank, and (real frames) the network's answer from the reference
extrinsic itself, with the image and blank (its bias on that camera).

Synthetic: each test frame of --benchmark (the first --frames) gets one perturbation, uniform per
axis within +-max_deg (seeded). Real: every camera of --real gets the same --trials perturbations.

Run: ``.venv/bin/python experiments/depth_only_probe.py --run-dir runs/X [--benchmark DIR] [--real DIR]
[--frames 48] [--trials 8] [--max-deg 20] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import pathlib

import numpy as np
from tqdm import tqdm

from mamv2xcalib_jax.calibration.camera import Method, load_camera
from mamv2xcalib_jax.calibration.network_estimate import calibrate
from mamv2xcalib_jax.calibration.self_test import draw_start_rotations, rotation_angle_deg
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.inference import restore_stage
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import load_frames

IMAGES = ("image", "blank")


def with_image(batch: dict, image: str) -> dict:
    """The batch as it is ("image") or with its images zeroed ("blank")."""
    return batch if image == "image" else {**batch, "image": np.zeros_like(batch["image"])}


def remaining_error_deg(stage, batches: list[dict], mesh, start: np.ndarray) -> float:
    """Angle (deg) between the reference and the network's answer from ``start`` [3, 3]."""
    correction = calibrate((stage,), batches, mesh, rotation=start).correction
    return float(rotation_angle_deg(correction @ start))


def summary(start_errors: list[float], errors: dict[str, list[float]]) -> dict:
    row = {"trials": len(start_errors), "start_mean_deg": float(np.mean(start_errors))}
    for image, values in errors.items():
        row[f"{image}_mean_deg"] = float(np.mean(values))
        row[f"{image}_median_deg"] = float(np.median(values))
    return row


def probe_synthetic(stage, mesh, benchmark: pathlib.Path, frames: int, max_deg: float, seed: int) -> dict:
    records = load_frames(benchmark, "test")[:frames]
    data = dataclasses.replace(stage.config.data, eval_max_distance=None, batch_size=1)
    loader = BatchLoader(records, data, "test", 0, max_deg, pad_to_multiple=mesh.devices.size)
    with contextlib.closing(loader):
        batches = list(loader)
    starts = draw_start_rotations(max_deg, len(batches), seed)
    errors = {image: [] for image in IMAGES}
    for batch, start in tqdm(list(zip(batches, starts)), desc="synthetic test frames", unit="frame"):
        for image in IMAGES:
            errors[image].append(remaining_error_deg(stage, [with_image(batch, image)], mesh, start))
    return summary([float(rotation_angle_deg(S)) for S in starts], errors)


def probe_real(stage, mesh, root: pathlib.Path, trials: int, max_deg: float, seed: int) -> dict:
    method = Method((stage,), None)
    records = load_frames(root, None)
    starts = draw_start_rotations(max_deg, trials, seed)
    cameras = {}
    for camera in tqdm(sorted({r.camera_name for r in records}), desc="real cameras", unit="camera"):
        data = load_camera(camera, [r for r in records if r.camera_name == camera], stage.config, method, mesh)
        variants = {image: [with_image(b, image) for b in data.batches] for image in IMAGES}
        errors = {image: [remaining_error_deg(stage, batches, mesh, S) for S in starts] for image, batches in variants.items()}
        row = summary([float(rotation_angle_deg(S)) for S in starts], errors)
        for image, batches in variants.items():
            row[f"{image}_from_reference_deg"] = remaining_error_deg(stage, batches, mesh, np.eye(3))
        cameras[camera] = row
    overall = {key: float(np.mean([row[key] for row in cameras.values()])) for key in next(iter(cameras.values()))}
    overall["trials"] = int(sum(row["trials"] for row in cameras.values()))
    return {"cameras": cameras, "overall (mean of cameras)": overall}


def print_row(name: str, row: dict) -> None:
    reference = ""
    if "image_from_reference_deg" in row:
        reference = f" | from the reference: {row['image_from_reference_deg']:5.2f} / {row['blank_from_reference_deg']:5.2f}"
    print(f"{name:40s} {row['trials']:4d} trials  start {row['start_mean_deg']:5.2f}  image {row['image_mean_deg']:5.2f}"
          f" (median {row['image_median_deg']:5.2f})  blank {row['blank_mean_deg']:5.2f} (median {row['blank_median_deg']:5.2f}){reference}")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=pathlib.Path, required=True)
    parser.add_argument("--model", default="stage1_20deg", help="the stage folder under --run-dir")
    parser.add_argument("--benchmark", type=pathlib.Path, help="a synthetic benchmark folder (its test split)")
    parser.add_argument("--real", type=pathlib.Path, help="a folder of real frames (readers.load_frames)")
    parser.add_argument("--frames", type=int, default=48)
    parser.add_argument("--trials", type=int, default=8)
    parser.add_argument("--max-deg", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path)
    args = parser.parse_args(argv)
    if args.benchmark is None and args.real is None:
        parser.error("give --benchmark, --real or both")
    mesh = data_mesh()
    stage = restore_stage(args.run_dir / args.model, experiment_preset("cpu", 1, []))
    result = {"run_dir": str(args.run_dir), "model": args.model, "max_deg": args.max_deg, "seed": args.seed}
    if args.benchmark is not None:
        result["synthetic"] = probe_synthetic(stage, mesh, args.benchmark, args.frames, args.max_deg, args.seed)
        print_row(f"synthetic {args.benchmark.name}", result["synthetic"])
    if args.real is not None:
        result["real"] = probe_real(stage, mesh, args.real, args.trials, args.max_deg, args.seed)
        for name, row in {**result["real"]["cameras"], "overall (mean of cameras)": result["real"]["overall (mean of cameras)"]}.items():
            print_row(name, row)
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
