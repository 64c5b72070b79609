"""Helpers that write small dataset fixtures into a test's tmp_path, and locate the shared real data."""

from __future__ import annotations

import json
import pathlib

import cv2
import numpy as np
import pytest

from mamv2xcalib_jax.readers import write_pcd

REAL_DATA = pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real"
OPENCALIB = REAL_DATA / "pjlab_opencalib" / "lidar2camera"

requires_real_data = pytest.mark.skipif(
    not OPENCALIB.is_dir(), reason=f"shared real data not found at {OPENCALIB.resolve()}"
)


def compressible_points(n: int, seed: int = 0) -> np.ndarray:
    """[n, 4] float32 points on a coarse grid, so LZF really compresses them (random floats do not)."""
    rng = np.random.default_rng(seed)
    return np.round(rng.uniform(-50.0, 50.0, size=(n, 4)), 1).astype(np.float32)


def write_bin(path: pathlib.Path, points: np.ndarray) -> pathlib.Path:
    """Writes a KITTI-style .bin file (float32 x, y, z, intensity)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    np.asarray(points, np.float32).reshape(-1, 4).tofile(path)
    return path


def truncate(path: pathlib.Path, keep_bytes: int) -> pathlib.Path:
    """Cuts a file to its first keep_bytes bytes (a negative value drops that many from the end)."""
    data = path.read_bytes()
    path.write_bytes(data[:keep_bytes])
    return path


def random_rigid(rng: np.random.Generator, scale: float = 10.0) -> np.ndarray:
    """A random proper [4, 4] rigid transform (rotation from a QR decomposition, translation ~ scale)."""
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    T = np.eye(4)
    T[:3, :3] = q
    T[:3, 3] = rng.uniform(-scale, scale, 3)
    return T


def write_image(path: pathlib.Path, height: int, width: int, seed: int = 0) -> pathlib.Path:
    """Writes a random-colour image (JPEG or PNG by suffix) of the given size."""
    path.parent.mkdir(parents=True, exist_ok=True)
    image = np.random.default_rng(seed).integers(0, 256, size=(height, width, 3), dtype=np.uint8)
    assert cv2.imwrite(str(path), image)
    return path


def write_json(path: pathlib.Path, tree) -> pathlib.Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(tree, indent=1))
    return path


def _rt(T: np.ndarray) -> dict:
    return {"rotation": T[:3, :3].tolist(), "translation": T[:3, 3:4].tolist()}


def write_v2x_seq(root: pathlib.Path, seed: int = 0, image_size=(30, 40)) -> dict:
    """Writes a two-pair V2X-Seq cooperative fixture with known geometry.

    The truth is set up in the world frame: vehicle LiDAR pose W_vl (vl -> world) and roadside
    virtual-LiDAR pose W_il (il -> world). The written virtuallidar_to_world is W_il shifted by
    minus the pair's system_error_offset (as the synthetic generator does), and novatel_to_world is
    W_vl inv(lidar_to_novatel). Returns {vehicle_frame: {"W_vl", "W_il", "il_ic", "written_il_w",
    "delta", "K", "timestamp"}} plus "split_file".
    """
    rng = np.random.default_rng(seed)
    height, width = image_size
    truth = {}
    pairs, infra_info, vehicle_info = [], [], []
    for index, (infra_frame, vehicle_frame) in enumerate([("000010", "000020"), ("000011", "000021")]):
        W_vl, W_il, il_ic, vl_nov = (random_rigid(rng) for _ in range(4))
        delta = rng.uniform(-2.0, 2.0, 2)
        written = W_il.copy()
        written[:2, 3] -= delta
        nov_w = W_vl @ np.linalg.inv(vl_nov)
        K = np.array([[50.0 + index, 0, width / 2], [0, 52.0, height / 2], [0, 0, 1]])
        infra = root / "infrastructure-side"
        vehicle = root / "vehicle-side"
        write_image(infra / "image" / f"{infra_frame}.jpg", height, width, seed + index)
        write_json(infra / "calib" / "camera_intrinsic" / f"{infra_frame}.json",
                   {"cam_K": K.reshape(-1).tolist(), "cam_D": [0.1, 0, 0, 0, 0], "height": height, "width": width})
        write_json(infra / "calib" / "virtuallidar_to_camera" / f"{infra_frame}.json", _rt(il_ic))
        write_json(infra / "calib" / "virtuallidar_to_world" / f"{infra_frame}.json", _rt(written))
        write_json(vehicle / "calib" / "lidar_to_novatel" / f"{vehicle_frame}.json", {"transform": _rt(vl_nov)})
        write_json(vehicle / "calib" / "novatel_to_world" / f"{vehicle_frame}.json", _rt(nov_w))
        write_pcd(vehicle / "velodyne" / f"{vehicle_frame}.pcd", compressible_points(50, seed + index))
        timestamp = 1626155123881356 + 100000 * index
        infra_info.append({
            "frame_id": infra_frame, "image_path": f"image/{infra_frame}.jpg",
            "pointcloud_path": f"velodyne/{infra_frame}.pcd", "image_timestamp": str(timestamp),
            "pointcloud_timestamp": str(timestamp),
            "calib_camera_intrinsic_path": f"calib/camera_intrinsic/{infra_frame}.json",
            "calib_virtuallidar_to_camera_path": f"calib/virtuallidar_to_camera/{infra_frame}.json",
            "calib_virtuallidar_to_world_path": f"calib/virtuallidar_to_world/{infra_frame}.json",
        })
        vehicle_info.append({
            "frame_id": vehicle_frame, "image_path": f"image/{vehicle_frame}.jpg",
            "pointcloud_path": f"velodyne/{vehicle_frame}.pcd", "image_timestamp": str(timestamp),
            "pointcloud_timestamp": str(timestamp), "sequence_id": "0007",
            "calib_lidar_to_novatel_path": f"calib/lidar_to_novatel/{vehicle_frame}.json",
            "calib_novatel_to_world_path": f"calib/novatel_to_world/{vehicle_frame}.json",
        })
        pairs.append({
            "infrastructure_image_path": f"infrastructure-side/image/{infra_frame}.jpg",
            "infrastructure_pointcloud_path": f"infrastructure-side/velodyne/{infra_frame}.pcd",
            "vehicle_image_path": f"vehicle-side/image/{vehicle_frame}.jpg",
            "vehicle_pointcloud_path": f"vehicle-side/velodyne/{vehicle_frame}.pcd",
            "infrastructure_frame": infra_frame, "vehicle_frame": vehicle_frame,
            "system_error_offset": {"delta_x": float(delta[0]), "delta_y": float(delta[1])},
        })
        truth[vehicle_frame] = {"W_vl": W_vl, "W_il": W_il, "il_ic": il_ic, "written_il_w": written,
                                "delta": delta, "K": K, "timestamp": timestamp / 1e6}
    write_json(root / "cooperative" / "data_info.json", pairs)
    write_json(root / "infrastructure-side" / "data_info.json", infra_info)
    write_json(root / "vehicle-side" / "data_info.json", vehicle_info)
    split = write_json(root / "cooperative" / "cooperative-split-data.json",
                       {"cooperative_split": {"train": ["000020"], "val": ["000021"], "test": []}})
    truth["split_file"] = split
    return truth


TUMTRAF_LABELS = "labels_point_clouds/s110_lidar_ouster_south_and_vehicle_lidar_robosense_registered"


def write_tumtraf(root: pathlib.Path, seed: int = 0, with_streams=("s110_camera_basler_south1_8mm",
                  "s110_camera_basler_south2_8mm")) -> dict:
    """Writes a two-frame TUMTraf-V2X fixture (train split) with 1920x1200 images of two cameras.

    Cameras in with_streams get streams/coordinate_systems in the label files; the others only a
    dev-kit calibration file ROOT/calib/<camera>.json (projection_from_s110_lidar_ouster_south).
    Returns {"cameras": {camera: (K, roadside_to_camera)}, "frames": [(stem, vehicle_to_roadside, timestamp)]}.
    """
    rng = np.random.default_rng(seed)
    cameras = ("s110_camera_basler_south1_8mm", "s110_camera_basler_south2_8mm")
    calib = {}
    for index, camera in enumerate(cameras):
        K = np.array([[1400.0 + 10 * index, 0.0, 967.8], [0.0, 1403.0, 581.7], [0.0, 0.0, 1.0]])
        calib[camera] = (K, random_rigid(rng))
        if camera not in with_streams:
            P = K @ calib[camera][1][:3]
            write_json(root / "calib" / f"{camera}.json", {
                "image_width": 1920, "image_height": 1200, "intrinsic_camera_matrix": (K * 0.9).tolist(),
                "projection_from_s110_lidar_ouster_south": P.tolist()})
    streams = {c: {"type": "camera", "stream_properties": {"intrinsics_pinhole": {
        "camera_matrix_3x4": np.hstack([calib[c][0], np.zeros((3, 1))]).tolist(), "width_px": 1920, "height_px": 1200,
        "distortion_coeffs_1xN": [-0.17, 0.12, 0.0, 0.0, -0.03]}}} for c in with_streams}
    systems = {"s110_lidar_ouster_south": {"type": "sensor_cs", "parent": "", "children": list(with_streams)}}
    systems.update({c: {"type": "sensor_cs", "parent": "s110_lidar_ouster_south", "children": [],
                        "pose_wrt_parent": {"matrix4x4": calib[c][1].reshape(-1).tolist()}} for c in with_streams})
    frames = []
    for index in range(2):
        stem = f"1688626050_{47334296 + index * 100000000:09d}"
        timestamp = 1688626050.047334296 + index * 0.1
        vehicle_to_roadside = random_rigid(rng, 30.0)
        images = [f"{stem}_{c}.jpg" for c in cameras] + [f"{stem}_vehicle_camera_basler_16mm.jpg"]
        clouds = [f"{stem}_vehicle_lidar_robosense.pcd", f"{stem}_s110_lidar_ouster_south.pcd"]
        for camera, name in zip(cameras, images):
            write_image(root / "train" / "images" / camera / name, 1200, 1920, seed + index)
        write_pcd(root / "train" / "point_clouds" / "vehicle_lidar_robosense" / clouds[0], compressible_points(40))
        label = {"openlabel": {
            "metadata": {"schema_version": "1.0.0"},
            "coordinate_systems": systems, "streams": streams,
            "frames": {str(index): {"objects": {}, "frame_properties": {
                "timestamp": timestamp, "image_file_names": images, "point_cloud_file_names": clouds,
                "transforms": {"vehicle_lidar_robosense_to_s110_lidar_ouster_south": {
                    "src": "vehicle_lidar_robosense", "dst": "s110_lidar_ouster_south",
                    "transform_src_to_dst": {"matrix4x4": vehicle_to_roadside.tolist()}}}}}}}}
        write_json(root / "train" / TUMTRAF_LABELS / f"{stem}_registered.json", label)
        frames.append((f"{stem}_registered", vehicle_to_roadside, timestamp))
    return {"cameras": calib, "frames": frames}
