"""Image edges and their attraction maps (NumPy + OpenCV preprocessing; float32 outputs).

An attraction map is high on image edges and decays with the distance to them, so a LiDAR edge
point projected near an edge is pulled onto it. It is built at several scales: a coarse scale
(wide decay) gives a basin that reaches a projection degrees away, a fine one pins it to the pixel.
Scales are angles (radians of view), turned into pixels with the focal length, so the same
settings serve any resolution and lens.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np


class AttractionMap(NamedTuple):
    """One scale of attraction, stored at a resolution that keeps about ``_PIXELS_PER_SIGMA`` pixels
    per decay length (a coarse map needs no full resolution).

    Attributes:
      values: [C, h, w] float32 in [-1, 1], one map per orientation channel.
      scale: float, map pixels per image pixel (the map's K is the image's K scaled by it).
      sigma_px: float, decay length in image pixels.
    """

    values: np.ndarray
    scale: float
    sigma_px: float


_PIXELS_PER_SIGMA = 2.5


class ImageEdges(NamedTuple):
    """Soft image edges.

    Attributes:
      strength: [H, W] float32 in [0, 1], gradient magnitude normalised so strong edges reach 1.
      orientation: [H, W] float32 in [0, pi), direction of the grey-level gradient (the edge normal).
    """

    strength: np.ndarray
    orientation: np.ndarray


def image_edges(image: np.ndarray, smoothing_px: float = 1.0) -> ImageEdges:
    """Grey-level gradient of a Gaussian-smoothed image, magnitude and orientation.

    The smoothing should match the detail the LiDAR can resolve (about half its angular step in
    pixels): texture finer than the scan (foliage, asphalt grain) then does not pose as edges. The
    magnitude is divided by its 99th percentile over the image (a dim or hazy image gets the same
    range as a crisp one) and clipped to [0, 1].

    Args: image: uint8 or float [H, W, 3] RGB or [H, W] grey; smoothing_px: Gaussian sigma, pixels.
    Returns: ImageEdges.
    """
    image = np.asarray(image)
    grey = image.astype(np.float32)
    if grey.ndim == 3:
        grey = cv2.cvtColor(grey, cv2.COLOR_RGB2GRAY)
    if smoothing_px > 0:
        grey = cv2.GaussianBlur(grey, (0, 0), smoothing_px)
    gx = cv2.Sobel(grey, cv2.CV_32F, 1, 0, ksize=3)
    gy = cv2.Sobel(grey, cv2.CV_32F, 0, 1, ksize=3)
    magnitude = np.sqrt(gx * gx + gy * gy)
    orientation = np.mod(np.arctan2(gy, gx), np.pi).astype(np.float32)
    reference = np.percentile(magnitude, 99.0)
    if not reference > 0:
        return ImageEdges(np.zeros(magnitude.shape, np.float32), orientation)
    return ImageEdges(np.clip(magnitude / reference, 0.0, 1.0).astype(np.float32), orientation)


def orientation_channels(edges: ImageEdges, bins: int) -> np.ndarray:
    """Edge strength split by orientation: channel b holds strength * cos^2(orientation - b pi / bins).

    An edge feeds the channels of the orientations near its own; a LiDAR contour whose normal
    falls in bin b is compared with channel b only. bins = 1 keeps one channel of all edges.
    Args: bins >= 1. Returns: [bins, H, W] float32.
    """
    if bins == 1:
        return edges.strength[None]
    centres = np.arange(bins, dtype=np.float32) * np.float32(np.pi / bins)
    return (edges.strength[None] * np.cos(edges.orientation[None] - centres[:, None, None]) ** 2).astype(np.float32)


def attraction_map(edges: np.ndarray, sigma_px: float, levels: int = 4, background: float = 3.0) -> AttractionMap:
    """Edge attraction at one scale: A(x) = max over edge pixels y of E(y) exp(-|x - y| / sigma).

    This is the inverse distance transform of Levinson & Thrun (2013), weighted by edge strength:
    unlike a blur it does not grow where edges are dense (foliage), so a point is drawn to the
    nearest strong edge, not to the busiest region. Then the local mean (a Gaussian window of
    ``background`` * sigma) is subtracted: what a point gains by landing on dense texture (foliage,
    repeated paint) by chance is removed, so only alignment scores above zero and a pose that
    merely moves many LiDAR edges into busy image regions gains nothing. Values lie in [-1, 1].
    It is computed for ``levels`` strength levels
    with Euclidean distance transforms (OpenCV's 5x5 mask: within 2 %), on a map downsampled (by max-pooling, which keeps
    every edge) to about ``_PIXELS_PER_SIGMA`` pixels per sigma.

    Args: edges: [C, H, W] float in [0, 1] (channels, e.g. orientation_channels); sigma_px: decay
      length in image pixels (> 0); levels: strength levels; background: width of the subtracted
      local mean in sigmas (0: none, values in [0, 1]). Returns: AttractionMap, values [C, h, w].
    """
    if not sigma_px > 0:
        raise ValueError(f"sigma_px must be positive, got {sigma_px}")
    channels, height, width = edges.shape
    factor = max(1, int(sigma_px // _PIXELS_PER_SIGMA))
    if factor > 1:
        h, w = -(-height // factor), -(-width // factor)
        padded = np.zeros((channels, h * factor, w * factor), np.float32)
        padded[:, :height, :width] = edges
        edges = padded.reshape(channels, h, factor, w, factor).max(axis=(2, 4))
    sigma = sigma_px / factor
    values = np.zeros(edges.shape, np.float32)
    for c in range(channels):
        for level in np.arange(1, levels + 1) / levels:
            # Pixels at least about this strong; distanceTransform measures the distance to zeros.
            far_from = np.where(edges[c] >= level - 0.5 / levels, 0, 255).astype(np.uint8)
            if not np.any(far_from == 0):
                continue
            distance = cv2.distanceTransform(far_from, cv2.DIST_L2, cv2.DIST_MASK_5)
            values[c] = np.maximum(values[c], (level * np.exp(-distance / sigma)).astype(np.float32))
    if background > 0:
        for c in range(channels):
            values[c] -= cv2.GaussianBlur(values[c], (0, 0), background * sigma, borderType=cv2.BORDER_REPLICATE)
    return AttractionMap(values=values, scale=1.0 / factor, sigma_px=float(sigma_px))
