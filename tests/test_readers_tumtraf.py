"""TUMTraf-V2X reader on a small OpenLABEL fixture (two frames, two cameras, 1920x1200 images)."""

import json

import numpy as np
import pytest

from mamv2xcalib_jax.readers import (
    TUMTRAF_RANGE,
    DataError,
    detect_layout,
    filter_range,
    load_frames,
    read_tumtraf,
)
from tests.fixtures_data import TUMTRAF_LABELS, write_image, write_json, write_tumtraf

CAMERAS = ("s110_camera_basler_south1_8mm", "s110_camera_basler_south2_8mm")


def test_records_per_frame_and_camera(tmp_path):
    truth = write_tumtraf(tmp_path)
    assert detect_layout(tmp_path) == "tumtraf"
    records = read_tumtraf(tmp_path, "train", cameras=CAMERAS)
    assert len(records) == 4
    assert [r.frame_id for r in records[:2]] == [f"train/{truth['frames'][0][0]}/{c}" for c in CAMERAS]
    rng = np.random.default_rng(5)
    vehicle_points = rng.uniform(-20, 20, size=(10, 3))
    for record, (stem, vehicle_to_roadside, timestamp) in zip(records, [f for f in truth["frames"] for _ in CAMERAS]):
        K, roadside_to_camera = truth["cameras"][record.camera_name]
        # Vehicle points -> roadside LiDAR -> camera, step by step.
        in_roadside = vehicle_points @ vehicle_to_roadside[:3, :3].T + vehicle_to_roadside[:3, 3]
        expected = in_roadside @ roadside_to_camera[:3, :3].T + roadside_to_camera[:3, 3]
        got = vehicle_points @ record.lidar_to_camera[:3, :3].T + record.lidar_to_camera[:3, 3]
        np.testing.assert_allclose(got, expected, atol=1e-9)
        np.testing.assert_array_equal(record.intrinsics, K)
        assert record.image_size == (1200, 1920)  # kept as stored, no crop to 1080
        assert record.sequence_id == f"train/{record.camera_name}"
        assert record.timestamp == pytest.approx(timestamp)
        assert record.image_path.name == f"{stem.removesuffix('_registered')}_{record.camera_name}.jpg"
        assert record.pointcloud_path.parent.name == "vehicle_lidar_robosense"
        np.testing.assert_allclose(record.distortion, [-0.17, 0.12, 0.0, 0.0, -0.03])


def test_load_frames_dispatch_uses_default_cameras(tmp_path):
    write_tumtraf(tmp_path)
    # The default camera list includes the north camera, absent from this fixture: a clear error.
    with pytest.raises(DataError, match=r"no calibration for s110_camera_basler_north_8mm"):
        load_frames(tmp_path, "train")


def test_devkit_calibration_fallback(tmp_path):
    truth = write_tumtraf(tmp_path, with_streams=(CAMERAS[0],))
    records = read_tumtraf(tmp_path, cameras=CAMERAS)
    south2 = [r for r in records if r.camera_name == CAMERAS[1]]
    K, roadside_to_camera = truth["cameras"][CAMERAS[1]]
    _, vehicle_to_roadside, _ = truth["frames"][0]
    np.testing.assert_allclose(south2[0].intrinsics, K, atol=1e-6)
    np.testing.assert_allclose(south2[0].lidar_to_camera, roadside_to_camera @ vehicle_to_roadside, atol=1e-6)
    assert south2[0].distortion is None and south2[0].image_size == (1200, 1920)


def _edit_label(root, edit):
    label = sorted((root / "train" / TUMTRAF_LABELS).glob("*.json"))[0]
    tree = json.loads(label.read_text())
    edit(tree["openlabel"])
    write_json(label, tree)
    return label


def _frame_properties(openlabel):
    return next(iter(openlabel["frames"].values()))["frame_properties"]


@pytest.mark.parametrize(
    "edit, match",
    [
        (lambda d: _frame_properties(d)["transforms"].clear(),
         r"missing calibration key 'frame_properties.transforms.vehicle_lidar_robosense_to_s110_lidar_ouster_south'"),
        (lambda d: d["streams"][CAMERAS[0]]["stream_properties"]["intrinsics_pinhole"].pop("camera_matrix_3x4"),
         r"missing calibration key 'streams.s110_camera_basler_south1_8mm.+camera_matrix_3x4'"),
        (lambda d: d["coordinate_systems"][CAMERAS[1]].pop("pose_wrt_parent"),
         r"missing calibration key 'coordinate_systems.s110_camera_basler_south2_8mm.pose_wrt_parent'"),
        (lambda d: d["coordinate_systems"][CAMERAS[1]].update(parent="s110_base"), r"parent is 's110_base'"),
        (lambda d: _frame_properties(d)["image_file_names"].pop(0), r"image_file_names lists 0 files of s110_camera_basler_south1"),
        (lambda d: d["streams"][CAMERAS[0]]["stream_properties"]["intrinsics_pinhole"].update(height_px=1080),
         r"image is \(1200, 1920\).*says \(1080, 1920\)"),
    ],
)
def test_bad_label(tmp_path, edit, match):
    write_tumtraf(tmp_path)
    label = _edit_label(tmp_path, edit)
    with pytest.raises(DataError, match=match) as error:
        read_tumtraf(tmp_path, cameras=CAMERAS)
    assert "frame train/" in str(error.value) and (label.name in str(error.value) or ".jpg" in str(error.value))


def test_missing_files(tmp_path):
    truth = write_tumtraf(tmp_path)
    stem = truth["frames"][1][0].removesuffix("_registered")
    cloud = tmp_path / "train" / "point_clouds" / "vehicle_lidar_robosense" / f"{stem}_vehicle_lidar_robosense.pcd"
    cloud.unlink()
    with pytest.raises(DataError, match=rf"point cloud not found.*{stem}.*frame train/{stem}"):
        read_tumtraf(tmp_path, cameras=CAMERAS)
    write_tumtraf(tmp_path)
    (tmp_path / "train" / "images" / CAMERAS[1] / f"{stem}_{CAMERAS[1]}.jpg").unlink()
    with pytest.raises(DataError, match=rf"image file not found.*frame train/{stem}.*/{CAMERAS[1]}"):
        read_tumtraf(tmp_path, cameras=CAMERAS)


def test_truncated_image_header(tmp_path):
    truth = write_tumtraf(tmp_path)
    stem = truth["frames"][0][0].removesuffix("_registered")
    image = write_image(tmp_path / "train" / "images" / CAMERAS[0] / f"{stem}_{CAMERAS[0]}.jpg", 1200, 1920)
    image.write_bytes(image.read_bytes()[:100])
    with pytest.raises(DataError, match=r"JPEG header"):
        read_tumtraf(tmp_path, cameras=CAMERAS)


def test_unknown_and_empty_split(tmp_path):
    write_tumtraf(tmp_path)
    with pytest.raises(DataError, match="unknown split 'dev'"):
        read_tumtraf(tmp_path, "dev", cameras=CAMERAS)
    (tmp_path / "val" / TUMTRAF_LABELS).mkdir(parents=True)
    with pytest.raises(DataError, match="no OpenLABEL file"):
        read_tumtraf(tmp_path, "val", cameras=CAMERAS)


def test_range_filter_counts():
    points = np.array([[1.0, 0, 0, 5], [0, 2.0, 0, 5], [3.0, 4.0, 0, 5], [0, 0, 119.9, 5], [120.0, 0, 0, 5], [-200, 0, 0, 5]], np.float32)
    kept, removed = filter_range(points, *TUMTRAF_RANGE)
    # Strict bounds as the release: 2 < r < 120; brute-force check row by row.
    expected = [row for row in points if 2.0 < np.sqrt((row[:3].astype(np.float64) ** 2).sum()) < 120.0]
    np.testing.assert_array_equal(kept, np.array(expected))
    assert removed == 4
