"""Geometry against independent truth: round trips, closed forms, a NumPy z-buffer loop."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax import geometry as g


def random_rotations(rng, n):
    """Uniform random rotations from normalised Gaussian quaternions, plus edge cases."""
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    edge = np.array(
        [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1],  # 0 and 180 deg
         [np.cos(1e-4), np.sin(1e-4), 0, 0], [1e-4, 0.6, 0.8, 0], [1e-7, 0.0, 0.6, 0.8]], dtype=np.float64)
    edge /= np.linalg.norm(edge, axis=1, keepdims=True)
    return np.concatenate([q, edge]).astype(np.float32)


def numpy_matrix(q):
    """Rotation matrix from a quaternion via Rodrigues' formula (a different derivation)."""
    w, v = q[0], q[1:]
    angle = 2 * np.arctan2(np.linalg.norm(v), w)
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3)
    k = v / np.linalg.norm(v)
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx


def test_quaternion_to_matrix_matches_rodrigues_and_is_orthonormal():
    q = random_rotations(np.random.default_rng(0), 50)
    R = np.asarray(jax.jit(g.quaternion_to_matrix)(q))
    for qi, Ri in zip(q, R):
        np.testing.assert_allclose(Ri, numpy_matrix(qi.astype(np.float64)), atol=2e-6)
    np.testing.assert_allclose(R @ np.swapaxes(R, 1, 2), np.broadcast_to(np.eye(3), R.shape), atol=2e-6)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=2e-6)


def test_matrix_quaternion_round_trip_including_180_degrees():
    q = random_rotations(np.random.default_rng(1), 200)
    R = g.quaternion_to_matrix(q)
    q_back = np.asarray(jax.jit(g.matrix_to_quaternion)(R))
    # q and -q are the same rotation: compare up to sign.
    dots = np.abs(np.sum(q_back * q, axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-5)
    np.testing.assert_allclose(np.asarray(g.quaternion_to_matrix(q_back)), np.asarray(R), atol=1e-5)
    assert np.all(q_back[:, 0] >= 0)


def test_normalize_quaternion_unit_norm_sign_and_gradient():
    q = jnp.array([[-2.0, 0.0, 2.0, 1.0], [0.5, -0.5, 0.5, 0.5], [0.0, 0.0, 0.0, 0.0]])
    canonical = jax.jit(g.normalize_quaternion)(q)
    raw = jax.jit(lambda x: g.normalize_quaternion(x, canonical=False))(q)
    np.testing.assert_allclose(raw[0], np.array([-2.0, 0.0, 2.0, 1.0]) / 3.0, rtol=1e-6)
    np.testing.assert_allclose(canonical[0], -raw[0], rtol=1e-6)
    np.testing.assert_allclose(canonical[1], raw[1], rtol=1e-6)
    np.testing.assert_array_equal(raw[2], np.zeros(4))
    # d(q/|q|)/dq = (I - u u^T) / |q|: its row sums along u vanish.
    jac = jax.jacobian(lambda x: g.normalize_quaternion(x, canonical=False))(q[0])
    u = np.asarray(raw[0])
    np.testing.assert_allclose(np.asarray(jac), (np.eye(4) - np.outer(u, u)) / 3.0, atol=1e-6)


def test_quaternion_product_composes_matrices_and_conjugate_inverts():
    rng = np.random.default_rng(2)
    q, r = random_rotations(rng, 20)[:20], random_rotations(rng, 20)[:20]
    lhs = g.quaternion_to_matrix(jax.vmap(g.quaternion_multiply)(q, r))
    rhs = g.quaternion_to_matrix(q) @ g.quaternion_to_matrix(r)
    np.testing.assert_allclose(np.asarray(lhs), np.asarray(rhs), atol=1e-5)
    identity = g.quaternion_multiply(q, g.quaternion_conjugate(q))
    np.testing.assert_allclose(np.asarray(identity), np.tile([1, 0, 0, 0], (20, 1)), atol=1e-6)


def test_euler_xyz_is_rz_ry_rx_and_round_trips():
    angles = np.array([0.3, -0.5, 1.2])
    rx, ry, rz = angles
    Rx = np.array([[1, 0, 0], [0, np.cos(rx), -np.sin(rx)], [0, np.sin(rx), np.cos(rx)]])
    Ry = np.array([[np.cos(ry), 0, np.sin(ry)], [0, 1, 0], [-np.sin(ry), 0, np.cos(ry)]])
    Rz = np.array([[np.cos(rz), -np.sin(rz), 0], [np.sin(rz), np.cos(rz), 0], [0, 0, 1]])
    np.testing.assert_allclose(np.asarray(g.euler_xyz_to_matrix(jnp.asarray(angles))), Rz @ Ry @ Rx, atol=1e-6)
    batch = np.random.default_rng(3).uniform(-1.4, 1.4, size=(100, 3)).astype(np.float32)
    back = jax.jit(jax.vmap(lambda a: g.matrix_to_euler_xyz(g.euler_xyz_to_matrix(a))))(batch)
    np.testing.assert_allclose(np.asarray(back), batch, atol=2e-5)


def test_roll_pitch_yaw_reads_rx_ry_rz_products():
    rpy = np.random.default_rng(4).uniform(-1.2, 1.2, size=(50, 3))
    for roll, pitch, yaw in rpy:
        Rx = g.euler_xyz_to_matrix(jnp.array([roll, 0.0, 0.0]))
        Ry = g.euler_xyz_to_matrix(jnp.array([0.0, pitch, 0.0]))
        Rz = g.euler_xyz_to_matrix(jnp.array([0.0, 0.0, yaw]))
        got = g.matrix_to_roll_pitch_yaw(Rx @ Ry @ Rz)
        np.testing.assert_allclose(np.asarray(got), [roll, pitch, yaw], atol=2e-5)


def test_rotation_angle_matches_axis_angle():
    rng = np.random.default_rng(5)
    axis = rng.normal(size=(30, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    angle = rng.uniform(0, np.pi, size=30)
    q = np.concatenate([np.cos(angle / 2)[:, None], np.sin(angle / 2)[:, None] * axis], axis=1).astype(np.float32)
    np.testing.assert_allclose(np.asarray(g.rotation_angle(g.quaternion_to_matrix(q))), angle, atol=2e-3)


def test_sample_rotation_perturbation_bounds_and_spread():
    angles = np.rad2deg(np.asarray(jax.jit(g.sample_rotation_perturbation, static_argnums=(1, 2))(
        jax.random.PRNGKey(0), 20.0, (4000,))))
    assert angles.shape == (4000, 3)
    assert np.all(np.abs(angles) <= 20.0)
    # Uniform on [-20, 20]: mean 0, std 20/sqrt(3).
    np.testing.assert_allclose(angles.mean(axis=0), 0.0, atol=0.7)
    np.testing.assert_allclose(angles.std(axis=0), 20 / np.sqrt(3), rtol=0.05)


def test_transforms_invert_and_compose():
    rng = np.random.default_rng(6)
    R = g.quaternion_to_matrix(random_rotations(rng, 2)[:2])
    T1 = g.make_transform(R[0], jnp.array([1.0, -2.0, 3.0]))
    T2 = g.make_transform(R[1], jnp.array([0.5, 0.1, -4.0]))
    np.testing.assert_allclose(np.asarray(g.invert_transform(T1) @ T1), np.eye(4), atol=1e-5)
    np.testing.assert_allclose(np.asarray(g.invert_transform(T1)), np.linalg.inv(np.asarray(T1)), atol=1e-5)
    points = rng.normal(size=(10, 3)).astype(np.float32)
    chained = g.transform_points(T1, g.transform_points(T2, points))
    np.testing.assert_allclose(np.asarray(g.transform_points(g.compose_transforms(T1, T2), points)),
                               np.asarray(chained), atol=1e-5)
    homogeneous = np.concatenate([points, np.ones((10, 1))], axis=1) @ np.asarray(T1).T
    np.testing.assert_allclose(np.asarray(g.transform_points(T1, points)), homogeneous[:, :3], atol=1e-5)


def test_rotate_points_is_the_matrix_product_batched_jitted_and_differentiated():
    rng = np.random.default_rng(7)
    M = rng.normal(size=(2, 5, 3, 3)).astype(np.float32)  # any matrices, batched over [2, 5]
    points = rng.normal(size=(2, 5, 11, 3)).astype(np.float32)
    expected = np.einsum("abij,abnj->abni", M.astype(np.float64), points.astype(np.float64))
    np.testing.assert_allclose(np.asarray(jax.jit(g.rotate_points)(M, points)), expected, rtol=1e-5, atol=1e-5)
    one = jax.vmap(g.rotate_points, in_axes=(None, 0))(M[0, 0], points[0])  # one matrix for 5 clouds
    np.testing.assert_allclose(np.asarray(one), np.einsum("ij,bnj->bni", M[0, 0], points[0]), rtol=1e-5, atol=1e-5)
    # d/dM sum(w * M p) = sum_n w_n p_n^T, a closed form.
    weights = rng.normal(size=points.shape).astype(np.float32)
    grad = jax.grad(lambda m: jnp.sum(weights * g.rotate_points(m, points)))(M)
    np.testing.assert_allclose(np.asarray(grad), np.einsum("abni,abnj->abij", weights, points), rtol=1e-4, atol=1e-4)


K = np.array([[50.0, 0, 31.5], [0, 48.0, 20.2], [0, 0, 1]], dtype=np.float32)


def brute_force_depth(points, K, height, width, max_depth):
    image = np.zeros((height, width, 1), np.float32)
    best = np.full((height, width), np.inf)
    for x, y, z in points:
        if z <= 0:
            continue
        u = K[0, 0] * x / z + K[0, 2]
        v = K[1, 1] * y / z + K[1, 2]
        if 0 <= u < width and 0 <= v < height:
            r, c = int(np.floor(v)), int(np.floor(u))
            if z < best[r, c]:
                best[r, c] = z
                image[r, c, 0] = min(z / max_depth, 1.0)
    return image


def random_cloud(rng, n):
    return np.stack([rng.uniform(-30, 30, n), rng.uniform(-20, 20, n), rng.uniform(-10, 100, n)], 1).astype(np.float32)


def test_depth_map_matches_brute_force_z_buffer():
    rng = np.random.default_rng(7)
    points = random_cloud(rng, 3000)
    # Duplicate pixels at different depths: the nearest must win whatever the order.
    points = np.concatenate([points, points[:500] * np.array([1, 1, 1.5], np.float32)])
    got = jax.jit(g.depth_map, static_argnums=(2, 3))(points, K, 40, 64)
    np.testing.assert_allclose(np.asarray(got), brute_force_depth(points, K, 40, 64, 80.0), atol=1e-6)
    shuffled = points[rng.permutation(len(points))]
    np.testing.assert_array_equal(np.asarray(g.depth_map(shuffled, K, 40, 64)), np.asarray(got))
    assert float(got.max()) <= 1.0 and float(got.min()) >= 0.0


def test_depth_map_padding_is_ignored_and_traces_once():
    rng = np.random.default_rng(8)
    traces = []

    @jax.jit
    def padded_depth(points, valid):
        traces.append(1)
        return g.depth_map(points, K, 40, 64, valid=valid)

    capacity = 4096
    for n in (10, 700, 2500):
        points = random_cloud(rng, n)
        padded = np.concatenate([points, rng.uniform(-5, 5, (capacity - n, 3)).astype(np.float32) + [0, 0, 10]])
        valid = np.arange(capacity) < n
        np.testing.assert_allclose(np.asarray(padded_depth(padded, valid)), brute_force_depth(points, K, 40, 64, 80.0),
                                   atol=1e-6)
    assert len(traces) == 1


def test_depth_map_vmaps_over_a_batch():
    rng = np.random.default_rng(9)
    clouds = np.stack([random_cloud(rng, 500) for _ in range(3)])
    batch = jax.vmap(lambda p: g.depth_map(p, K, 40, 64))(clouds)
    for cloud, image in zip(clouds, batch):
        np.testing.assert_allclose(np.asarray(image), brute_force_depth(cloud, K, 40, 64, 80.0), atol=1e-6)


def test_scaled_intrinsics_project_to_scaled_pixels():
    rng = np.random.default_rng(10)
    points = random_cloud(rng, 100)
    points[:, 2] = np.abs(points[:, 2]) + 1
    pixels, _ = g.project_points(points, K)
    scaled, _ = jax.jit(g.project_points)(points, g.scale_intrinsics(K, 0.5, 0.25))
    np.testing.assert_allclose(np.asarray(scaled), np.asarray(pixels) * [0.5, 0.25], rtol=1e-5, atol=1e-4)


def test_rotation_homography_maps_pixels_whatever_the_depth():
    rng = np.random.default_rng(11)
    R = g.euler_xyz_to_matrix(jnp.deg2rad(jnp.array([3.0, -5.0, 8.0])))
    directions = np.stack([rng.uniform(-0.4, 0.4, 50), rng.uniform(-0.3, 0.3, 50), np.ones(50)], 1)
    for depth in (2.0, 17.0, 90.0):
        points = (directions * depth).astype(np.float32)
        rotated_pixels, _ = g.project_points(g.rotate_points(R, points), K)
        pixels, _ = g.project_points(points, K)
        homogeneous = np.concatenate([np.asarray(pixels), np.ones((50, 1))], 1) @ np.asarray(
            jax.jit(g.rotation_homography)(K, R)).T
        np.testing.assert_allclose(homogeneous[:, :2] / homogeneous[:, 2:], np.asarray(rotated_pixels), atol=1e-3)


@pytest.mark.parametrize("fn", [g.quaternion_to_matrix, g.matrix_to_quaternion, g.euler_xyz_to_matrix,
                                g.matrix_to_roll_pitch_yaw])
def test_rotation_functions_have_finite_gradients(fn):
    x = {g.quaternion_to_matrix: jnp.array([0.9, 0.1, -0.3, 0.2]),
         g.matrix_to_quaternion: g.euler_xyz_to_matrix(jnp.array([0.2, 0.3, -0.1])),
         g.euler_xyz_to_matrix: jnp.array([0.2, 0.3, -0.1]),
         g.matrix_to_roll_pitch_yaw: g.euler_xyz_to_matrix(jnp.array([0.2, 0.3, -0.1]))}[fn]
    grad = jax.grad(lambda a: jnp.sum(jnp.sin(fn(a))))(x)
    assert np.all(np.isfinite(np.asarray(grad)))


def test_mean_quaternion_of_symmetric_spreads_is_the_centre_with_finite_gradients():
    centre = g.euler_xyz_to_matrix(jnp.deg2rad(jnp.array([5.0, -3.0, 8.0])))
    offsets = jnp.deg2rad(jnp.array([[2.0, 0, 0], [-2.0, 0, 0], [0, 3.0, 0], [0, -3.0, 0]]))
    q = g.matrix_to_quaternion(g.euler_xyz_to_matrix(offsets) @ centre)  # [4, 4]
    q = q * jnp.array([[1.0], [-1.0], [1.0], [-1.0]])  # either sign is the same rotation
    mean = jax.jit(g.mean_quaternion, static_argnames="axis")(q[None], axis=1)[0]
    np.testing.assert_allclose(np.asarray(g.quaternion_to_matrix(mean)), np.asarray(centre), atol=2e-3)
    same = jnp.broadcast_to(g.matrix_to_quaternion(centre), (3, 2, 4))
    np.testing.assert_allclose(np.asarray(g.mean_quaternion(same, axis=0)), np.asarray(same[0]), atol=1e-6)
    grad = jax.grad(lambda x: jnp.sum(g.mean_quaternion(x, axis=0) * jnp.array([0.3, 0.1, -0.2, 0.5])))(same[:, 0])
    assert np.all(np.isfinite(np.asarray(grad)))
