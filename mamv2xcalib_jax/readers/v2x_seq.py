"""Reader for the V2X-Seq / DAIR-V2X cooperative layout (real releases and the synthetic benchmark).

One FrameRecord per cooperative pair: the roadside (infrastructure) camera image and the vehicle
LiDAR cloud, with the true vehicle-LiDAR -> roadside-camera extrinsic composed per pair:

    T_il->w  = virtuallidar_to_world, translation x, y += system_error_offset (delta_x, delta_y)
    T_il->vl = inv(T_vl->nov) inv(T_nov->w) T_il->w
    T_vl->ic = T_il->ic inv(T_il->vl)

Paths in cooperative/data_info.json are relative to ROOT; paths in a side's data_info.json are
relative to that side's folder (ROOT is tried as well). Calibration paths default to
calib/<kind>/<frame>.json in the side folder when data_info does not list them. image_size is
read from the image header and must match camera_intrinsic's height/width when those are given.
Timestamps are microseconds (string or int) on disk and seconds in the record; the record uses the
vehicle pointcloud_timestamp. sequence_id is the vehicle frame's sequence_id (V2X-Seq) or batch_id (DAIR-V2X-C).
camera_name is the infrastructure frame's camera_name, else "infrastructure_camera"; the record's
calibration_source is the virtuallidar_to_camera JSON (format "v2x_seq"), the camera's own link.
"""

from __future__ import annotations

import pathlib
from collections.abc import Mapping

import numpy as np

from mamv2xcalib_jax.readers.calibration import invert_rigid, load_json, read_dair_intrinsic, read_dair_rigid
from mamv2xcalib_jax.readers.images import read_image_size
from mamv2xcalib_jax.readers.records import CalibrationSource, FrameRecord, data_error, make_record

SPLITS = ("train", "val", "test")
INFRA, VEHICLE, COOP = "infrastructure-side", "vehicle-side", "cooperative"


def compose_vehicle_lidar_to_camera(
    virtuallidar_to_world: np.ndarray,
    virtuallidar_to_camera: np.ndarray,
    lidar_to_novatel: np.ndarray,
    novatel_to_world: np.ndarray,
    delta_xy: tuple[float, float],
) -> np.ndarray:
    """The V2X-Seq transform chain (module docstring); all inputs and the output [4, 4] float64."""
    infra_to_world = virtuallidar_to_world.copy()
    infra_to_world[0, 3] += delta_xy[0]
    infra_to_world[1, 3] += delta_xy[1]
    infra_to_vehicle = invert_rigid(lidar_to_novatel) @ invert_rigid(novatel_to_world) @ infra_to_world
    return virtuallidar_to_camera @ invert_rigid(infra_to_vehicle)


def find_split_file(root: pathlib.Path) -> pathlib.Path | None:
    """The first *split*.json in ROOT/cooperative or ROOT (sorted by name), or None."""
    for folder in (root / COOP, root):
        found = sorted(folder.glob("*split*.json")) if folder.is_dir() else []
        if found:
            return found[0]
    return None


def read_split(path: pathlib.Path, split: str) -> set[str]:
    """Vehicle frame ids of one split from {"cooperative_split": {"train": [...], ...}}."""
    if split not in SPLITS:
        raise data_error(f"unknown split {split!r}, expected one of {SPLITS}", path)
    tree = load_json(path)
    try:
        return {str(f) for f in tree["cooperative_split"][split]}
    except (KeyError, TypeError):
        raise data_error(f"missing key 'cooperative_split.{split}'", path) from None


def _index(side: pathlib.Path) -> dict[str, Mapping]:
    info_path = side / "data_info.json"
    entries = load_json(info_path)
    if not isinstance(entries, list):
        raise data_error("data_info.json must be a list of frames", info_path)
    index = {}
    for number, entry in enumerate(entries):
        if not isinstance(entry, Mapping) or "frame_id" not in entry:
            raise data_error(f"entry {number} has no 'frame_id'", info_path)
        index[str(entry["frame_id"])] = entry
    return index


def _resolve(root: pathlib.Path, side: pathlib.Path, relative: str) -> pathlib.Path:
    in_side = side / relative
    return in_side if in_side.exists() or not (root / relative).exists() else root / relative


def _calib(root, side, entry, key, kind, frame) -> pathlib.Path:
    relative = entry.get(key, f"calib/{kind}/{frame}.json")
    return _resolve(root, side, relative)


def _frame_of(pair: Mapping, frame_key: str, path_keys: tuple[str, ...], where: pathlib.Path, number: int) -> str:
    if frame_key in pair:
        return str(pair[frame_key])
    for key in path_keys:
        if key in pair:
            return pathlib.Path(pair[key]).stem
    raise data_error(f"pair {number} has neither {frame_key!r} nor any of {list(path_keys)}", where)


def _microseconds_to_seconds(value, path, frame) -> float:
    try:
        return int(value) / 1e6
    except (TypeError, ValueError):
        raise data_error(f"timestamp {value!r} is not an integer of microseconds", path, frame) from None


def read_v2x_seq(
    root: str | pathlib.Path, split: str | None = None, split_file: str | pathlib.Path | None = None
) -> list[FrameRecord]:
    """Reads the cooperative pairs of a V2X-Seq / DAIR-V2X-C folder.

    Args:
      root: the dataset folder holding cooperative/, infrastructure-side/ and vehicle-side/.
      split: "train", "val", "test" or None (all pairs).
      split_file: the split JSON; default: the first *split*.json in ROOT/cooperative or ROOT.

    Returns:
      one FrameRecord per pair (frame_id = vehicle frame id), in data_info order.

    Raises:
      DataError: naming file and frame for a missing data_info, split, calibration, image or cloud,
        a missing key, or a non-rigid rotation.
    """
    root = pathlib.Path(root)
    coop_info = root / COOP / "data_info.json"
    pairs = load_json(coop_info)
    if not isinstance(pairs, list):
        raise data_error("cooperative data_info.json must be a list of pairs", coop_info)
    keep = None
    if split is not None:
        split_path = pathlib.Path(split_file) if split_file is not None else find_split_file(root)
        if split_path is None:
            raise data_error(f"split {split!r} asked for, but no *split*.json in ROOT or ROOT/cooperative", root)
        keep = read_split(split_path, split)
    infra_side, vehicle_side = root / INFRA, root / VEHICLE
    infra_index, vehicle_index = _index(infra_side), _index(vehicle_side)
    records = []
    for number, pair in enumerate(pairs):
        vehicle_frame = _frame_of(pair, "vehicle_frame", ("vehicle_pointcloud_path", "vehicle_image_path"), coop_info, number)
        if keep is not None and vehicle_frame not in keep:
            continue
        infra_frame = _frame_of(pair, "infrastructure_frame", ("infrastructure_image_path", "infrastructure_pointcloud_path"), coop_info, number)
        if infra_frame not in infra_index:
            raise data_error(f"infrastructure frame {infra_frame} not in infrastructure-side/data_info.json", coop_info, vehicle_frame)
        if vehicle_frame not in vehicle_index:
            raise data_error("vehicle frame not in vehicle-side/data_info.json", coop_info, vehicle_frame)
        infra, vehicle = infra_index[infra_frame], vehicle_index[vehicle_frame]
        offset = pair.get("system_error_offset", {"delta_x": 0.0, "delta_y": 0.0})
        try:
            delta = (float(offset["delta_x"]), float(offset["delta_y"]))
        except (KeyError, TypeError, ValueError):
            raise data_error(f"system_error_offset {offset!r} needs numeric delta_x and delta_y", coop_info, vehicle_frame) from None
        camera_file = _calib(root, infra_side, infra, "calib_virtuallidar_to_camera_path", "virtuallidar_to_camera", infra_frame)
        lidar_to_camera = compose_vehicle_lidar_to_camera(
            read_dair_rigid(_calib(root, infra_side, infra, "calib_virtuallidar_to_world_path", "virtuallidar_to_world", infra_frame), vehicle_frame),
            read_dair_rigid(camera_file, vehicle_frame),
            read_dair_rigid(_calib(root, vehicle_side, vehicle, "calib_lidar_to_novatel_path", "lidar_to_novatel", vehicle_frame), vehicle_frame, wrapper="transform"),
            read_dair_rigid(_calib(root, vehicle_side, vehicle, "calib_novatel_to_world_path", "novatel_to_world", vehicle_frame), vehicle_frame),
            delta,
        )
        intrinsic_path = _calib(root, infra_side, infra, "calib_camera_intrinsic_path", "camera_intrinsic", infra_frame)
        K, distortion, size = read_dair_intrinsic(intrinsic_path, vehicle_frame)
        image = (root / pair["infrastructure_image_path"] if "infrastructure_image_path" in pair
                 else _resolve(root, infra_side, infra.get("image_path", f"image/{infra_frame}.jpg")))
        cloud = (root / pair["vehicle_pointcloud_path"] if "vehicle_pointcloud_path" in pair
                 else _resolve(root, vehicle_side, vehicle.get("pointcloud_path", f"velodyne/{vehicle_frame}.pcd")))
        if not cloud.is_file():
            raise data_error("vehicle point cloud not found", cloud, vehicle_frame)
        stored_size = read_image_size(image, vehicle_frame)
        if size is not None and size != stored_size:
            raise data_error(f"camera_intrinsic says (height, width) {size}, the image is {stored_size}", intrinsic_path, vehicle_frame)
        if "pointcloud_timestamp" not in vehicle:
            raise data_error("vehicle frame has no 'pointcloud_timestamp'", vehicle_side / "data_info.json", vehicle_frame)
        records.append(make_record(
            frame_id=vehicle_frame,
            sequence_id=str(vehicle.get("sequence_id", vehicle.get("batch_id", pair.get("vehicle_sequence", "")))),
            timestamp=_microseconds_to_seconds(vehicle["pointcloud_timestamp"], vehicle_side / "data_info.json", vehicle_frame),
            image_path=image,
            pointcloud_path=cloud,
            intrinsics=K,
            lidar_to_camera=lidar_to_camera,
            image_size=stored_size,
            distortion=distortion,
            camera_name=str(infra.get("camera_name", "infrastructure_camera")),
            calibration_source=CalibrationSource(camera_file, "v2x_seq"),
        ))
    return records
