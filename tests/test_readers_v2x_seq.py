"""V2X-Seq / DAIR-V2X cooperative reader on a small fixture with known world geometry."""

import json
import shutil

import numpy as np
import pytest

from mamv2xcalib_jax.readers import DataError, compose_vehicle_lidar_to_camera, load_frames, read_v2x_seq
from tests.fixtures_data import random_rigid, write_json, write_v2x_seq


@pytest.fixture
def dataset(tmp_path):
    return tmp_path, write_v2x_seq(tmp_path)


def _world_points(n=20, seed=3):
    return np.random.default_rng(seed).uniform(-30, 30, size=(n, 3))


def _apply(T, points):
    return points @ T[:3, :3].T + T[:3, 3]


def test_chain_matches_world_geometry(dataset):
    root, truth = dataset
    records = read_v2x_seq(root)
    assert [r.frame_id for r in records] == ["000020", "000021"]
    for record in records:
        t = truth[record.frame_id]
        world = _world_points()
        # Independent truth: the same world points seen by the vehicle LiDAR and by the roadside camera.
        in_vehicle = _apply(np.linalg.inv(t["W_vl"]), world)
        in_camera = _apply(t["il_ic"] @ np.linalg.inv(t["W_il"]), world)
        np.testing.assert_allclose(_apply(record.lidar_to_camera, in_vehicle), in_camera, atol=1e-9)
        assert record.lidar_to_camera_distance == pytest.approx(np.linalg.norm(record.lidar_to_camera[:3, 3]))
        np.testing.assert_array_equal(record.intrinsics, t["K"])
        np.testing.assert_array_equal(record.distortion, [0.1, 0, 0, 0, 0])
        assert record.image_size == (30, 40) and record.sequence_id == "0007"
        assert record.timestamp == pytest.approx(t["timestamp"], abs=1e-6)
        assert record.image_path == root / "infrastructure-side" / "image" / f"{int(record.frame_id) - 10:06d}.jpg"
        assert record.pointcloud_path.is_file() and record.lidar_to_camera.dtype == np.float64


def test_chain_equals_hand_product():
    rng = np.random.default_rng(0)
    il_w, il_ic, vl_nov, nov_w = (random_rigid(rng) for _ in range(4))
    delta = (0.7, -1.3)
    shifted = il_w + np.pad(np.array([[delta[0]], [delta[1]], [0.0]]), ((0, 1), (3, 0)))
    expected = il_ic @ np.linalg.inv(np.linalg.inv(vl_nov) @ np.linalg.inv(nov_w) @ shifted)
    got = compose_vehicle_lidar_to_camera(il_w, il_ic, vl_nov, nov_w, delta)
    np.testing.assert_allclose(got, expected, atol=1e-10)
    np.testing.assert_array_equal(got[3], [0, 0, 0, 1])


def test_system_error_offset_effect(dataset):
    root, truth = dataset
    with_offset = {r.frame_id: r for r in read_v2x_seq(root)}
    info_path = root / "cooperative" / "data_info.json"
    pairs = json.loads(info_path.read_text())
    for pair in pairs:
        pair["system_error_offset"] = {"delta_x": 0.0, "delta_y": 0.0}
    write_json(info_path, pairs)
    without = {r.frame_id: r for r in read_v2x_seq(root)}
    for frame, t in ((f, truth[f]) for f in ("000020", "000021")):
        points = _world_points()
        in_vehicle = _apply(np.linalg.inv(t["W_vl"]), points)
        difference = _apply(without[frame].lidar_to_camera, in_vehicle) - _apply(with_offset[frame].lidar_to_camera, in_vehicle)
        # Dropping the offset shifts every world point by (delta_x, delta_y, 0) before il -> camera.
        expected = (t["il_ic"][:3, :3] @ t["written_il_w"][:3, :3].T) @ np.array([*t["delta"], 0.0])
        np.testing.assert_allclose(difference, np.broadcast_to(expected, difference.shape), atol=1e-9)
        assert np.linalg.norm(expected) > 0.1


def test_split_and_dispatch(dataset):
    root, truth = dataset
    assert [r.frame_id for r in read_v2x_seq(root, "train")] == ["000020"]
    assert [r.frame_id for r in load_frames(root, "val")] == ["000021"]
    assert read_v2x_seq(root, "test") == []
    moved = root / "elsewhere.json"
    shutil.move(truth["split_file"], moved)
    with pytest.raises(DataError, match="no \\*split\\*.json"):
        read_v2x_seq(root, "train")
    assert [r.frame_id for r in read_v2x_seq(root, "val", split_file=moved)] == ["000021"]
    with pytest.raises(DataError, match="unknown split 'dev'"):
        read_v2x_seq(root, "dev", split_file=moved)


def test_paths_from_side_info_when_pair_lacks_them(dataset):
    root, _ = dataset
    info_path = root / "cooperative" / "data_info.json"
    pairs = json.loads(info_path.read_text())
    for pair in pairs:
        for key in ("infrastructure_image_path", "vehicle_pointcloud_path"):
            del pair[key]
    write_json(info_path, pairs)
    records = read_v2x_seq(root)
    assert records[0].image_path == root / "infrastructure-side" / "image" / "000010.jpg"
    assert records[1].pointcloud_path == root / "vehicle-side" / "velodyne" / "000021.pcd"


@pytest.mark.parametrize(
    "relative, match",
    [
        ("infrastructure-side/calib/virtuallidar_to_world/000011.json", r"not found.*virtuallidar_to_world/000011\.json.*frame 000021"),
        ("vehicle-side/calib/lidar_to_novatel/000020.json", r"not found.*lidar_to_novatel/000020\.json.*frame 000020"),
        ("vehicle-side/velodyne/000021.pcd", r"point cloud not found.*000021\.pcd.*frame 000021"),
        ("infrastructure-side/image/000010.jpg", r"image file not found.*000010\.jpg.*frame 000020"),
        ("vehicle-side/data_info.json", r"not found.*vehicle-side/data_info\.json"),
    ],
)
def test_missing_files(dataset, relative, match):
    root, _ = dataset
    (root / relative).unlink()
    with pytest.raises(DataError, match=match):
        read_v2x_seq(root)


@pytest.mark.parametrize(
    "relative, key, match",
    [
        ("vehicle-side/calib/lidar_to_novatel/000021.json", "transform", r"missing calibration key 'transform'.*000021\.json.*frame 000021"),
        ("infrastructure-side/calib/virtuallidar_to_camera/000010.json", "rotation", r"missing calibration key 'rotation'.*frame 000020"),
        ("infrastructure-side/calib/camera_intrinsic/000010.json", "cam_K", r"missing calibration key 'cam_K'.*camera_intrinsic/000010"),
    ],
)
def test_missing_calibration_key(dataset, relative, key, match):
    root, _ = dataset
    path = root / relative
    tree = json.loads(path.read_text())
    del tree[key]
    write_json(path, tree)
    with pytest.raises(DataError, match=match):
        read_v2x_seq(root)


def test_bad_values(dataset):
    root, _ = dataset
    path = root / "infrastructure-side/calib/virtuallidar_to_camera/000010.json"
    tree = json.loads(path.read_text())
    tree["rotation"][0][0] += 0.5
    write_json(path, tree)
    with pytest.raises(DataError, match=r"not a proper rotation.*frame 000020"):
        read_v2x_seq(root)


def test_size_mismatch_and_unknown_frame(dataset):
    root, _ = dataset
    path = root / "infrastructure-side/calib/camera_intrinsic/000011.json"
    tree = json.loads(path.read_text())
    tree["height"] = 1080
    write_json(path, tree)
    with pytest.raises(DataError, match=r"\(1080, 40\), the image is \(30, 40\).*frame 000021"):
        read_v2x_seq(root)
    info_path = root / "vehicle-side" / "data_info.json"
    write_json(info_path, json.loads(info_path.read_text())[:1])
    with pytest.raises(DataError, match=r"vehicle frame not in vehicle-side.*frame 000021"):
        read_v2x_seq(root)
