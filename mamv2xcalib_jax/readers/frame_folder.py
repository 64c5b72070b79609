"""Reader for a folder of single frames (the generic layout users point at their own recordings).

Layout. Every point cloud found under ROOT (recursively, sorted) is one frame:

    <dir>/<stem>.pcd | <stem>.bin          the LiDAR cloud (PCD any encoding, or KITTI float32 x4)
    <dir>/<stem>.jpg | .jpeg | .png         the camera image: same folder, or a sibling folder
                                            image_2/, image/ or images/ (KITTI object layout)
    calibration, the first that exists:
      <dir>/<stem>.txt | <stem>.json        per-frame calibration (same folder or sibling calib/)
      <dir>/calib.txt | calib.json          one calibration for all frames of the folder
      <dir>/*intrinsic*.json + <dir>/*extrinsic*.json   OpenCalib manual_calib JSON pair

Calibration formats:
  * text 'KEY: values' lines: OpenCalib (K: 9 values, T: 12 or 16 values LiDAR->camera row-major,
    optional D: distortion) or KITTI (P2, R0_rect, Tr_velo_to_cam; the camera is camera 2).
  * JSON {"K": 3x3 or 9, "lidar_to_camera": 4x4 / 3x4 / 16 / 12, "distortion": [...] optional}.
  * OpenCalib JSONs: param.cam_K.data (3x3), param.cam_dist.data; param.sensor_calib.data (4x4).

Cameras: a camera is identified by its calibration source. Frames read with a folder-wide file
(calib.txt, calib.json, the OpenCalib pair) belong to the camera named by that folder, relative to
ROOT ("." for ROOT itself), so the OpenCalib frames ours/1, ours/2 and manual_calib/data are three
cameras. Frames with per-frame files belong to the camera of the folder holding those files (for a
sibling calib/ folder, the folder above it), unless their intrinsics (K and distortion) differ:
then each distinct intrinsics is its own camera, "<folder>#1", "<folder>#2", ... in frame order.
Every record carries its calibration_source (the file, and its format: "opencalib_txt", "kitti",
"ours_json", or "opencalib_json" naming the extrinsic JSON of the pair).

Record fields: frame_id is the cloud's path relative to ROOT without suffix; sequence_id the folder
holding the frame (relative to ROOT); timestamp the stem read as a number when it is one (KITTI-style
indices, so that consecutive_sequences sees missing indices as gaps), else 0. image_size comes from
the image file itself (OpenCalib's manual intrinsic JSON says 1920x1080 for a 1920x1200 image), K is
used as stored. Folders train/, val/, test/ directly under ROOT act as splits.
"""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np

from mamv2xcalib_jax.readers.calibration import (
    as_matrix,
    check_rotation,
    get_key,
    load_json,
    read_opencalib_extrinsic_json,
    read_opencalib_intrinsic_json,
    read_text_calibration,
    to_homogeneous,
)
from mamv2xcalib_jax.readers.images import read_image_size
from mamv2xcalib_jax.readers.records import CalibrationSource, FrameRecord, data_error, make_record

CLOUD_SUFFIXES = (".pcd", ".bin")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")
_IMAGE_SIBLINGS = ("image_2", "image", "images")
_CALIB_SIBLINGS = ("calib",)


def _candidates(directory: pathlib.Path, stem: str, suffixes, siblings) -> list[pathlib.Path]:
    folders = [directory] + [directory.parent / name for name in siblings]
    return [folder / f"{stem}{suffix}" for folder in folders for suffix in suffixes]


def _first_existing(paths) -> pathlib.Path | None:
    return next((p for p in paths if p.is_file()), None)


def _read_json_calibration(path: pathlib.Path, frame: str):
    tree = load_json(path, frame)
    if isinstance(tree, dict) and len(tree) == 1 and "K" not in tree:
        raise data_error("a single-key JSON looks like an OpenCalib file: name it *intrinsic*.json / "
                         "*extrinsic*.json, or use {'K', 'lidar_to_camera'}", path, frame)
    K = as_matrix(get_key(tree, ["K"], path, frame), [(3, 3)], "K", path, frame)
    T = to_homogeneous(as_matrix(get_key(tree, ["lidar_to_camera"], path, frame), [(4, 4), (3, 4)],
                                 "lidar_to_camera", path, frame))
    dist = tree.get("distortion")
    return (K, check_rotation(T, "lidar_to_camera", path, frame),
            None if dist is None else np.asarray(dist, np.float64), "ours_json")


def _read_calibration(cloud: pathlib.Path, frame: str):
    """(K, lidar_to_camera, distortion, CalibrationSource, the camera's folder) of one cloud."""
    directory, stem = cloud.parent, cloud.stem
    own = _first_existing(_candidates(directory, stem, (".txt", ".json"), _CALIB_SIBLINGS))
    shared = _first_existing([directory / "calib.txt", directory / "calib.json"])
    path = own or shared
    if path is not None:
        reader = _read_json_calibration if path.suffix == ".json" else read_text_calibration
        K, T, dist, kind = reader(path, frame)
        camera_folder = directory if path.parent == directory else directory.parent
        return K, T, dist, CalibrationSource(path, kind), camera_folder
    intrinsic = sorted(directory.glob("*intrinsic*.json"))
    extrinsic = sorted(directory.glob("*extrinsic*.json"))
    if len(intrinsic) == 1 and len(extrinsic) == 1:
        K, dist = read_opencalib_intrinsic_json(intrinsic[0], frame)
        T = read_opencalib_extrinsic_json(extrinsic[0], frame)
        return K, T, dist, CalibrationSource(extrinsic[0], "opencalib_json"), directory
    raise data_error(
        f"no calibration found: expected {stem}.txt/.json, calib.txt/.json, or one *intrinsic*.json and one "
        f"*extrinsic*.json in {directory} (found {len(intrinsic)} and {len(extrinsic)})", cloud, frame)


def _split_cameras_by_intrinsics(records: list[FrameRecord]) -> list[FrameRecord]:
    """Renames the frames of a camera folder whose (K, distortion) differ to "<folder>#<n>"."""
    def key(record):
        return record.intrinsics.tobytes(), None if record.distortion is None else record.distortion.tobytes()

    distinct: dict[str, list] = {}
    for record in records:
        if key(record) not in distinct.setdefault(record.camera_name, []):
            distinct[record.camera_name].append(key(record))
    return [record if len(distinct[record.camera_name]) == 1 else dataclasses.replace(
        record, camera_name=f"{record.camera_name}#{distinct[record.camera_name].index(key(record)) + 1}")
        for record in records]


def _timestamp(stem: str) -> float:
    try:
        return float(stem)
    except ValueError:
        return 0.0


def read_frame_folder(root: str | pathlib.Path, split: str | None = None) -> list[FrameRecord]:
    """Reads every frame of a single-frame folder (layout in the module docstring).

    Args:
      root: the folder.
      split: None for all frames, or "train"/"val"/"test" to read ROOT/<split>/ only.

    Returns:
      one FrameRecord per point cloud, sorted by path.

    Raises:
      DataError: naming file and frame for a cloud without image or calibration, a bad calibration,
        an unreadable image header, or a folder with no point cloud at all.
    """
    root = pathlib.Path(root)
    base = root if split is None else root / split
    if not base.is_dir():
        raise data_error(f"no folder for split {split!r}" if split else "dataset folder not found", base)
    clouds = sorted(p for p in base.rglob("*") if p.suffix.lower() in CLOUD_SUFFIXES and p.is_file())
    if not clouds:
        raise data_error(f"no point cloud ({'/'.join(CLOUD_SUFFIXES)}) found", base)
    records = []
    for cloud in clouds:
        frame = cloud.relative_to(root).with_suffix("").as_posix()
        image = _first_existing(_candidates(cloud.parent, cloud.stem, IMAGE_SUFFIXES, _IMAGE_SIBLINGS))
        if image is None:
            raise data_error(f"no image {cloud.stem}{'/'.join(IMAGE_SUFFIXES)} next to the point cloud", cloud, frame)
        K, T, dist, source, camera_folder = _read_calibration(cloud, frame)
        sequence_dir = image.parent if image.parent == cloud.parent else cloud.parent.parent
        records.append(make_record(
            frame_id=frame,
            sequence_id=sequence_dir.relative_to(root).as_posix(),
            timestamp=_timestamp(cloud.stem),
            image_path=image,
            pointcloud_path=cloud,
            intrinsics=K,
            lidar_to_camera=T,
            image_size=read_image_size(image, frame),
            distortion=dist,
            camera_name=camera_folder.relative_to(root).as_posix(),
            calibration_source=source,
        ))
    return _split_cameras_by_intrinsics(records)
