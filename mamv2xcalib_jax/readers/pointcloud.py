"""LiDAR point cloud I/O: PCD (ascii, binary, binary_compressed, via pypcd4) and KITTI-style .bin."""

from __future__ import annotations

import logging
import pathlib
import re

import numpy as np
import pypcd4

from mamv2xcalib_jax.readers.records import data_error

_log = logging.getLogger(__name__)

# Field names that different PCD writers use for the return strength.
_INTENSITY_FIELDS = ("intensity", "i", "reflectance", "reflectivity")
# Field names that drivers (Velodyne, Ouster, Hesai, RoboSense ROS drivers) use for a point's laser.
_RING_FIELDS = ("ring", "laser_id")
_PCD_DATA_LINE = re.compile(rb"(?:^|\n)DATA [a-z_]+\r?\n")
_PCD_ENCODINGS = {
    "ascii": pypcd4.Encoding.ASCII,
    "binary": pypcd4.Encoding.BINARY,
    "binary_compressed": pypcd4.Encoding.BINARY_COMPRESSED,
}


def _are_laser_numbers(values: np.ndarray) -> bool:
    """Whether [N] values are whole numbers >= 0 (a ring field's laser numbers)."""
    return bool(np.all(np.isfinite(values)) and np.all(values == np.round(values)) and np.all(values >= 0))


def _read_pcd(path: pathlib.Path, frame: str | None) -> tuple[np.ndarray, np.ndarray | None]:
    with open(path, "rb") as f:
        head = f.read(4096)
    # pypcd4 reads past an incomplete header and then fails with an unrelated message.
    if not _PCD_DATA_LINE.search(head):
        raise data_error("PCD header incomplete: no DATA line (truncated or not a PCD file)", path, frame)
    try:
        cloud = pypcd4.PointCloud.from_path(path)
    except Exception as exc:  # pypcd4 raises ValueError, struct.error, pydantic errors, ... on bad files
        raise data_error(f"cannot parse PCD (truncated or corrupt): {type(exc).__name__}: {exc}", path, frame) from exc
    fields = cloud.fields
    missing = [name for name in ("x", "y", "z") if name not in fields]
    if missing:
        raise data_error(f"PCD lacks field(s) {missing}; has {list(fields)}", path, frame)
    if len(cloud.pc_data) != cloud.points:
        raise data_error(f"PCD truncated: header says {cloud.points} points, data holds {len(cloud.pc_data)}", path, frame)
    intensity = next((name for name in _INTENSITY_FIELDS if name in fields), None)
    xyz = np.stack([cloud.pc_data[name] for name in ("x", "y", "z")], axis=-1).astype(np.float32)
    if intensity is None:
        values = np.zeros((len(xyz), 1), np.float32)
    else:
        values = np.asarray(cloud.pc_data[intensity], np.float32).reshape(len(xyz), 1)
    ring = next((name for name in _RING_FIELDS if name in fields), None)
    rings = None
    if ring is not None:
        rings = np.asarray(cloud.pc_data[ring], np.float64).reshape(len(xyz))
        if not _are_laser_numbers(rings):
            # Only the refinement reads it, and only for blurred beams: the cloud itself is fine.
            _log.warning("%s", data_error(f"PCD field {ring!r} holds values that are no laser number (a whole "
                                          "number >= 0 per point): ignored", path, frame))
            rings = None
        else:
            rings = rings.astype(np.int32)
    return np.concatenate([xyz.reshape(-1, 3), values], axis=-1), rings


def _read_bin(path: pathlib.Path, frame: str | None) -> np.ndarray:
    raw = path.read_bytes()
    if len(raw) % 16:
        raise data_error(f"KITTI .bin size {len(raw)} bytes is not a multiple of 16 (float32 x, y, z, intensity)", path, frame)
    return np.frombuffer(raw, np.float32).reshape(-1, 4).copy()


def read_point_cloud_with_rings(path: str | pathlib.Path, frame: str | None = None
                                ) -> tuple[np.ndarray, np.ndarray | None, int]:
    """Reads a point cloud, its lasers where the file names them, and drops the rows with a NaN or inf value.

    Args:
      path: a .pcd file (ascii, binary or binary_compressed; fields x y z, optionally intensity, and
        optionally the laser of each point as ``ring`` or ``laser_id``) or a KITTI-style .bin file
        (float32 x, y, z, intensity per point).
      frame: the frame id, only used in error messages.

    Returns:
      (points, rings, dropped): points float32 [N, 4] (x, y, z, intensity; intensity 0 if the file has
      none); rings int32 [N], each point's laser as the file numbers it, or None where the file has no
      such field (a .bin never has); dropped the number of non-finite rows removed.

    Raises:
      DataError: naming the file (and frame) if it is missing, unparsable, truncated, lacks x/y/z,
        has an unknown suffix, or holds no finite point. A ring field that is not a whole number >= 0
        per point is ignored (rings None) with a warning naming the file.
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise data_error("point cloud file not found", path, frame)
    suffix = path.suffix.lower()
    if suffix == ".pcd":
        points, rings = _read_pcd(path, frame)
    elif suffix == ".bin":
        points, rings = _read_bin(path, frame), None
    else:
        raise data_error(f"unknown point cloud format {suffix!r} (expected .pcd or .bin)", path, frame)
    finite = np.all(np.isfinite(points), axis=1)
    points = points[finite]
    if len(points) == 0:
        raise data_error("point cloud is empty (no finite point)", path, frame)
    return points, None if rings is None else rings[finite], int(np.count_nonzero(~finite))


def read_point_cloud_with_count(path: str | pathlib.Path, frame: str | None = None) -> tuple[np.ndarray, int]:
    """Reads a point cloud as (points float32 [N, 4] (x, y, z, intensity), the number of non-finite
    rows dropped). See read_point_cloud_with_rings for formats and errors."""
    points, _, dropped = read_point_cloud_with_rings(path, frame)
    return points, dropped


def read_point_cloud(path: str | pathlib.Path, frame: str | None = None) -> np.ndarray:
    """Reads a point cloud as float32 [N, 4] (x, y, z, intensity), non-finite rows dropped.

    See read_point_cloud_with_rings for formats and errors.
    """
    return read_point_cloud_with_rings(path, frame)[0]


def write_pcd(path: str | pathlib.Path, points: np.ndarray, compression: str = "binary_compressed",
              rings: np.ndarray | None = None) -> None:
    """Writes points as a PCD file with float32 fields x y z intensity (and uint16 ring).

    Args:
      path: output file; its parent folders are created.
      points: [N, 3] (intensity written as 0) or [N, 4] (x, y, z, intensity).
      compression: "binary_compressed" (LZF, as in V2X-Seq), "binary" or "ascii".
      rings: optional [N] whole numbers in 0..65535, each point's laser, written as field ``ring``.

    Raises:
      ValueError: on a bad shape, ring value or compression name.
    """
    points = np.asarray(points, np.float32)
    if points.ndim != 2 or points.shape[1] not in (3, 4):
        raise ValueError(f"points must be [N, 3] or [N, 4], got {points.shape}")
    if compression not in _PCD_ENCODINGS:
        raise ValueError(f"compression must be one of {sorted(_PCD_ENCODINGS)}, got {compression!r}")
    if points.shape[1] == 3:
        points = np.concatenate([points, np.zeros((len(points), 1), np.float32)], axis=1)
    path = pathlib.Path(path)
    if rings is None:
        cloud = pypcd4.PointCloud.from_xyzi_points(points)
    else:
        rings = np.asarray(rings, np.float64)
        if rings.shape != (len(points),) or not _are_laser_numbers(rings) or np.any(rings > 65535):
            raise ValueError(f"rings must be [{len(points)}] whole numbers in 0..65535, got shape {rings.shape}")
        columns = [points[:, k] for k in range(4)] + [rings.astype(np.uint16)]
        cloud = pypcd4.PointCloud.from_points(columns, ("x", "y", "z", "intensity", "ring"), (np.float32,) * 4 + (np.uint16,))
    path.parent.mkdir(parents=True, exist_ok=True)
    cloud.save(path, encoding=_PCD_ENCODINGS[compression])


def filter_range(points: np.ndarray, min_range: float, max_range: float) -> tuple[np.ndarray, int]:
    """Keeps the points whose distance from the sensor origin lies strictly in (min_range, max_range).

    Args:
      points: [N, C] with x, y, z in the first three columns, metres.

    Returns:
      (kept [M, C], removed: int = N - M).
    """
    distance = np.linalg.norm(points[:, :3], axis=1)
    keep = (distance > min_range) & (distance < max_range)
    return points[keep], int(len(points) - np.count_nonzero(keep))
