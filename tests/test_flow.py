"""The flow of a rotation on a grid against projected 3D points, and the rotation back from a flow."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax import geometry as g

K_FULL = np.array([[300.0, 0.0, 255.0], [0.0, 310.0, 131.0], [0.0, 0.0, 1.0]], np.float32)  # a 512x256 image
HEIGHT, WIDTH = 32, 64  # its 1/8 grid
K_GRID = np.asarray(g.scale_intrinsics(K_FULL, 1 / 8, 1 / 8))


def rotation(degrees):
    return g.euler_xyz_to_matrix(jnp.deg2rad(jnp.asarray(degrees, jnp.float32)))


def test_cell_centres_are_pixel_centres_of_the_full_image_cells():
    centres = np.asarray(g.cell_centres(HEIGHT, WIDTH))
    assert centres.shape == (HEIGHT, WIDTH, 2)
    np.testing.assert_array_equal(centres[0, 0], [0.5, 0.5])
    np.testing.assert_array_equal(centres[3, 7], [7.5, 3.5])  # (u, v) = (column, row)
    # Cell (r, c) of the 1/8 grid is full-size pixels [8c, 8c+8) x [8r, 8r+8): its centre is 8c + 4.
    np.testing.assert_allclose(centres[3, 7] * 8, [60.0, 28.0])


def test_rotation_flow_is_where_projected_points_move_at_any_depth():
    R = rotation([4.0, -9.0, 15.0])
    flow = np.asarray(jax.jit(g.rotation_flow, static_argnums=(2, 3))(R, K_GRID, HEIGHT, WIDTH))
    assert flow.shape == (HEIGHT, WIDTH, 2)
    rng = np.random.default_rng(0)
    for row, col in [(0, 0), (5, 40), (31, 63), (17, 2)]:
        centre = np.array([col + 0.5, row + 0.5])
        ray = np.linalg.solve(K_GRID.astype(np.float64), np.array([*centre, 1.0]))
        points = (ray[None] * rng.uniform(1.0, 90.0, (3, 1))).astype(np.float32)  # three depths, one pixel
        moved, _ = g.project_points(g.rotate_points(R, points), K_GRID)
        np.testing.assert_allclose(np.asarray(moved) - centre, np.broadcast_to(flow[row, col], (3, 2)), atol=2e-4)


def test_rotation_flow_of_the_identity_is_zero_and_batches_broadcast():
    Rs = jnp.stack([jnp.eye(3), rotation([0.0, 0.0, 10.0])])
    Ks = jnp.stack([K_GRID, K_GRID * jnp.array([[2.0], [2.0], [1.0]])])
    flow = jax.jit(jax.vmap(g.rotation_flow, in_axes=(0, 0, None, None)), static_argnums=(2, 3))(Rs, Ks, 4, 6)
    np.testing.assert_allclose(np.asarray(flow[0]), 0.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(flow[1]), np.asarray(g.rotation_flow(Rs[1], Ks[1], 4, 6)), atol=1e-5)
    # A roll about the optical axis turns cells about the principal point: the flow there is ~0.
    cx, cy = Ks[1, 0, 2], Ks[1, 1, 2]
    big = g.rotation_flow(Rs[1], Ks[1], int(2 * cy), int(2 * cx))
    assert float(jnp.linalg.norm(big[int(cy), int(cx)])) < 0.1 < float(jnp.linalg.norm(big[0, 0]))


def test_rotation_from_flow_inverts_rotation_flow_per_sample():
    angles = jnp.array([[0.0, 0.0, 0.0], [3.0, -2.0, 1.0], [-15.0, 20.0, -18.0], [20.0, 20.0, 20.0]])
    Rs = rotation(angles)
    Ks = jnp.broadcast_to(jnp.asarray(K_GRID), (4, 3, 3)) * jnp.array([1.0, 1.2, 0.8, 1.0])[:, None, None]
    flows = g.rotation_flow(Rs, Ks, HEIGHT, WIDTH)
    solution = jax.jit(g.rotation_from_flow)(flows, Ks, jnp.ones((4, HEIGHT, WIDTH)))
    np.testing.assert_allclose(np.asarray(solution.rotation), np.asarray(Rs), atol=2e-5)
    np.testing.assert_allclose(np.asarray(g.quaternion_to_matrix(solution.quaternion)), np.asarray(Rs), atol=2e-5)


def test_zero_weights_mask_out_corrupted_cells():
    R = rotation([5.0, 6.0, -7.0])
    flow = g.rotation_flow(R, K_GRID, HEIGHT, WIDTH)
    corrupted = flow.at[:10].add(jnp.asarray(np.random.default_rng(1).normal(size=(10, WIDTH, 2)) * 3.0,
                                             jnp.float32))
    weights = jnp.ones((HEIGHT, WIDTH)).at[:10].set(0.0)
    masked = g.rotation_from_flow(corrupted, K_GRID, weights).rotation
    unmasked = g.rotation_from_flow(corrupted, K_GRID, jnp.ones((HEIGHT, WIDTH))).rotation
    np.testing.assert_allclose(np.asarray(masked), np.asarray(R), atol=2e-5)
    assert float(g.rotation_angle(unmasked.T @ R)) > 1e-3
    zero = g.rotation_from_flow(corrupted, K_GRID, jnp.zeros((HEIGHT, WIDTH)))
    np.testing.assert_allclose(np.asarray(zero.rotation), np.eye(3), atol=1e-6)


def test_fused_flows_of_two_frames_give_their_shared_rotation():
    R = rotation([-8.0, 2.0, 11.0])
    K2 = K_GRID * np.array([[1.3], [1.3], [1.0]], np.float32)
    noise = np.random.default_rng(2).normal(size=(2, HEIGHT, WIDTH, 2)).astype(np.float32) * 0.2
    flows = g.rotation_flow(R, jnp.stack([K_GRID, K2]), HEIGHT, WIDTH) + noise
    profiles = g.flow_attitude_profile(flows, jnp.stack([K_GRID, K2]), jnp.ones((2, HEIGHT, WIDTH)))
    fused = g.fuse_attitude_profiles(profiles)
    single = g.rotation_from_flow(flows, jnp.stack([K_GRID, K2]), jnp.ones((2, HEIGHT, WIDTH)))
    error = lambda estimate: float(jnp.rad2deg(g.rotation_angle(estimate.T @ R)))  # noqa: E731
    assert error(fused.rotation) < 0.05
    assert error(fused.rotation) <= max(error(single.rotation[0]), error(single.rotation[1]))


def test_gradients_of_rotation_from_flow_match_float64_finite_differences():
    rng = np.random.default_rng(3)
    height, width = 4, 6
    K = np.asarray(g.scale_intrinsics(K_FULL, 1 / 64, 1 / 64), np.float64)
    R = np.asarray(rotation([7.0, -4.0, 12.0]), np.float64)
    with jax.enable_x64(True):
        flow = g.rotation_flow(jnp.asarray(R), jnp.asarray(K), height, width)
        flow = flow + rng.normal(size=(height, width, 2)) * 0.1
        weights = jnp.asarray(rng.uniform(0.5, 1.5, (height, width)))
        mix = jnp.asarray(rng.normal(size=(3, 3)))
        loss = jax.jit(lambda f, w: jnp.sum(g.rotation_from_flow(f, jnp.asarray(K), w).rotation * mix))
        grads = jax.grad(loss, argnums=(0, 1))(flow, weights)
        for index, (arg, grad) in enumerate(zip((flow, weights), grads)):
            direction = rng.normal(size=arg.shape)
            args = lambda sign: [a + sign * 1e-6 * direction if i == index else a  # noqa: E731
                                 for i, a in enumerate((flow, weights))]
            numeric = (loss(*args(1)) - loss(*args(-1))) / 2e-6
            np.testing.assert_allclose(float(jnp.sum(grad * direction)), float(numeric), rtol=1e-5, atol=1e-9)


def test_bad_flow_shapes_are_named():
    with pytest.raises(ValueError, match="weights"):
        g.rotation_from_flow(jnp.zeros((2, 4, 6, 2)), jnp.asarray(K_GRID), jnp.zeros((2, 4, 5)))
    with pytest.raises(ValueError, match="flow"):
        g.flow_attitude_profile(jnp.zeros((2, 4, 6, 3)), jnp.asarray(K_GRID), jnp.zeros((2, 4, 6)))
