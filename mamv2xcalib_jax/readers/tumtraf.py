"""Reader for TUMTraf-V2X (OpenLABEL JSON labels of the registered vehicle + roadside clouds).

Layout (as released):

    ROOT/<split>/labels_point_clouds/s110_lidar_ouster_south_and_vehicle_lidar_robosense_registered/*.json
    ROOT/<split>/images/<camera>/<image file name>
    ROOT/<split>/point_clouds/vehicle_lidar_robosense/<point cloud file name>

Per label file, openlabel.frames.<key>.frame_properties holds `timestamp` (s), `image_file_names`,
`point_cloud_file_names` and the vehicle-LiDAR -> roadside-LiDAR (s110_lidar_ouster_south)
transform at transforms.vehicle_lidar_robosense_to_s110_lidar_ouster_south.transform_src_to_dst.matrix4x4.
Camera calibration, per camera, from the label file:
    openlabel.streams.<camera>.stream_properties.intrinsics_pinhole: camera_matrix_3x4 (K = its first
        three columns), width_px, height_px, distortion_coeffs_1xN (optional);
    openlabel.coordinate_systems.<camera>: parent s110_lidar_ouster_south, pose_wrt_parent.matrix4x4
        = roadside-LiDAR -> camera (points of the parent into the camera frame);
or, where the label file lacks them, from a dev-kit calibration file <calibration_dir>/<camera>.json:
    image_height, image_width and projection_from_s110_lidar_ouster_south (P = K [R | t], split into
    K, R, t by an RQ decomposition; see _camera_from_devkit for why its intrinsic_camera_matrix is not used).
The images are 1920x1200: K and the 1200 rows are kept as stored (no crop to 1080). The stored image
size is read from each image header and must match the calibration's.
One FrameRecord per (frame, camera): frame_id "<split>/<label file stem>/<camera>", sequence_id
"<split>/<camera>" (recordings are told apart by time gaps, see consecutive_sequences), camera_name
the camera; calibration_source the label file (format "tumtraf") or the dev-kit file ("tumtraf_devkit").
The release keeps vehicle points at 2 m < range < 120 m: apply filter_range(points, *TUMTRAF_RANGE).
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping, Sequence

import cv2
import numpy as np

from mamv2xcalib_jax.readers.calibration import (
    as_matrix,
    check_rotation,
    get_key,
    load_json,
    rigid_transform,
    to_homogeneous,
)
from mamv2xcalib_jax.readers.images import read_image_size
from mamv2xcalib_jax.readers.records import CalibrationSource, FrameRecord, data_error, make_record

SPLITS = ("train", "val", "test")
CAMERAS = ("s110_camera_basler_south1_8mm", "s110_camera_basler_south2_8mm", "s110_camera_basler_north_8mm")
ROADSIDE_LIDAR = "s110_lidar_ouster_south"
VEHICLE_LIDAR = "vehicle_lidar_robosense"
LABEL_FOLDER = "s110_lidar_ouster_south_and_vehicle_lidar_robosense_registered"
TRANSFORM_KEY = f"{VEHICLE_LIDAR}_to_{ROADSIDE_LIDAR}"
TUMTRAF_RANGE = (2.0, 120.0)


def is_tumtraf(root: str | pathlib.Path) -> bool:
    """True if ROOT/<split>/labels_point_clouds/<registered folder> exists for some split."""
    return any((pathlib.Path(root) / s / "labels_point_clouds" / LABEL_FOLDER).is_dir() for s in SPLITS)


def _camera_from_label(doc: Mapping, camera: str, path: pathlib.Path, frame: str):
    """(K, distortion, (h, w), roadside_lidar_to_camera) from the label's streams/coordinate_systems, or None."""
    stream = doc.get("streams", {}).get(camera)
    frame_cs = doc.get("coordinate_systems", {}).get(camera)
    if stream is None or frame_cs is None:
        return None
    prefix = ["streams", camera, "stream_properties", "intrinsics_pinhole"]
    pinhole = get_key(doc, prefix, path, frame)
    K = as_matrix(get_key(doc, prefix + ["camera_matrix_3x4"], path, frame), [(3, 4), (3, 3)],
                  ".".join(prefix + ["camera_matrix_3x4"]), path, frame)[:, :3]
    size = (int(get_key(doc, prefix + ["height_px"], path, frame)), int(get_key(doc, prefix + ["width_px"], path, frame)))
    dist = pinhole.get("distortion_coeffs_1xN")
    parent = frame_cs.get("parent")
    if parent != ROADSIDE_LIDAR:
        raise data_error(f"coordinate_systems.{camera}.parent is {parent!r}, expected {ROADSIDE_LIDAR!r}", path, frame)
    pose_key = ["coordinate_systems", camera, "pose_wrt_parent", "matrix4x4"]
    pose = to_homogeneous(as_matrix(get_key(doc, pose_key, path, frame), [(4, 4)], ".".join(pose_key), path, frame))
    return K, None if dist is None else np.asarray(dist, np.float64).reshape(-1), size, check_rotation(pose, ".".join(pose_key), path, frame)


def _camera_from_devkit(path: pathlib.Path, frame: str):
    """(K, None, (h, w), roadside_lidar_to_camera) from a dev-kit calibration <camera>.json.

    The dev-kit's projection_from_s110_lidar_ouster_south was not made with its own
    intrinsic_camera_matrix (K^-1 P is not a rotation), so K, R, t are all taken from P by an RQ
    decomposition, which reproduces P exactly; dist_coefficients belong to the other K and are dropped.
    """
    tree = load_json(path, frame)
    key = f"projection_from_{ROADSIDE_LIDAR}"
    P = as_matrix(get_key(tree, [key], path, frame), [(3, 4)], key, path, frame)
    K, R, centre = cv2.decomposeProjectionMatrix(P)[:3]
    centre = centre[:3, 0] / centre[3, 0]
    pose = check_rotation(rigid_transform(R, -R @ centre), key, path, frame)
    size = (int(get_key(tree, ["image_height"], path, frame)), int(get_key(tree, ["image_width"], path, frame)))
    return K / K[2, 2], None, size, pose


def _file_for(names: Sequence[str], sensor: str, what: str, path: pathlib.Path, frame: str) -> str:
    matches = [n for n in names if sensor in n]
    if len(matches) != 1:
        raise data_error(f"{what} lists {len(matches)} files of {sensor} (expected 1): {list(names)}", path, frame)
    return matches[0]


def _timestamp(properties: Mapping, cloud_name: str, path: pathlib.Path, frame: str) -> float:
    if "timestamp" in properties:
        return float(properties["timestamp"])
    seconds, _, rest = cloud_name.partition("_")
    nanoseconds = rest.partition("_")[0]
    if seconds.isdigit() and nanoseconds.isdigit():
        return int(seconds) + int(nanoseconds) * 1e-9
    raise data_error("frame has no timestamp and the file name is not <s>_<ns>_...", path, frame)


def read_tumtraf(
    root: str | pathlib.Path,
    split: str | None = None,
    cameras: Sequence[str] = CAMERAS,
    calibration_dir: str | pathlib.Path | None = None,
) -> list[FrameRecord]:
    """Reads TUMTraf-V2X frames, one record per (frame, camera).

    Args:
      root: the dataset folder with train/, val/, test/.
      split: one of those, or None for every split present.
      cameras: the roadside cameras to pair with the vehicle LiDAR.
      calibration_dir: folder of dev-kit <camera>.json files, used where a label file has no
        streams/coordinate_systems entry for a camera; default ROOT/calib if it exists.

    Returns:
      records sorted by (split, label file, camera order).

    Raises:
      DataError: naming file and frame for a missing label key, calibration, image or cloud, or an
        image whose size differs from its calibration.
    """
    root = pathlib.Path(root)
    if split is not None and split not in SPLITS:
        raise data_error(f"unknown split {split!r}, expected one of {SPLITS}", root)
    splits = [split] if split is not None else [s for s in SPLITS if (root / s / "labels_point_clouds" / LABEL_FOLDER).is_dir()]
    calib_dir = pathlib.Path(calibration_dir) if calibration_dir is not None else root / "calib"
    devkit_cache: dict[str, tuple] = {}
    records = []
    for split_name in splits:
        label_dir = root / split_name / "labels_point_clouds" / LABEL_FOLDER
        labels = sorted(label_dir.glob("*.json"))
        if not labels:
            raise data_error("no OpenLABEL file found", label_dir)
        for label in labels:
            doc = get_key(load_json(label), ["openlabel"], label)
            frames = get_key(doc, ["frames"], label)
            for key, frame_obj in frames.items():
                base_id = f"{split_name}/{label.stem}" + (f"/{key}" if len(frames) > 1 else "")
                properties = get_key(frame_obj, ["frame_properties"], label, base_id)
                transform_key = ["frame_properties", "transforms", TRANSFORM_KEY, "transform_src_to_dst", "matrix4x4"]
                vehicle_to_roadside = check_rotation(to_homogeneous(as_matrix(
                    get_key(frame_obj, transform_key, label, base_id), [(4, 4)], ".".join(transform_key), label, base_id)),
                    TRANSFORM_KEY, label, base_id)
                cloud_name = _file_for(get_key(properties, ["point_cloud_file_names"], label, base_id),
                                       VEHICLE_LIDAR, "point_cloud_file_names", label, base_id)
                cloud = root / split_name / "point_clouds" / VEHICLE_LIDAR / cloud_name
                if not cloud.is_file():
                    raise data_error("vehicle point cloud not found", cloud, base_id)
                timestamp = _timestamp(properties, cloud_name, label, base_id)
                image_names = get_key(properties, ["image_file_names"], label, base_id)
                for camera in cameras:
                    frame = f"{base_id}/{camera}"
                    calibration = _camera_from_label(doc, camera, label, frame)
                    source = CalibrationSource(label, "tumtraf")
                    if calibration is None:
                        devkit = calib_dir / f"{camera}.json"
                        if not devkit.is_file():
                            raise data_error(f"no calibration for {camera}: neither streams/coordinate_systems "
                                             f"in the label file nor {devkit}", label, frame)
                        if camera not in devkit_cache:
                            devkit_cache[camera] = _camera_from_devkit(devkit, frame)
                        calibration = devkit_cache[camera]
                        source = CalibrationSource(devkit, "tumtraf_devkit")
                    K, distortion, size, roadside_to_camera = calibration
                    image = root / split_name / "images" / camera / _file_for(image_names, camera, "image_file_names", label, frame)
                    stored = read_image_size(image, frame)
                    if stored != size:
                        raise data_error(f"image is {stored} (height, width), the calibration says {size}", image, frame)
                    records.append(make_record(
                        frame_id=frame,
                        sequence_id=f"{split_name}/{camera}",
                        timestamp=timestamp,
                        image_path=image,
                        pointcloud_path=cloud,
                        intrinsics=K,
                        lidar_to_camera=roadside_to_camera @ vehicle_to_roadside,
                        image_size=size,
                        distortion=distortion,
                        camera_name=camera,
                        calibration_source=source,
                    ))
    return records
