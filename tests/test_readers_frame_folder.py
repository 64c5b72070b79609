"""Generic single-frame folder reader: the real OpenCalib frames, KITTI and stem layouts, bad input."""

import json

import numpy as np
import pytest

from mamv2xcalib_jax.readers import DataError, detect_layout, load_frames, read_frame_folder, read_point_cloud
from tests.fixtures_data import OPENCALIB, compressible_points, random_rigid, requires_real_data, write_bin, write_image, write_json

# From ../shared/data/real/README.md: points inside the image with the reference calibration.
REAL_IN_IMAGE = {
    "lidar2camera/auto_calib_v2.0/data/ours/1/calib": 12437,
    "lidar2camera/auto_calib_v2.0/data/ours/2/calib": 10863,
    "lidar2camera/manual_calib/data/0": 9748,
}


@requires_real_data
def test_real_opencalib_frames_project_into_image():
    root = OPENCALIB.parent
    assert detect_layout(root) == "frame_folder"
    records = load_frames(root)
    assert {r.frame_id: r for r in records}.keys() == REAL_IN_IMAGE.keys()
    for record in records:
        assert record.image_size == (1200, 1920)  # the manual intrinsic JSON's 1920x1080 is not used
        points = read_point_cloud(record.pointcloud_path).astype(np.float64)
        camera = points[:, :3] @ record.lidar_to_camera[:3, :3].T + record.lidar_to_camera[:3, 3]
        K, (height, width) = record.intrinsics, record.image_size
        z = camera[:, 2]
        front = z > 0
        u = K[0, 0] * camera[front, 0] / z[front] + K[0, 2]
        v = K[1, 1] * camera[front, 1] / z[front] + K[1, 2]
        inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
        assert int(inside.sum()) == REAL_IN_IMAGE[record.frame_id]
        depth = z[front][inside]
        assert 6.0 < depth.min() < 7.0 and 120.0 < depth.max() < 130.0
        assert record.distortion.shape == (4,) and np.abs(record.distortion).max() < 0.2
        assert 0.3 < record.lidar_to_camera_distance < 0.7


@requires_real_data
def test_real_calibration_values():
    records = {r.frame_id: r for r in read_frame_folder(OPENCALIB)}
    auto = records["auto_calib_v2.0/data/ours/1/calib"]
    np.testing.assert_array_equal(auto.intrinsics, [[2152.8, 0, 971.3], [0, 2155.5, 605.9], [0, 0, 1]])
    np.testing.assert_array_equal(auto.lidar_to_camera[:, 3], [-0.0323222, -0.396685, -0.0869361, 1.0])
    manual = records["manual_calib/data/0"]
    np.testing.assert_array_equal(manual.intrinsics[0], [2109.75, 0, 949.828])
    np.testing.assert_array_equal(manual.lidar_to_camera[2], [0.99985, 0.0125045, 0.0120187, -0.574468])


def _write_stem_frame(folder, stem, T, K, calib="json"):
    write_bin(folder / f"{stem}.bin", compressible_points(30))
    write_image(folder / f"{stem}.png", 12, 16)
    if calib == "json":
        write_json(folder / f"{stem}.json", {"K": K.tolist(), "lidar_to_camera": T[:3].reshape(-1).tolist(), "distortion": [0.01, 0, 0, 0]})
    else:
        (folder / f"{stem}.txt").write_text(
            f"K: {' '.join(map(str, K.reshape(-1)))}\nT: {' '.join(map(str, T[:3].reshape(-1)))}\n")


def test_stem_layout_json_and_txt(tmp_path):
    rng = np.random.default_rng(1)
    K = np.array([[10.0, 0, 8], [0, 11.0, 6], [0, 0, 1]])
    transforms = {stem: random_rigid(rng) for stem in ("000003", "000004", "000006")}
    for stem, T in transforms.items():
        _write_stem_frame(tmp_path / "drive", stem, T, K, calib="json" if stem != "000004" else "txt")
    records = read_frame_folder(tmp_path)
    assert [r.frame_id for r in records] == ["drive/000003", "drive/000004", "drive/000006"]
    for record in records:
        np.testing.assert_allclose(record.lidar_to_camera, transforms[record.frame_id[-6:]], atol=1e-12)
        np.testing.assert_array_equal(record.intrinsics, K)
        assert record.sequence_id == "drive" and record.image_size == (12, 16)
    assert [r.timestamp for r in records] == [3.0, 4.0, 6.0]
    assert records[1].distortion is None and records[0].distortion.tolist() == [0.01, 0, 0, 0]


def test_kitti_layout(tmp_path):
    rng = np.random.default_rng(2)
    K = np.array([[721.5, 0, 609.6], [0, 721.5, 172.9], [0, 0, 1]])
    P2 = np.hstack([K, K @ np.array([[0.06], [-0.0003], [0.003]])])
    R0 = random_rigid(rng, 0.0)[:3, :3]
    Tr = random_rigid(rng)[:3]
    points = compressible_points(25)
    write_bin(tmp_path / "velodyne" / "000007.bin", points)
    write_image(tmp_path / "image_2" / "000007.png", 20, 30)
    (tmp_path / "calib").mkdir()
    (tmp_path / "calib" / "000007.txt").write_text(
        "".join(f"{k}: {' '.join(map(str, v.reshape(-1)))}\n" for k, v in
                [("P0", P2), ("P2", P2), ("R0_rect", R0), ("Tr_velo_to_cam", Tr), ("Tr_imu_to_velo", Tr)]))
    (record,) = read_frame_folder(tmp_path)
    assert record.sequence_id == "." and record.image_path.parent.name == "image_2"
    # KITTI's own projection: P2 R0_rect Tr_velo_to_cam x, against K lidar_to_camera x.
    homogeneous = np.hstack([points[:, :3].astype(np.float64), np.ones((25, 1))])
    kitti = (P2 @ np.vstack([np.hstack([R0, np.zeros((3, 1))]), [0, 0, 0, 1]]) @ np.vstack([Tr, [0, 0, 0, 1]]) @ homogeneous.T).T
    ours = (record.intrinsics @ (record.lidar_to_camera @ homogeneous.T)[:3]).T
    np.testing.assert_allclose(ours[:, :2] / ours[:, 2:], kitti[:, :2] / kitti[:, 2:], rtol=1e-9)


def test_shared_folder_calibration_and_splits(tmp_path):
    T = random_rigid(np.random.default_rng(3))
    K = np.array([[5.0, 0, 4], [0, 5.0, 3], [0, 0, 1]])
    for split in ("train", "val"):
        for stem in ("a", "b"):
            write_bin(tmp_path / split / f"{stem}.bin", compressible_points(5))
            write_image(tmp_path / split / f"{stem}.jpg", 6, 8)
        (tmp_path / split / "calib.txt").write_text(
            f"K: {' '.join(map(str, K.reshape(-1)))}\nD: 0.1 0.2 0 0 0\nT: {' '.join(map(str, T.reshape(-1)))}\n")
    assert [r.frame_id for r in load_frames(tmp_path, "val")] == ["val/a", "val/b"]
    assert len(load_frames(tmp_path)) == 4
    assert all(r.timestamp == 0.0 for r in load_frames(tmp_path))
    with pytest.raises(DataError, match="no folder for split 'test'"):
        load_frames(tmp_path, "test")


def test_bad_input(tmp_path):
    K = np.eye(3)
    T = np.eye(4)
    _write_stem_frame(tmp_path, "f", T, K)
    (tmp_path / "f.png").unlink()
    with pytest.raises(DataError, match=r"no image f\.jpg.*f\.bin.*frame f"):
        read_frame_folder(tmp_path)
    write_image(tmp_path / "f.png", 12, 16)
    (tmp_path / "f.json").unlink()
    with pytest.raises(DataError, match=r"no calibration found.*frame f"):
        read_frame_folder(tmp_path)
    write_json(tmp_path / "f.json", {"K": K.tolist()})
    with pytest.raises(DataError, match=r"missing calibration key 'lidar_to_camera'.*f\.json.*frame f"):
        read_frame_folder(tmp_path)
    (tmp_path / "f.json").unlink()
    (tmp_path / "f.txt").write_text("K: 1 0 0 0 1 0 0 0 1\nD: 0 0 0 0\n")
    with pytest.raises(DataError, match=r"missing calibration key 'T'.*f\.txt.*frame f"):
        read_frame_folder(tmp_path)
    (tmp_path / "f.txt").write_text("K: 1 0 0 0 1 0 0 0\nT: 1 0 0 0 0 1 0 0 0 0 1 0\n")
    with pytest.raises(DataError, match=r"'K' has 8 values.*f\.txt"):
        read_frame_folder(tmp_path)
    (tmp_path / "f.txt").write_text("K 1 0 0 0 1 0 0 0 1\n")
    with pytest.raises(DataError, match=r"line 1 is not 'KEY: values'"):
        read_frame_folder(tmp_path)


def test_opencalib_json_pair_missing_key(tmp_path):
    write_bin(tmp_path / "0.bin", compressible_points(5))
    write_image(tmp_path / "0.png", 4, 4)
    write_json(tmp_path / "cam-intrinsic.json", {"cam": {"param": {"cam_K": {"data": np.eye(3).tolist()}}}})
    write_json(tmp_path / "lidar-to-cam-extrinsic.json", {"x": {"param": {"sensor_calib": {}}}})
    with pytest.raises(DataError, match=r"missing calibration key 'param.sensor_calib.data'.*extrinsic\.json.*frame 0"):
        read_frame_folder(tmp_path)
    write_json(tmp_path / "lidar-to-cam-extrinsic.json", {"x": {"param": {"sensor_calib": {"data": np.eye(4).tolist()}}}})
    (record,) = read_frame_folder(tmp_path)
    assert record.distortion is None and record.image_size == (4, 4)
    (tmp_path / "cam-intrinsic.json").write_text(json.dumps({"a": 1, "b": 2}))
    with pytest.raises(DataError, match=r"one top-level object.*intrinsic\.json"):
        read_frame_folder(tmp_path)
    (tmp_path / "0.json").write_text("{not json")  # a per-frame calibration takes precedence
    with pytest.raises(DataError, match=r"invalid JSON.*0\.json.*frame 0"):
        read_frame_folder(tmp_path)


def test_empty_folder(tmp_path):
    with pytest.raises(DataError, match="no point cloud"):
        read_frame_folder(tmp_path)
    with pytest.raises(DataError, match="dataset folder not found"):
        load_frames(tmp_path / "absent")
