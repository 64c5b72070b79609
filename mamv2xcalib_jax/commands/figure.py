"""`mamv2xcalib figure`: a frame with its LiDAR projected, true extrinsic beside a perturbed one.

Works on any layout ``load_frames`` reads (the synthetic benchmark, V2X-Seq, TUMTraf, a folder of
frames). The perturbation is the training one: Euler XYZ angles uniform in [-max_deg, max_deg],
``T_init = dT T_true`` with ``dT`` a pure rotation of the camera.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import cv2
import numpy as np

from mamv2xcalib_jax.readers import DataError, load_frames, read_image, read_point_cloud
from mamv2xcalib_jax.visualize import label, lidar_to_camera_points, overlay_points

HELP = "draw a frame with its projected LiDAR (coloured by depth): true vs perturbed extrinsic"
MAX_DEPTH = 80.0  # metres at the far end of the colour map


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the figure options."""
    parser.add_argument("--data", required=True, type=pathlib.Path, help="dataset root (any supported layout)")
    parser.add_argument("--frame", default=None, help="frame id (default: the first frame)")
    parser.add_argument("--max-deg", type=float, default=10.0, help="perturbation bound per Euler angle, degrees")
    parser.add_argument("--seed", type=int, default=0, help="seed of the perturbation")
    parser.add_argument("--scale", type=float, default=0.5, help="output scale of each panel")
    parser.add_argument("--out", required=True, type=pathlib.Path, help="output image (.png or .jpg)")


def perturbation(max_deg: float, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(dT [3, 3], its Euler angles [3] in degrees) from the contract's sampler (Euler XYZ, R = Rz Ry Rx)."""
    import jax

    from mamv2xcalib_jax.geometry import euler_xyz_to_matrix, sample_rotation_perturbation

    angles = sample_rotation_perturbation(jax.random.PRNGKey(seed), max_deg)
    return np.asarray(euler_xyz_to_matrix(angles), np.float64), np.rad2deg(np.asarray(angles, np.float64))


def make_figure(data: pathlib.Path, frame: str | None, max_deg: float, seed: int, scale: float) -> np.ndarray:
    """The side-by-side figure, uint8 [h, 2w, 3] RGB. Raises DataError for an unknown frame id."""
    records = load_frames(data, None)
    if frame is not None:
        records = [r for r in records if r.frame_id == frame]
        if not records:
            raise DataError(f"frame {frame!r} not found in {data}")
    record = records[0]
    image = read_image(record.image_path, record.frame_id)
    points = read_point_cloud(record.pointcloud_path, record.frame_id)
    dT, angles = perturbation(max_deg, seed)
    perturbed = record.lidar_to_camera.copy()
    perturbed[:3] = dT @ perturbed[:3]
    radius = max(1, round(image.shape[1] / 640))
    panels = []
    for T, text in ((record.lidar_to_camera, f"frame {record.frame_id}: true extrinsic"),
                    (perturbed, "perturbed: rx %.1f, ry %.1f, rz %.1f deg" % tuple(angles))):
        panel = label(overlay_points(image, lidar_to_camera_points(points, T), record.intrinsics, MAX_DEPTH, radius),
                      text)
        panels.append(cv2.resize(panel, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA))
    return np.concatenate(panels, axis=1)


def run(args: argparse.Namespace) -> int:
    """Writes the figure to --out."""
    try:
        figure = make_figure(args.data, args.frame, args.max_deg, args.seed, args.scale)
    except DataError as error:
        print(f"figure: {error}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), figure[..., ::-1]):
        print(f"figure: cannot write {args.out}", file=sys.stderr)
        return 2
    print(f"wrote {args.out} ({figure.shape[1]}x{figure.shape[0]})")
    return 0
