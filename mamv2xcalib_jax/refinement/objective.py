"""The alignment objective between image edges and projected LiDAR edges: pure JAX.

Every function is jit-, vmap- and grad-safe. Each LiDAR edge point is projected and samples an
image's attraction map bilinearly (a soft splat: the value and its gradient move continuously with
the projection), in the map's channel for the image orientation of the point's contour normal,
weighted by its edge strength. A frame's score is

    S = sum_i w_i v_i A(pi(K p_i)) / sum_i w_i   in [-1, 1],

with v_i a visibility that fades from 1 to 0 as a point nears the camera plane (points behind the
camera count 0, their pixels are never formed) and A = 0 outside the image. The maps of
``image_features.attraction_map`` are edge attraction minus its local mean, so a point scores
above 0 only when it is closer to an edge than chance. Robust by construction: the map is
bounded, so a LiDAR edge with no image edge near it (an outlier) adds a bounded, nearly constant
term and cannot drag the rotation; the normaliser is fixed, so turning points out of view (to 0,
chance level) never pays.

Rotations: the correction R_c is left-multiplied onto the extrinsic and turns the camera frame
about the camera centre, as the architecture notes define the perturbation (T_init = dT T_LC):
p_cam = R p + t becomes R_c (R p + t), i.e. R' = R_c R, t' = R_c t. The objective therefore takes
points already in the camera frame of the initial extrinsic and rotates them by R_c.

Composable pieces: ``sample_map`` (bilinear lookup), ``frame_score`` (one frame, points already in
the camera frame: bring your own transform), ``camera_score`` / ``camera_loss`` (a correction
shared by all frames of one camera).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from mamv2xcalib_jax.geometry.projection import project_points
from mamv2xcalib_jax.geometry.transforms import rotate_points


class EdgePoints(NamedTuple):
    """LiDAR edge points of the F frames of one camera, padded to N points (a pytree).

    Attributes:
      points: [F, N, 3] camera frame of the initial extrinsic.
      normals: [F, N, 3] unit contour normals (perpendicular to the ray), same frame.
      spans: [F, N, 3] the contour lies somewhere on points +- spans / 2 (0: at the point).
      weights: [F, N] edge strengths, 0 for padding.
      intrinsics: [F, 3, 3] K of the full-resolution (undistorted) image.
    """

    points: jax.Array
    normals: jax.Array
    spans: jax.Array
    weights: jax.Array
    intrinsics: jax.Array


def sample_map(values: jax.Array, pixels: jax.Array, channel: jax.Array | None = None) -> jax.Array:
    """Bilinear lookup of a map at continuous pixel coordinates, 0 outside the map.

    Pixel (r, c) covers [c, c+1) x [r, r+1) (as ``project_points``), so its value sits at its centre
    (c + 0.5, r + 0.5); between centres the value is interpolated, beyond the outer centres it fades
    linearly to 0 over half a pixel past the border.

    Args: values: [h, w], or [C, h, w] with channel: [...] int, the channel each lookup reads;
      pixels: [..., 2] (u, v) = (column, row) in map pixels.
    Returns: [...] same dtype as values.
    """
    if values.ndim == 2:
        values, channel = values[None], jnp.zeros(pixels.shape[:-1], jnp.int32)
    _, h, w = values.shape
    x = pixels[..., 0] - 0.5
    y = pixels[..., 1] - 0.5
    x0 = jnp.floor(x)
    y0 = jnp.floor(y)
    fx = x - x0
    fy = y - y0
    x0 = x0.astype(jnp.int32)
    y0 = y0.astype(jnp.int32)
    flat = values.reshape(-1)

    def corner(dy, dx):
        row, col = y0 + dy, x0 + dx
        inside = (row >= 0) & (row < h) & (col >= 0) & (col < w)
        index = jnp.where(inside, (channel * h + row) * w + col, 0)
        return jnp.where(inside, flat[index], 0.0)

    top = corner(0, 0) * (1 - fx) + corner(0, 1) * fx
    bottom = corner(1, 0) * (1 - fx) + corner(1, 1) * fx
    # Points far outside (or with a non-finite pixel) read 0 through ``inside``; the interpolation
    # weights stay finite because x, y are finite whenever the point is in front of the camera.
    return top * (1 - fy) + bottom * fy


def visibility(depth: jax.Array, min_depth: float = 0.5) -> jax.Array:
    """Soft in-front-of-camera weight: 0 for depth <= min_depth / 2, 1 from min_depth, linear between.

    Args: depth: [...] metres. Returns: [...] in [0, 1].
    """
    return jnp.clip((depth - 0.5 * min_depth) / (0.5 * min_depth), 0.0, 1.0)


def contour_channel(points_cam: jax.Array, normals: jax.Array, K: jax.Array, channels: int) -> jax.Array:
    """Orientation channel of each point's contour normal as it appears in the image.

    The normal is projected (a step of 0.01 rad along it, at the point's range) and its image angle
    in [0, pi) is rounded to the nearest of ``channels`` bins centred at b pi / channels, matching
    ``image_features.orientation_channels``.
    Args: points_cam, normals: [N, 3]; K: [3, 3]. Returns: [N] int32 (no gradient).
    """
    distance = jnp.linalg.norm(points_cam, axis=-1, keepdims=True)
    pixels, _ = project_points(points_cam, K)
    shifted, _ = project_points(points_cam + 0.01 * distance * normals, K)
    step = jax.lax.stop_gradient(shifted - pixels)
    angle = jnp.mod(jnp.arctan2(step[..., 1], step[..., 0]), jnp.pi)
    return jnp.mod(jnp.round(angle / (jnp.pi / channels)), channels).astype(jnp.int32)


def frame_score(points_cam: jax.Array, normals: jax.Array, spans: jax.Array, weights: jax.Array, K: jax.Array,
                values: jax.Array, map_scale: float | jax.Array = 1.0, min_depth: float = 0.5) -> jax.Array:
    """Weighted mean attraction of one frame's edge points, in [-1, 1] (module docstring).

    Each point reads the orientation channel of its projected contour normal. A point whose contour
    may lie anywhere across a gap (``spans``: a depth edge between two distant beams) scores the
    best of the gap's centre and ends, so an image edge anywhere in the gap counts in full and no
    position inside it is favoured.
    Args:
      points_cam: [N, 3] camera frame (apply your own rotation / extrinsic first).
      normals, spans: [N, 3] contour normals and spans, same frame (rotated with the points).
      weights: [N] >= 0 edge strengths (0 for padding).
      K: [3, 3] intrinsics of the full-resolution image.
      values: [C, h, w] attraction maps by orientation channel; map_scale: map pixels per image
        pixel (the map's K = scale K).
      min_depth: metres, see ``visibility``.
    Returns: scalar.
    """
    channel = contour_channel(points_cam, normals, K, values.shape[0])

    def attraction_at(points):
        pixels, depth = project_points(points, K)
        # Behind the camera the pixel is meaningless: park it outside the map (value 0, gradient 0).
        pixels = jnp.where((depth > 0)[..., None], jnp.clip(pixels * map_scale, -1e6, 1e6), -1e6)
        return sample_map(values, pixels, channel) * visibility(depth, min_depth)

    attraction = jnp.maximum(attraction_at(points_cam),
                             jnp.maximum(attraction_at(points_cam - 0.5 * spans), attraction_at(points_cam + 0.5 * spans)))
    total = jnp.maximum(jnp.sum(weights), 1e-12)
    return jnp.sum(weights * attraction) / total


def camera_score(correction: jax.Array, edges: EdgePoints, maps: jax.Array, map_scale: float | jax.Array = 1.0,
                 min_depth: float = 0.5) -> tuple[jax.Array, jax.Array]:
    """Score of one rotation correction shared by the F frames of a camera.

    Args:
      correction: [3, 3] R_c, left-multiplied onto the extrinsic (rotates the camera-frame points).
      edges: EdgePoints with F frames.
      maps: [F, C, h, w] attraction maps of the F images at one scale, by orientation channel;
        map_scale: their pixels per image pixel.
    Returns: (mean over frames, scalar; per-frame scores, [F]).
    """
    rotated, normals, spans = (rotate_points(correction, a) for a in (edges.points, edges.normals, edges.spans))
    per_frame = jax.vmap(frame_score, in_axes=(0, 0, 0, 0, 0, 0, None, None))(
        rotated, normals, spans, edges.weights, edges.intrinsics, maps, map_scale, min_depth)
    return jnp.mean(per_frame), per_frame


def camera_loss(correction: jax.Array, edges: EdgePoints, maps: jax.Array, map_scale: float | jax.Array = 1.0,
                min_depth: float = 0.5) -> jax.Array:
    """-camera_score, a loss to minimise (in [-1, 1]). Same arguments; returns a scalar."""
    return -camera_score(correction, edges, maps, map_scale, min_depth)[0]
