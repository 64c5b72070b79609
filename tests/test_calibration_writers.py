"""Results in the user's formats: every calibration format written back and read again with our
readers, the result file's conventions and numbers, the overlay picture."""

import json
import re
import shutil

import cv2
import numpy as np
import pytest

from mamv2xcalib_jax.calibration.writers import (
    CONVENTIONS,
    CameraResult,
    draw_overlays,
    write_camera_calibrations,
    write_corrected_calibration,
    write_result_file,
)
from mamv2xcalib_jax.readers import CalibrationSource, read_frame_folder, read_tumtraf, read_v2x_seq, write_pcd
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

SOUTH1, SOUTH2 = "s110_camera_basler_south1_8mm", "s110_camera_basler_south2_8mm"
NUMBER = re.compile(r"-?\d+(?:\.\d*)?(?:[eE][+-]?\d+)?")


def _text(values) -> str:
    return " ".join(map(repr, np.asarray(values, np.float64).reshape(-1).tolist()))


def _rotation(axis, degrees) -> np.ndarray:
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    return cv2.Rodrigues(axis * np.deg2rad(degrees))[0]


def _correction(degrees=2.5, translation=(0.01, -0.02, 0.03)) -> np.ndarray:
    D = np.eye(4)
    D[:3, :3] = _rotation([0.3, -1.0, 0.5], degrees)
    D[:3, 3] = translation
    return D


def _frame(folder, stem, size=(6, 8)):
    write_bin(folder / f"{stem}.bin", compressible_points(5))
    write_image(folder / f"{stem}.png", *size)


def _opencalib_txt(root):
    _frame(root / "cam", "calib")
    T = random_rigid(np.random.default_rng(1))
    (root / "cam" / "calib.txt").write_text(
        f"# vendor export\nK: 2152.8 0 971.3 0 2155.5 605.9 0 0 1\nD: -0.1192 0.162 0.00073985 0.0014\nT:  {_text(T[:3])}\n")
    return read_frame_folder, "cam/calib"


def _kitti(root):
    rng = np.random.default_rng(2)
    K = np.array([[721.5, 0, 609.6], [0, 721.5, 172.9], [0, 0, 1]])
    P2 = np.hstack([K, K @ np.array([[0.06], [-0.0003], [0.003]])])
    write_bin(root / "velodyne" / "000007.bin", compressible_points(5))
    write_image(root / "image_2" / "000007.png", 6, 8)
    (root / "calib").mkdir()
    (root / "calib" / "000007.txt").write_text("".join(
        f"{k}: {_text(v)}\n" for k, v in [("P0", P2), ("P2", P2), ("R0_rect", random_rigid(rng)[:3, :3]),
                                          ("Tr_velo_to_cam", random_rigid(rng)[:3]), ("Tr_imu_to_velo", random_rigid(rng)[:3])]))
    return read_frame_folder, "velodyne/000007"


def _opencalib_json(root):
    _frame(root, "0")
    K = np.array([[2109.75, 0, 949.828], [0, 2071.72, 576.237], [0, 0, 1]])
    matrix = {"rows": 4, "cols": 4, "type": 6, "continuous": True}
    (root / "center_camera-intrinsic.json").write_text(json.dumps({"center_camera-intrinsic": {
        "sensor_name": "center_camera", "param": {"img_dist_w": 1920, "cam_K": {**matrix, "data": K.tolist()},
                                                 "cam_dist": {"data": [[-0.108, 0.138, -0.0037, -0.0048]]}}}}, indent=4))
    (root / "lidar-to-center_camera-extrinsic.json").write_text(json.dumps({"lidar-to-center_camera-extrinsic": {
        "sensor_name": "top_center_lidar", "target_sensor_name": "center_camera", "device_type": "relational",
        "param": {"time_lag": 0, "sensor_calib": {**matrix, "data": random_rigid(np.random.default_rng(3)).tolist()}}}},
        indent=4))
    return read_frame_folder, "0"


def _ours_json(root):
    _frame(root / "site", "000001")
    write_json(root / "site" / "000001.json", {"note": "site 3, pole 2", "K": [[5.0, 0, 4], [0, 5.0, 3], [0, 0, 1]],
                                               "lidar_to_camera": random_rigid(np.random.default_rng(4))[:3].reshape(-1).tolist(),
                                               "distortion": [0.01, 0, 0, 0]})
    return read_frame_folder, "site/000001"


def _v2x_seq(root):
    write_v2x_seq(root)
    return read_v2x_seq, "000021"


def _tumtraf(root):
    truth = write_tumtraf(root, with_streams=(SOUTH1,))
    return (lambda r: read_tumtraf(r, cameras=(SOUTH1, SOUTH2))), f"train/{truth['frames'][1][0]}/{SOUTH1}"


def _tumtraf_devkit(root):
    truth = write_tumtraf(root, with_streams=(SOUTH1,))
    return (lambda r: read_tumtraf(r, cameras=(SOUTH1, SOUTH2))), f"train/{truth['frames'][0][0]}/{SOUTH2}"


BUILDERS = {"opencalib_txt": _opencalib_txt, "kitti": _kitti, "opencalib_json": _opencalib_json,
            "ours_json": _ours_json, "v2x_seq": _v2x_seq, "tumtraf": _tumtraf, "tumtraf_devkit": _tumtraf_devkit}


def _changed_numbers(original: str, written: str) -> int:
    """How many numbers differ; asserts that everything but the numbers is byte-for-byte the same."""
    assert NUMBER.sub("#", original) == NUMBER.sub("#", written)
    return sum(a != b for a, b in zip(NUMBER.findall(original), NUMBER.findall(written)))


def _read_back(read, root, record, written, tmp_path):
    """The frame as the reader sees it once ``written`` replaces its calibration file in a copy of ROOT."""
    after = tmp_path / "after"
    shutil.copytree(root, after, symlinks=True)
    shutil.copyfile(written, after / record.calibration_source.path.relative_to(root))
    return {r.frame_id: r for r in read(after)}[record.frame_id]


@pytest.mark.parametrize("kind", sorted(BUILDERS))
def test_every_format_round_trips_through_our_reader(kind, tmp_path):
    root = tmp_path / "data"
    read, frame = BUILDERS[kind](root)
    record = {r.frame_id: r for r in read(root)}[frame]
    assert record.calibration_source.format == kind
    corrected = _correction() @ record.lidar_to_camera
    written = write_corrected_calibration(record, corrected, tmp_path / "out")
    assert written == tmp_path / "out" / record.calibration_source.path.name
    again = _read_back(read, root, record, written, tmp_path)
    np.testing.assert_allclose(again.lidar_to_camera, corrected, rtol=0, atol=1e-9)
    np.testing.assert_allclose(again.intrinsics, record.intrinsics, rtol=1e-12, atol=1e-9)
    np.testing.assert_array_equal(again.distortion, record.distortion)
    # Only the camera's extrinsic changed: its 12 numbers (the last row stays 0 0 0 1).
    assert _changed_numbers(record.calibration_source.path.read_text(), written.read_text()) == 12


@requires_real_data
def test_real_opencalib_files_round_trip(tmp_path):
    """The three real calibrations (text and JSON pair), read back over the real images and clouds."""
    root = OPENCALIB.parent
    for record in read_frame_folder(root):
        folder = tmp_path / record.camera_name
        folder.mkdir(parents=True)
        for item in record.calibration_source.path.parent.iterdir():
            (folder / item.name).symlink_to(item.resolve())
        corrected = _correction(-1.2) @ record.lidar_to_camera
        written = write_corrected_calibration(record, corrected, tmp_path / "out" / record.camera_name)
        (folder / written.name).unlink()
        shutil.copyfile(written, folder / written.name)
        (again,) = read_frame_folder(folder)
        np.testing.assert_allclose(again.lidar_to_camera, corrected, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(again.intrinsics, record.intrinsics)
        np.testing.assert_array_equal(again.distortion, record.distortion)
        assert _changed_numbers(record.calibration_source.path.read_text(), written.read_text()) == 12


def test_bare_sources_and_bad_input(tmp_path):
    root = tmp_path / "data"
    _opencalib_txt(root)
    (record,) = read_frame_folder(root)
    corrected = _correction() @ record.lidar_to_camera
    from_source = write_corrected_calibration(record.calibration_source, corrected, tmp_path / "a")
    from_record = write_corrected_calibration(record, corrected, tmp_path / "b")
    assert from_source.read_text() == from_record.read_text()
    with pytest.raises(ValueError, match="refusing to overwrite"):
        write_corrected_calibration(record, corrected, root / "cam")
    with pytest.raises(ValueError, match="must be a finite 4x4"):
        write_corrected_calibration(record, corrected[:3], tmp_path / "c")
    with pytest.raises(ValueError, match="not a rigid transform"):
        write_corrected_calibration(record, 2 * corrected, tmp_path / "c")
    write_v2x_seq(tmp_path / "v2x")
    v2x = read_v2x_seq(tmp_path / "v2x")[0]
    with pytest.raises(ValueError, match="pass the FrameRecord"):
        write_corrected_calibration(v2x.calibration_source, v2x.lidar_to_camera, tmp_path / "c")
    _opencalib_txt(tmp_path / "other")
    with pytest.raises(ValueError, match="same name would overwrite each other"):
        write_camera_calibrations([record, *read_frame_folder(tmp_path / "other")], np.eye(3), tmp_path / "c")
    (root / "cam" / "calib.txt").write_text("K: 1 0 0 0 1 0 0 0 1\nT: 1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1 5\n")
    with pytest.raises(ValueError, match="T: line .* holds 17 numbers"):
        write_corrected_calibration(CalibrationSource(root / "cam" / "calib.txt", "opencalib_txt"), corrected, tmp_path / "c")


def test_one_camera_correction_goes_into_every_file_of_the_camera(tmp_path):
    root = tmp_path / "data"
    rng = np.random.default_rng(5)
    K = [[5.0, 0, 4], [0, 5.0, 3], [0, 0, 1]]
    for stem in ("000001", "000002"):
        _frame(root, stem)
        write_json(root / f"{stem}.json", {"K": K, "lidar_to_camera": random_rigid(rng).tolist()})
    records = read_frame_folder(root)
    assert {r.camera_name for r in records} == {"."}
    C = _rotation([1.0, 0.2, 0.0], 0.7)
    written = write_camera_calibrations(records, C, tmp_path / "out")
    assert [p.name for p in written] == ["000001.json", "000002.json"]
    for path in written:
        shutil.copyfile(path, root / path.name)
    for before, after in zip(records, read_frame_folder(root)):
        np.testing.assert_allclose(after.lidar_to_camera[:3, :3], C @ before.lidar_to_camera[:3, :3], atol=1e-12)
        np.testing.assert_allclose(after.lidar_to_camera[:3, 3], C @ before.lidar_to_camera[:3, 3], atol=1e-12)
    # TUMTraf: each frame's label file gets the camera's pose corrected, the other camera's pose kept.
    write_tumtraf(tmp_path / "tum", with_streams=(SOUTH1, SOUTH2))
    south1 = [r for r in read_tumtraf(tmp_path / "tum", cameras=(SOUTH1, SOUTH2)) if r.camera_name == SOUTH1]
    labels = write_camera_calibrations(south1, C, tmp_path / "tum_out")
    assert len(labels) == 2
    for path in labels:
        original = next(r.calibration_source.path for r in south1 if r.calibration_source.path.name == path.name)
        before, after = (json.loads(p.read_text())["openlabel"]["coordinate_systems"] for p in (original, path))
        assert before[SOUTH2] == after[SOUTH2] and before[SOUTH1] != after[SOUTH1]


def _rx(a):
    return np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])


def _ry(a):
    return np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])


def _rz(a):
    return np.array([[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]])


def test_result_file_states_the_conventions_and_the_correction(tmp_path):
    nominal = random_rigid(np.random.default_rng(6))
    axis = np.array([0.2, -0.9, 0.4]) / np.linalg.norm([0.2, -0.9, 0.4])
    C = _rotation(axis, 1.7)
    corrected = np.eye(4)
    corrected[:3, :3], corrected[:3, 3] = C @ nominal[:3, :3], C @ nominal[:3, 3]
    confidence = {"verdict": "ok", "spread_deg": np.float32(0.25), "halves_deg": [0.1, 0.2], "frames": np.int64(7)}
    path = write_result_file(tmp_path / "r" / "result.json", {
        "cam_a": CameraResult(nominal, corrected, confidence, [tmp_path / "calib.txt"]),
        "cam_b": CameraResult(nominal, nominal)})
    result = json.loads(path.read_text())
    assert result["conventions"] == json.loads(json.dumps(CONVENTIONS))
    for phrase in ("p_cam = R p_lidar + t", "(w, x, y, z)", "Rx(roll) Ry(pitch) Rz(yaw)", "R' = C R", "t' = C t"):
        assert phrase in json.dumps(result["conventions"])
    a = result["cameras"]["cam_a"]
    np.testing.assert_array_equal(a["nominal_lidar_to_camera"], nominal)
    np.testing.assert_array_equal(a["corrected_lidar_to_camera"], corrected)
    correction = a["correction"]
    np.testing.assert_allclose(correction["matrix"], C, atol=1e-12)
    np.testing.assert_allclose(correction["translation_m"], 0, atol=1e-12)
    half = np.deg2rad(1.7) / 2
    np.testing.assert_allclose(correction["quaternion_wxyz"], [np.cos(half), *(np.sin(half) * axis)], atol=1e-12)
    np.testing.assert_allclose(correction["angle_deg"], 1.7, atol=1e-10)
    np.testing.assert_allclose(correction["axis"], axis, atol=1e-10)
    np.testing.assert_allclose(correction["rotation_vector_deg"], 1.7 * axis, atol=1e-10)
    roll, pitch, yaw = np.deg2rad(correction["roll_pitch_yaw_deg"])
    np.testing.assert_allclose(_rx(roll) @ _ry(pitch) @ _rz(yaw), C, atol=1e-12)
    assert a["confidence"] == {"verdict": "ok", "spread_deg": 0.25, "halves_deg": [0.1, 0.2], "frames": 7}
    assert a["written_files"] == [str(tmp_path / "calib.txt")]
    b = result["cameras"]["cam_b"]["correction"]
    assert b["angle_deg"] < 1e-12 and b["axis"] is None and b["rotation_vector_deg"] == [0.0, 0.0, 0.0]
    np.testing.assert_allclose(b["quaternion_wxyz"], [1, 0, 0, 0], atol=1e-15)


def test_overlay_picture_has_the_expected_size_and_shows_both_projections(tmp_path):
    height, width = 60, 80
    K = np.array([[40.0, 0, 40], [0, 40.0, 30], [0, 0, 1]])
    rng = np.random.default_rng(7)
    grey = np.full((height, width, 3), 128, np.uint8)
    cv2.imwrite(str(tmp_path / "f.png"), grey)
    points = np.column_stack([rng.uniform(-5, 5, 300), rng.uniform(-3, 3, 300), rng.uniform(5, 40, 300),
                              np.zeros(300)]).astype(np.float32)
    write_pcd(tmp_path / "f.pcd", points)
    write_json(tmp_path / "f.json", {"K": K.tolist(), "lidar_to_camera": np.eye(4).tolist(), "distortion": [0.05, 0, 0, 0]})
    (record,) = read_frame_folder(tmp_path)
    corrected = _correction(8.0, (0, 0, 0)) @ record.lidar_to_camera
    out = draw_overlays(record, record.lidar_to_camera, corrected, tmp_path / "pictures" / "f.png", width=160)
    picture = cv2.imread(str(out))
    assert picture.shape == (2 * 120, 160, 3)
    top, bottom = picture[:120], picture[120:]
    coloured = [np.any(np.abs(view.astype(int) - 128) > 40, axis=2) for view in (top, bottom)]
    assert all(mask.sum() > 200 for mask in coloured)  # the points are drawn in both views
    assert (coloured[0] != coloured[1]).sum() > 200  # at different places


@requires_real_data
def test_overlay_of_a_real_frame(tmp_path):
    record = read_frame_folder(OPENCALIB.parent)[0]
    out = draw_overlays(record, record.lidar_to_camera, _correction(1.0, (0, 0, 0)) @ record.lidar_to_camera,
                        tmp_path / "real.jpg", width=640)
    assert cv2.imread(str(out)).shape == (2 * 400, 640, 3)
