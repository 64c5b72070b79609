"""LiDAR edges on constructed scans with known depth steps, and image edges / attraction maps on
known images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mamv2xcalib_jax.readers.images import undistort_image
from mamv2xcalib_jax.refinement.image_features import (
    attraction_map,
    image_edges,
    orientation_channels,
)
from mamv2xcalib_jax.refinement.lidar_features import (DEPTH_EDGE_MIN, depth_edge_strength, levelling_rotation,
                                                       lidar_edges, rows_from_ring_field, rows_from_scan_order,
                                                       scan_frame, scan_neighbours, spin_axis)
from mamv2xcalib_jax.refinement.targets import (CameraFrame, build_targets, check_frame, default_sigmas,
                                                prepare_scene)

STEP = np.deg2rad(0.25)


def spinning_scan(range_fn, beams=16, elevation_deg=(-10.0, 5.0), intensity_fn=None):
    """Points of a spinning LiDAR whose return along (azimuth, elevation) is range_fn(az, el) metres
    (nan: nothing returned). Returns [N, 4] float64 and the (azimuth, elevation) of each point."""
    azimuth = np.arange(-np.pi, np.pi, STEP)
    elevation = np.deg2rad(np.linspace(*elevation_deg, beams))
    az, el = (a.reshape(-1) for a in np.meshgrid(azimuth, elevation, indexing="ij"))
    r = range_fn(az, el)
    keep = np.isfinite(r)
    az, el, r = az[keep], el[keep], r[keep]
    xyz = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1) * r[:, None]
    intensity = np.full(len(r), 20.0) if intensity_fn is None else intensity_fn(az, el)
    return np.concatenate([xyz, intensity[:, None]], axis=1), az, el


def panel(az, el):
    """A wall at 20 m all round, and a near panel at 10 m for azimuth in [10, 20) degrees."""
    near = (az >= np.deg2rad(10) - 1e-9) & (az < np.deg2rad(20) - 1e-9)
    return np.where(near, 10.0, 20.0)


def test_scan_rows_follow_the_beams_and_neighbours_the_azimuth():
    points, az, el = spinning_scan(panel)
    nb = scan_neighbours(points)
    # The right neighbour is one azimuth step on, on the same beam (cyclic at +-180 deg).
    j = nb.right
    assert np.all(j >= 0)
    np.testing.assert_allclose(np.mod(az[j] - az, 2 * np.pi), STEP, atol=1e-9)
    np.testing.assert_allclose(el[j], el, atol=1e-12)
    # Beams 1 deg apart (4 steps) are close enough to compare: up is the next beam, same azimuth.
    assert np.all(nb.known_up[el < el.max()]) and not np.any(nb.known_up[el == el.max()])
    up = nb.up[el < el.max()]
    np.testing.assert_allclose(el[up] - el[el < el.max()], np.deg2rad(1.0), atol=1e-9)


def slab_under_the_horizon(beams):
    """A slab at 10 m up to the horizon, the wall at 20 m above it, beams over -15..15 deg."""
    return spinning_scan(lambda az, el: np.where(el < 0, 10.0, 20.0), beams=beams, elevation_deg=(-15.0, 15.0))


def test_a_horizontal_contour_lies_half_way_to_the_next_beam():
    points, _, el = slab_under_the_horizon(beams=31)  # 1 deg apart: 4 azimuth steps
    edges = lidar_edges(points, use_intensity=False)
    # The slab's top beam all round, moved half way to the beam above it, with a vertical contour
    # normal and the chord to that beam as its span.
    top = el[el < 0].max()
    assert len(edges.points) == np.sum(el == top)
    elevation = np.arcsin(edges.points[:, 2] / np.linalg.norm(edges.points, axis=1))
    np.testing.assert_allclose(elevation, top + np.deg2rad(0.5), atol=1e-5)
    np.testing.assert_allclose(np.abs(edges.normals[:, 2]), np.cos(top), atol=1e-4)
    np.testing.assert_allclose(np.linalg.norm(edges.spans, axis=1), 10.0 * np.deg2rad(1.0), rtol=1e-3)


def test_rows_too_far_apart_place_no_horizontal_contour():
    # 2 deg apart (8 azimuth steps, a 16-beam unit): where between them the contour lies is unknown.
    # (Real frames thinned to such rows calibrate worse with these edges kept; RESULTS.md, Round 15.)
    points, _, el = slab_under_the_horizon(beams=16)
    assert np.allclose(np.diff(np.unique(el)), np.deg2rad(2.0))
    assert len(lidar_edges(points, use_intensity=False).points) == 0


def test_depth_edges_are_the_near_side_of_a_range_step():
    points, az, el = spinning_scan(panel)
    edges = lidar_edges(points, use_intensity=False)
    direction = np.arctan2(edges.points[:, 1], edges.points[:, 0])
    distance = np.linalg.norm(edges.points, axis=1)
    # Exactly the first and the last panel column, on every beam, nothing else.
    assert len(edges.points) == 2 * 16
    np.testing.assert_allclose(distance, 10.0, rtol=1e-5)
    first, last = np.deg2rad(10), np.deg2rad(20) - STEP
    # Each is moved half a step towards the wall behind it, where its contour lies on average.
    expected = np.where(np.abs(direction - first) < STEP, first - STEP / 2, last + STEP / 2)
    np.testing.assert_allclose(direction, expected, atol=1e-5)
    # One-sided step from disparity 1/10 to 1/20: strength (1 - 0.75) = 0.25.
    np.testing.assert_allclose(edges.weights, 0.25, atol=1e-5)
    assert np.all(edges.is_depth)
    # The contour normal runs along the azimuth (perpendicular to the vertical panel edge).
    tangent = np.stack([-np.sin(direction), np.cos(direction), np.zeros_like(direction)], -1)
    np.testing.assert_allclose(np.abs(np.sum(edges.normals * tangent, axis=1)), 1.0, atol=1e-3)


def test_flat_ground_at_a_grazing_angle_has_no_depth_edges():
    # Beams 0.5 deg apart hit the ground metres apart, yet disparity is smooth across them.
    height = 1.7
    points, _, el = spinning_scan(lambda az, el: height / np.sin(-el), beams=31, elevation_deg=(-20.0, -5.0))
    assert np.ptp(np.linalg.norm(points[:, :3], axis=1)) > 10
    edges = lidar_edges(points, use_intensity=False)
    assert len(edges.points) == 0


def test_a_pole_against_the_sky_is_an_edge_but_lost_returns_are_bridged():
    def scene(az, el):
        pole = np.abs(az - np.deg2rad(30)) < 1.6 * STEP  # three columns wide
        wall = np.full(az.shape, 25.0)
        # Above the horizon only the pole returns; one lost return on the wall is bridged.
        lost = (np.abs(az - np.deg2rad(-40)) < STEP / 2) & (el < 0)
        return np.where(pole, 8.0, np.where((el < 0) & ~lost, wall, np.nan))

    points, az, el = spinning_scan(scene)
    edges = lidar_edges(points, use_intensity=False)
    direction = np.arctan2(edges.points[:, 1], edges.points[:, 0])
    elevation = np.arcsin(edges.points[:, 2] / np.linalg.norm(edges.points, axis=1))
    upper = elevation > np.deg2rad(-0.5)
    # Above the horizon only the pole's columns are edges, with the sky on their sides.
    assert np.all(np.abs(direction[upper] - np.deg2rad(30)) < 2.5 * STEP)
    assert upper.sum() >= 2 * 5
    # The wall's top beam is an edge (sky above it) but the lost return below it made none.
    below_top = elevation < np.deg2rad(-1.5)
    assert not np.any(below_top & (np.abs(direction - np.deg2rad(-40)) < 3 * STEP))
    assert np.all(np.abs(elevation[~upper & ~below_top] - np.deg2rad(-1.0)) <= STEP / 2 + 1e-5)


def test_a_scan_thinned_at_random_reads_its_gaps_as_dropped_points_not_as_sky():
    # The panel scene with a far building (at 50 m, behind the wall for azimuth in [-120, -100) deg),
    # so that the wall lies within half the cloud's reach, where a gap may be sky.
    far = lambda az, el: np.where(np.abs(az + np.deg2rad(110)) < np.deg2rad(10), 50.0, panel(az, el))
    points, az, _ = spinning_scan(far)
    assert scan_neighbours(points).regular_share > 0.95 and scan_neighbours(points).regular
    assert scan_neighbours(points[::97]).regular  # rows too short to judge read as a raw scan's
    keep = np.random.default_rng(0).random(len(points)) < 0.25
    thinned, az = points[keep], az[keep]
    nb = scan_neighbours(thinned)
    assert 0.15 < nb.regular_share < 0.35 and not nb.regular
    # Read as a regular scan (every missing neighbour empty space), the long gaps on the flat wall at
    # 20 m would be sky and its points edges.
    as_regular = nb._replace(empty_left=nb.left < 0, empty_right=nb.right < 0, empty_down=nb.down < 0,
                             empty_up=nb.up < 0)
    assert np.sum((depth_edge_strength(as_regular).strength >= DEPTH_EDGE_MIN) & (nb.range > 15.0)) > 20
    # Read as dropped points, the edges are the panel's border columns at 10 m, where the range steps.
    edges = lidar_edges(thinned, use_intensity=False)
    assert len(edges.points) >= 16
    direction = np.arctan2(edges.points[:, 1], edges.points[:, 0])
    on_panel = np.abs(np.linalg.norm(edges.points, axis=1) - 10.0) < 1e-3
    to_border = np.minimum(np.abs(direction - np.deg2rad(10)), np.abs(direction - np.deg2rad(20)))
    # (The wall's own edges: its columns beside the far building, a range step too.) Elsewhere a gap is
    # read as empty space only where no adjacent row returned either, which a random draw leaves
    # about once in a thousand points.
    at_building = np.minimum(np.abs(direction + np.deg2rad(120)), np.abs(direction + np.deg2rad(100))) < 12 * STEP
    explained = on_panel & (to_border < 12 * STEP) | ~on_panel & at_building
    assert np.sum(~explained) <= 0.002 * len(thinned)
    assert np.sum(on_panel) >= 16


def test_a_thinned_scan_keeps_the_sky_where_no_adjacent_row_returned():
    # A pole before a wall at 20 m that ends at the horizon (sky above it), and a far building at 50 m
    # (the wall within half the cloud's reach); half the points kept at random.
    def scene(az, el):
        pole = np.abs(az - np.deg2rad(30)) < 1.6 * STEP
        building = np.abs(az + np.deg2rad(110)) < np.deg2rad(10)
        return np.where(pole, 8.0, np.where(el < 0, np.where(building, 50.0, 20.0), np.nan))

    points, _, el = spinning_scan(scene)
    keep = np.random.default_rng(0).random(len(points)) < 0.5
    points, el = points[keep], el[keep]
    nb = scan_neighbours(points)
    assert not nb.regular
    direction = np.arctan2(points[:, 1], points[:, 0])
    at_pole = np.abs(direction - np.deg2rad(30)) < 3 * STEP
    wall = ~at_pole & (np.linalg.norm(points[:, :3], axis=1) < 30.0)
    edges = depth_edge_strength(nb).strength >= DEPTH_EDGE_MIN
    none = np.zeros(len(points), bool)
    no_evidence = depth_edge_strength(nb._replace(empty_left=none, empty_right=none, empty_down=none,
                                                  empty_up=none)).strength >= DEPTH_EDGE_MIN
    # The wall's top beam has the sky above it and the pole the sky beside it: edges, which a gap read
    # as no evidence would lose.
    # (At the building's sides the range steps: edges by any rule.)
    beside_building = np.minimum(np.abs(direction + np.deg2rad(120)), np.abs(direction + np.deg2rad(100))) < 12 * STEP
    top = el == el[el < 0].max()
    assert np.mean(edges[top & wall]) > 0.9 and not np.any(no_evidence[top & wall & ~beside_building])
    assert np.sum(edges & at_pole & (el > 0)) >= 3 and not np.any(no_evidence & at_pole & (el > 0))
    # Below the top beam the wall's gaps are dropped points (the rows beside returned there): no edges.
    assert np.sum(edges & ~top & wall & ~beside_building) <= 0.002 * len(points)


def tilt(points, rotation_vector_deg):
    """points [N, 4] turned by the rotation vector (degrees), and the rotation [3, 3]."""
    rotation = cv2.Rodrigues(np.deg2rad(np.asarray(rotation_vector_deg, np.float64)).reshape(3, 1))[0]
    return np.concatenate([points[:, :3] @ rotation.T, points[:, 3:]], axis=1), rotation


@pytest.mark.parametrize("rotation_vector_deg", [(0.0, 3.0, 0.0), (-4.0, 7.0, 20.0), (10.0, 0.0, -90.0)])
def test_a_tilted_scan_has_its_spin_axis_found_and_the_same_edges(rotation_vector_deg):
    # A cloud stored in a frame turned against the spin axis (a vehicle frame): by 0.5 deg already no
    # beam is one elevation cluster any more.
    points, _, _ = spinning_scan(panel)
    turned, rotation = tilt(points, rotation_vector_deg)
    np.testing.assert_allclose(spin_axis(turned), rotation @ [0.0, 0.0, 1.0], atol=1e-7)
    np.testing.assert_allclose(levelling_rotation(turned) @ rotation @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0], atol=1e-7)
    level, edges = lidar_edges(points, use_intensity=False), lidar_edges(turned, use_intensity=False)
    assert len(edges.points) == len(level.points) == 2 * 16
    # The same edge points, normals and spans, in the turned frame.
    np.testing.assert_allclose(edges.points, level.points @ rotation.T, atol=1e-4)
    np.testing.assert_allclose(edges.normals, level.normals @ rotation.T, atol=1e-4)
    np.testing.assert_allclose(edges.spans, level.spans @ rotation.T, atol=1e-5)


def test_a_level_scan_is_left_as_it_is_and_a_scan_without_beams_has_no_spin_axis(caplog):
    points, _, _ = spinning_scan(panel)
    np.testing.assert_allclose(spin_axis(points), [0.0, 0.0, 1.0], atol=1e-9)
    assert np.array_equal(levelling_rotation(points), np.eye(3))
    assert not caplog.records
    directions = np.random.default_rng(0).normal(size=(5000, 3))
    assert spin_axis(directions * 20.0 / np.linalg.norm(directions, axis=1, keepdims=True)) is None
    assert np.array_equal(levelling_rotation(directions), np.eye(3))
    assert "no spinning LiDAR's beams" in caplog.text


def lasers_off_the_origin(points, el, order_by_ring):
    """The scan as fired by two blocks of lasers 0.2 m apart in height (a Velodyne HDL-64E's are): seen
    from the origin each beam's elevation then varies with range (by 2.3 deg at 5 m). Stored ring after
    ring, each swept from behind the sensor (KITTI's order), or as scanned (one azimuth, every beam)."""
    raised = points.copy()
    raised[:, 2] += np.where(el > np.median(el), 0.2, 0.0)
    if not order_by_ring:
        return raised, None
    azimuth = np.arctan2(points[:, 1], points[:, 0])
    order = np.lexsort((azimuth, el))
    return raised[order], np.unique(el, return_inverse=True)[1][order]


def panel_before_a_curved_wall(az, el):
    """A near panel at 3.5 m for azimuth in [10, 20) degrees before a wall 5 to 40 m away."""
    near = (az >= np.deg2rad(10) - 1e-9) & (az < np.deg2rad(20) - 1e-9)
    return np.where(near, 3.5, 5.0 + 35.0 * (0.5 + 0.5 * np.sin(3 * az)))


def test_beams_fired_from_points_off_the_origin_take_their_rows_from_the_scan_order(caplog):
    points, _, el = spinning_scan(panel_before_a_curved_wall)
    assert scan_frame(points)[1] is None and not caplog.records
    stored, beam = lasers_off_the_origin(points, el, order_by_ring=True)
    level, rows = scan_frame(stored)
    np.testing.assert_array_equal(level, np.eye(3))
    np.testing.assert_array_equal(rows, beam)
    assert not caplog.records
    # The panel's two contours on every beam, as from the single-origin scan.
    assert len(lidar_edges(stored, use_intensity=False).points) == 2 * 16
    # Stored as scanned, the rows cannot be read off the order: merged rows lose contours, and it says so.
    stored, _ = lasers_off_the_origin(points, el, order_by_ring=False)
    assert scan_frame(stored)[1] is None
    assert "no sharp elevation cones" in caplog.text
    assert len(lidar_edges(stored, use_intensity=False).points) < 2 * 16


def test_beams_fired_from_points_off_the_origin_take_their_rows_from_a_ring_field(caplog):
    points, _, el = spinning_scan(panel_before_a_curved_wall)
    stored, _ = lasers_off_the_origin(points, el, order_by_ring=False)
    shuffle = np.random.default_rng(1).permutation(len(stored))
    # A driver's laser numbers, in firing order rather than by elevation, for points in no useful order.
    laser = np.random.default_rng(2).permutation(16)[np.unique(el, return_inverse=True)[1]]
    stored, laser = stored[shuffle], laser[shuffle]
    level, rows = scan_frame(stored, laser)
    np.testing.assert_array_equal(level, np.eye(3))
    np.testing.assert_array_equal(rows, np.unique(el, return_inverse=True)[1][shuffle])
    assert not caplog.records
    assert len(lidar_edges(stored, use_intensity=False, rings=laser).points) == 2 * 16
    # A constant field (a driver without ring numbers) is no help: the warning, and merged rows.
    assert rows_from_ring_field(np.zeros(len(stored), int), stored) is None
    assert scan_frame(stored, np.zeros(len(stored), int))[1] is None
    assert "no ring field naming 8 or more lasers" in caplog.text
    with pytest.raises(ValueError, match="rings must be"):
        lidar_edges(stored, rings=laser[:-1])


def test_a_ring_field_leaves_sharp_rows_as_found_from_the_elevations():
    points, _, el = spinning_scan(panel)
    wrong = np.random.default_rng(0).integers(0, 40, len(points))
    plain, ringed = lidar_edges(points), lidar_edges(points, rings=wrong)
    for a, b in zip(plain[:-1], ringed[:-1]):
        np.testing.assert_array_equal(a, b)


def test_rows_from_scan_order_refuse_an_order_that_is_not_ring_after_ring():
    points, _, _ = spinning_scan(panel)
    assert rows_from_scan_order(points) is None  # one azimuth, every beam, then the next azimuth
    shuffled = points[np.random.default_rng(0).permutation(len(points))]
    assert rows_from_scan_order(shuffled) is None


def test_intensity_edges_at_the_border_of_a_painted_stripe():
    stripe = lambda az, el: np.where((az >= np.deg2rad(40) - 1e-9) & (az < np.deg2rad(41) - 1e-9), 180.0, 20.0)
    points, _, _ = spinning_scan(lambda az, el: np.full(az.shape, 20.0), intensity_fn=stripe)
    edges = lidar_edges(points)
    direction = np.rad2deg(np.arctan2(edges.points[:, 1], edges.points[:, 0]))
    assert not np.any(edges.is_depth) and len(edges.points) == 2 * 16
    # Half way between the returns on either side of both borders, contrast (180 - 20) / (180 + 20).
    np.testing.assert_allclose(np.sort(np.unique(np.round(direction, 3))), [39.875, 40.875], atol=1e-3)
    np.testing.assert_allclose(edges.weights, 0.8, atol=1e-5)
    # The span joins the two returns: the chord of one azimuth step at 20 m on the beam's cone.
    elevation = np.arcsin(edges.points[:, 2] / np.linalg.norm(edges.points, axis=1))
    np.testing.assert_allclose(np.linalg.norm(edges.spans, axis=1), 40.0 * np.sin(STEP / 2) * np.cos(elevation), rtol=1e-4)


def test_lidar_edges_reject_bad_shapes_and_skip_non_finite_rows():
    with pytest.raises(ValueError, match="points must be"):
        lidar_edges(np.zeros((10, 5)))
    points, _, _ = spinning_scan(panel)
    with_nan = np.concatenate([points, np.full((3, 4), np.nan)])
    assert len(lidar_edges(with_nan).points) == len(lidar_edges(points).points)


def square_image(size=64, lo=40, hi=200):
    image = np.full((size, size), lo, np.uint8)
    image[16:48, 16:48] = hi
    return image


def test_image_edges_of_a_square_lie_on_its_outline_with_their_orientation():
    edges = image_edges(square_image(), smoothing_px=1.0)
    assert edges.strength.shape == (64, 64) and edges.strength.dtype == np.float32
    assert edges.strength[32, 15:17].max() > 0.9 and edges.strength[15:17, 32].max() > 0.9
    assert edges.strength[32, 32] < 0.01 and edges.strength[3, 3] < 0.01
    # The left border's gradient runs along x (angle 0), the top border's along y (pi / 2).
    np.testing.assert_allclose(edges.orientation[32, 16] % np.pi, 0.0, atol=1e-3)
    np.testing.assert_allclose(edges.orientation[16, 32], np.pi / 2, atol=1e-3)


def test_orientation_channels_split_the_strength_by_direction():
    edges = image_edges(square_image(), 1.0)
    channels = orientation_channels(edges, 4)
    assert channels.shape == (4, 64, 64)
    # cos^2 weights over 4 evenly spaced bins sum to 2.
    np.testing.assert_allclose(channels.sum(axis=0), 2 * edges.strength, atol=1e-5)
    assert channels[0, 32, 16] > 0.9 and channels[2, 32, 16] < 1e-3
    np.testing.assert_array_equal(orientation_channels(edges, 1)[0], edges.strength)


def test_attraction_decays_exponentially_with_distance_to_an_edge():
    edges = np.zeros((1, 50, 60), np.float32)
    edges[0, 20, 30] = 1.0
    sigma = 2.0
    got = attraction_map(edges, sigma, background=0.0)
    assert got.scale == 1.0
    rows, cols = np.mgrid[0:50, 0:60]
    want = np.exp(-np.hypot(rows - 20, cols - 30) / sigma)
    np.testing.assert_allclose(got.values[0], want, atol=0.02)


def test_coarse_attraction_maps_are_stored_downsampled():
    edges = np.zeros((2, 100, 150), np.float32)
    edges[:, 50, 75] = 1.0
    got = attraction_map(edges, sigma_px=20.0)
    factor = round(1 / got.scale)
    assert factor > 1 and got.values.shape == (2, -(-100 // factor), -(-150 // factor))
    with pytest.raises(ValueError, match="sigma_px"):
        attraction_map(edges, 0.0)


def test_background_removes_what_dense_texture_gives_by_chance():
    texture = np.zeros((200, 200), np.uint8)
    texture[:, :100] = ((np.indices((200, 100)).sum(axis=0) // 3) % 2 * 255).astype(np.uint8)  # fine checkerboard
    texture[:, 150:] = 255  # one isolated step edge at column 150
    channels = image_edges(texture, 1.0).strength[None]
    raw = attraction_map(channels, 4.0, background=0.0).values[0]
    centred = attraction_map(channels, 4.0).values[0]
    assert raw[100, 30:70].mean() > 0.5  # texture attracts everywhere...
    assert abs(centred[100, 30:70].mean()) < 0.1  # ...no better than chance once centred
    assert centred[100, 149:151].max() > 0.5  # while an isolated edge still stands out
    assert centred.min() >= -1.0 and centred.max() <= 1.0


def test_undistort_image_moves_a_point_to_its_pinhole_pixel():
    K = np.array([[300.0, 0, 200], [0, 300.0, 150], [0, 0, 1]])
    D = np.array([-0.2, 0.05, 0.001, -0.002])
    point = np.array([[0.35, 0.25, 1.0]])
    distorted = cv2.projectPoints(point, np.zeros(3), np.zeros(3), K, D)[0].reshape(2)
    image = np.zeros((300, 400), np.float32)
    cv2.circle(image, tuple(np.round(distorted * 16).astype(int)), 3 * 16, 1.0, -1, cv2.LINE_AA, shift=4)
    undistorted = undistort_image(image, K, D)
    rows, cols = np.indices(undistorted.shape)
    centroid = np.array([(cols * undistorted).sum(), (rows * undistorted).sum()]) / undistorted.sum()
    pinhole = (K @ point[0])[:2]
    np.testing.assert_allclose(centroid, pinhole, atol=0.3)
    np.testing.assert_array_equal(undistort_image(image, K, None), image)


def _frame(**changes):
    points, _, _ = spinning_scan(panel)
    frame = CameraFrame(image=np.zeros((60, 80, 3), np.uint8), points=points.astype(np.float32),
                        intrinsics=np.array([[60.0, 0, 40], [0, 60.0, 30], [0, 0, 1]]),
                        lidar_to_camera=np.array([[0.0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]]))
    return frame._replace(**changes)


@pytest.mark.parametrize("field, value, message", [
    ("intrinsics", np.full((3, 3), np.nan), "intrinsics holds NaN"),
    ("lidar_to_camera", np.eye(3), "lidar_to_camera must be"),
    ("points", np.zeros((5, 2)), "points must be"),
    ("points", np.full((5, 4), np.nan), "no finite point"),
    ("distortion", np.array([0.1, np.inf, 0, 0]), "distortion holds NaN"),
    ("image", np.full((60, 80), np.nan, np.float32), "image holds NaN"),
    ("image", np.zeros((4, 80, 3), np.uint8), "image must be"),
    ("rings", np.zeros(3, int), "rings must be"),
])
def test_bad_frames_raise_naming_the_field(field, value, message):
    with pytest.raises(ValueError, match=message):
        check_frame(_frame(**{field: value}), 0)


def test_build_targets_pads_to_one_shape_and_sets_scales_from_the_data():
    frame = _frame()
    targets = build_targets([frame, frame], search=np.deg2rad(3.0), max_points=128)
    assert targets.edges.points.shape == (2, 128, 3) and targets.edges.weights.shape == (2, 128)
    assert len(targets.maps) == len(targets.sigmas) == len(targets.map_scales)
    assert all(m.shape[:2] == (2, 4) for m in targets.maps)
    # The panel's edges face the camera (x forward in the LiDAR frame): 16 beams x 2 columns.
    assert int((targets.edges.weights[0] > 0).sum()) == 32
    sigmas = default_sigmas(np.deg2rad(6.0), np.deg2rad(0.2), 2000.0)
    np.testing.assert_allclose(np.rad2deg(sigmas), [1.0, 0.5, 0.25, 0.125])
    assert min(default_sigmas(np.deg2rad(6.0), np.deg2rad(0.2), 100.0)) >= 2.0 / 100.0 - 1e-12


def test_a_scene_prepared_once_gives_the_targets_of_any_start_extrinsic():
    frame = _frame()
    scene = prepare_scene([frame], np.deg2rad(3.0))
    turn = cv2.Rodrigues(np.deg2rad(np.array([1.0, -2.0, 0.5])))[0]
    T = frame.lidar_to_camera.copy()
    T[:3] = turn @ T[:3]
    start = frame._replace(lidar_to_camera=T)
    fresh = build_targets([start], search=np.deg2rad(3.0), max_points=128, seed=2)
    reused = build_targets([start], search=np.deg2rad(3.0), max_points=128, seed=2, scene=scene)
    for a, b in zip(fresh.edges, reused.edges):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert (fresh.map_scales, fresh.sigmas, fresh.image_size) == (reused.map_scales, reused.sigmas, reused.image_size)
    for a, b in zip(fresh.maps, reused.maps):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(ValueError, match="prepared for"):
        build_targets([start], search=np.deg2rad(4.0), max_points=128, scene=scene)
    with pytest.raises(ValueError, match="prepared for"):
        build_targets([start, start], search=np.deg2rad(3.0), max_points=128, scene=scene)


def test_depth_edges_fade_with_parallax_intensity_edges_do_not():
    stripe = lambda az, el: np.where((az >= np.deg2rad(15) - 1e-9) & (az < np.deg2rad(16) - 1e-9), 180.0, 20.0)
    points, _, _ = spinning_scan(lambda az, el: np.where(np.abs(az - np.deg2rad(-15)) < np.deg2rad(2), 10.0, 20.0),
                                 intensity_fn=stripe)
    edges = lidar_edges(points)
    # A near panel (two contour columns) and a stripe (two borders), on 16 beams each.
    assert edges.is_depth.sum() == 32 and (~edges.is_depth).sum() == 32
    near = _frame(points=points.astype(np.float32))
    # The same camera 6 m to the LiDAR's right: its rays to the edges differ from the LiDAR's by 15-35 deg.
    T = near.lidar_to_camera.copy()
    T[:3, 3] = T[:3, :3] @ np.array([0.0, 6.0, 0.0])
    far = near._replace(lidar_to_camera=T)
    used = [int((np.asarray(build_targets([frame], search=np.deg2rad(30.0), max_points=512).edges.weights) > 0).sum())
            for frame in (near, far)]
    assert used == [64, 32]
    # Fewer edges of weight > 0 than places (the 32 depth edges of the far camera weigh 0): the
    # weighted ones fill the places, the rest is padding; and fewer places than weighted edges.
    for max_points, expected in ((48, 32), (16, 16)):
        weights = np.asarray(build_targets([far], search=np.deg2rad(30.0), max_points=max_points).edges.weights)
        assert weights.shape == (1, max_points) and int((weights > 0).sum()) == expected
