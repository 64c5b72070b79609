"""Rotations as pure JAX functions: quaternions (w, x, y, z), Euler angles, perturbations.

Every function broadcasts over leading batch dimensions and is safe under ``jax.jit``,
``jax.vmap`` and ``jax.grad``. Quaternions are Hamilton products, scalar first; a unit
quaternion q rotates a vector p as q * (0, p) * conj(q).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def quaternion_multiply(q: jax.Array, r: jax.Array) -> jax.Array:
    """Hamilton product q * r.

    Args: q, r: [..., 4] (w, x, y, z). Returns: [..., 4].
    """
    w1, x1, y1, z1 = jnp.moveaxis(q, -1, 0)
    w2, x2, y2, z2 = jnp.moveaxis(r, -1, 0)
    return jnp.stack(
        [
            w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2,
            w1 * x2 + x1 * w2 + y1 * z2 - z1 * y2,
            w1 * y2 - x1 * z2 + y1 * w2 + z1 * x2,
            w1 * z2 + x1 * y2 - y1 * x2 + z1 * w2,
        ],
        axis=-1,
    )


def quaternion_conjugate(q: jax.Array) -> jax.Array:
    """Conjugate (w, -x, -y, -z); the inverse of a unit quaternion. [..., 4] -> [..., 4]."""
    q = jnp.asarray(q)
    return q * jnp.array([1.0, -1.0, -1.0, -1.0], dtype=q.dtype)


def normalize_quaternion(q: jax.Array, canonical: bool = True) -> jax.Array:
    """q / ||q|| over the last axis (0 stays 0). [..., 4] -> [..., 4].

    ``canonical`` also flips the sign to w >= 0 (the canonical one of the pair q, -q); network
    heads leave it off, since the flip has no gradient across w = 0.
    """
    q = q * jax.lax.rsqrt(jnp.maximum(jnp.sum(q * q, axis=-1, keepdims=True), 1e-24))
    return jnp.where(q[..., :1] < 0, -q, q) if canonical else q


def safe_norm(x: jax.Array, axis: int = -1, eps: float = 1e-12) -> jax.Array:
    """Euclidean norm, 0 where the squared norm is <= ``eps``, with gradient 0 (not NaN) there.

    [..., D] -> [...]. ``eps=0`` keeps the exact norm of every non-zero vector.
    """
    squared = jnp.sum(x * x, axis=axis)
    nonzero = squared > eps
    return jnp.where(nonzero, jnp.sqrt(jnp.where(nonzero, squared, 1.0)), 0.0)


def quaternion_to_matrix(q: jax.Array) -> jax.Array:
    """Rotation matrix of a quaternion (normalised first). [..., 4] -> [..., 3, 3].

    The zero quaternion, which is no rotation, gives the identity with a zero gradient (finite,
    not NaN), so padding or a collapsed network output cannot poison a batch.
    """
    nonzero = jnp.any(q != 0, axis=-1, keepdims=True)
    safe = jnp.where(nonzero, q, 1.0)  # no 0 / 0, in the value or the gradient
    q = jnp.where(nonzero, safe / jnp.linalg.norm(safe, axis=-1, keepdims=True), 0.0)
    w, x, y, z = jnp.moveaxis(q, -1, 0)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return jnp.stack([jnp.stack(row, axis=-1) for row in rows], axis=-2)


def matrix_to_quaternion(R: jax.Array) -> jax.Array:
    """Unit quaternion (w >= 0) of a rotation matrix, robust at every angle up to 180 deg.

    Each of the four components is recovered from the diagonal; the one with the largest
    magnitude is used to divide the off-diagonal terms (Shepperd's method), so no division
    by a small number happens near 180 deg.

    Args: R: [..., 3, 3]. Returns: [..., 4] (w, x, y, z).
    """
    m00, m11, m22 = R[..., 0, 0], R[..., 1, 1], R[..., 2, 2]
    # 4 * component^2 for w, x, y, z.
    squares = jnp.stack(
        [1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22], axis=-1
    )
    magnitudes = jnp.sqrt(jnp.maximum(squares, 1e-12))
    d21 = R[..., 2, 1] - R[..., 1, 2]
    d02 = R[..., 0, 2] - R[..., 2, 0]
    d10 = R[..., 1, 0] - R[..., 0, 1]
    s01 = R[..., 0, 1] + R[..., 1, 0]
    s02 = R[..., 0, 2] + R[..., 2, 0]
    s12 = R[..., 1, 2] + R[..., 2, 1]
    a, b, c, d = jnp.moveaxis(magnitudes, -1, 0)
    # Candidate i holds 4*q_i*q (scaled by q_i); dividing by 2|q_i| gives +-q.
    candidates = jnp.stack(
        [
            jnp.stack([a * a, d21, d02, d10], axis=-1),
            jnp.stack([d21, b * b, s01, s02], axis=-1),
            jnp.stack([d02, s01, c * c, s12], axis=-1),
            jnp.stack([d10, s02, s12, d * d], axis=-1),
        ],
        axis=-2,
    ) / (2.0 * jnp.maximum(magnitudes, 0.1))[..., None]
    best = jnp.argmax(squares, axis=-1)
    q = jnp.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
    return normalize_quaternion(q)


def _axis_rotation(angle: jax.Array, axis: int) -> jax.Array:
    c, s = jnp.cos(angle), jnp.sin(angle)
    one, zero = jnp.ones_like(angle), jnp.zeros_like(angle)
    if axis == 0:
        rows = [[one, zero, zero], [zero, c, -s], [zero, s, c]]
    elif axis == 1:
        rows = [[c, zero, s], [zero, one, zero], [-s, zero, c]]
    else:
        rows = [[c, -s, zero], [s, c, zero], [zero, zero, one]]
    return jnp.stack([jnp.stack(row, axis=-1) for row in rows], axis=-2)


def euler_xyz_to_matrix(angles: jax.Array) -> jax.Array:
    """R = Rz(rz) . Ry(ry) . Rx(rx), the paper's perturbation convention.

    Args: angles: [..., 3] (rx, ry, rz) in radians. Returns: [..., 3, 3].
    """
    rx, ry, rz = jnp.moveaxis(angles, -1, 0)
    return _axis_rotation(rz, 2) @ _axis_rotation(ry, 1) @ _axis_rotation(rx, 0)


def matrix_to_euler_xyz(R: jax.Array) -> jax.Array:
    """Inverse of ``euler_xyz_to_matrix`` for |ry| < 90 deg. [..., 3, 3] -> [..., 3] radians."""
    rx = jnp.arctan2(R[..., 2, 1], R[..., 2, 2])
    ry = jnp.arcsin(jnp.clip(-R[..., 2, 0], -1.0, 1.0))
    rz = jnp.arctan2(R[..., 1, 0], R[..., 0, 0])
    return jnp.stack([rx, ry, rz], axis=-1)


def matrix_to_roll_pitch_yaw(R: jax.Array) -> jax.Array:
    """Roll, pitch, yaw in the evaluation's convention R = Rx(roll) . Ry(pitch) . Rz(yaw).

    This is how the release reads its errors: roll = atan2(-R12, R22), pitch = asin(R02),
    yaw = atan2(-R01, R00).

    Args: R: [..., 3, 3]. Returns: [..., 3] (roll, pitch, yaw) in radians.
    """
    roll = jnp.arctan2(-R[..., 1, 2], R[..., 2, 2])
    pitch = jnp.arcsin(jnp.clip(R[..., 0, 2], -1.0, 1.0))
    yaw = jnp.arctan2(-R[..., 0, 1], R[..., 0, 0])
    return jnp.stack([roll, pitch, yaw], axis=-1)


def rotation_angle(R: jax.Array) -> jax.Array:
    """Angle in [0, pi] of a rotation matrix, in radians. [..., 3, 3] -> [...].

    atan2(sin, cos) with sin * axis read from the skew part of R and cos from its trace. Unlike
    arccos of the trace, it keeps full precision near the identity (arccos reads angles below
    ~1e-8 rad as 0 in float64) and its gradient stays bounded there; at exactly the identity,
    where the angle has a cone-shaped minimum, the gradient is 0.
    """
    sin_axis = 0.5 * jnp.stack(
        [R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], axis=-1
    )
    cos = 0.5 * (jnp.trace(R, axis1=-2, axis2=-1) - 1.0)
    return jnp.arctan2(safe_norm(sin_axis, eps=0.0), cos)


def mean_quaternion(q: jax.Array, axis: int = -2) -> jax.Array:
    """Mean of nearby rotations as quaternions: each aligned to the first one's hemisphere
    (q and -q are one rotation), averaged and normalised (w >= 0).

    For rotations a few degrees apart this agrees with the chordal L2 mean to second order, and
    unlike an SVD or eigenvector mean its gradient stays finite when the rotations coincide.
    Args: q: [..., T, ..., 4] with the T axis at ``axis``. Returns: [..., 4].
    """
    q = jnp.moveaxis(q, axis, 0)
    signs = jnp.where(jnp.sum(q * q[:1], axis=-1, keepdims=True) < 0, -1.0, 1.0)
    return normalize_quaternion(jnp.mean(q * signs, axis=0))


def sample_rotation_perturbation(key: jax.Array, max_deg: float, shape: tuple[int, ...] = ()) -> jax.Array:
    """Euler angles (rx, ry, rz), each uniform in [-max_deg, max_deg] degrees.

    Args: key: PRNG key; max_deg: bound in degrees; shape: batch shape.
    Returns: [*shape, 3] angles in radians, for ``euler_xyz_to_matrix``.
    """
    bound = jnp.deg2rad(max_deg)
    return jax.random.uniform(key, (*shape, 3), minval=-bound, maxval=bound)


def axis_angle_to_matrix(rotvec: jax.Array) -> jax.Array:
    """so(3) exponential: the rotation by |w| radians about w / |w| (Rodrigues' formula).

    R = I + a [w]x + b [w]x^2 with a = sin(t) / t, b = (1 - cos(t)) / t^2, t = |w|; near t = 0 the
    coefficients come from their Taylor series, so the value and the gradient are exact at w = 0.
    Args: rotvec: [..., 3] radians. Returns: [..., 3, 3].
    """
    theta2 = jnp.sum(rotvec * rotvec, axis=-1)
    small = theta2 < 1e-6
    theta = jnp.sqrt(jnp.where(small, 1.0, theta2))
    a = jnp.where(small, 1.0 - theta2 / 6.0, jnp.sin(theta) / theta)
    b = jnp.where(small, 0.5 - theta2 / 24.0, (1.0 - jnp.cos(theta)) / jnp.where(small, 1.0, theta2))
    x, y, z = jnp.moveaxis(rotvec, -1, 0)
    zero = jnp.zeros_like(x)
    skew = jnp.stack([jnp.stack([zero, -z, y], -1), jnp.stack([z, zero, -x], -1), jnp.stack([-y, x, zero], -1)], -2)
    eye = jnp.eye(3, dtype=rotvec.dtype)
    return eye + a[..., None, None] * skew + b[..., None, None] * (skew @ skew)


def matrix_to_axis_angle(R: jax.Array) -> jax.Array:
    """so(3) logarithm: the rotation vector w with axis_angle_to_matrix(w) = R, |w| <= pi.

    Goes through the quaternion (robust at every angle): w = 2 atan2(|v|, s) v / |v| for q = (s, v),
    s >= 0. Args: R: [..., 3, 3]. Returns: [..., 3] radians.
    """
    q = matrix_to_quaternion(R)
    vector = q[..., 1:]
    norm2 = jnp.sum(vector * vector, axis=-1)
    small = norm2 < 1e-12
    norm = jnp.sqrt(jnp.where(small, 1.0, norm2))
    # 2 atan2(n, s) / n -> 2 / s as n -> 0.
    factor = jnp.where(small, 2.0 / q[..., 0], 2.0 * jnp.arctan2(norm, q[..., 0]) / norm)
    return factor[..., None] * vector
