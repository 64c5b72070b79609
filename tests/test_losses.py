"""Losses against closed forms, the trace formula and finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from mamv2xcalib_jax import geometry as g
from mamv2xcalib_jax.losses import (
    calibration_loss,
    flow_sequence_loss,
    point_cloud_loss,
    quaternion_angle,
    sequence_loss,
)


def unit(q):
    q = np.asarray(q, np.float64)
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def test_quaternion_angle_equals_trace_angle_of_relative_rotation():
    rng = np.random.default_rng(0)
    q, r = unit(rng.normal(size=(100, 4))), unit(rng.normal(size=(100, 4)))
    R1, R2 = np.asarray(g.quaternion_to_matrix(q)), np.asarray(g.quaternion_to_matrix(r))
    trace_angle = np.arccos(np.clip((np.trace(np.swapaxes(R1, 1, 2) @ R2, axis1=1, axis2=2) - 1) / 2, -1, 1))
    got = np.asarray(jax.jit(quaternion_angle)(q.astype(np.float32), r.astype(np.float32)))
    np.testing.assert_allclose(got, trace_angle, atol=2e-3)
    # Sign and scale invariance.
    np.testing.assert_allclose(np.asarray(quaternion_angle(-3 * q, r)), got, atol=1e-5)


def test_point_cloud_loss_closed_form_for_a_rotation_about_z():
    # Rotating a point at radius rho about z by theta moves it by 2 rho sin(theta/2).
    theta = 0.3
    q_pred = jnp.array([np.cos(theta / 2), 0, 0, np.sin(theta / 2)], jnp.float32)
    q_gt = jnp.array([1.0, 0, 0, 0])
    points = jnp.array([[3.0, 4.0, 7.0], [0.0, 1.0, -2.0], [1.0, 0.0, 0.0]])
    expected = np.mean([5.0, 1.0, 1.0]) * 2 * np.sin(theta / 2)
    np.testing.assert_allclose(float(point_cloud_loss(q_pred, q_gt, points)), expected, rtol=1e-5)
    mask = jnp.array([True, False, True])
    np.testing.assert_allclose(float(point_cloud_loss(q_pred, q_gt, points, mask)), 3.0 * 2 * np.sin(theta / 2),
                               rtol=1e-5)


def test_losses_are_zero_with_finite_gradients_at_zero_error():
    q = jnp.asarray(unit([0.9, 0.2, -0.1, 0.3]), jnp.float32)
    points = jnp.asarray(np.random.default_rng(1).normal(size=(20, 3)) * 10, jnp.float32)
    fns = {
        "angle": lambda p: quaternion_angle(p, q),
        "points": lambda p: point_cloud_loss(p, q, points),
        "total": lambda p: calibration_loss(p, q, points),
    }
    for name, fn in fns.items():
        assert abs(float(fn(q))) < 1e-3, name
        grad = jax.grad(fn)(q)
        assert np.all(np.isfinite(np.asarray(grad))), name


@pytest.mark.parametrize("which", ["angle", "points", "total", "sequence"])
def test_loss_gradients_match_finite_differences(which):
    rng = np.random.default_rng(2)
    q_gt = jnp.asarray(unit(rng.normal(size=(3, 4))))
    q_pred = jnp.asarray(unit(np.asarray(q_gt) + 0.2 * rng.normal(size=(3, 4))))
    points = jnp.asarray(rng.normal(size=(3, 16, 3)) * 5)
    mask = jnp.asarray(rng.uniform(size=(3, 16)) > 0.3)
    fns = {
        "angle": lambda p: jnp.sum(quaternion_angle(p, q_gt)),
        "points": lambda p: jnp.sum(point_cloud_loss(p, q_gt, points, mask)),
        "total": lambda p: jnp.sum(calibration_loss(p, q_gt, points, mask)),
        "sequence": lambda p: sequence_loss(jnp.stack([p, p * 1.1, p + 0.05]), q_gt, points, mask),
    }
    with jax.enable_x64(True):
        check_grads(fns[which], (q_pred.astype(jnp.float64),), order=1, modes=["rev"], eps=1e-5, atol=1e-4, rtol=1e-4)


def test_sequence_loss_weights_iterations_geometrically():
    rng = np.random.default_rng(3)
    target = jnp.asarray(unit(rng.normal(size=(2, 4))), jnp.float32)
    predictions = jnp.asarray(unit(rng.normal(size=(4, 2, 4))), jnp.float32)
    expected = sum(0.8 ** (3 - i) * float(jnp.mean(calibration_loss(predictions[i], target))) for i in range(4))
    got = jax.jit(sequence_loss)(predictions, target)
    np.testing.assert_allclose(float(got), expected, rtol=1e-5)
    # Padding samples with weight 0 do not count.
    padded_pred = jnp.concatenate([predictions, predictions[:, :1]], axis=1)
    padded_target = jnp.concatenate([target, target[:1] * 0 + jnp.array([0.0, 1, 0, 0])], axis=0)
    weighted = sequence_loss(padded_pred, padded_target, sample_weights=jnp.array([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(float(weighted), expected, rtol=1e-5)


def test_flow_sequence_loss_is_the_gamma_weighted_mean_absolute_error_of_real_samples():
    rng = np.random.default_rng(5)
    flows = rng.normal(size=(3, 2, 4, 5, 2)).astype(np.float32)  # [iters, B, h, w, 2]
    target = rng.normal(size=(2, 4, 5, 2)).astype(np.float32)
    expected = 0.0
    for i in range(3):
        per_sample = [np.mean([abs(flows[i, b, r, c, k] - target[b, r, c, k])
                               for r in range(4) for c in range(5) for k in range(2)]) for b in range(2)]
        expected += 0.7 ** (2 - i) * np.mean(per_sample)
    got = jax.jit(flow_sequence_loss, static_argnames="gamma")(flows, target, gamma=0.7)
    np.testing.assert_allclose(float(got), expected, rtol=1e-5)
    padded = flow_sequence_loss(np.concatenate([flows, flows[:, :1] + 9.0], axis=1),
                                np.concatenate([target, target[:1]]), 0.7, jnp.array([1.0, 1.0, 0.0]))
    np.testing.assert_allclose(float(padded), expected, rtol=1e-5)
    # A stage-2 flow stack [iters, B, T, h, w, 2] against [B, T, h, w, 2].
    assert flow_sequence_loss(flows[:, :, None], target[:, None]).shape == ()
    with pytest.raises(ValueError, match="flows"):
        flow_sequence_loss(flows, target[:1])


def test_losses_vmap_over_a_batch():
    rng = np.random.default_rng(4)
    q_gt = jnp.asarray(unit(rng.normal(size=(5, 4))), jnp.float32)
    q_pred = jnp.asarray(unit(rng.normal(size=(5, 4))), jnp.float32)
    points = jnp.asarray(rng.normal(size=(5, 8, 3)), jnp.float32)
    vmapped = jax.vmap(calibration_loss)(q_pred, q_gt, points)
    np.testing.assert_allclose(np.asarray(vmapped), np.asarray(calibration_loss(q_pred, q_gt, points)), rtol=1e-5)
