"""Round 21 probe: which part of a real cloud carries the networks' +5 deg bias about the camera's x axis?

Writes copies of a frame folder, each frame's cloud edited one way (the images and calibrations linked, not
copied), for `calibrate --no-refine` on each copy (the network's answer from the reference extrinsic):
  even        only beams at least 1 deg apart (the recorded LiDAR's beams are 0.17 deg apart between -6 and
              +2 deg, unlike any synthetic LiDAR's evenly spaced ones)
  random      as many points as "even", drawn at random from all beams (the control for the count)
  near40      points within 40 m of the camera
  ground      points within 0.15 m of the ground plane fitted under the reference extrinsic
  no_ground   the others
  no_high     points less than 3 m above the ground (trees and buildings' upper parts removed)

    python experiments/measurements/round21/cloud_edit_probe.py ../shared/data/real/pjlab_opencalib /tmp/cloud_probe
"""
import argparse
import pathlib

import numpy as np

from mamv2xcalib_jax.calibration.ground import fit_ground_plane
from mamv2xcalib_jax.readers.layout import load_frames
from mamv2xcalib_jax.readers.pointcloud import read_point_cloud_with_rings, write_pcd
from mamv2xcalib_jax.visualize import lidar_to_camera_points

EDITS = ("even", "random", "near40", "ground", "no_ground", "no_high")


def elevation_deg(points: np.ndarray) -> np.ndarray:
    """Elevation [N] in degrees of points [N, >=3] about the sensor's x-y plane."""
    return np.degrees(np.arctan2(points[:, 2], np.linalg.norm(points[:, :2], axis=1)))


def beam_elevations(clouds: list[tuple[np.ndarray, np.ndarray | None]]) -> np.ndarray:
    """The median elevation of each beam over the clouds that name their beams, sorted."""
    named = [(elevation_deg(p), r) for p, r in clouds if r is not None]
    beams = np.unique(np.concatenate([r for _, r in named]))
    return np.sort([np.median(np.concatenate([e[r == b] for e, r in named])) for b in beams])


def even_beams(table: np.ndarray, spacing: float) -> np.ndarray:
    """Indices into the sorted ``table`` kept greedily from the lowest beam, each >= spacing deg above the last."""
    kept = [0]
    for index in range(1, len(table)):
        if table[index] - table[kept[-1]] >= spacing:
            kept.append(index)
    return np.asarray(kept)


def edit_masks(points: np.ndarray, lidar_to_camera: np.ndarray, table: np.ndarray, kept_beams: np.ndarray,
               rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Keep-masks [N] bool, one per edit, for a cloud points [N, >=3]."""
    beam = np.abs(elevation_deg(points)[:, None] - table[None, :]).argmin(axis=1)
    even = np.isin(beam, kept_beams)
    random = np.zeros(len(points), bool)
    random[rng.choice(len(points), int(even.sum()), replace=False)] = True
    camera = lidar_to_camera_points(points, lidar_to_camera)
    plane = fit_ground_plane(camera)
    above = camera @ plane.normal + plane.height  # height above the fitted ground, m
    return {"even": even, "random": random, "near40": np.linalg.norm(camera, axis=1) < 40.0,
            "ground": np.abs(above) < 0.15, "no_ground": np.abs(above) >= 0.15, "no_high": above < 3.0}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=pathlib.Path)
    parser.add_argument("out", type=pathlib.Path)
    parser.add_argument("--spacing", type=float, default=1.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    records = load_frames(args.data)
    clouds = [read_point_cloud_with_rings(record.pointcloud_path)[:2] for record in records]
    table = beam_elevations(clouds)
    kept = even_beams(table, args.spacing)
    print(f"{len(table)} beams, {len(kept)} kept at >= {args.spacing} deg apart")
    rng = np.random.default_rng(args.seed)
    for record, (points, _) in zip(records, clouds):
        masks = edit_masks(points, record.lidar_to_camera, table, kept, rng)
        relative = record.pointcloud_path.relative_to(args.data.resolve() if record.pointcloud_path.is_absolute() else args.data)
        for edit, keep in masks.items():
            folder = args.out / edit / relative.parent
            folder.mkdir(parents=True, exist_ok=True)
            for sibling in record.pointcloud_path.parent.iterdir():
                if sibling.suffix != ".pcd" and not (folder / sibling.name).exists():
                    (folder / sibling.name).symlink_to(sibling.resolve())
            write_pcd(folder / relative.name, points[keep])
        print(relative, len(points), {edit: int(keep.sum()) for edit, keep in masks.items()})


if __name__ == "__main__":
    main()
