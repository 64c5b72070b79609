"""Drawing projected LiDAR points over camera images (NumPy + OpenCV, for figures)."""

from __future__ import annotations

import pathlib

import cv2
import numpy as np


def overlay_points(image: np.ndarray, points_cam: np.ndarray, K: np.ndarray, max_depth: float = 80.0,
                   radius: int = 1) -> np.ndarray:
    """The image with each point in view drawn as a dot coloured by depth (turbo map, 0..max_depth).

    Args: image: uint8 [H, W, 3] RGB; points_cam: [N, 3] camera frame; K: [3, 3] for this image.
    Returns: uint8 [H, W, 3] RGB. Far points are drawn first so near ones stay on top.
    """
    height, width = image.shape[:2]
    z = points_cam[:, 2]
    front = z > 0.1
    uv = points_cam[front] @ np.asarray(K, np.float64).T
    uv = uv[:, :2] / uv[:, 2:]
    depth = z[front]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < width) & (uv[:, 1] >= 0) & (uv[:, 1] < height)
    uv, depth = uv[inside], depth[inside]
    order = np.argsort(-depth)
    levels = np.clip(depth[order] / max_depth * 255, 0, 255).astype(np.uint8)
    colours = cv2.applyColorMap(levels[:, None], cv2.COLORMAP_TURBO)[:, 0, ::-1]  # RGB
    out = np.ascontiguousarray(image.copy())
    for (u, v), colour in zip(uv[order].astype(int), colours.tolist()):
        cv2.circle(out, (int(u), int(v)), radius, colour, -1, lineType=cv2.LINE_AA)
    return out


def lidar_to_camera_points(points: np.ndarray, lidar_to_camera: np.ndarray) -> np.ndarray:
    """LiDAR points [N, >=3] into the camera frame with a 4x4 transform. Returns float64 [N, 3]."""
    return points[:, :3].astype(np.float64) @ lidar_to_camera[:3, :3].T + lidar_to_camera[:3, 3]


def label(image: np.ndarray, text: str) -> np.ndarray:
    """The image with a caption in its top-left corner (white, outlined in black). uint8 [H, W, 3]."""
    out = np.ascontiguousarray(image.copy())
    scale = max(image.shape[1] / 800, 0.3)
    origin = (10, int(30 * scale) + 8)
    thickness = max(1, round(2 * scale))
    cv2.putText(out, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 3 * thickness, cv2.LINE_AA)
    cv2.putText(out, text, origin, cv2.FONT_HERSHEY_SIMPLEX, scale, (255, 255, 255), thickness, cv2.LINE_AA)
    return out


def resize_for_display(image: np.ndarray, K: np.ndarray, width: int) -> tuple[np.ndarray, np.ndarray]:
    """Image resized to ``width`` (aspect kept) and its intrinsics scaled to match."""
    scale = width / image.shape[1]
    height = int(round(image.shape[0] * scale))
    resized = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    K = np.asarray(K, np.float64).copy()
    K[0] *= width / image.shape[1]
    K[1] *= height / image.shape[0]
    return resized, K


def save_image(path, image: np.ndarray, jpeg_quality: int = 90):
    """Writes a uint8 [H, W, 3] RGB image (format by suffix), creating its folder. Returns the path.

    Raises: OSError if OpenCV cannot write it (unknown suffix, unwritable folder).
    """
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(image), cv2.COLOR_RGB2BGR),
                       [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality]):
        raise OSError(f"could not write the image {path}")
    return path
