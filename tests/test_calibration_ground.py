"""The ground plane under a camera, and rotations about its normal: planes with known normals and
heights, a wall with more points than the road, clouds with no ground, and the recorded frames."""

import pathlib

import numpy as np
import pytest

from mamv2xcalib_jax.calibration.ground import fit_ground_plane, rotation_about

REAL = pathlib.Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real" / "pjlab_opencalib"


def road_under(up: np.ndarray, height: float, count: int, rng: np.random.Generator, noise: float = 0.02) -> np.ndarray:
    """[count, 3] points of the plane n.p + height = 0 (n = up), ahead of the camera, with noise."""
    up = up / np.linalg.norm(up)
    across = np.cross(up, [0.0, 0.0, 1.0])
    across /= np.linalg.norm(across)
    ahead = np.cross(across, up)
    ahead *= np.sign(ahead[2])
    return (rng.uniform(-12, 12, (count, 1)) * across + rng.uniform(4, 30, (count, 1)) * ahead - height * up
            + rng.normal(0, noise, (count, 3)))


@pytest.mark.parametrize("pitch_deg, roll_deg, height", [(0.0, 0.0, 1.6), (-3.0, 2.0, 1.4), (22.0, -1.0, 7.5)])
def test_the_fit_recovers_a_known_ground_among_clutter(pitch_deg, roll_deg, height):
    pitch, roll = np.deg2rad(pitch_deg), np.deg2rad(roll_deg)
    up = rotation_about([0.0, 0.0, 1.0], roll_deg) @ np.array([0.0, -np.cos(pitch), -np.sin(pitch)])
    rng = np.random.default_rng(3)
    clutter = rng.uniform([-15, -8, 2], [15, 4, 35], (1500, 3))
    points = np.concatenate([road_under(up, height, 4000, rng), clutter])
    plane = fit_ground_plane(points, seed=0)
    assert np.rad2deg(np.arccos(np.clip(plane.normal @ up, -1, 1))) < 0.2
    assert abs(plane.height - height) < 0.03
    assert 3700 <= plane.inliers <= plane.candidates
    # Deterministic, and the intensity column is ignored.
    again = fit_ground_plane(np.concatenate([points, np.ones((len(points), 1))], axis=1), seed=0)
    np.testing.assert_array_equal(again.normal, plane.normal)


def test_a_wall_with_more_points_than_the_road_is_not_the_ground():
    rng = np.random.default_rng(0)
    road = road_under(np.array([0.0, -1.0, 0.0]), 1.6, 2000, rng)
    wall = np.stack([np.full(6000, 4.0), rng.uniform(-6, 1.6, 6000), rng.uniform(3, 40, 6000)], axis=1)  # x = 4
    plane = fit_ground_plane(np.concatenate([road, wall]))
    np.testing.assert_allclose(plane.normal, [0.0, -1.0, 0.0], atol=2e-3)
    # A plane above the camera (a ceiling) is not taken for the ground either.
    ceiling = road_under(np.array([0.0, -1.0, 0.0]), -3.0, 8000, rng)
    assert abs(fit_ground_plane(np.concatenate([road, ceiling])).height - 1.6) < 0.03


def test_no_ground_in_view_gives_none_and_bad_input_is_refused():
    rng = np.random.default_rng(0)
    assert fit_ground_plane(rng.uniform(-20, 20, (5000, 3))) is None  # scattered points, no plane
    assert fit_ground_plane(np.zeros((0, 3))) is None
    behind = road_under(np.array([0.0, -1.0, 0.0]), 1.6, 3000, rng) * [1.0, 1.0, -1.0]
    assert fit_ground_plane(behind) is None  # only points behind the camera
    with pytest.raises(ValueError, match=r"\[N, 3\]"):
        fit_ground_plane(np.zeros((10, 2)))
    points = road_under(np.array([0.0, -1.0, 0.0]), 1.6, 3000, rng)
    points[::7] = np.nan  # unreadable returns are dropped, not fitted
    assert abs(fit_ground_plane(points).height - 1.6) < 0.03


def test_rotations_about_an_axis_keep_the_axis_and_turn_the_plane_onto_itself():
    rng = np.random.default_rng(2)
    up = np.array([0.1, -0.9, -0.4])
    R = rotation_about(up, 17.0)
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R @ up, up, atol=1e-12)
    np.testing.assert_allclose(np.rad2deg(np.arccos((np.trace(R) - 1) / 2)), 17.0, atol=1e-9)
    road = road_under(up, 5.0, 200, rng, noise=0.0)
    unit = up / np.linalg.norm(up)
    np.testing.assert_allclose((road @ R.T) @ unit, road @ unit, atol=1e-9)  # heights above the road unchanged
    np.testing.assert_allclose(rotation_about(up, 10.0) @ rotation_about(up, -10.0), np.eye(3), atol=1e-12)


@pytest.mark.skipif(not REAL.exists(), reason="the recorded frames of ../shared are not here")
def test_the_recorded_vehicle_cameras_sit_about_1_6_m_over_a_level_road():
    """The recorded clouds in each camera's frame (reference extrinsic): vehicle cameras on a car,
    the road about 1.6 m below them and level within a few degrees."""
    from mamv2xcalib_jax.readers import load_frames
    from mamv2xcalib_jax.readers.pointcloud import read_point_cloud

    for record in load_frames(REAL):
        T = record.lidar_to_camera
        cam = read_point_cloud(record.pointcloud_path)[:, :3].astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        plane = fit_ground_plane(cam)
        assert 1.3 < plane.height < 1.9, (record.camera_name, plane)
        assert np.rad2deg(np.arccos(plane.normal @ [0.0, -1.0, 0.0])) < 4.0, (record.camera_name, plane)
