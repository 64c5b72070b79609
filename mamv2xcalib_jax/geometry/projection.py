"""Pinhole projection and sparse depth maps (OpenCV camera: x right, y down, z forward).

A point projects to continuous pixel coordinates u = fx x / z + cx (column), v = fy y / z + cy
(row) and lands in pixel (floor(v), floor(u)); pixel (r, c) covers [c, c+1) x [r, r+1).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp

from mamv2xcalib_jax.geometry.transforms import rotate_points


def project_points(points_cam: jax.Array, K: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Project camera-frame points.

    Args: points_cam: [..., N, 3]; K: [..., 3, 3].
    Returns: pixels [..., N, 2] as (u, v) = (column, row), and depth z [..., N].
    Points with z <= 0 get non-finite or meaningless pixels; mask them with ``depth > 0``.
    """
    z = points_cam[..., 2]
    safe_z = jnp.where(z > 0, z, 1.0)
    homogeneous = rotate_points(K, points_cam)
    pixels = homogeneous[..., :2] / safe_z[..., None]
    return pixels, z


def scale_intrinsics(K: jax.Array, scale_x: float, scale_y: float) -> jax.Array:
    """Intrinsics of the same camera for an image resized by (scale_x, scale_y).

    With the pixel-area convention above, resizing maps u -> scale_x * u exactly, so fx, cx
    (and fy, cy) scale alike. K: [..., 3, 3] -> [..., 3, 3].
    """
    scale = jnp.array([[scale_x, scale_x, scale_x], [scale_y, scale_y, scale_y], [1.0, 1.0, 1.0]], K.dtype)
    return K * scale


def cropped_intrinsics(K: jax.Array, left: float, top: float) -> jax.Array:
    """Intrinsics of the same camera for the window of its image whose top-left corner is at pixel
    (left, top): u -> u - left, v -> v - top, so the principal point moves by the corner.
    K: [..., 3, 3] -> [..., 3, 3]."""
    shift = jnp.array([[1.0, 0.0, -left], [0.0, 1.0, -top], [0.0, 0.0, 1.0]], K.dtype)
    return shift @ K


def in_view(points_cam: jax.Array, K: jax.Array, height: int, width: int, valid: jax.Array | None = None) -> jax.Array:
    """Mask of points in front of the camera that land inside a height x width image.

    Args: points_cam: [N, 3]; K: [3, 3]; valid: optional [N] bool. Returns: [N] bool.
    """
    pixels, z = project_points(points_cam, K)
    u, v = pixels[..., 0], pixels[..., 1]
    mask = (z > 0) & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    return mask if valid is None else mask & valid


def depth_map(
    points_cam: jax.Array,
    K: jax.Array,
    height: int,
    width: int,
    max_depth: float = 80.0,
    valid: jax.Array | None = None,
) -> jax.Array:
    """Sparse, z-buffered depth image of a point cloud.

    The nearest point of each pixel wins. Values are depth / max_depth clipped to [0, 1];
    empty pixels are 0. Points behind the camera, outside the image or with ``valid=False``
    are dropped, so a fixed-size padded array traces once for clouds of any size. To get a
    smaller image, scale K with ``scale_intrinsics`` instead of resizing the result.

    Not differentiable with respect to where the points land: pixels are chosen by ``floor``, so
    the gradient with respect to the points (and so to a rotation applied to them) flows only into
    the depth values of the winning pixels, 1 / max_depth per unit of z below the clip, never into
    which pixels they are. A rotation about the optical axis, which moves every pixel and no
    depth, has gradient exactly 0. For a gradient with respect to the rotation, use a soft
    alignment objective (``mamv2xcalib_jax.refinement``).

    Args: points_cam: [N, 3] camera frame; K: [3, 3]; height, width: static ints;
      valid: optional [N] bool mask of real (non-padding) points.
    Returns: [height, width, 1] float32.
    """
    mask = in_view(points_cam, K, height, width, valid)
    pixels, z = project_points(points_cam, K)
    col = jnp.where(mask, jnp.floor(pixels[..., 0]), 0).astype(jnp.int32)
    row = jnp.where(mask, jnp.floor(pixels[..., 1]), 0).astype(jnp.int32)
    flat = jnp.where(mask, row * width + col, height * width)  # out of range: dropped
    nearest = jnp.full((height * width,), jnp.inf, jnp.float32)
    nearest = nearest.at[flat].min(z.astype(jnp.float32), mode="drop")
    image = jnp.where(jnp.isfinite(nearest), jnp.clip(nearest / max_depth, 0.0, 1.0), 0.0)
    return image.reshape(height, width, 1)


def mirrored_intrinsics(intrinsics: jax.Array, width: int) -> jax.Array:
    """The intrinsics of the left-right mirrored image: u -> width - u, i.e. the camera-frame
    points' x negated and cx -> width - cx (the skew changes sign). [..., 3, 3] -> [..., 3, 3]."""
    return intrinsics.at[..., 0, 2].set(width - intrinsics[..., 0, 2]).at[..., 0, 1].multiply(-1.0)


def rotation_homography(K: jax.Array, R: jax.Array) -> jax.Array:
    """Pixel map H = K R K^-1 induced by rotating the camera-frame points by R.

    A point p with pixel x ~ K p moves to pixel x' ~ K R p = H x, whatever its depth.
    Args: K: [..., 3, 3]; R: [..., 3, 3]. Returns: [..., 3, 3].
    """
    return K @ R @ jnp.linalg.inv(K)


def perturbed_depth(
    points: jax.Array,
    point_mask: jax.Array,
    rotation: jax.Array,
    intrinsics: jax.Array,
    height: int,
    width: int,
    max_depth: float = 80.0,
    rasterise: Callable[[jax.Array, jax.Array, jax.Array, jax.Array], jax.Array] | None = None,
    image_size: jax.Array | None = None,
) -> jax.Array:
    """Depth maps of camera-frame points rotated by one rotation per sample (z-buffered, on device).

    Training passes the batch's "rotation" (R_error); the evaluation cascade passes the residual
    rotation after each stage. Pure and jit/vmap-safe (height, width static).

    Args:
      points: [B, P, 3] or [B, T, P, 3] true camera frame; point_mask: [B, P] or [B, T, P] bool.
      rotation: [B, 3, 3], shared by the T frames of a sample.
      intrinsics: [B, 3, 3] or [B, T, 3, 3] at (height, width).
      rasterise: optional ``(points [P, 3], K [3, 3], valid [P], image_size [2]) -> [height, width, 1]``
        in place of the z-buffered :func:`depth_map` (e.g. the release's depth map); it gets
        ``image_size`` ([B, 2] or [B, T, 2]) frame by frame.
    Returns: [B, H, W, 1] or [B, T, H, W, 1] float32, depth / max_depth clipped to [0, 1], 0 where
      empty (or what ``rasterise`` makes).
    """
    lead = points.shape[:-2]
    R = rotation.reshape(rotation.shape[:1] + (1,) * (len(lead) - 1) + (3, 3))
    rotated = rotate_points(R, points).reshape(-1, *points.shape[-2:])
    if rasterise is None:
        rasterise = lambda p, K, m, size: depth_map(p, K, height, width, max_depth, m)  # noqa: E731
        sizes = jnp.zeros((rotated.shape[0], 2), jnp.int32)
    else:
        sizes = image_size.reshape(-1, 2)
    depth = jax.vmap(rasterise)(rotated, intrinsics.reshape(-1, 3, 3), point_mask.reshape(-1, points.shape[-2]), sizes)
    return depth.reshape(*lead, height, width, 1)
