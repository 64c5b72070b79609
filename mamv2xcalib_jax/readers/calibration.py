"""Calibration file parsing shared by the readers: JSON access with clear errors, rigid transforms
(float64 NumPy), OpenCalib / KITTI text files, OpenCalib JSON files, DAIR-V2X / V2X-Seq JSONs."""

from __future__ import annotations

import json
import pathlib
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from mamv2xcalib_jax.readers.records import data_error


def load_json(path: str | pathlib.Path, frame: str | None = None) -> Any:
    """Parses a JSON file; DataError naming file and frame if it is missing or invalid."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise data_error("file not found", path, frame)
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise data_error(f"invalid JSON: {exc}", path, frame) from exc


def get_key(tree: Any, keys: Sequence[str], path: pathlib.Path | str, frame: str | None = None) -> Any:
    """Returns tree[k0][k1]...; DataError 'missing key a.b.c' naming file and frame if absent."""
    node = tree
    for depth, key in enumerate(keys):
        if not isinstance(node, Mapping) or key not in node:
            raise data_error(f"missing calibration key {'.'.join(keys[: depth + 1])!r}", path, frame)
        node = node[key]
    return node


def as_matrix(values: Any, shapes: Sequence[tuple[int, int]], what: str, path, frame=None) -> np.ndarray:
    """Converts nested or flat numbers to a float64 matrix of the first shape whose size matches.

    Args:
      values: nested lists or a flat list of numbers.
      shapes: accepted (rows, cols) shapes, e.g. [(4, 4), (3, 4)].
      what: the key name for error messages.

    Raises:
      DataError: naming key, file and frame if the values are not numbers of an accepted size.
    """
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise data_error(f"{what!r} is not numeric: {exc}", path, frame) from exc
    for shape in shapes:
        if array.size == shape[0] * shape[1]:
            matrix = array.reshape(shape)
            if not np.all(np.isfinite(matrix)):
                raise data_error(f"{what!r} holds non-finite values", path, frame)
            return matrix
    raise data_error(f"{what!r} has {array.size} values, expected a shape in {list(shapes)}", path, frame)


def rigid_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """[3, 3] rotation and [3] translation -> [4, 4] float64 transform."""
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = np.reshape(translation, 3)
    return T


def corrected_extrinsic(C: np.ndarray, T: np.ndarray) -> np.ndarray:
    """[C 0; 0 1] T: the extrinsic T with the camera turned by the rotation C about its own centre
    (R' = C R, t' = C t), as a calibration's correction (or a known start rotation) applies.
    C [3, 3], T [4, 4] -> [4, 4] float64."""
    return rigid_transform(np.asarray(C, np.float64), np.zeros(3)) @ np.asarray(T, np.float64)


def invert_rigid(T: np.ndarray) -> np.ndarray:
    """Inverse of a [4, 4] rigid transform, in closed form: [R^T, -R^T t]."""
    R, t = T[:3, :3], T[:3, 3]
    return rigid_transform(R.T, -R.T @ t)


def to_homogeneous(matrix: np.ndarray) -> np.ndarray:
    """[3, 4] or [4, 4] -> [4, 4] with last row (0, 0, 0, 1)."""
    return rigid_transform(matrix[:3, :3], matrix[:3, 3])


def check_rotation(T: np.ndarray, what: str, path, frame=None, tol: float = 1e-3) -> np.ndarray:
    """Returns T if its rotation block is orthonormal with determinant +1 (within tol), else DataError."""
    R = T[:3, :3]
    if np.abs(R @ R.T - np.eye(3)).max() > tol or np.linalg.det(R) < 0:
        raise data_error(f"{what!r} rotation is not a proper rotation matrix", path, frame)
    return T


def parse_key_value_text(path: pathlib.Path, frame: str | None = None) -> dict[str, np.ndarray]:
    """Parses 'KEY: v1 v2 ...' lines (OpenCalib calib.txt, KITTI calib) into float64 vectors."""
    if not path.is_file():
        raise data_error("calibration file not found", path, frame)
    entries = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        key, sep, rest = line.partition(":")
        if not sep:
            raise data_error(f"line {number} is not 'KEY: values'", path, frame)
        try:
            entries[key.strip()] = np.array([float(v) for v in rest.split()], dtype=np.float64)
        except ValueError as exc:
            raise data_error(f"line {number} ({key.strip()}) is not numeric: {exc}", path, frame) from exc
    return entries


def is_kitti_text(entries: Mapping[str, np.ndarray]) -> bool:
    """Whether parsed 'KEY: values' entries are a KITTI calib file (P2 or Tr_velo_to_cam present)."""
    return "P2" in entries or "Tr_velo_to_cam" in entries


def kitti_rectification(entries: Mapping[str, np.ndarray], path, frame=None) -> np.ndarray:
    """[4, 4] from KITTI's camera 0 to the rectified camera 2: [I | K^-1 P2[:, 3]] R0_rect, with P2 = K [I | b].

    lidar_to_camera = kitti_rectification(entries) Tr_velo_to_cam. Args: entries of parse_key_value_text.
    """
    for key in ("P2", "R0_rect", "Tr_velo_to_cam"):
        if key not in entries:
            raise data_error(f"missing calibration key {key!r} (KITTI calib)", path, frame)
    P2 = as_matrix(entries["P2"], [(3, 4)], "P2", path, frame)
    offset = rigid_transform(np.eye(3), np.linalg.solve(P2[:, :3], P2[:, 3]))
    return offset @ rigid_transform(as_matrix(entries["R0_rect"], [(3, 3)], "R0_rect", path, frame), np.zeros(3))


def read_text_calibration(path: pathlib.Path, frame: str | None = None):
    """Reads an OpenCalib calib.txt (K, D, T lines) or a KITTI calib file (P2, R0_rect, Tr_velo_to_cam).

    Returns:
      (K [3, 3], lidar_to_camera [4, 4], distortion [k] or None, format), the arrays float64, format
      "kitti" or "opencalib_txt". For KITTI the camera is camera 2 (rectified):
      lidar_to_camera = kitti_rectification(entries) Tr_velo_to_cam.

    Raises:
      DataError: naming the missing key, the file and the frame.
    """
    entries = parse_key_value_text(path, frame)
    distortion = entries.get("D")
    if is_kitti_text(entries):
        rectification = kitti_rectification(entries, path, frame)
        K = as_matrix(entries["P2"], [(3, 4)], "P2", path, frame)[:, :3]
        velo = to_homogeneous(as_matrix(entries["Tr_velo_to_cam"], [(3, 4)], "Tr_velo_to_cam", path, frame))
        return K, rectification @ velo, distortion, "kitti"
    for key in ("K", "T"):
        if key not in entries:
            raise data_error(f"missing calibration key {key!r} (expected K:, T: and optional D: lines)", path, frame)
    K = as_matrix(entries["K"], [(3, 3)], "K", path, frame)
    T = to_homogeneous(as_matrix(entries["T"], [(4, 4), (3, 4)], "T", path, frame))
    return K, check_rotation(T, "T", path, frame), distortion, "opencalib_txt"


def _single_entry(tree: Any, path: pathlib.Path, frame: str | None) -> Mapping:
    """OpenCalib JSONs wrap their content in one top-level key named after the sensor pair."""
    if not isinstance(tree, Mapping) or len(tree) != 1:
        raise data_error("expected one top-level object (OpenCalib calibration JSON)", path, frame)
    return next(iter(tree.values()))


def read_opencalib_intrinsic_json(path: pathlib.Path, frame: str | None = None):
    """OpenCalib '<camera>-intrinsic.json' -> (K [3, 3], distortion [k] or None)."""
    entry = _single_entry(load_json(path, frame), path, frame)
    K = as_matrix(get_key(entry, ["param", "cam_K", "data"], path, frame), [(3, 3)], "param.cam_K.data", path, frame)
    dist = entry.get("param", {}).get("cam_dist", {}).get("data")
    return K, None if dist is None else np.asarray(dist, np.float64).reshape(-1)


def read_opencalib_extrinsic_json(path: pathlib.Path, frame: str | None = None) -> np.ndarray:
    """OpenCalib '<lidar>-to-<camera>-extrinsic.json' -> lidar_to_camera [4, 4]."""
    entry = _single_entry(load_json(path, frame), path, frame)
    data = get_key(entry, ["param", "sensor_calib", "data"], path, frame)
    T = to_homogeneous(as_matrix(data, [(4, 4), (3, 4)], "param.sensor_calib.data", path, frame))
    return check_rotation(T, "param.sensor_calib.data", path, frame)


def read_dair_rigid(path: pathlib.Path, frame: str | None = None, wrapper: str | None = None) -> np.ndarray:
    """DAIR-V2X / V2X-Seq {"rotation": 3x3, "translation": 3x1} (optionally inside {wrapper: ...}) -> [4, 4]."""
    tree = load_json(path, frame)
    prefix = [wrapper] if wrapper else []
    rotation = as_matrix(get_key(tree, prefix + ["rotation"], path, frame), [(3, 3)], "rotation", path, frame)
    translation = as_matrix(get_key(tree, prefix + ["translation"], path, frame), [(3, 1)], "translation", path, frame)
    return check_rotation(rigid_transform(rotation, translation), "rotation", path, frame)


def read_dair_intrinsic(path: pathlib.Path, frame: str | None = None):
    """DAIR-V2X camera_intrinsic JSON -> (K [3, 3], distortion [k] or None, (height, width) or None)."""
    tree = load_json(path, frame)
    K = as_matrix(get_key(tree, ["cam_K"], path, frame), [(3, 3)], "cam_K", path, frame)
    dist = tree.get("cam_D")
    size = (int(tree["height"]), int(tree["width"])) if "height" in tree and "width" in tree else None
    return K, None if dist is None else np.asarray(dist, np.float64).reshape(-1), size
