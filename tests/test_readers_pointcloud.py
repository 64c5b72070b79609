"""Point cloud reader and writer: round trips per encoding, NaN rows, real OpenCalib files, bad input."""

import numpy as np
import pytest

from mamv2xcalib_jax.readers import (DataError, read_point_cloud, read_point_cloud_with_count, read_point_cloud_with_rings,
                                     write_pcd)
from tests.fixtures_data import OPENCALIB, compressible_points, requires_real_data, truncate, write_bin


@pytest.mark.parametrize("compression", ["ascii", "binary", "binary_compressed"])
def test_write_read_round_trip(tmp_path, compression):
    points = compressible_points(500)
    path = tmp_path / "c.pcd"
    write_pcd(path, points, compression)
    header = path.read_bytes()[:200]
    assert f"DATA {compression}\n".encode() in header
    back, dropped = read_point_cloud_with_count(path)
    assert back.dtype == np.float32 and back.shape == (500, 4) and dropped == 0
    np.testing.assert_allclose(back, points, rtol=0, atol=1e-6)


def test_write_xyz_only_gets_zero_intensity(tmp_path):
    points = compressible_points(10)[:, :3]
    write_pcd(tmp_path / "c.pcd", points)
    back = read_point_cloud(tmp_path / "c.pcd")
    np.testing.assert_array_equal(back[:, :3], points)
    np.testing.assert_array_equal(back[:, 3], np.zeros(10, np.float32))


def test_pcd_without_intensity_field(tmp_path):
    path = tmp_path / "xyz.pcd"
    path.write_text(
        "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 2\nHEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3\n4 5 6\n"
    )
    np.testing.assert_array_equal(read_point_cloud(path), [[1, 2, 3, 0], [4, 5, 6, 0]])


@pytest.mark.parametrize("suffix", [".pcd", ".bin"])
def test_nan_and_inf_rows_dropped_and_counted(tmp_path, suffix):
    points = compressible_points(100)
    bad = [3, 17, 50, 99]
    points[3, 0] = np.nan
    points[17, 2] = np.inf
    points[50, 1] = -np.inf
    points[99, 3] = np.nan
    path = tmp_path / f"c{suffix}"
    write_pcd(path, points) if suffix == ".pcd" else write_bin(path, points)
    back, dropped = read_point_cloud_with_count(path)
    assert dropped == len(bad)
    np.testing.assert_array_equal(back, np.delete(points, bad, axis=0))


@pytest.mark.parametrize("compression", ["ascii", "binary_compressed"])
def test_a_ring_field_round_trips_and_follows_the_dropped_rows(tmp_path, compression):
    points = compressible_points(200)
    points[7, 1] = np.nan
    rings = np.arange(200) % 64
    write_pcd(tmp_path / "c.pcd", points, compression, rings=rings)
    back, back_rings, dropped = read_point_cloud_with_rings(tmp_path / "c.pcd")
    assert dropped == 1 and back_rings.dtype == np.int32
    np.testing.assert_array_equal(back_rings, np.delete(rings, 7))
    np.testing.assert_array_equal(back, np.delete(points, 7, axis=0))
    write_pcd(tmp_path / "plain.pcd", points)
    assert read_point_cloud_with_rings(tmp_path / "plain.pcd")[1] is None
    with pytest.raises(ValueError, match="rings must be"):
        write_pcd(tmp_path / "bad.pcd", points, rings=rings - 1)


def test_a_ring_field_that_is_no_laser_number_is_ignored_with_a_warning(tmp_path, caplog):
    path = tmp_path / "c.pcd"
    path.write_text(
        "VERSION 0.7\nFIELDS x y z laser_id\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n1 2 3 0\n4 5 6 1.5\n"
    )
    points, rings, _ = read_point_cloud_with_rings(path)
    np.testing.assert_array_equal(points, [[1, 2, 3, 0], [4, 5, 6, 0]])
    assert rings is None
    assert "'laser_id' holds values that are no laser number" in caplog.text and "c.pcd" in caplog.text


def test_kitti_bin(tmp_path):
    points = np.random.default_rng(1).normal(size=(77, 4)).astype(np.float32)
    back = read_point_cloud(write_bin(tmp_path / "000001.bin", points))
    np.testing.assert_array_equal(back, points)


def test_missing_file_names_file_and_frame(tmp_path):
    with pytest.raises(DataError, match=r"not found.*nope\.pcd.*frame 000042"):
        read_point_cloud(tmp_path / "nope.pcd", frame="000042")


def test_unknown_suffix(tmp_path):
    (tmp_path / "c.ply").write_text("ply\n")
    with pytest.raises(DataError, match=r"unknown point cloud format.*c\.ply"):
        read_point_cloud(tmp_path / "c.ply")


@pytest.mark.parametrize("compression", ["ascii", "binary", "binary_compressed"])
@pytest.mark.parametrize("where", ["header", "data"])
def test_truncated_pcd(tmp_path, compression, where):
    path = tmp_path / "c.pcd"
    write_pcd(path, compressible_points(1000), compression)
    size = path.stat().st_size
    header_end = path.read_bytes().index(f"DATA {compression}\n".encode())
    truncate(path, header_end - 20 if where == "header" else size // 2)
    with pytest.raises(DataError, match=r"(truncated|incomplete).*c\.pcd.*frame f1"):
        read_point_cloud(path, frame="f1")


def test_truncated_bin(tmp_path):
    path = truncate(write_bin(tmp_path / "c.bin", compressible_points(10)), -6)
    with pytest.raises(DataError, match=r"multiple of 16.*c\.bin"):
        read_point_cloud(path)


def test_pcd_without_xyz(tmp_path):
    path = tmp_path / "c.pcd"
    path.write_text(
        "VERSION 0.7\nFIELDS a b\nSIZE 4 4\nTYPE F F\nCOUNT 1 1\nWIDTH 1\nHEIGHT 1\n"
        "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA ascii\n1 2\n"
    )
    with pytest.raises(DataError, match=r"lacks field.*'x'"):
        read_point_cloud(path)


@pytest.mark.parametrize("suffix", [".pcd", ".bin"])
def test_empty_cloud(tmp_path, suffix):
    path = tmp_path / f"empty{suffix}"
    write_pcd(path, np.zeros((0, 4))) if suffix == ".pcd" else write_bin(path, np.zeros((0, 4)))
    with pytest.raises(DataError, match=r"empty.*empty\." + suffix[1:]):
        read_point_cloud(path)


def test_all_nan_cloud_is_empty(tmp_path):
    write_pcd(tmp_path / "c.pcd", np.full((5, 4), np.nan))
    with pytest.raises(DataError, match="empty"):
        read_point_cloud(tmp_path / "c.pcd")


@requires_real_data
@pytest.mark.parametrize(
    "relative, count",
    [
        ("auto_calib_v2.0/data/ours/1/calib.pcd", 101340),  # binary_compressed, extra fields ring timestamp
        ("auto_calib_v2.0/data/ours/2/calib.pcd", 98805),
        ("manual_calib/data/0.pcd", 78238),  # ascii
    ],
)
def test_real_opencalib_clouds(relative, count):
    path = OPENCALIB / relative
    header = path.read_bytes()[:400].decode("ascii", "replace")
    assert f"POINTS {count}\n" in header
    points, dropped = read_point_cloud_with_count(path)
    assert points.shape == (count - dropped, 4) and points.dtype == np.float32
    assert np.all(np.isfinite(points))
    # A 128 m rotating LiDAR: ranges within ~185 m, intensities 0..255 as 8-bit returns.
    radius = np.linalg.norm(points[:, :2], axis=1)
    assert 100.0 < radius.max() < 185.0 and radius.min() < 5.0
    assert points[:, 3].min() >= 0.0 and 200.0 <= points[:, 3].max() <= 255.0


@requires_real_data
@pytest.mark.parametrize("relative", ["auto_calib_v2.0/data/ours/1/calib.pcd", "auto_calib_v2.0/data/ours/2/calib.pcd"])
def test_real_ring_fields_name_the_beams_the_elevations_show(relative):
    from mamv2xcalib_jax.refinement.lidar_features import rows_from_ring_field, scan_rows

    points, rings, _ = read_point_cloud_with_rings(OPENCALIB / relative)
    assert rings is not None and len(rings) == len(points)
    away = np.linalg.norm(points[:, :3], axis=1) > 0.5
    xyz = points[away, :3].astype(np.float64)
    elevation = np.arcsin(xyz[:, 2] / np.linalg.norm(xyz, axis=1))
    # The driver's 64 lasers are the 64 elevation clusters the refinement finds on its own.
    np.testing.assert_array_equal(rows_from_ring_field(rings[away], xyz), scan_rows(elevation))
    assert len(np.unique(rings)) == 64
