"""Write a degraded copy of a folder of real frames, to measure calibrate on sensors unlike the ones
recorded: a LiDAR with fewer beams or fewer points, a darker, noisier or blurred image.

Every frame the readers find under --data is written to ``OUT/<camera>/<frame>.pcd`` + ``.png`` with one
``calib.json`` per camera (K, distortion, lidar_to_camera as read), so ``mamv2xcalib calibrate --data OUT``
sees the same cameras. Degradations (all optional, deterministic, seeded by --seed):

  --beams N     keep N of the LiDAR's beams, evenly spaced in beam number (beams are found from the
                elevation angles in the LiDAR frame, as the refinement finds them; see ``beam_index``)
  --beam-spacing D  keep the beams nearest an elevation grid D deg apart (a 16-beam unit: 2)
  --every K     keep every K-th point along each beam (a coarser azimuth resolution)
  --keep F      keep a random fraction F of the points (lost returns; after the others)
  --laser-offset M  the upper half of the beams fired from M metres higher (a second block of lasers,
                as a Velodyne HDL-64E's): their points raised by M, right on vertical surfaces
  --ring-order  store the points ring after ring, each swept from behind the sensor (KITTI's order)
  --rings       write each point's beam (``beam_index``, told apart before any offset) as the PCD's
                ``ring`` field, as LiDAR drivers do
  --tilt D      store the cloud in a frame pitched D deg against the LiDAR's spin axis (as in a vehicle
                frame), the extrinsic turned to match, so the calibration is the same (applied last)
  --dark G      the image as seen at dusk: linear brightness times G, then sensor noise (sigma 0.03)
  --blur S      Gaussian blur of S pixels (at the image's own size)
  --jpeg Q      JPEG quality Q (applied last)

Run: ``.venv/bin/python experiments/degrade_frames.py --data ../shared/data/real/pjlab_opencalib --out /tmp/d16 --beams 16``.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

import cv2
import numpy as np

from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.readers.images import read_image
from mamv2xcalib_jax.readers.pointcloud import read_point_cloud, write_pcd
from mamv2xcalib_jax.refinement.lidar_features import scan_rows


def beam_index(points: np.ndarray) -> np.ndarray:
    """The beam of each point of a spinning LiDAR, numbered from the lowest (the refinement's own scan
    rows: ``refinement.lidar_features.scan_rows``). points: [N, >=3] LiDAR frame, none at the origin.
    Returns: [N] int64, 0 .. beams - 1."""
    xyz = np.asarray(points, np.float64)[:, :3]
    return scan_rows(np.arcsin(np.clip(xyz[:, 2] / np.linalg.norm(xyz, axis=1), -1.0, 1.0)))


def keep_beams(points: np.ndarray, beams: int | None = None, spacing_deg: float | None = None) -> np.ndarray:
    """Whole beams of the cloud (``beam_index``): ``beams`` evenly spaced in beam number, or the beam
    nearest each elevation of a grid ``spacing_deg`` apart over the cloud's elevation range (a sparser
    scanner such as a 16-beam unit 2 deg apart, whatever the source's beam layout). points: [N, C] ->
    [M, C]. Raises ValueError if the cloud has fewer beams than asked for."""
    if (beams is None) == (spacing_deg is None):
        raise ValueError("give beams or spacing_deg")
    index = beam_index(points)
    total = int(index.max()) + 1
    if spacing_deg is not None:
        xyz = np.asarray(points, np.float64)[:, :3]
        elevation = np.degrees(np.arctan2(xyz[:, 2], np.hypot(xyz[:, 0], xyz[:, 1])))
        centres = np.array([np.median(elevation[index == b]) for b in range(total)])
        grid = centres[0] + spacing_deg * np.arange(int(np.floor((centres[-1] - centres[0]) / spacing_deg + 0.5)) + 1)
        kept = np.unique(np.argmin(np.abs(centres[None, :] - grid[:, None]), axis=1))
    elif beams > total:
        raise ValueError(f"the cloud has {total} beams, fewer than the {beams} asked for")
    else:
        kept = np.unique(np.round(np.linspace(0, total - 1, beams)).astype(np.int64))
    return points[np.isin(index, kept)]


def thin_azimuth(points: np.ndarray, every: int) -> np.ndarray:
    """Every ``every``-th point of each beam in azimuth order: a scanner of coarser horizontal
    resolution. points: [N, C] -> [M, C]."""
    index = beam_index(points)
    azimuth = np.arctan2(points[:, 1], points[:, 0])
    order = np.lexsort((azimuth, index))
    rank = np.arange(len(order)) - np.searchsorted(index[order], index[order])
    return points[np.sort(order[rank % every == 0])]


def raise_upper_block(points: np.ndarray, metres: float) -> np.ndarray:
    """The upper half of the beams (``beam_index``) raised by ``metres``: as fired by a second block of
    lasers that much higher, exact on vertical surfaces. points: [N, C] -> [N, C]."""
    index = beam_index(points)
    raised = points.copy()
    raised[index >= (index.max() + 1) // 2, 2] += metres
    return raised


def ring_after_ring(points: np.ndarray) -> np.ndarray:
    """The points reordered beam after beam (``beam_index``, lowest first), each beam by azimuth from
    behind the sensor (-180 deg) round: KITTI's order. points: [N, C] -> [N, C]."""
    return points[np.lexsort((np.arctan2(points[:, 1], points[:, 0]), beam_index(points)))]


def tilt_frame(points: np.ndarray, lidar_to_camera: np.ndarray, degrees: float) -> tuple[np.ndarray, np.ndarray]:
    """The cloud in a frame turned by ``degrees`` about the LiDAR's y axis, and the extrinsic from that
    frame (the camera sees every point where it saw it). points: [N, C]; lidar_to_camera: [4, 4].
    Returns ([N, C], [4, 4])."""
    turn = np.eye(4)
    turn[:3, :3] = cv2.Rodrigues(np.array([[0.0], [np.deg2rad(degrees)], [0.0]]))[0]
    turned = points.copy()
    turned[:, :3] = points[:, :3] @ turn[:3, :3].T
    return turned, lidar_to_camera @ turn.T


def degrade_image(rgb: np.ndarray, dark: float | None, blur: float | None, jpeg: int | None,
                  rng: np.random.Generator) -> np.ndarray:
    """rgb: [H, W, 3] uint8 -> [H, W, 3] uint8 (see the module docstring)."""
    image = rgb.astype(np.float32) / 255.0
    if dark is not None:
        linear = image ** 2.2 * dark
        image = np.clip(linear, 0.0, 1.0) ** (1 / 2.2)
        image = image + rng.normal(0.0, 0.03, image.shape).astype(np.float32)
    if blur is not None:
        image = cv2.GaussianBlur(image, (0, 0), blur)
    out = np.clip(np.round(image * 255.0), 0, 255).astype(np.uint8)
    if jpeg is not None:
        ok, encoded = cv2.imencode(".jpg", out[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, int(jpeg)])
        out = cv2.imdecode(encoded, cv2.IMREAD_COLOR)[..., ::-1]
    return np.ascontiguousarray(out)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=pathlib.Path, required=True)
    parser.add_argument("--out", type=pathlib.Path, required=True)
    parser.add_argument("--beams", type=int)
    parser.add_argument("--beam-spacing", type=float)
    parser.add_argument("--every", type=int)
    parser.add_argument("--keep", type=float)
    parser.add_argument("--laser-offset", type=float)
    parser.add_argument("--ring-order", action="store_true")
    parser.add_argument("--rings", action="store_true")
    parser.add_argument("--tilt", type=float)
    parser.add_argument("--dark", type=float)
    parser.add_argument("--blur", type=float)
    parser.add_argument("--jpeg", type=int)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    if args.keep is not None and not 0 < args.keep <= 1:
        parser.error("--keep must be in (0, 1]")
    if args.beams is not None and args.beam_spacing is not None:
        parser.error("--beams or --beam-spacing, not both")
    records = load_frames(args.data)
    calibrations = {}
    for number, record in enumerate(records):
        rng = np.random.default_rng([args.seed, number])
        points = read_point_cloud(record.pointcloud_path, record.frame_id)
        points = points[np.all(np.isfinite(points), axis=1) & np.any(points[:, :3] != 0, axis=1)]
        before = len(points)
        if args.rings:
            # A fifth column carries each point's beam through every selection and move below.
            points = np.concatenate([points, beam_index(points)[:, None].astype(points.dtype)], axis=1)
        if args.beams is not None or args.beam_spacing is not None:
            points = keep_beams(points, args.beams, args.beam_spacing)
        if args.every is not None:
            points = thin_azimuth(points, args.every)
        if args.keep is not None:
            points = points[rng.random(len(points)) < args.keep]
        # Beams are told apart before the offset blurs them.
        if args.ring_order:
            points = ring_after_ring(points)
        if args.laser_offset is not None:
            points = raise_upper_block(points, args.laser_offset)
        lidar_to_camera = np.asarray(record.lidar_to_camera, np.float64)
        if args.tilt is not None:
            points, lidar_to_camera = tilt_frame(points, lidar_to_camera, args.tilt)
        image = degrade_image(read_image(record.image_path, record.frame_id), args.dark, args.blur, args.jpeg, rng)
        folder = args.out / record.camera_name.replace("/", "__")
        stem = f"frame{number:04d}"
        points, rings = (points[:, :4], points[:, 4]) if args.rings else (points, None)
        write_pcd(folder / f"{stem}.pcd", points, compression="binary", rings=rings)
        cv2.imwrite(str(folder / f"{stem}.png"), image[..., ::-1])
        calibration = {"K": np.asarray(record.intrinsics).tolist(),
                       "lidar_to_camera": lidar_to_camera.tolist(),
                       "distortion": None if record.distortion is None else np.asarray(record.distortion).tolist()}
        if calibrations.setdefault(folder, calibration) != calibration:
            raise SystemExit(f"{record.frame_id}: its camera {record.camera_name} has frames of two calibrations")
        print(f"{record.frame_id} -> {folder / stem}: {before} -> {len(points)} points")
    for folder, calibration in calibrations.items():
        if calibration["distortion"] is None:
            del calibration["distortion"]
        (folder / "calib.json").write_text(json.dumps(calibration, indent=1))
    (args.out / "degradation.json").write_text(json.dumps({k: v for k, v in vars(args).items() if k not in ("data", "out")}
                                                           | {"source": str(args.data)}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
