"""Cameras are told apart by their calibration source, and every record names that source."""

import numpy as np

from mamv2xcalib_jax.readers import read_frame_folder, read_tumtraf, read_v2x_seq
from tests.fixtures_data import (
    OPENCALIB,
    compressible_points,
    random_rigid,
    requires_real_data,
    write_bin,
    write_image,
    write_json,
    write_tumtraf,
    write_v2x_seq,
)


def _text(values: np.ndarray) -> str:
    return " ".join(map(repr, np.asarray(values, np.float64).reshape(-1).tolist()))


def _frame(folder, stem):
    write_bin(folder / f"{stem}.bin", compressible_points(5))
    write_image(folder / f"{stem}.png", 6, 8)


@requires_real_data
def test_real_frames_are_three_cameras_named_by_their_folders():
    records = read_frame_folder(OPENCALIB.parent)
    named = {r.camera_name: r for r in records}
    assert sorted(named) == ["lidar2camera/auto_calib_v2.0/data/ours/1", "lidar2camera/auto_calib_v2.0/data/ours/2",
                             "lidar2camera/manual_calib/data"]
    assert len(records) == 3
    for name, record in named.items():
        assert record.calibration_source.path.is_file()
        assert record.calibration_source.path.parent == (OPENCALIB.parent / name)
    assert named["lidar2camera/auto_calib_v2.0/data/ours/1"].calibration_source.format == "opencalib_txt"
    manual = named["lidar2camera/manual_calib/data"].calibration_source
    assert manual.format == "opencalib_json" and manual.path.name.endswith("-extrinsic.json")


def test_constructed_folders_one_camera_per_calibration_source(tmp_path):
    rng = np.random.default_rng(0)
    K1 = np.array([[5.0, 0, 4], [0, 5.0, 3], [0, 0, 1]])
    K2 = K1 * np.array([[2.0], [2.0], [1.0]])
    T = random_rigid(rng)
    # a folder-wide calib.txt: both frames are one camera
    for stem in ("a", "b"):
        _frame(tmp_path / "site" / "cam_a", stem)
    (tmp_path / "site" / "cam_a" / "calib.txt").write_text(f"K: {_text(K1)}\nT: {_text(T[:3])}\n")
    # the OpenCalib JSON pair
    _frame(tmp_path / "cam_b", "0")
    write_json(tmp_path / "cam_b" / "cam-intrinsic.json", {"cam": {"param": {"cam_K": {"data": K1.tolist()}}}})
    write_json(tmp_path / "cam_b" / "lidar-to-cam-extrinsic.json", {"x": {"param": {"sensor_calib": {"data": T.tolist()}}}})
    # per-frame JSONs: same K -> one camera; the frame with another K -> a second camera
    for stem, K in (("000001", K1), ("000002", K2), ("000003", K1)):
        _frame(tmp_path / "cam_c", stem)
        write_json(tmp_path / "cam_c" / f"{stem}.json", {"K": K.tolist(), "lidar_to_camera": random_rigid(rng).tolist()})
    # KITTI: per-frame files in a sibling calib/ -> the folder above it
    write_bin(tmp_path / "kitti" / "velodyne" / "000007.bin", compressible_points(5))
    write_image(tmp_path / "kitti" / "image_2" / "000007.png", 6, 8)
    P2 = np.hstack([K1, np.zeros((3, 1))])
    (tmp_path / "kitti" / "calib").mkdir()
    (tmp_path / "kitti" / "calib" / "000007.txt").write_text(
        f"P2: {_text(P2)}\nR0_rect: {_text(np.eye(3))}\nTr_velo_to_cam: {_text(T[:3])}\n")
    # a calibration in ROOT itself
    _frame(tmp_path, "top")
    (tmp_path / "calib.json").write_text('{"K": %s, "lidar_to_camera": %s}' % (K1.tolist(), T.tolist()))

    records = {r.frame_id: r for r in read_frame_folder(tmp_path)}
    cameras = {frame: r.camera_name for frame, r in records.items()}
    assert cameras == {
        "site/cam_a/a": "site/cam_a", "site/cam_a/b": "site/cam_a", "cam_b/0": "cam_b",
        "cam_c/000001": "cam_c#1", "cam_c/000002": "cam_c#2", "cam_c/000003": "cam_c#1",
        "kitti/velodyne/000007": "kitti", "top": ".",
    }
    formats = {frame: (r.calibration_source.path.relative_to(tmp_path).as_posix(), r.calibration_source.format)
               for frame, r in records.items()}
    assert formats == {
        "site/cam_a/a": ("site/cam_a/calib.txt", "opencalib_txt"), "site/cam_a/b": ("site/cam_a/calib.txt", "opencalib_txt"),
        "cam_b/0": ("cam_b/lidar-to-cam-extrinsic.json", "opencalib_json"),
        "cam_c/000001": ("cam_c/000001.json", "ours_json"), "cam_c/000002": ("cam_c/000002.json", "ours_json"),
        "cam_c/000003": ("cam_c/000003.json", "ours_json"),
        "kitti/velodyne/000007": ("kitti/calib/000007.txt", "kitti"), "top": ("calib.json", "ours_json"),
    }
    # a split reads ROOT/<split> but still names cameras relative to ROOT
    _frame(tmp_path / "val", "x")
    (tmp_path / "val" / "calib.txt").write_text(f"K: {_text(K1)}\nT: {_text(T[:3])}\n")
    assert [r.camera_name for r in read_frame_folder(tmp_path, "val")] == ["val"]


def test_v2x_seq_and_tumtraf_keep_their_camera_names_and_name_the_camera_file(tmp_path):
    write_v2x_seq(tmp_path / "v2x")
    for record in read_v2x_seq(tmp_path / "v2x"):
        assert record.camera_name == "infrastructure_camera"
        source = record.calibration_source
        assert source.format == "v2x_seq" and source.path.parent.name == "virtuallidar_to_camera" and source.path.is_file()
    truth = write_tumtraf(tmp_path / "tum", with_streams=("s110_camera_basler_south1_8mm",))
    records = read_tumtraf(tmp_path / "tum", cameras=tuple(truth["cameras"]))
    sources = {(r.camera_name, r.calibration_source.format, r.calibration_source.path.name) for r in records}
    stems = [stem for stem, _, _ in truth["frames"]]
    assert sources == ({("s110_camera_basler_south1_8mm", "tumtraf", f"{stem}.json") for stem in stems}
                       | {("s110_camera_basler_south2_8mm", "tumtraf_devkit", "s110_camera_basler_south2_8mm.json")})
