"""The flow a rotation induces on a grid of pixels, and the rotation back from a flow.

A rotation R of the camera-frame points (p -> R p) moves the pixel of every point by the
homography H = K R K^-1, whatever its depth. On a grid (the network's feature map at stride s),
cell (r, c) covers the full-size pixels [s c, s c + s) x [s r, s r + s), so with the intrinsics
scaled to the grid, ``scale_intrinsics(K, 1/s, 1/s)``, its centre is (u, v) = (c + 0.5, r + 0.5):
the pixel-area convention of ``geometry.projection``. Flows are (du, dv) = (column, row) in cells,
[..., h, w, 2], like the network's cumulative flow.

The network's flow goes from the RGB features to the depth features, and the depth map is drawn
from the perturbed points R_error p; so its ideal flow is ``rotation_flow(R_error, K_grid, h, w)``,
and since its target is the correction R_error^T, the network's rotation is the conjugate of
``rotation_from_flow(...).quaternion``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from mamv2xcalib_jax.geometry.projection import rotation_homography
from mamv2xcalib_jax.geometry.wahba import WahbaSolution, attitude_profile, solve_attitude_profile


def cell_centres(height: int, width: int) -> jax.Array:
    """Pixel coordinates (u, v) = (c + 0.5, r + 0.5) of the cells of a height x width grid.

    Returns: float32 [height, width, 2].
    """
    rows, cols = jnp.meshgrid(jnp.arange(height, dtype=jnp.float32), jnp.arange(width, dtype=jnp.float32),
                              indexing="ij")
    return jnp.stack([cols, rows], axis=-1) + 0.5


def _homogeneous(pixels: jax.Array) -> jax.Array:
    return jnp.concatenate([pixels, jnp.ones_like(pixels[..., :1])], axis=-1)


def pixel_bearings(pixels: jax.Array, intrinsics: jax.Array) -> jax.Array:
    """Unit viewing directions K^-1 (u, v, 1) / |.| of pixels.

    Args: pixels: [..., N, 2] (u, v); intrinsics: [..., 3, 3]. Returns: [..., N, 3].
    """
    rays = jnp.einsum("...ij,...nj->...ni", jnp.linalg.inv(intrinsics), _homogeneous(pixels))
    return rays * jax.lax.rsqrt(jnp.sum(rays * rays, axis=-1, keepdims=True))


def rotation_flow(rotation: jax.Array, intrinsics: jax.Array, height: int, width: int) -> jax.Array:
    """The flow of every grid cell when the camera-frame points rotate by ``rotation``.

    Cell centre x moves to H x with H = K R K^-1 (module docstring). A cell whose ray rotates
    behind the camera (more than 90 deg off the optical axis) gets a meaningless flow.
    Args: rotation: [..., 3, 3]; intrinsics: [..., 3, 3] at the grid; height, width: static ints.
    Returns: [..., height, width, 2] (du, dv) in cells.
    """
    centres = cell_centres(height, width).reshape(-1, 2).astype(intrinsics.dtype)  # [hw, 2]
    moved = jnp.einsum("...ij,nj->...ni", rotation_homography(intrinsics, rotation), _homogeneous(centres))
    z = moved[..., 2:]
    flow = moved[..., :2] / jnp.where(z > 0, z, 1.0) - centres
    return flow.reshape(flow.shape[:-2] + (height, width, 2))


def _check_flow(flow: jax.Array, intrinsics: jax.Array, weights: jax.Array) -> None:
    if flow.ndim < 3 or flow.shape[-1] != 2 or weights.shape != flow.shape[:-1] or intrinsics.shape[-2:] != (3, 3):
        raise ValueError(
            f"need flow [..., h, w, 2], intrinsics [..., 3, 3] and weights [..., h, w]; got flow {flow.shape}, "
            f"intrinsics {intrinsics.shape}, weights {weights.shape}"
        )


def flow_attitude_profile(flow: jax.Array, intrinsics: jax.Array, weights: jax.Array) -> jax.Array:
    """Wahba's attitude profile matrix of a flow: each cell's bearing pair
    (K^-1 x, K^-1 (x + flow)), normalised, with the cell's weight.

    Sum these over frames or iterations that share one rotation and solve once with
    :func:`geometry.wahba.fuse_attitude_profiles`.
    Args: flow: [..., h, w, 2]; intrinsics: [..., 3, 3] at the grid; weights: [..., h, w] (>= 0).
    Returns: [..., 3, 3].
    """
    _check_flow(flow, intrinsics, weights)
    height, width = flow.shape[-3:-1]
    lead = flow.shape[:-3]
    centres = cell_centres(height, width).reshape(-1, 2).astype(flow.dtype)
    start = jnp.broadcast_to(centres, lead + (height * width, 2))
    end = start + flow.reshape(lead + (height * width, 2))
    return attitude_profile(pixel_bearings(start, intrinsics), pixel_bearings(end, intrinsics),
                            weights.reshape(lead + (height * width,)))


def rotation_from_flow(flow: jax.Array, intrinsics: jax.Array, weights: jax.Array,
                       prior: float = 1e-6) -> WahbaSolution:
    """The rotation R of the camera-frame points that best explains a flow (weighted Wahba).

    The inverse of :func:`rotation_flow`: ``rotation_from_flow(rotation_flow(R, K, h, w), K, w=1)``
    is R. All-zero weights give the identity (``geometry.wahba``).
    Args: flow: [..., h, w, 2]; intrinsics: [..., 3, 3] at the grid; weights: [..., h, w] (>= 0).
    Returns: :class:`WahbaSolution` (rotation [..., 3, 3], quaternion [..., 4]).
    """
    return solve_attitude_profile(flow_attitude_profile(flow, intrinsics, weights), prior)
