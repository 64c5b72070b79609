"""Training losses as pure JAX functions.

Quaternions are (w, x, y, z); ``target`` and ``prediction`` are the rotation that corrects
the perturbation (the network's output convention). All losses reduce only where stated, so
they compose under ``jax.vmap`` and inside a user's own loss.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mamv2xcalib_jax.geometry.rotations import quaternion_conjugate, quaternion_multiply, quaternion_to_matrix


def safe_norm(x: jax.Array, axis: int = -1, eps: float = 1e-12) -> jax.Array:
    """Euclidean norm whose gradient is 0 (not NaN) at the zero vector. [..., D] -> [...]."""
    squared = jnp.sum(x * x, axis=axis)
    nonzero = squared > eps
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, squared, 1.0)), 0.0)


def masked_mean(values: jax.Array, weights: jax.Array | None = None, axis: int = -1) -> jax.Array:
    """Mean of ``values`` over ``axis`` weighted by ``weights`` (bool or float, broadcast to
    ``values``; 0 for padding), 0 where all weights are 0. [..., N] -> [...]."""
    if weights is None:
        return jnp.mean(values, axis=axis)
    w = jnp.broadcast_to(weights.astype(values.dtype), values.shape)
    return jnp.sum(values * w, axis=axis) / jnp.maximum(jnp.sum(w, axis=axis), 1.0)


def quaternion_angle(q: jax.Array, r: jax.Array) -> jax.Array:
    """Geodesic angle between two rotations, 2 atan2(|v|, |w|) of q * conj(r), in radians.

    Invariant to the sign and the scale of either quaternion; its gradient is finite at zero
    error. Args: q, r: [..., 4]. Returns: [...].
    """
    difference = quaternion_multiply(q, quaternion_conjugate(r))
    return 2.0 * jnp.arctan2(safe_norm(difference[..., 1:]), jnp.abs(difference[..., 0]))


def point_cloud_loss(
    points: jax.Array, q_gt: jax.Array, q_pred: jax.Array, mask: jax.Array | None = None
) -> jax.Array:
    """Mean distance in metres that the residual rotation moves the points.

    The residual is R_res = R(q_gt)^T R(q_pred); the loss is mean_i |R_res p_i - p_i|, the
    release's |inv(T_gt^-1 T_pred) p - p| for pure rotations.

    Args: points: [..., N, 3] camera frame; q_gt, q_pred: [..., 4]; mask: optional [..., N]
      bool/float weights of real points. Returns: [...].
    """
    residual = quaternion_multiply(quaternion_conjugate(q_gt), q_pred)
    R = quaternion_to_matrix(residual)
    moved = points @ jnp.swapaxes(R, -1, -2)
    return masked_mean(safe_norm(moved - points), mask)


def calibration_loss(
    q_gt: jax.Array,
    q_pred: jax.Array,
    points: jax.Array | None = None,
    mask: jax.Array | None = None,
    rotation_weight: float = 0.9,
    point_weight: float = 0.1,
) -> jax.Array:
    """rotation_weight * quaternion_angle + point_weight * point_cloud_loss, per sample.

    Args: q_gt, q_pred: [..., 4]; points: optional [..., N, 3] (no point term if None);
      mask: optional [..., N]. Returns: [...].
    """
    loss = rotation_weight * quaternion_angle(q_pred, q_gt)
    if points is not None and point_weight:
        loss = loss + point_weight * point_cloud_loss(points, q_gt, q_pred, mask)
    return loss


def sequence_loss(
    predictions: jax.Array,
    target: jax.Array,
    points: jax.Array | None = None,
    mask: jax.Array | None = None,
    gamma: float = 0.8,
    rotation_weight: float = 0.9,
    point_weight: float = 0.1,
    sample_weights: jax.Array | None = None,
) -> jax.Array:
    """Weighted sum over iterations of the batch-mean calibration loss, weights gamma^(N-1-i).

    Args: predictions: [iters, B, 4]; target: [B, 4]; points: optional [B, N, 3];
      mask: optional [B, N]; sample_weights: optional [B] (0 for padding samples).
    Returns: scalar.
    """
    per_sample = jax.vmap(lambda q: calibration_loss(target, q, points, mask, rotation_weight, point_weight))(
        predictions
    )  # [iters, B]
    return _iteration_weighted_sum(masked_mean(per_sample, sample_weights), gamma)


def _iteration_weighted_sum(per_iteration: jax.Array, gamma: float) -> jax.Array:
    """sum_i gamma^(N-1-i) per_iteration[i] (RAFT's weights: the last iteration counts most). [N] -> []."""
    iterations = per_iteration.shape[0]
    weights = gamma ** jnp.arange(iterations - 1, -1, -1, dtype=per_iteration.dtype)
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
