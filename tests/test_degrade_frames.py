"""experiments/degrade_frames.py: beams found from elevation angles, a degraded copy the readers read back."""

import json

import numpy as np
import pytest

from experiments.degrade_frames import (beam_index, degrade_image, keep_beams, main, raise_upper_block, ring_after_ring,
                                        thin_azimuth, tilt_frame)
from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.readers.pointcloud import read_point_cloud, read_point_cloud_with_rings, write_pcd


def _spinning_lidar(beams=32, per_beam=500, seed=0):
    """A cloud of known beams: elevations -25 .. 15 deg, ranges 3-80 m, all azimuths, shuffled."""
    rng = np.random.default_rng(seed)
    elevations = np.deg2rad(np.linspace(-25.0, 15.0, beams))
    beam = np.repeat(np.arange(beams), per_beam)
    azimuth = rng.uniform(-np.pi, np.pi, beam.size)
    distance = rng.uniform(3.0, 80.0, beam.size)
    # Elevation noise of 0.01 deg: beams 1.3 deg apart stay distinct.
    elevation = elevations[beam] + np.deg2rad(rng.normal(0.0, 0.01, beam.size))
    points = np.stack([distance * np.cos(elevation) * np.cos(azimuth), distance * np.cos(elevation) * np.sin(azimuth),
                       distance * np.sin(elevation), rng.uniform(0, 255, beam.size)], axis=1)
    order = rng.permutation(beam.size)
    return points[order], beam[order]


def test_beam_index_recovers_the_beams_in_order_of_elevation():
    points, beam = _spinning_lidar()
    np.testing.assert_array_equal(beam_index(points), beam)


def test_keep_beams_keeps_evenly_spaced_whole_beams():
    points, beam = _spinning_lidar(beams=32)
    kept = keep_beams(points, 8)
    kept_beams = np.unique(beam_index(points)[np.isin(points[:, 0], kept[:, 0])])
    np.testing.assert_array_equal(kept_beams, [0, 4, 9, 13, 18, 22, 27, 31])
    assert len(kept) == 8 * 500
    with pytest.raises(ValueError, match="32 beams"):
        keep_beams(points, 64)


def test_keep_beams_on_an_elevation_grid_takes_the_nearest_beams():
    points, beam = _spinning_lidar(beams=41)  # -25 .. 15 deg, 1 deg apart
    kept = keep_beams(points, spacing_deg=4.0)
    kept_beams = np.unique(beam_index(points)[np.isin(points[:, 0], kept[:, 0])])
    np.testing.assert_array_equal(kept_beams, np.arange(0, 41, 4))
    with pytest.raises(ValueError, match="beams or spacing_deg"):
        keep_beams(points)


def test_thin_azimuth_keeps_every_kth_point_of_each_beam():
    points, beam = _spinning_lidar(beams=8, per_beam=300)
    kept = thin_azimuth(points, 3)
    kept_beam = beam_index(kept)
    np.testing.assert_array_equal(np.bincount(kept_beam), np.full(8, 100))
    for b in range(8):
        azimuth = np.sort(np.arctan2(points[beam == b, 1], points[beam == b, 0]))
        np.testing.assert_array_equal(np.sort(np.arctan2(kept[kept_beam == b, 1], kept[kept_beam == b, 0])), azimuth[::3])


def test_a_tilted_frame_moves_no_point_in_the_camera():
    points, _ = _spinning_lidar(beams=8, per_beam=50)
    lidar_to_camera = np.eye(4)[[1, 2, 0, 3]]
    lidar_to_camera[:3, 3] = [0.3, -1.2, 2.0]
    turned, turned_to_camera = tilt_frame(points, lidar_to_camera, 7.0)
    in_camera = lambda p, T: p[:, :3] @ T[:3, :3].T + T[:3, 3]
    np.testing.assert_allclose(in_camera(turned, turned_to_camera), in_camera(points, lidar_to_camera), atol=1e-9)
    # Pitched about y: a point straight ahead on x rises or falls by 7 deg, intensity untouched.
    ahead, _ = tilt_frame(np.array([[10.0, 0.0, 0.0, 5.0]]), lidar_to_camera, 7.0)
    np.testing.assert_allclose(np.rad2deg(np.arctan2(-ahead[0, 2], ahead[0, 0])), 7.0)
    assert ahead[0, 3] == 5.0


def test_the_upper_block_is_raised_and_rings_follow_one_another():
    points, beam = _spinning_lidar(beams=8, per_beam=100)
    raised = raise_upper_block(points, 0.2)
    np.testing.assert_allclose(raised[:, 2] - points[:, 2], np.where(beam >= 4, 0.2, 0.0))
    np.testing.assert_array_equal(raised[:, [0, 1, 3]], points[:, [0, 1, 3]])
    ordered = ring_after_ring(points)
    ordered_beam = beam_index(ordered)
    np.testing.assert_array_equal(ordered_beam, np.repeat(np.arange(8), 100))
    azimuth = np.arctan2(ordered[:, 1], ordered[:, 0]).reshape(8, 100)
    assert np.all(np.diff(azimuth, axis=1) >= 0)


def test_degrade_image_is_seeded_and_darkens():
    rgb = np.random.default_rng(0).integers(0, 256, (40, 60, 3), dtype=np.uint8)
    a = degrade_image(rgb, 0.25, 1.0, 50, np.random.default_rng(1))
    b = degrade_image(rgb, 0.25, 1.0, 50, np.random.default_rng(1))
    np.testing.assert_array_equal(a, b)
    assert a.shape == rgb.shape and a.dtype == np.uint8
    assert a.mean() < 0.75 * rgb.mean()
    np.testing.assert_array_equal(degrade_image(rgb, None, None, None, np.random.default_rng(1)), rgb)


def test_the_degraded_copy_reads_back_as_the_same_cameras(tmp_path):
    import cv2

    source = tmp_path / "source" / "cam_a"
    points, _ = _spinning_lidar(beams=16, per_beam=100)
    write_pcd(source / "0001.pcd", points)
    image = np.random.default_rng(2).integers(0, 256, (48, 64, 3), dtype=np.uint8)
    cv2.imwrite(str(source / "0001.png"), image)
    K = [[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]]
    T = np.eye(4)[[1, 2, 0, 3]].tolist()
    (source / "calib.json").write_text(json.dumps({"K": K, "lidar_to_camera": T}))
    out = tmp_path / "out"
    assert main(["--data", str(tmp_path / "source"), "--out", str(out), "--beams", "4"]) == 0
    (record,) = load_frames(out)
    (original,) = load_frames(tmp_path / "source")
    np.testing.assert_allclose(record.intrinsics, original.intrinsics)
    np.testing.assert_allclose(record.lidar_to_camera, original.lidar_to_camera)
    assert len(read_point_cloud(record.pointcloud_path)) == 4 * 100
    assert json.loads((out / "degradation.json").read_text())["beams"] == 4


def test_the_copy_keeps_each_beam_as_its_ring_through_the_laser_offset(tmp_path):
    import cv2

    source = tmp_path / "source" / "cam_a"
    points, beam = _spinning_lidar(beams=16, per_beam=100)
    write_pcd(source / "0001.pcd", points)
    cv2.imwrite(str(source / "0001.png"), np.zeros((48, 64, 3), np.uint8))
    (source / "calib.json").write_text(json.dumps({"K": [[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]],
                                                   "lidar_to_camera": np.eye(4).tolist()}))
    out = tmp_path / "out"
    assert main(["--data", str(tmp_path / "source"), "--out", str(out), "--beams", "8", "--laser-offset", "0.2",
                 "--rings"]) == 0
    (record,) = load_frames(out)
    copied, rings, _ = read_point_cloud_with_rings(record.pointcloud_path)
    # 8 of the 16 beams kept (0, 2, 4, 6, 9, 11, 13, 15), the upper four raised; each point's ring is its
    # beam in the source, found before the offset moved it.
    kept = np.isin(beam, np.unique(np.round(np.linspace(0, 15, 8)).astype(int)))
    by_x = np.argsort(copied[:, 0])
    copied, rings = copied[by_x], rings[by_x]
    by_x = np.argsort(points[kept, 0])
    source, source_beam = points[kept][by_x], beam[kept][by_x]
    np.testing.assert_allclose(copied[:, [0, 1]], source[:, [0, 1]], rtol=1e-6)
    np.testing.assert_array_equal(rings, source_beam)
    np.testing.assert_allclose(copied[:, 2] - source[:, 2], np.where(source_beam >= 9, 0.2, 0.0), atol=1e-5)
