"""Reprojection pictures like the paper's Figure 3: ground truth, before and after calibration."""

from __future__ import annotations

from pathlib import Path
from typing import Sequence

import numpy as np

from mamv2xcalib_jax.inference import CascadeResult
from mamv2xcalib_jax.readers import read_image, read_point_cloud
from mamv2xcalib_jax.visualize import label, lidar_to_camera_points, overlay_points, resize_for_display, save_image


def draw_reprojections(loader, result: CascadeResult, stages: Sequence, out_dir: Path, count: int,
                       width: int = 640) -> list[Path]:
    """Write ``count`` pictures (the first samples of the pass) into ``out_dir``; returns the paths.

    Each stacks three views of the sample's (last) frame: the LiDAR projected with the true
    extrinsic, with the perturbed one, and with the cascade's corrected one.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    max_depth = stages[0].config.data.max_depth
    final_errors = result.errors[stages[-1].label]["total"]
    initial_errors = result.errors["initial"]["total"]
    paths = []
    for index in range(min(count, len(result.sample_ids))):
        sample_id = int(result.sample_ids[index])
        record = loader.sample_frames(sample_id)[-1]
        image, K = resize_for_display(read_image(record.image_path, record.frame_id), record.intrinsics, width)
        cloud = read_point_cloud(record.pointcloud_path, record.frame_id)
        true_cam = lidar_to_camera_points(cloud, record.lidar_to_camera)
        perturbation = result.perturbations[index].astype(np.float64)
        corrected = result.corrections[index].astype(np.float64) @ perturbation
        views = [
            label(overlay_points(image, true_cam, K, max_depth), "ground truth"),
            label(overlay_points(image, true_cam @ perturbation.T, K, max_depth),
                  f"before: {initial_errors[index]:.2f} deg"),
            label(overlay_points(image, true_cam @ corrected.T, K, max_depth),
                  f"after: {final_errors[index]:.2f} deg"),
        ]
        path = out_dir / f"{index:02d}_{record.frame_id.replace('/', '_')}.jpg"
        paths.append(save_image(path, np.concatenate(views, axis=0)))
    return paths
