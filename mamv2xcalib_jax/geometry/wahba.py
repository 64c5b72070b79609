"""Weighted Wahba problem: the rotation that best maps one set of vectors onto another.

Given pairs (a_i, b_i) and weights w_i >= 0, find the rotation R minimising
sum_i w_i |b_i - R a_i|^2, i.e. maximising tr(R^T B) with the attitude profile matrix
B = sum_i w_i b_i a_i^T. Davenport's q-method solves it exactly: the optimal unit quaternion is
the eigenvector of the largest eigenvalue of the symmetric 4x4 matrix

    K = [[tr B, z^T], [z, B + B^T - tr(B) I]],  z = (B21 - B12, B02 - B20, B10 - B01)

(Hamilton quaternions (w, x, y, z) acting as R p = q (0, p) q*, the convention of
``geometry.rotations``). The method has no singularity at 180 deg.

Because B is linear in the weights, several frames or iterations fuse exactly by summing their
profile matrices before one solve (:func:`fuse_attitude_profiles`).

Degenerate problems. A small prior toward the identity, ``prior * |B|_F + 1e-12`` times the
identity added to B, breaks ties: all weights zero gives the identity; parallel vectors (every a_i
along one direction, every b_i along another) give the smallest rotation taking one direction to
the other (in float32 only approximately: the tie is resolved at the prior's scale). The gradient of
the eigenvector divides by the gaps between the largest eigenvalue and the others; each gap is
floored at 1e-4 of the eigenvalue spread plus 1e-6, so gradients stay finite when the top
eigenvalue is (nearly) repeated: exact where the problem determines the rotation, bounded where it
does not. Weights are meant of order one per pair or more (a total weight far below 1e-6 behaves
like zero weight).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mamv2xcalib_jax.geometry.rotations import quaternion_to_matrix

_PRIOR_FLOOR = 1e-12  # the prior when B = 0: K = diag(3, -1, -1, -1) * 1e-12, whose top eigenvector is the identity
_GAP_RELATIVE, _GAP_FLOOR = 1e-4, 1e-6


class WahbaSolution(NamedTuple):
    rotation: jax.Array  # [..., 3, 3], R with b ~ R a
    quaternion: jax.Array  # [..., 4] unit (w, x, y, z), w >= 0


def attitude_profile(source: jax.Array, target: jax.Array, weights: jax.Array) -> jax.Array:
    """B = sum_i w_i b_i a_i^T, the data of a weighted Wahba problem.

    Args: source (a): [..., N, 3]; target (b): [..., N, 3]; weights: [..., N] (>= 0).
    Returns: [..., 3, 3].
    """
    if source.shape[-1] != 3 or target.shape != source.shape or weights.shape != source.shape[:-1]:
        raise ValueError(
            f"attitude_profile needs source and target [..., N, 3] and weights [..., N]; got {source.shape}, "
            f"{target.shape}, {weights.shape}"
        )
    return jnp.einsum("...n,...ni,...nj->...ij", weights, target, source)


def davenport_matrix(profile: jax.Array) -> jax.Array:
    """Davenport's K of an attitude profile matrix (see the module docstring). [..., 3, 3] -> [..., 4, 4].

    q^T K q = tr(R(q)^T B) for every unit quaternion q.
    """
    trace = jnp.trace(profile, axis1=-2, axis2=-1)
    z = jnp.stack(
        [profile[..., 2, 1] - profile[..., 1, 2], profile[..., 0, 2] - profile[..., 2, 0],
         profile[..., 1, 0] - profile[..., 0, 1]], axis=-1)
    lower = profile + jnp.swapaxes(profile, -1, -2) - trace[..., None, None] * jnp.eye(3, dtype=profile.dtype)
    top = jnp.concatenate([trace[..., None], z], axis=-1)[..., None, :]  # [..., 1, 4]
    bottom = jnp.concatenate([z[..., :, None], lower], axis=-1)  # [..., 3, 4]
    return jnp.concatenate([top, bottom], axis=-2)


def _canonical_top_eigenvector(vectors: jax.Array) -> jax.Array:
    q = vectors[..., :, -1]  # eigh sorts ascending
    return jnp.where(q[..., :1] < 0, -q, q)


@jax.custom_jvp
def top_eigenvector(matrix: jax.Array) -> jax.Array:
    """Unit eigenvector of the largest eigenvalue of a symmetric 4x4 matrix, first component >= 0.

    Its derivative is first-order perturbation theory, dq = sum_j v_j (v_j^T dK q) / (l_top - l_j),
    with every gap floored (module docstring), so it stays finite for repeated eigenvalues.
    Args: matrix: [..., 4, 4] symmetric. Returns: [..., 4].
    """
    return _canonical_top_eigenvector(jnp.linalg.eigh(matrix)[1])


@top_eigenvector.defjvp
def _top_eigenvector_jvp(primals, tangents):
    (matrix,), (d_matrix,) = primals, tangents
    values, vectors = jnp.linalg.eigh(matrix)
    q = _canonical_top_eigenvector(vectors)
    gaps = values[..., -1:] - values  # [..., 4], the last one 0
    floor = _GAP_RELATIVE * (values[..., -1:] - values[..., :1]) + _GAP_FLOOR
    inverse_gaps = jnp.where(jnp.arange(4) < 3, 1.0 / jnp.maximum(gaps, floor), 0.0)
    coupling = jnp.einsum("...ij,...ik,...k->...j", vectors, d_matrix, q)  # v_j^T dK q
    return q, jnp.einsum("...ij,...j->...i", vectors, coupling * inverse_gaps)


def solve_attitude_profile(profile: jax.Array, prior: float = 1e-6) -> WahbaSolution:
    """The rotation maximising tr(R^T B) (Davenport's q-method, with the identity prior).

    Args: profile: B [..., 3, 3]; prior: weight of the tie-breaking prior toward the identity,
      relative to |B|_F (module docstring). Returns: :class:`WahbaSolution`.
    """
    if profile.shape[-2:] != (3, 3):
        raise ValueError(f"the attitude profile matrix must be [..., 3, 3], got {profile.shape}")
    squared = jnp.sum(profile * profile, axis=(-2, -1))
    scale = jnp.where(squared > 0, jnp.sqrt(jnp.where(squared > 0, squared, 1.0)), 0.0)  # |B|_F, gradient 0 at B = 0
    regularised = profile + (prior * scale + _PRIOR_FLOOR)[..., None, None] * jnp.eye(3, dtype=profile.dtype)
    q = top_eigenvector(davenport_matrix(regularised))
    return WahbaSolution(rotation=quaternion_to_matrix(q), quaternion=q)


def wahba(source: jax.Array, target: jax.Array, weights: jax.Array, prior: float = 1e-6) -> WahbaSolution:
    """The rotation R minimising sum_i w_i |b_i - R a_i|^2 (for unit vectors: Wahba's problem).

    Vectors need not be unit length (a longer pair counts more); pass unit bearings for the
    classical problem. Zero weights, parallel vectors and 180-degree answers are handled as the
    module docstring says.
    Args: source (a): [..., N, 3]; target (b): [..., N, 3]; weights: [..., N] (>= 0).
    Returns: :class:`WahbaSolution` (rotation [..., 3, 3], quaternion [..., 4]).
    """
    return solve_attitude_profile(attitude_profile(source, target, weights), prior)


def fuse_attitude_profiles(profiles: jax.Array, axis: int = -3, prior: float = 1e-6) -> WahbaSolution:
    """One rotation from several problems (frames, iterations) that share it: their profile
    matrices summed along ``axis``, then one solve. Weight a problem by scaling its matrix.

    Args: profiles: [..., T, ..., 3, 3] with the T axis at ``axis`` (default: just before the
      matrix axes). Returns: :class:`WahbaSolution` without the T axis.
    """
    if profiles.shape[-2:] != (3, 3) or axis % profiles.ndim >= profiles.ndim - 2:
        raise ValueError(f"profiles must be [..., T, ..., 3, 3] with T at axis {axis}, got {profiles.shape}")
    return solve_attitude_profile(jnp.sum(profiles, axis=axis), prior)
