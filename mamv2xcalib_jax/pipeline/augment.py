"""Augmentation of training samples: photometric (blur, noise, brightness, contrast, gamma, JPEG), the
left-right mirror and the zoom.

The photometric operations change only pixel values, so points, intrinsics and extrinsic stay exact.
The mirror changes all of them together (``mirror_samples``), so a mirrored sample is an exact
sample of the mirrored world; the zoom (``zoom_sample``) is an exact sample of a camera with a
narrower view. The photometric operations run in camera order (optics blur, sensor
noise, tone, compression) on the image at the network resolution; each is applied with probability
``DataConfig.augment_probability`` at a magnitude drawn within its bound. The T frames of a sample
(one camera) share the drawn choices and magnitudes; noise and compression are drawn per frame.
Everything is a function of ``augment_rng(seed, epoch, sample_id)``, like the training
perturbations; the mirror has its own stream (``mirror_drawn``), so turning it on leaves the
photometric draws as they were, and so has the zoom.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.geometry import cropped_intrinsics, mirrored_intrinsics, scale_intrinsics
from mamv2xcalib_jax.pipeline.config import DataConfig
from mamv2xcalib_jax.pipeline.samples import IMAGENET_MEAN, IMAGENET_STD, on_host

_AUGMENT_STREAM, _MIRROR_STREAM, _ZOOM_STREAM = 4, 5, 6  # beside the loader's permutation (2) and grouping (3) streams
JPEG_QUALITY_MAX = 95
# S R S for S = diag(-1, 1, 1) and R = Rz(rz) Ry(ry) Rx(rx) is Rz(-rz) Ry(-ry) Rx(rx)
MIRRORED_ANGLE_SIGNS = np.array([1.0, -1.0, -1.0], np.float32)


def augmentation_enabled(config: DataConfig) -> bool:
    """Whether any photometric augmentation is on."""
    magnitudes = (config.augment_brightness, config.augment_contrast, config.augment_gamma, config.augment_blur,
                  config.augment_noise, config.augment_jpeg_quality)
    return config.augment_probability > 0 and any(m > 0 for m in magnitudes)


def augment_rng(seed: int, epoch: int, sample_id: int) -> np.random.Generator:
    """The random stream of one training sample's augmentation."""
    return np.random.default_rng([seed, _AUGMENT_STREAM, epoch, sample_id])


def augment_images(images: Sequence[np.ndarray], config: DataConfig, rng: np.random.Generator) -> list[np.ndarray]:
    """Augmented copies of one sample's network images (the inputs are not modified).

    Args:
      images: T arrays [H, W, 3] float32, ImageNet-normalised RGB (``PreparedFrame.image``).
      config: the augment_* fields.
      rng: ``augment_rng(seed, epoch, sample_id)``.
    Returns: T arrays [H, W, 3] float32, ImageNet-normalised.
    """
    p = config.augment_probability

    def draw(bound: float, low: float, high: float) -> float | None:
        chosen, value = rng.uniform() < p, rng.uniform(low, high)
        return value if bound > 0 and chosen else None

    sigma = draw(config.augment_blur, 0.0, config.augment_blur)
    noise = draw(config.augment_noise, 0.0, config.augment_noise)
    brightness = draw(config.augment_brightness, -config.augment_brightness, config.augment_brightness)
    contrast = draw(config.augment_contrast, -config.augment_contrast, config.augment_contrast)
    log_gamma = draw(config.augment_gamma, -config.augment_gamma, config.augment_gamma)
    lowest = min(config.augment_jpeg_quality, JPEG_QUALITY_MAX)
    jpeg = draw(config.augment_jpeg_quality, lowest, JPEG_QUALITY_MAX + 1)
    out = []
    for image in images:
        rgb = image * IMAGENET_STD + IMAGENET_MEAN  # [0, 1]
        if sigma is not None and sigma > 0:
            rgb = cv2.GaussianBlur(rgb, (0, 0), sigma)
        if noise is not None:
            rgb = rgb + rng.standard_normal(rgb.shape, dtype=np.float32) * np.float32(noise)
        rgb = np.clip(rgb, 0.0, 1.0)
        if brightness is not None:
            rgb = rgb * np.float32(1.0 + brightness)
        if contrast is not None:
            mean = rgb.mean()
            rgb = (rgb - mean) * np.float32(1.0 + contrast) + mean
        rgb = np.clip(rgb, 0.0, 1.0)
        if log_gamma is not None:
            rgb = rgb ** np.float32(np.exp(log_gamma))
        if jpeg is not None:
            rgb = _jpeg(rgb, int(jpeg))
        out.append(((rgb - IMAGENET_MEAN) / IMAGENET_STD).astype(np.float32))
    return out


def mirror_drawn(config: DataConfig, seed: int, epoch: int, sample_id: int) -> bool:
    """Whether training sample ``sample_id`` of ``epoch`` is mirrored (probability ``config.augment_mirror``)."""
    if config.augment_mirror <= 0:
        return False
    return bool(np.random.default_rng([seed, _MIRROR_STREAM, epoch, sample_id]).uniform() < config.augment_mirror)


def mirror_samples(image: np.ndarray, points: np.ndarray, intrinsics: np.ndarray, angles_deg: np.ndarray,
                   rows: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The batch with the samples of ``rows`` mirrored left-right, every frame of a sample alike.

    The mirror image of a scene is the scene with the camera-frame x negated (S = diag(-1, 1, 1)),
    seen through ``geometry.mirrored_intrinsics`` (cx -> width - cx); a perturbation R of the points
    becomes S R S, whose Euler angles are (rx, -ry, -rz). The depth map the step rasterises from the
    mirrored points is then the mirror image of the original one, pixel for pixel.

    Args:
      image: [B, (T,) H, W, 3]; points: [B, (T,) P, 3] true camera frame; intrinsics: [B, (T,) 3, 3] at
        the network resolution; angles_deg: [B, 3] (rx, ry, rz) of R = Rz Ry Rx.
      rows: [B] bool, the samples to mirror.
      width: W, the width the depth map is rasterised at.
    Returns: new (image, points, intrinsics, angles_deg); the inputs are not modified.
    """
    rows = np.asarray(rows, bool)
    image, points, angles_deg = image.copy(), points.copy(), angles_deg.copy()
    image[rows] = image[rows][..., ::-1, :]
    points[rows, ..., 0] *= -1.0
    angles_deg[rows] *= MIRRORED_ANGLE_SIGNS
    mirrored = np.asarray(mirrored_intrinsics(jnp.asarray(intrinsics[rows]), width), intrinsics.dtype)
    intrinsics = intrinsics.copy()
    intrinsics[rows] = mirrored
    return image, points, intrinsics, angles_deg


def zoom_drawn(config: DataConfig, seed: int, epoch: int, sample_id: int) -> tuple[float, float, float] | None:
    """The zoom window of training sample ``sample_id`` of ``epoch``: (top, left, side) in fractions
    of the network image, the side uniform in [config.augment_zoom_min, 1] and the window uniform
    inside the image; None (probability 1 - ``config.augment_zoom``): not zoomed."""
    if config.augment_zoom <= 0:
        return None
    rng = np.random.default_rng([seed, _ZOOM_STREAM, epoch, sample_id])
    if rng.uniform() >= config.augment_zoom:
        return None
    side = rng.uniform(config.augment_zoom_min, 1.0)
    return float(rng.uniform(0.0, 1.0 - side)), float(rng.uniform(0.0, 1.0 - side)), float(side)


def zoom_sample(images: Sequence[np.ndarray], intrinsics: Sequence[np.ndarray],
                window: tuple[float, float, float]) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """One sample's frames seen through a camera that images only ``window`` of the view.

    The window (top, left, side), fractions of the [H, W] image, is magnified to the whole image
    (bilinear): a pixel coordinate (u, v) (pixel-area convention) maps to ((u - left W) / side,
    (v - top H) / side), and K maps alike (fx, fy / side; the principal point moved and scaled), so
    every point lands in the new image where its content moved to. The camera frame, the points and
    the perturbation are unchanged.

    Args: images: T arrays [H, W, 3] float32; intrinsics: T arrays [3, 3] at that resolution;
      window: from ``zoom_drawn``.
    Returns: (T images [H, W, 3] float32, T intrinsics [3, 3] float32).
    """
    top, left, side = window
    out_images, out_intrinsics = [], []
    for image, K in zip(images, intrinsics):
        height, width = image.shape[:2]
        x0, y0, scale = left * width, top * height, 1.0 / side
        # cv2 maps pixel indices (centres at integers): index' = scale (index + 0.5 - x0) - 0.5.
        affine = np.array([[scale, 0.0, scale * (0.5 - x0) - 0.5], [0.0, scale, scale * (0.5 - y0) - 0.5]])
        out_images.append(cv2.warpAffine(image, affine, (width, height), flags=cv2.INTER_LINEAR,
                                         borderMode=cv2.BORDER_REPLICATE))
        with on_host():
            zoomed = scale_intrinsics(cropped_intrinsics(jnp.asarray(K, jnp.float32), x0, y0), scale, scale)
        out_intrinsics.append(np.asarray(zoomed, np.float32))
    return out_images, out_intrinsics


def _jpeg(rgb: np.ndarray, quality: int) -> np.ndarray:
    """rgb [H, W, 3] in [0, 1] through JPEG at ``quality`` and back."""
    bgr = np.rint(rgb[..., ::-1] * 255.0).astype(np.uint8)  # OpenCV's JPEG takes BGR
    ok, encoded = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, quality])
    if not ok:
        raise RuntimeError(f"JPEG encoding at quality {quality} failed")
    return cv2.imdecode(encoded, cv2.IMREAD_COLOR)[..., ::-1].astype(np.float32) / 255.0
