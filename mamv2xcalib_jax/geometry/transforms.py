"""Rigid transforms as 4x4 homogeneous matrices: T_a_to_b @ [p_a; 1] = [p_b; 1]."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def make_transform(R: jax.Array, t: jax.Array | None = None) -> jax.Array:
    """4x4 transform from a rotation [..., 3, 3] and a translation [..., 3] (zero if None)."""
    if t is None:
        t = jnp.zeros(R.shape[:-1], R.dtype)
    top = jnp.concatenate([R, t[..., :, None]], axis=-1)
    bottom = jnp.broadcast_to(jnp.array([0.0, 0.0, 0.0, 1.0], R.dtype), (*R.shape[:-2], 1, 4))
    return jnp.concatenate([top, bottom], axis=-2)


def compose_transforms(*transforms: jax.Array) -> jax.Array:
    """Product T1 @ T2 @ ... (apply the last first). Each [..., 4, 4]."""
    result = transforms[0]
    for T in transforms[1:]:
        result = result @ T
    return result


def invert_transform(T: jax.Array) -> jax.Array:
    """Inverse of a rigid transform using R^T, no general matrix inverse. [..., 4, 4]."""
    R_inv = jnp.swapaxes(T[..., :3, :3], -1, -2)
    t_inv = -(R_inv @ T[..., :3, 3:])[..., 0]
    return make_transform(R_inv, t_inv)


def transform_points(T: jax.Array, points: jax.Array) -> jax.Array:
    """Apply a transform to points. T: [..., 4, 4]; points: [..., N, 3] -> [..., N, 3]."""
    return rotate_points(T[..., :3, :3], points) + T[..., None, :3, 3]


def rotate_points(R: jax.Array, points: jax.Array) -> jax.Array:
    """Apply a 3x3 matrix to points (a rotation about the origin, or intrinsics): ``points @ R^T``.
    R: [..., 3, 3]; points: [..., N, 3] -> [..., N, 3]."""
    return points @ jnp.swapaxes(R, -1, -2)
