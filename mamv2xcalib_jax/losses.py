"""Training losses as pure JAX functions.

Quaternions are (w, x, y, z); ``prediction`` and ``target`` are the rotation that corrects
the perturbation (the network's output convention). Every loss takes ``(prediction, target, ...)``
in that order, as do the metrics. All losses reduce only where stated, so they compose under
``jax.vmap`` and inside a user's own loss; their weights may be traced values (no Python branch
on them), so they can be swept or scheduled under ``jax.jit``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mamv2xcalib_jax.geometry.rotations import (
    quaternion_conjugate,
    quaternion_multiply,
    quaternion_to_matrix,
    safe_norm,
)
from mamv2xcalib_jax.geometry.transforms import rotate_points


def masked_mean(values: jax.Array, weights: jax.Array | None = None, axis: int = -1) -> jax.Array:
    """Weighted mean sum(w x) / sum(w) of ``values`` over ``axis``; 0 where the weights sum to 0.

    Args: values: [..., N]; weights: optional bool mask or non-negative float weights,
      broadcast to ``values`` (0 for padding). Returns: [...].
    """
    if weights is None:
        return jnp.mean(values, axis=axis)
    w = jnp.broadcast_to(jnp.asarray(weights).astype(values.dtype), values.shape)
    total = jnp.sum(w, axis=axis)
    nonzero = total > 0
    return jnp.where(nonzero, jnp.sum(values * w, axis=axis) / jnp.where(nonzero, total, 1.0), 0.0)


def quaternion_angle(prediction: jax.Array, target: jax.Array) -> jax.Array:
    """Geodesic angle between two rotations, 2 atan2(|v|, |w|) of prediction * conj(target), in radians.

    Symmetric; invariant to the sign and the scale of either quaternion; its gradient is finite
    at zero error. Args: prediction, target: [..., 4]. Returns: [...].
    """
    difference = quaternion_multiply(prediction, quaternion_conjugate(target))
    return 2.0 * jnp.arctan2(safe_norm(difference[..., 1:]), jnp.abs(difference[..., 0]))


def point_cloud_loss(
    prediction: jax.Array, target: jax.Array, points: jax.Array, mask: jax.Array | None = None
) -> jax.Array:
    """Mean distance in metres that the residual rotation moves the points.

    The residual is R_res = R(target)^T R(prediction); the loss is mean_i |R_res p_i - p_i|, the
    release's |inv(T_gt^-1 T_pred) p - p| for pure rotations.

    Args: prediction, target: [..., 4]; points: [..., N, 3] camera frame; mask: optional [..., N]
      bool/float weights of real points. Returns: [...].
    """
    residual = quaternion_multiply(quaternion_conjugate(target), prediction)
    R = quaternion_to_matrix(residual)
    moved = rotate_points(R, points)
    return masked_mean(safe_norm(moved - points), mask)


def calibration_loss(
    prediction: jax.Array,
    target: jax.Array,
    points: jax.Array | None = None,
    mask: jax.Array | None = None,
    rotation_weight: float | jax.Array = 0.9,
    point_weight: float | jax.Array = 0.1,
) -> jax.Array:
    """rotation_weight * quaternion_angle + point_weight * point_cloud_loss, per sample.

    Args: prediction, target: [..., 4]; points: optional [..., N, 3] (no point term if None);
      mask: optional [..., N]; rotation_weight, point_weight: scalars, may be traced.
    Returns: [...].
    """
    loss = rotation_weight * quaternion_angle(prediction, target)
    if points is not None:
        loss = loss + point_weight * point_cloud_loss(prediction, target, points, mask)
    return loss


def sequence_loss(
    predictions: jax.Array,
    target: jax.Array,
    points: jax.Array | None = None,
    mask: jax.Array | None = None,
    gamma: float | jax.Array = 0.8,
    rotation_weight: float | jax.Array = 0.9,
    point_weight: float | jax.Array = 0.1,
    sample_weights: jax.Array | None = None,
) -> jax.Array:
    """Weighted sum over iterations of the batch-mean calibration loss, weights gamma^(N-1-i).

    Args: predictions: [iters, B, 4]; target: [B, 4]; points: optional [B, N, 3];
      mask: optional [B, N]; gamma and the loss weights: scalars, may be traced;
      sample_weights: optional [B] (0 for padding samples).
    Returns: scalar.
    """
    per_sample = jax.vmap(lambda q: calibration_loss(q, target, points, mask, rotation_weight, point_weight))(
        predictions
    )  # [iters, B]
    return _iteration_weighted_sum(masked_mean(per_sample, sample_weights), gamma)


def _iteration_weighted_sum(per_iteration: jax.Array, gamma: float | jax.Array) -> jax.Array:
    """sum_i gamma^(N-1-i) per_iteration[i] (RAFT's weights: the last iteration counts most); gamma
    may be traced. [N] -> []."""
    iterations = per_iteration.shape[0]
    exponents = jnp.arange(iterations - 1, -1, -1, dtype=per_iteration.dtype)
    weights = jnp.asarray(gamma, per_iteration.dtype) ** exponents
    return jnp.sum(weights * per_iteration)


def flow_sequence_loss(
    flows: jax.Array, target: jax.Array, gamma: float = 0.8, sample_weights: jax.Array | None = None
) -> jax.Array:
    """RAFT's flow loss: sum over iterations, weights gamma^(N-1-i), of the batch-mean L1 flow error
    (mean over cells and both components).

    Args: flows: [iters, B, ..., h, w, 2]; target: [B, ..., h, w, 2], e.g. geometry.rotation_flow of
      the perturbation; sample_weights: optional [B] (0 for padding samples). Returns: scalar.
    """
    if flows.shape[1:] != target.shape:
        raise ValueError(f"flows [iters, *target.shape] needed, got flows {flows.shape} and target {target.shape}")
    per_sample = jnp.mean(jnp.abs(flows - target).reshape(flows.shape[:2] + (-1,)), axis=-1)  # [iters, B]
    return _iteration_weighted_sum(masked_mean(per_sample, sample_weights), gamma)
