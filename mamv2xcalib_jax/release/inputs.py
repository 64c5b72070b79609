"""The release's input preparation, exactly: what its checkpoints were trained on.

(evaluate_calib_mam.py and DatasetLidarCamera.py at commit a05fd5d; the training scripts do the same.)

Image (host, NumPy): BGR channel order (mmcv.imread), ``/ 255``, then ImageNet's mean/std *by
channel index* (so blue takes 0.485 / 0.229 and red 0.406 / 0.225; the channels are never
reordered to RGB), zero-padded at the bottom and right to the canvas (1080 x 1920), then resized
bilinearly to the network size (``F.interpolate(mode="bilinear")``: align_corners=False, no
antialiasing). The network's encoders then apply (x - 0.45) / 0.225 themselves
(``ModelConfig.rgb_encoder_input_norm``).

Depth (device, JAX): the camera-frame points projected with the raw image's K; a point is kept if
0 < u < W, 0 < v < H (the raw size, strict) and z > 0; it lands in pixel (trunc v, trunc u); when
several points land in one pixel the one that comes LAST in the cloud wins (NumPy's fancy
assignment in the release; here chosen explicitly, since a scatter leaves the winner among
repeated indices unspecified); value z / max_depth, not clipped; empty pixels 0; then padded and
resized like the image. The release projects in float64, here in float32: a point within ~1e-4
px of a pixel border may fall in the neighbouring pixel.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

RELEASE_CANVAS = (1080, 1920)
# torchvision Normalize(mean, std) as the release applies it: to the B, G, R channels in this order.
RELEASE_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
RELEASE_STD = np.array([0.229, 0.224, 0.225], np.float32)


@functools.lru_cache(maxsize=16)
def _linear_taps(size_in: int, size_out: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """PyTorch's bilinear source taps (align_corners=False, no antialias) along one axis.

    Output index i samples ``src = (i + 0.5) * size_in / size_out - 0.5``, clamped below at 0,
    between ``lo = floor(src)`` and ``hi = min(lo + 1, size_in - 1)`` with weight ``frac = src - lo``
    on ``hi``. Returns (lo, hi) int [size_out] and frac float32 [size_out].
    """
    src = np.maximum((np.arange(size_out) + 0.5) * (size_in / size_out) - 0.5, 0.0)
    lo = np.floor(src).astype(np.int64)
    hi = np.minimum(lo + 1, size_in - 1)
    return lo, hi, (src - lo).astype(np.float32)


def resize_bilinear(image, height: int, width: int):
    """``F.interpolate(image, size=(height, width), mode="bilinear")`` (align_corners=False, no
    antialias) in NHWC: [..., H, W, C] -> [..., height, width, C].

    Separable (rows, then columns); a NumPy array gives a NumPy array, a JAX array a JAX array.
    """
    rows_lo, rows_hi, rows_frac = _linear_taps(image.shape[-3], height)
    cols_lo, cols_hi, cols_frac = _linear_taps(image.shape[-2], width)
    rows_frac, cols_frac = rows_frac[:, None, None], cols_frac[:, None]
    rows = image[..., rows_lo, :, :] * (1 - rows_frac) + image[..., rows_hi, :, :] * rows_frac
    return rows[..., cols_lo, :] * (1 - cols_frac) + rows[..., cols_hi, :] * cols_frac


def _pad_to_canvas(image: np.ndarray, canvas: tuple[int, int]) -> np.ndarray:
    """Zero-pad [h, w, C] at the bottom and right to [canvas[0], canvas[1], C]."""
    height, width = image.shape[:2]
    if height > canvas[0] or width > canvas[1]:
        raise ValueError(f"image of {height}x{width} does not fit the release's {canvas[0]}x{canvas[1]} canvas "
                         f"(set data.release_canvas)")
    return np.pad(image, [(0, canvas[0] - height), (0, canvas[1] - width), (0, 0)])


def release_image(rgb: np.ndarray, height: int, width: int, canvas: tuple[int, int] = RELEASE_CANVAS) -> np.ndarray:
    """The release's network image from a decoded frame.

    Args: rgb: uint8 [h, w, 3] in RGB order (as ``readers.images.read_image`` gives it), h, w at
      most the canvas; height, width: network size; canvas: the padded size.
    Returns: float32 [height, width, 3] in B, G, R order, normalised as the release does.
    """
    if rgb.ndim != 3 or rgb.shape[-1] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"release_image expects uint8 [h, w, 3], got {rgb.dtype} {rgb.shape}")
    bgr = rgb[..., ::-1].astype(np.float32) / 255.0
    normalised = (bgr - RELEASE_MEAN) / RELEASE_STD
    return resize_bilinear(_pad_to_canvas(normalised, canvas), height, width).astype(np.float32)


def release_depth_map(points_cam: jax.Array, K: jax.Array, image_size: jax.Array, canvas: tuple[int, int],
                      max_depth: float = 80.0, valid: jax.Array | None = None) -> jax.Array:
    """The release's depth map of one frame at the canvas size (before the resize).

    Args: points_cam: [N, 3] camera frame, in the cloud's order (it decides which point wins a
      pixel); K: [3, 3] at the raw image's pixels; image_size: [2] int (h, w) of the raw image;
      canvas: static (height, width) >= image_size; valid: optional [N] bool.
    Returns: [canvas_h, canvas_w, 1] float32, z / max_depth of the last point of each pixel, 0 elsewhere.
    """
    projected = points_cam @ K.T
    z = projected[:, 2]
    safe_z = jnp.where(z > 0, z, 1.0)
    u, v = projected[:, 0] / safe_z, projected[:, 1] / safe_z
    height, width = image_size[0], image_size[1]
    keep = (z > 0) & (u > 0) & (u < width) & (v > 0) & (v < height)
    if valid is not None:
        keep = keep & valid
    pixels = canvas[0] * canvas[1]
    flat = jnp.where(keep, jnp.floor(v).astype(jnp.int32) * canvas[1] + jnp.floor(u).astype(jnp.int32), pixels)
    last = jnp.full((pixels,), -1, jnp.int32).at[flat].max(jnp.arange(z.shape[0], dtype=jnp.int32), mode="drop")
    depth = jnp.where(last >= 0, z[jnp.maximum(last, 0)] / max_depth, 0.0).astype(jnp.float32)
    return depth.reshape(canvas[0], canvas[1], 1)


def release_network_depth(points_cam: jax.Array, K: jax.Array, image_size: jax.Array, height: int, width: int,
                          canvas: tuple[int, int] = RELEASE_CANVAS, max_depth: float = 80.0,
                          valid: jax.Array | None = None) -> jax.Array:
    """:func:`release_depth_map` resized to the network size: [N, 3] points -> [height, width, 1]."""
    return resize_bilinear(release_depth_map(points_cam, K, image_size, canvas, max_depth, valid), height, width)
