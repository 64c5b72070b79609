"""The JAX edge-alignment objective: bilinear lookup, gradients against float64 finite differences,
jit/vmap, points behind the camera, and the maximum at the true rotation of a rendered scene."""

from __future__ import annotations

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax.geometry.rotations import axis_angle_to_matrix, euler_xyz_to_matrix, matrix_to_axis_angle
from mamv2xcalib_jax.refinement.image_features import attraction_map, image_edges, orientation_channels
from mamv2xcalib_jax.refinement.objective import (
    EdgePoints,
    camera_loss,
    camera_score,
    contour_channel,
    frame_score,
    sample_map,
)

K = np.array([[300.0, 0.0, 160.0], [0.0, 300.0, 120.0], [0.0, 0.0, 1.0]])


def brute_bilinear(values: np.ndarray, u: float, v: float) -> float:
    """Bilinear interpolation between pixel centres (c + 0.5, r + 0.5), zero outside, by loops."""
    h, w = values.shape
    total = 0.0
    for r in range(h):
        for c in range(w):
            weight = max(0.0, 1 - abs(u - (c + 0.5))) * max(0.0, 1 - abs(v - (r + 0.5)))
            total += weight * values[r, c]
    return total


def test_sample_map_matches_brute_force_inside_and_outside():
    rng = np.random.default_rng(0)
    values = rng.uniform(size=(5, 7)).astype(np.float32)
    pixels = np.concatenate([rng.uniform(-1.5, 8.5, size=(40, 1)), rng.uniform(-1.5, 6.5, size=(40, 1))], axis=1)
    pixels[:3] = [[0.5, 0.5], [3.5, 2.5], [6.5, 4.5]]  # pixel centres read the pixel exactly
    got = np.asarray(jax.jit(sample_map)(jnp.asarray(values), jnp.asarray(pixels, jnp.float32)))
    want = [brute_bilinear(values, u, v) for u, v in pixels]
    np.testing.assert_allclose(got, want, atol=1e-5)
    np.testing.assert_allclose(got[:3], [values[0, 0], values[2, 3], values[4, 6]], atol=1e-6)


def test_sample_map_reads_the_requested_channel():
    values = np.stack([np.full((4, 4), 0.25), np.full((4, 4), 0.75)]).astype(np.float32)
    pixels = jnp.array([[2.0, 2.0], [2.0, 2.0]])
    got = sample_map(jnp.asarray(values), pixels, jnp.array([1, 0]))
    np.testing.assert_allclose(np.asarray(got), [0.75, 0.25], atol=1e-6)


def _smooth_map(height=240, width=320, channels=2) -> np.ndarray:
    """Smooth blobs, so that finite differences see the true derivative of the bilinear surface."""
    v, u = np.mgrid[0:height, 0:width] + 0.5
    maps = [np.exp(-((u - 100 - 40 * c) ** 2 + (v - 90) ** 2) / 2000.0) - np.exp(-((u - 220) ** 2 + (v - 150 + 20 * c) ** 2) / 3000.0)
            for c in range(channels)]
    return np.stack(maps).astype(np.float64)


def _random_edges(rng, n=64, frames=1):
    points = np.concatenate([rng.uniform(-4, 4, (frames, n, 2)), rng.uniform(8, 20, (frames, n, 1))], axis=-1)
    normals = rng.normal(size=(frames, n, 3))
    normals -= np.sum(normals * points, -1, keepdims=True) * points / np.sum(points * points, -1, keepdims=True)
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    # Gaps of a few pixels, perpendicular to the ray like the normals.
    spans = 0.02 * np.linalg.norm(points, axis=-1, keepdims=True) * normals * rng.uniform(0, 1, (frames, n, 1))
    weights = rng.uniform(0.1, 1.0, (frames, n))
    return EdgePoints(jnp.asarray(points), jnp.asarray(normals), jnp.asarray(spans), jnp.asarray(weights),
                      jnp.asarray(np.stack([K] * frames)))


def test_gradient_matches_float64_finite_differences():
    with jax.enable_x64(True):
        rng = np.random.default_rng(1)
        edges = _random_edges(rng, frames=2)
        maps = jnp.asarray(np.stack([_smooth_map(), _smooth_map()[::-1]]))
        loss = lambda w: camera_loss(axis_angle_to_matrix(w), edges, maps, 1.0)
        w0 = jnp.array([0.01, -0.02, 0.015], jnp.float64)
        grad = np.asarray(jax.jit(jax.grad(loss))(w0))
        eps = 1e-6
        loss = jax.jit(loss)
        numeric = [(loss(w0.at[i].add(eps)) - loss(w0.at[i].add(-eps))) / (2 * eps) for i in range(3)]
        assert np.all(np.abs(grad) > 1e-4)
        np.testing.assert_allclose(grad, np.asarray(numeric), rtol=2e-3, atol=1e-7)


def test_jit_and_vmap_agree_with_a_python_loop():
    rng = np.random.default_rng(2)
    edges = _random_edges(rng)
    edges = jax.tree.map(lambda a: a.astype(jnp.float32), edges)
    maps = jnp.asarray(_smooth_map()[None], jnp.float32)
    rotvecs = jnp.asarray(rng.uniform(-0.05, 0.05, (3, 3)), jnp.float32)
    score = lambda w: camera_score(axis_angle_to_matrix(w), edges, maps)[0]
    batched = np.asarray(jax.jit(jax.vmap(score))(rotvecs))
    looped = [float(score(w)) for w in rotvecs]  # op by op, no jit
    np.testing.assert_allclose(batched, looped, rtol=1e-5, atol=1e-7)


def test_points_behind_the_camera_are_ignored_with_finite_gradients():
    rng = np.random.default_rng(3)
    edges = jax.tree.map(lambda a: a.astype(jnp.float32), _random_edges(rng, n=32))
    maps = jnp.asarray(_smooth_map()[None] + 1.0, jnp.float32)  # positive everywhere in the image
    # Mirrored through the camera centre a point projects to the same pixel (u = fx x / z): it must
    # still count 0, as must one on the camera plane.
    behind = EdgePoints(jnp.concatenate([edges.points, -edges.points, edges.points.at[:, :, 2].set(0.0)], 1),
                        jnp.concatenate([edges.normals] * 3, 1), jnp.concatenate([edges.spans] * 3, 1),
                        jnp.concatenate([edges.weights, edges.weights, edges.weights], 1), edges.intrinsics)
    identity = jnp.eye(3)
    score = jax.jit(lambda e: camera_score(identity, e, maps)[0])
    front_only, with_behind = float(score(edges)), float(score(behind))
    np.testing.assert_allclose(with_behind, front_only / 3, rtol=1e-5)
    grad = jax.jit(jax.grad(lambda w: camera_loss(axis_angle_to_matrix(w), behind, maps)))(jnp.zeros(3))
    assert np.all(np.isfinite(np.asarray(grad)))


def test_an_edge_anywhere_in_a_points_span_counts_in_full():
    values = np.zeros((1, 240, 320), np.float32)
    values[0, :, 170] = 1.0  # an edge at column 170 (u = 170.5)
    point = np.array([[0.0, 0.0, 10.0]])  # projects to u = 160
    K32 = jnp.asarray(K, jnp.float32)
    score = lambda span: float(frame_score(jnp.asarray(point, jnp.float32), jnp.array([[1.0, 0, 0]]),
                                           jnp.asarray(span, jnp.float32), jnp.ones(1), K32, jnp.asarray(values)))
    # Column 170.5 is 10.5 px (0.35 m at 10 m) right of the point: reached by the end of a 0.7 m span.
    np.testing.assert_allclose(score([[0.7, 0.0, 0.0]]), 1.0, atol=1e-4)
    assert score([[0.0, 0.0, 0.0]]) == 0.0 and score([[0.3, 0.0, 0.0]]) == 0.0


def test_contour_channel_follows_the_projected_normal():
    points = jnp.array([[0.0, 0.0, 10.0], [0.0, 0.0, 10.0], [0.0, 0.0, 10.0]])
    normals = jnp.array([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [np.sqrt(0.5), np.sqrt(0.5), 0.0]])
    got = np.asarray(contour_channel(points, normals, jnp.asarray(K, jnp.float32), 4))
    # x in the image is gradient angle 0 (bin 0), y is pi/2 (bin 2), the diagonal pi/4 (bin 1).
    np.testing.assert_array_equal(got, [0, 2, 1])


def _box_scene():
    """Silhouette points of a box face and two poles (3-D rectangles facing the camera), and the
    image a camera at the identity sees of them: filled shapes, so each outline is a step edge."""
    rectangles = [((-2.0, -1.0), (2.0, 1.5), 12.0, 200), ((-5.2, -3.0), (-4.8, 2.0), 15.0, 120),
                  ((4.3, -2.5), (4.7, 2.0), 18.0, 160)]
    image = np.full((240, 320), 40, np.uint8)
    points, normals = [], []
    for (x0, y0), (x1, y1), z, grey in rectangles:
        corners = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]])
        pixels = corners @ K.T
        pixels = pixels[:, :2] / pixels[:, 2:] - 0.5  # OpenCV draws pixel centres at integers
        cv2.fillConvexPoly(image, np.round(pixels * 16).astype(np.int32), grey, cv2.LINE_AA, shift=4)
        for a, b, n in ((corners[0], corners[1], (0, 1, 0)), (corners[1], corners[2], (1, 0, 0)),
                        (corners[2], corners[3], (0, 1, 0)), (corners[3], corners[0], (1, 0, 0))):
            s = np.linspace(0.05, 0.95, 40)[:, None]
            points.append(a + s * (b - a))
            normals.append(np.tile(np.asarray(n, float), (40, 1)))
    return np.concatenate(points), np.concatenate(normals), image


def test_score_is_highest_at_the_true_rotation():
    points, normals, image = _box_scene()
    channels = orientation_channels(image_edges(image, 1.0), 4)
    attraction = attraction_map(channels, 3.0)
    edges = EdgePoints(jnp.asarray(points[None], jnp.float32), jnp.asarray(normals[None], jnp.float32),
                       jnp.zeros((1, len(points), 3)), jnp.ones((1, len(points))), jnp.asarray(K[None], jnp.float32))
    maps = jnp.asarray(attraction.values[None])
    deg = np.deg2rad([0.25, 0.5, 1.0, 2.0])
    offsets = np.array([[s * d if k == axis else 0.0 for k in range(3)] for axis in range(3) for d in deg for s in (-1, 1)])
    score = jax.jit(jax.vmap(lambda w: camera_score(euler_xyz_to_matrix(w), edges, maps, attraction.scale)[0]))
    at_truth = float(score(jnp.zeros((1, 3)))[0])
    elsewhere = np.asarray(score(jnp.asarray(offsets, jnp.float32)))
    assert at_truth > 0.3
    assert np.all(elsewhere < at_truth)


@pytest.mark.parametrize("rotvec", [[0.0, 0.0, 0.0], [1e-5, -2e-5, 3e-5], [0.3, -0.2, 0.1], [0.0, 3.0, 0.5]])
def test_axis_angle_round_trip_and_rodrigues(rotvec):
    w = np.asarray(rotvec, np.float64)
    R = np.asarray(axis_angle_to_matrix(jnp.asarray(w, jnp.float32)), np.float64)
    np.testing.assert_allclose(R, cv2.Rodrigues(w)[0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(matrix_to_axis_angle(jnp.asarray(R, jnp.float32))), w, atol=2e-6)


def test_axis_angle_gradient_is_finite_and_exact_at_zero():
    # d(R e)/dw at w = 0 is -[e]x: rotating e about w moves it by w x e.
    e = jnp.array([0.2, -0.5, 0.7])
    jac = np.asarray(jax.jacobian(lambda w: axis_angle_to_matrix(w) @ e)(jnp.zeros(3)))
    skew = np.array([[0, -e[2], e[1]], [e[2], 0, -e[0]], [-e[1], e[0], 0]])
    np.testing.assert_allclose(jac, -skew, atol=1e-6)
