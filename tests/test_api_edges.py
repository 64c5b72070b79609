"""The public API's sharp edges: weighted means, traced loss weights, one argument order,
gradients of the rotation angle at the identity, the zero quaternion, the depth map's gradient,
and init_variables tracing once."""

import dataclasses
import inspect

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax import geometry as g
from mamv2xcalib_jax.losses import calibration_loss, masked_mean, point_cloud_loss, quaternion_angle, sequence_loss
from mamv2xcalib_jax.metrics import rotation_errors
from mamv2xcalib_jax.models import network
from mamv2xcalib_jax.models.config import ModelConfig


def unit(q):
    q = np.asarray(q, np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def skew(v):
    """[3] -> [3, 3] cross-product matrix, [v]x w = v x w."""
    x, y, z = v[0], v[1], v[2]
    zero = jnp.zeros_like(x)
    return jnp.stack([jnp.stack([zero, -z, y]), jnp.stack([z, zero, -x]), jnp.stack([-y, x, zero])])


def axis_angle_matrix(axis, angle):
    """Rodrigues' formula: rotation by ``angle`` about the unit ``axis``."""
    K = skew(axis)
    return jnp.eye(3, dtype=K.dtype) + jnp.sin(angle) * K + (1.0 - jnp.cos(angle)) * K @ K


# masked_mean ----------------------------------------------------------------------------------


def test_masked_mean_with_float_weights_is_the_weighted_mean():
    rng = np.random.default_rng(0)
    values = rng.normal(size=(3, 7)).astype(np.float32)
    weights = rng.uniform(0.0, 0.05, size=(3, 7)).astype(np.float32)  # each row sums below 1
    weights[1, :3] = 0.0
    expected = np.sum(weights * values, axis=-1) / np.sum(weights, axis=-1)
    np.testing.assert_allclose(np.asarray(jax.jit(masked_mean)(values, weights)), expected, rtol=1e-5)
    # A boolean mask is the same as 0/1 weights; all-zero weights give 0 with a finite gradient.
    mask = rng.uniform(size=(3, 7)) > 0.5
    np.testing.assert_allclose(np.asarray(masked_mean(values, mask)), np.asarray(masked_mean(values, mask * 1.0)))
    zero = jnp.zeros(7)
    assert float(masked_mean(values[0], zero)) == 0.0
    grad = jax.grad(lambda v, w: masked_mean(v, w), argnums=(0, 1))(jnp.asarray(values[0]), zero)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in grad)
    # Scaling all the weights does not change the mean.
    np.testing.assert_allclose(np.asarray(masked_mean(values, 1e-3 * weights)), expected, rtol=1e-4)


# loss weights under jit -----------------------------------------------------------------------


def test_loss_weights_may_be_traced_values_under_jit():
    rng = np.random.default_rng(1)
    target = jnp.asarray(unit(rng.normal(size=(4, 4))), jnp.float32)
    predictions = jnp.asarray(unit(np.asarray(target) + 0.2 * rng.normal(size=(3, 4, 4))), jnp.float32)
    points = jnp.asarray(rng.normal(size=(4, 10, 3)) * 5, jnp.float32)
    mask = jnp.asarray(rng.uniform(size=(4, 10)) > 0.2)
    angles = np.asarray(quaternion_angle(predictions, target))  # [iters, B]
    moved = np.asarray(point_cloud_loss(predictions, target, points, mask))  # [iters, B]

    per_sample = jax.jit(lambda rw, pw: calibration_loss(predictions[0], target, points, mask, rw, pw))
    for rw, pw in ((0.9, 0.1), (0.25, 0.0), (0.0, 2.0)):
        np.testing.assert_allclose(np.asarray(per_sample(rw, pw)), rw * angles[0] + pw * moved[0], rtol=1e-5,
                                   atol=1e-6)
    total = jax.jit(lambda gamma, rw, pw: sequence_loss(predictions, target, points, mask, gamma, rw, pw))
    for gamma, rw, pw in ((0.8, 0.9, 0.1), (0.5, 1.0, 0.0)):
        weights = gamma ** np.arange(2, -1, -1)
        expected = np.sum(weights * np.mean(rw * angles + pw * moved, axis=1))
        np.testing.assert_allclose(float(total(gamma, rw, pw)), expected, rtol=1e-5)
    # The weights are differentiable too (e.g. a learned balance).
    grad = jax.grad(lambda pw: jnp.sum(calibration_loss(predictions[0], target, points, mask, 0.9, pw)))(0.3)
    np.testing.assert_allclose(float(grad), np.sum(moved[0]), rtol=1e-5)


# one argument order ---------------------------------------------------------------------------


@pytest.mark.parametrize("fn", [quaternion_angle, point_cloud_loss, calibration_loss, sequence_loss, rotation_errors])
def test_every_loss_and_metric_takes_prediction_then_target(fn):
    first, second = list(inspect.signature(fn).parameters)[:2]
    assert first in ("prediction", "predictions") and second == "target", fn.__name__


def test_losses_called_by_keyword_agree_with_each_other():
    rng = np.random.default_rng(2)
    target = jnp.asarray(unit(rng.normal(size=(3, 4))), jnp.float32)
    prediction = jnp.asarray(unit(np.asarray(target) + 0.1 * rng.normal(size=(3, 4))), jnp.float32)
    points = jnp.asarray(rng.normal(size=(3, 6, 3)), jnp.float32)
    per_sample = calibration_loss(prediction=prediction, target=target, points=points)
    moved = point_cloud_loss(prediction=prediction, target=target, points=points)
    angle = quaternion_angle(prediction=prediction, target=target)
    np.testing.assert_allclose(np.asarray(per_sample), np.asarray(0.9 * angle + 0.1 * moved), rtol=1e-6)
    single = sequence_loss(predictions=prediction[None], target=target, points=points)
    np.testing.assert_allclose(float(single), float(jnp.mean(per_sample)), rtol=1e-6)
    errors = rotation_errors(prediction=prediction, target=target)
    np.testing.assert_allclose(np.asarray(errors["total"]), np.rad2deg(np.asarray(angle)), rtol=1e-5)


# rotation_angle at and near the identity ------------------------------------------------------


@pytest.mark.parametrize("angle", [1e-4, 1e-5, 1e-6, 1e-7, 1e-8])
def test_rotation_angle_value_and_slope_near_the_identity(angle):
    with jax.enable_x64(True):
        axis = jnp.asarray(unit([0.3, -0.5, 0.8]))
        along = jax.jit(jax.value_and_grad(lambda t: g.rotation_angle(axis_angle_matrix(axis, t))))
        value, slope = along(jnp.float64(angle))
        np.testing.assert_allclose(float(value), angle, rtol=1e-9)
        np.testing.assert_allclose(float(slope), 1.0, rtol=1e-9)  # d|t|/dt


@pytest.mark.parametrize("angle", [1e-8, 1e-6, 1e-4, 0.5, 2.0, 3.1])
def test_rotation_angle_directional_derivative_is_the_axis_component(angle):
    # Moving R by R [w]x changes its angle by n . w (n its axis); the other components of w
    # turn the axis. An independent closed form, checked along three tangent directions.
    with jax.enable_x64(True):
        n = jnp.asarray(unit([0.2, 0.9, -0.4]))
        R = axis_angle_matrix(n, jnp.float64(angle))
        for w in np.random.default_rng(3).normal(size=(3, 3)):
            _, derivative = jax.jvp(g.rotation_angle, (R,), (R @ skew(jnp.asarray(w)),))
            np.testing.assert_allclose(float(derivative), float(n @ w), rtol=1e-7, atol=1e-12)


@pytest.mark.parametrize("angle", [1e-4, 0.5])
def test_rotation_angle_gradient_matches_central_differences(angle):
    with jax.enable_x64(True):
        R = np.asarray(axis_angle_matrix(jnp.asarray(unit([1.0, 2.0, -2.0])), jnp.float64(angle)))
        grad = np.asarray(jax.jit(jax.grad(g.rotation_angle))(jnp.asarray(R)))
        h = 1e-9
        numeric = np.zeros((3, 3))
        for i in range(3):
            for j in range(3):
                step = np.zeros((3, 3))
                step[i, j] = h
                numeric[i, j] = (float(g.rotation_angle(R + step)) - float(g.rotation_angle(R - step))) / (2 * h)
        np.testing.assert_allclose(grad, numeric, atol=1e-6)


def test_rotation_angle_gradient_at_exactly_the_identity_is_zero():
    # The angle has a cone-shaped minimum there; 0 is its smallest subgradient.
    for dtype in (jnp.float32, jnp.float64):
        with jax.enable_x64(dtype == jnp.float64):
            eye = jnp.eye(3, dtype=dtype)
            assert float(g.rotation_angle(eye)) == 0.0
            np.testing.assert_array_equal(np.asarray(jax.jit(jax.grad(g.rotation_angle))(eye)), np.zeros((3, 3)))
            # Through a parametrisation too: the gradient of the angle of exp([t a]x) at t = 0.
            slope = jax.grad(lambda t: g.rotation_angle(axis_angle_matrix(jnp.asarray([0.0, 0.6, 0.8], dtype), t)))
            assert float(slope(jnp.asarray(0.0, dtype))) == 0.0


def test_quaternion_to_matrix_of_zero_is_the_identity_with_a_finite_gradient():
    q = jnp.array([[0.0, 0.0, 0.0, 0.0], [0.9, 0.1, -0.3, 0.2]])
    R = jax.jit(g.quaternion_to_matrix)(q)
    np.testing.assert_array_equal(np.asarray(R[0]), np.eye(3))
    np.testing.assert_allclose(np.asarray(R[1]), np.asarray(g.quaternion_to_matrix(q[1] * 7.0)), atol=1e-6)
    grad = jax.grad(lambda x: jnp.sum(jnp.sin(g.quaternion_to_matrix(x))))(q)
    assert np.all(np.isfinite(np.asarray(grad)))
    np.testing.assert_array_equal(np.asarray(grad[0]), np.zeros(4))


# depth_map's gradient with respect to a rotation ----------------------------------------------

K = np.array([[40.0, 0.0, 16.0], [0.0, 40.0, 12.0], [0.0, 0.0, 1.0]])
HEIGHT, WIDTH, MAX_DEPTH = 24, 32, 80.0


def numpy_euler(a):
    rx, ry, rz = a
    Rx = np.array([[1, 0, 0], [0, np.cos(rx), -np.sin(rx)], [0, np.sin(rx), np.cos(rx)]])
    Ry = np.array([[np.cos(ry), 0, np.sin(ry)], [0, 1, 0], [-np.sin(ry), 0, np.cos(ry)]])
    Rz = np.array([[np.cos(rz), -np.sin(rz), 0], [np.sin(rz), np.cos(rz), 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def test_depth_map_gradient_is_that_of_the_winning_depths_only():
    rng = np.random.default_rng(4)
    a0 = np.array([0.02, -0.03, 0.05])
    # Points that land on pixel centres after the rotation a0, 2 or 3 per pixel at distinct depths
    # (some beyond max_depth, where the clip stops the gradient), so no float rounding moves a
    # point across a pixel edge.
    pixels = rng.choice(HEIGHT * WIDTH, size=60, replace=False)
    rows, cols = np.repeat(pixels // WIDTH, 3), np.repeat(pixels % WIDTH, 3)
    depth = rng.uniform(2.0, 100.0, size=rows.size)
    keep = np.ones(rows.size, bool)
    keep[2::3] = rng.uniform(size=rows.size // 3) > 0.5
    rows, cols, depth = rows[keep], cols[keep], depth[keep]
    rays = np.linalg.solve(K, np.stack([cols + 0.5, rows + 0.5, np.ones_like(depth)]))  # [3, N], z = 1
    points = (numpy_euler(a0).T @ (rays * depth)).T  # [N, 3], before the rotation
    pixel_weights = rng.uniform(0.5, 1.5, size=(HEIGHT, WIDTH, 1))

    def weighted_image(a):
        R = g.euler_xyz_to_matrix(a)
        return jnp.sum(pixel_weights * g.depth_map(g.rotate_points(R, jnp.asarray(points, jnp.float32)), K, HEIGHT,
                                                   WIDTH, MAX_DEPTH))

    grad = np.asarray(jax.jit(jax.grad(weighted_image))(jnp.asarray(a0, jnp.float32)))

    # Brute force: each pixel's nearest point; the gradient is sum over winners under the clip of
    # weight / max_depth * dz/da, dz/da by float64 central differences.
    winners = {}
    for index, (r, c, z) in enumerate(zip(rows, cols, depth)):
        if (r, c) not in winners or z < depth[winners[(r, c)]]:
            winners[(r, c)] = index
    expected = np.zeros(3)
    h = 1e-6
    for (r, c), index in winners.items():
        if depth[index] >= MAX_DEPTH:
            continue
        for k in range(3):
            step = np.eye(3)[k] * h
            dz = ((numpy_euler(a0 + step) @ points[index])[2] - (numpy_euler(a0 - step) @ points[index])[2]) / (2 * h)
            expected[k] += pixel_weights[r, c, 0] / MAX_DEPTH * dz
    np.testing.assert_allclose(grad, expected, rtol=1e-4, atol=1e-5)
    # A rotation about the optical axis (rz, applied last) moves every pixel but no depth: exactly 0.
    assert grad[2] == 0.0 and abs(grad[0]) > 0.1 and abs(grad[1]) > 0.1


# init_variables traces once -------------------------------------------------------------------


def test_init_variables_traces_once_per_config_and_stage(monkeypatch):
    traces = []
    build = network.build_model
    monkeypatch.setattr(network, "build_model", lambda config, stage: traces.append(stage) or build(config, stage))
    # Sizes no other test uses, so the first call here is this config's first trace.
    config = ModelConfig(height=16, width=24, iters_stage1=1, encoder_widths=(4, 4, 4, 6), feature_dim=4,
                         hidden_dim=4, context_dim=4, corr_levels=1, corr_radius=1, motion_dims=(4, 4, 4, 4, 4),
                         flow_head_dim=4, stage1_head_dims=(4,), gru_unroll=True)

    def shapes(c, seed):
        return jax.eval_shape(lambda key: network.init_variables(c, 1, key), jax.random.PRNGKey(seed))

    first = shapes(config, 0)
    assert traces == [1]
    again = shapes(config, 1)
    shapes(dataclasses.replace(config), 2)  # an equal config object
    assert traces == [1]
    assert jax.tree.structure(first) == jax.tree.structure(again)
    shapes(dataclasses.replace(config, hidden_dim=6), 0)  # another config is another network
    assert traces == [1, 1]
