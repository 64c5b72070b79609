"""The per-sample errors of an evaluation as a CSV table, to find which frames and drives fail."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from mamv2xcalib_jax.inference import CascadeResult

_AXES = ("total", "roll", "pitch", "yaw")


def sample_distances(result: CascadeResult, loader) -> np.ndarray:
    """[num_samples] metres from the vehicle LiDAR to the camera, at each sample's last frame."""
    return np.array([loader.sample_frames(int(i))[-1].lidar_to_camera_distance for i in result.sample_ids])


def write_sample_errors(path: Path, result: CascadeResult, loader) -> Path:
    """One row per evaluated sample: its id, drive, frames and the errors after each stage.

    Args:
      path: the CSV file to write.
      result: the cascade's output ([num_samples] errors per stage label).
      loader: the ``BatchLoader`` it ran over (``sample_frames`` names each sample's frames).
    Columns: sample_id, sequence_id, frame_ids ("|"-joined for T-frame samples), distance_m (vehicle
    LiDAR to camera, last frame), then for each stage label (first "initial") ``<label> total``
    and its roll, pitch and yaw, in degrees.
    """
    labels = list(result.errors)
    header = ["sample_id", "sequence_id", "frame_ids", "distance_m"]
    header += [f"{label} {axis}" for label in labels for axis in _AXES]
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(header)
        distances = sample_distances(result, loader)
        for row, (sample_id, distance) in enumerate(zip(result.sample_ids.tolist(), distances)):
            frames = loader.sample_frames(sample_id)
            errors = [f"{float(result.errors[label][axis][row]):.4f}" for label in labels for axis in _AXES]
            writer.writerow([sample_id, frames[-1].sequence_id, "|".join(f.frame_id for f in frames),
                             f"{distance:.2f}"] + errors)
    return path
