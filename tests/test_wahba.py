"""The weighted Wahba solver against closed forms, SciPy's Kabsch solver and float64 finite
differences, including its degenerate cases (zero weights, parallel vectors, 180 degrees)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax import geometry as g


def unit(x):
    return x / np.linalg.norm(x, axis=-1, keepdims=True)


def rotation_about(axis, angle):
    """Rodrigues' formula, in NumPy float64 (an independent derivation)."""
    k = unit(np.asarray(axis, np.float64))
    Kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + np.sin(angle) * Kx + (1 - np.cos(angle)) * Kx @ Kx


def noisy_problem(rng, R, n=20, noise=0.05):
    """Unit source vectors in a camera-like cone, their images under R plus noise, positive weights."""
    source = unit(np.stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-0.4, 0.4, n), np.ones(n)], 1))
    target = unit(source @ R.T + noise * rng.normal(size=(n, 3)))
    return source, target, rng.uniform(0.2, 2.0, n)


def solve(source, target, weights, **kwargs):
    return jax.jit(g.wahba, static_argnames="prior")(jnp.asarray(source), jnp.asarray(target),
                                                     jnp.asarray(weights), **kwargs)


@pytest.mark.parametrize("angle_deg", [0.0, 7.0, 90.0, 179.0, 180.0])
def test_exact_pairs_give_the_rotation_including_180_degrees(angle_deg):
    rng = np.random.default_rng(0)
    R = rotation_about([0.3, -0.5, 0.8], np.deg2rad(angle_deg))
    source, target, weights = noisy_problem(rng, R, noise=0.0)
    solution = solve(source.astype(np.float32), target.astype(np.float32), weights.astype(np.float32))
    np.testing.assert_allclose(np.asarray(solution.rotation), R, atol=2e-5)
    np.testing.assert_allclose(np.asarray(g.quaternion_to_matrix(solution.quaternion)), R, atol=2e-5)
    assert solution.quaternion[0] >= 0


def test_planar_noisy_problem_matches_the_closed_form_angle():
    # Vectors in the xy-plane, rotation about z: the optimum is atan2(sum w (a x b)_z, sum w a.b).
    rng = np.random.default_rng(1)
    phi = rng.uniform(0, 2 * np.pi, 30)
    source = np.stack([np.cos(phi), np.sin(phi), np.zeros(30)], 1)
    turned = phi + 0.4 + 0.1 * rng.normal(size=30)
    target = np.stack([np.cos(turned), np.sin(turned), np.zeros(30)], 1)
    weights = rng.uniform(0.1, 3.0, 30)
    cross = np.sum(weights * (source[:, 0] * target[:, 1] - source[:, 1] * target[:, 0]))
    dot = np.sum(weights * np.sum(source * target, axis=1))
    expected = rotation_about([0, 0, 1], np.arctan2(cross, dot))
    solution = solve(source.astype(np.float32), target.astype(np.float32), weights.astype(np.float32))
    np.testing.assert_allclose(np.asarray(solution.rotation), expected, atol=2e-5)


def test_noisy_weighted_problems_match_scipy_align_vectors():
    scipy_rotation = pytest.importorskip("scipy.spatial.transform").Rotation
    rng = np.random.default_rng(2)
    for angle_deg in (3.0, 40.0, 178.0):
        R = rotation_about(rng.normal(size=3), np.deg2rad(angle_deg))
        source, target, weights = noisy_problem(rng, R, noise=0.1)
        expected = scipy_rotation.align_vectors(target, source, weights)[0].as_matrix()
        got32 = solve(source.astype(np.float32), target.astype(np.float32), weights.astype(np.float32))
        np.testing.assert_allclose(np.asarray(got32.rotation), expected, atol=3e-5)
        with jax.enable_x64(True):
            got64 = solve(source, target, weights, prior=0.0)
            np.testing.assert_allclose(np.asarray(got64.rotation), expected, atol=1e-10)


def test_vmap_over_problems_equals_one_by_one():
    rng = np.random.default_rng(3)
    problems = [noisy_problem(rng, rotation_about(rng.normal(size=3), rng.uniform(0, 3))) for _ in range(4)]
    source, target, weights = (jnp.asarray(np.stack(parts), jnp.float32) for parts in zip(*problems))
    batched = jax.jit(jax.vmap(g.wahba))(source, target, weights)
    broadcast = g.wahba(source, target, weights)
    for i in range(4):
        single = g.wahba(source[i], target[i], weights[i])
        np.testing.assert_allclose(np.asarray(batched.rotation[i]), np.asarray(single.rotation), atol=1e-6)
        np.testing.assert_allclose(np.asarray(broadcast.quaternion[i]), np.asarray(single.quaternion), atol=1e-6)


def test_fused_profiles_equal_the_joint_problem():
    rng = np.random.default_rng(4)
    R = rotation_about([1.0, 2.0, -0.5], 0.3)
    frames = [noisy_problem(rng, R, noise=0.1) for _ in range(3)]
    profiles = jnp.stack([g.attitude_profile(*(jnp.asarray(x, jnp.float32) for x in frame)) for frame in frames])
    joint = [jnp.asarray(np.concatenate(parts), jnp.float32) for parts in zip(*frames)]
    fused = jax.jit(g.fuse_attitude_profiles)(profiles)
    np.testing.assert_allclose(np.asarray(fused.rotation), np.asarray(g.wahba(*joint).rotation), atol=1e-6)
    # The T axis anywhere: [3, 2, 3, 3] fused along axis 0 gives two identical solutions.
    pair = jax.jit(g.fuse_attitude_profiles, static_argnames="axis")(jnp.stack([profiles, profiles], 1), axis=0)
    np.testing.assert_allclose(np.asarray(pair.rotation[1]), np.asarray(fused.rotation), atol=1e-6)


def test_davenport_matrix_quadratic_form_is_the_wahba_gain():
    rng = np.random.default_rng(5)
    B = jnp.asarray(rng.normal(size=(3, 3)), jnp.float32)
    q = jnp.asarray(unit(rng.normal(size=(6, 4))), jnp.float32)
    gains = jnp.einsum("ni,ij,nj->n", q, g.davenport_matrix(B), q)
    expected = jnp.einsum("nij,ij->n", g.quaternion_to_matrix(q), B)
    np.testing.assert_allclose(np.asarray(gains), np.asarray(expected), atol=1e-5)


def loss_of(solution_fn, mix):
    return lambda *args: jnp.sum(solution_fn(*args).rotation * mix)


@pytest.mark.parametrize("case", ["generic", "coplanar", "near_180"])
def test_gradients_match_float64_finite_differences(case):
    rng = np.random.default_rng(6)
    R = rotation_about([0.2, 0.9, -0.3], np.deg2rad({"generic": 25.0, "coplanar": 10.0, "near_180": 179.5}[case]))
    source, target, weights = noisy_problem(rng, R, n=12, noise=0.05)
    if case == "coplanar":  # bearings of pixels on one image line: a plane through the centre
        source = unit(np.stack([np.linspace(-0.6, 0.6, 12), np.full(12, 0.2), np.ones(12)], 1))
        target = unit(source @ R.T + 0.02 * rng.normal(size=(12, 3)))
    mix = rng.normal(size=(3, 3))
    with jax.enable_x64(True):
        loss = jax.jit(loss_of(g.wahba, jnp.asarray(mix)))
        args = [jnp.asarray(x) for x in (source, target, weights)]
        grads = jax.grad(loss, argnums=(0, 1, 2))(*args)
        for index, grad in enumerate(grads):
            direction = rng.normal(size=args[index].shape)
            step = 1e-6
            shifted = lambda sign: [a + sign * step * direction if i == index else a  # noqa: E731
                                    for i, a in enumerate(args)]
            numeric = (loss(*shifted(1)) - loss(*shifted(-1))) / (2 * step)
            np.testing.assert_allclose(float(jnp.sum(grad * direction)), float(numeric), rtol=1e-5, atol=1e-8)


def test_all_zero_weights_give_the_identity_with_finite_gradients():
    rng = np.random.default_rng(7)
    source, target, _ = noisy_problem(rng, rotation_about([1, 0, 0], 0.5))
    args = (jnp.asarray(source, jnp.float32), jnp.asarray(target, jnp.float32), jnp.zeros(20, jnp.float32))
    solution = solve(*args)
    np.testing.assert_allclose(np.asarray(solution.rotation), np.eye(3), atol=1e-6)
    np.testing.assert_allclose(np.asarray(solution.quaternion), [1, 0, 0, 0], atol=1e-6)
    grads = jax.jit(jax.grad(loss_of(g.wahba, jnp.asarray(rng.normal(size=(3, 3)))), argnums=(0, 1, 2)))(*args)
    for grad in grads:
        assert np.all(np.isfinite(np.asarray(grad)))


def test_parallel_vectors_give_the_smallest_rotation_with_finite_gradients():
    scipy_rotation = pytest.importorskip("scipy.spatial.transform").Rotation
    a, b = unit(np.array([0.2, -0.1, 1.0])), unit(np.array([-0.3, 0.25, 1.0]))
    source, target = np.tile(a, (6, 1)), np.tile(b, (6, 1))  # every pair the same: rank-one B
    weights = np.linspace(0.5, 2.0, 6)
    smallest = scipy_rotation.align_vectors(b, a)[0].as_matrix()  # one vector pair: the shortest rotation
    with jax.enable_x64(True):
        np.testing.assert_allclose(np.asarray(solve(source, target, weights).rotation), smallest, atol=1e-6)
    args = [jnp.asarray(x, jnp.float32) for x in (source, target, weights)]
    rotation = np.asarray(solve(*args).rotation)
    np.testing.assert_allclose(rotation @ a, b, atol=1e-5)  # float32: a rotation taking a to b
    grads = jax.jit(jax.grad(loss_of(g.wahba, jnp.asarray(np.eye(3))), argnums=(0, 1, 2)))(*args)
    for grad in grads:
        assert np.all(np.isfinite(np.asarray(grad)))
    # The answer does not depend on the weights of identical pairs: their gradient is ~0.
    assert np.max(np.abs(np.asarray(grads[2]))) < 1e-3


def test_top_eigenvector_jvp_is_bounded_for_a_repeated_eigenvalue():
    matrix = jnp.diag(jnp.array([1.0, 1.0, -0.5, -2.0]))  # the top eigenvalue is double
    tangent = jnp.asarray(np.random.default_rng(8).normal(size=(4, 4)), jnp.float32)
    _, d_q = jax.jvp(g.top_eigenvector, (matrix,), (tangent + tangent.T,))
    assert np.all(np.isfinite(np.asarray(d_q)))
    assert np.max(np.abs(np.asarray(d_q))) < 1e6


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match="weights"):
        g.wahba(jnp.zeros((5, 3)), jnp.zeros((5, 3)), jnp.zeros(4))
    with pytest.raises(ValueError, match="3, 3"):
        g.solve_attitude_profile(jnp.zeros((4, 4)))
    with pytest.raises(ValueError, match="axis"):
        g.fuse_attitude_profiles(jnp.zeros((2, 3, 3)), axis=-1)
