"""Results in the user's own formats: the corrected extrinsic written back in the format it was read
from, one result JSON that states every convention, and overlay pictures (nominal vs corrected).

Writing back. The new file is the original with only the numbers of the camera's extrinsic changed:
every other byte (keys, their order, layout, comments of text files, other sensors) is kept, and a
number whose value does not change keeps its original spelling. Changed numbers are written as
Python's shortest round-trip repr, so reading the file back gives the corrected extrinsic exactly
(to float64 rounding of the formats that compose transforms). What changes, per format
(readers.CALIBRATION_FORMATS):

  opencalib_txt   the T: line (as many values as it had, 12 or 16).
  kitti           Tr_velo_to_cam, so that kitti_rectification(P2, R0_rect) Tr_velo_to_cam is the
                  corrected extrinsic; P2 and R0_rect are kept.
  opencalib_json  param.sensor_calib.data of the *-extrinsic.json (the intrinsic JSON is unchanged
                  and not written).
  ours_json       lidar_to_camera.
  v2x_seq         the virtuallidar_to_camera JSON's rotation and translation. The record's extrinsic
                  is the chain T_il->ic inv(T_il->vl); the correction is a rotation of the camera
                  about its own centre, so it belongs to the camera's link: T'_il->ic = D T_il->ic
                  with D = T_corrected inv(T_nominal). The world and vehicle links are untouched.
  tumtraf         the label file's coordinate_systems.<camera>.pose_wrt_parent.matrix4x4 (roadside
                  LiDAR -> camera), by the same D: the vehicle -> roadside transform is per frame.
  tumtraf_devkit  projection_from_s110_lidar_ouster_south, P' = K [R' | t'] with [R' | t'] = D [R | t]
                  and K from the RQ decomposition of P (as the reader does).

Chained formats (v2x_seq, tumtraf, tumtraf_devkit) need the FrameRecord (its nominal extrinsic and
camera name); the direct ones can also be written from a bare CalibrationSource.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import re
from collections.abc import Mapping, Sequence

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.geometry import matrix_to_axis_angle, matrix_to_quaternion, matrix_to_roll_pitch_yaw
from mamv2xcalib_jax.readers import CalibrationSource, FrameRecord, read_image, read_point_cloud, undistort_image
from mamv2xcalib_jax.readers.calibration import (
    as_matrix,
    get_key,
    kitti_rectification,
    load_json,
    parse_key_value_text,
    read_dair_rigid,
    rigid_transform,
)
from mamv2xcalib_jax.readers.tumtraf import ROADSIDE_LIDAR
from mamv2xcalib_jax.visualize import label, lidar_to_camera_points, overlay_points, resize_for_display, save_image

CHAINED_FORMATS = ("v2x_seq", "tumtraf", "tumtraf_devkit")
# An identity correction computed as T inv(T) is a rotation of ~1e-14 deg about a random axis.
_NO_AXIS_BELOW_DEG = 1e-9

CONVENTIONS = {
    "extrinsic": "LiDAR -> camera: p_cam = R p_lidar + t, T = [[R, t], [0, 0, 0, 1]], 4x4 row-major",
    "camera_frame": "OpenCV pinhole: x right, y down, z forward (u = fx x / z + cx, v = fy y / z + cy)",
    "correction": ("left-multiplied: T_corrected = D T_nominal, D = T_corrected inv(T_nominal) = [[C, d], [0, 1]]; "
                   "a rotation C of the camera about its own centre has d = 0, so R' = C R and t' = C t"),
    "quaternion": "(w, x, y, z), Hamilton product, unit, w >= 0",
    "axis_angle": "unit axis (x, y, z) in the camera frame (null for an angle under 1e-9 deg), angle in degrees; "
                  "rotation_vector_deg = axis * angle_deg",
    "roll_pitch_yaw": ("degrees, C = Rx(roll) Ry(pitch) Rz(yaw) about the camera axes: roll = atan2(-C12, C22), "
                       "pitch = asin(C02), yaw = atan2(-C01, C00) (the evaluation's convention)"),
    "units": {"angle": "degrees", "translation": "metres"},
}


def _checked_transform(T, what: str) -> np.ndarray:
    T = np.asarray(T, np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise ValueError(f"{what} must be a finite 4x4 matrix, got shape {T.shape}")
    R = T[:3, :3]
    # The readers' tolerance: real files store rotations to about six digits.
    if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0 or np.abs(T[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError(f"{what} is not a rigid transform (rotation not orthonormal, or last row not 0 0 0 1)")
    return T


def _correction(nominal: np.ndarray, corrected: np.ndarray) -> np.ndarray:
    """D = T_corrected inv(T_nominal), the left-multiplied correction of CONVENTIONS. [4, 4] float64."""
    return corrected @ np.linalg.inv(nominal)


# ---- editing numbers in place -----------------------------------------------------------------

_DECODER = json.JSONDecoder()


def _skip_space(text: str, pos: int) -> int:
    while pos < len(text) and text[pos] in " \t\r\n":
        pos += 1
    return pos


def _json_value_start(text: str, keys: Sequence[str], path: pathlib.Path) -> int:
    """Offset in JSON ``text`` where the value at tree[k0][k1]... starts (the last of duplicate keys, as json.loads)."""
    pos = _skip_space(text, 0)
    for depth, key in enumerate(keys):
        found = None
        if text[pos] == "{":
            pos = _skip_space(text, pos + 1)
            while text[pos] != "}":
                name, pos = _DECODER.raw_decode(text, pos)
                pos = _skip_space(text, _skip_space(text, pos) + 1)  # past the colon
                if name == key:
                    found = pos
                pos = _skip_space(text, _DECODER.raw_decode(text, pos)[1])
                if text[pos] == ",":
                    pos = _skip_space(text, pos + 1)
        if found is None:
            raise KeyError(f"no key {'.'.join(keys[: depth + 1])!r} in {path}")
        pos = found
    return pos


def _number_spans(text: str, pos: int) -> tuple[list[tuple[int, int]], int]:
    """(start, end) of every number of the (nested) JSON array or number at ``pos``, row-major; and its end."""
    if text[pos] != "[":
        value, end = _DECODER.raw_decode(text, pos)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ValueError(f"expected a number at offset {pos}, found {text[pos:end]!r}")
        return [(pos, end)], end
    spans, pos = [], _skip_space(text, pos + 1)
    while text[pos] != "]":
        inner, pos = _number_spans(text, pos)
        spans += inner
        pos = _skip_space(text, pos)
        if text[pos] == ",":
            pos = _skip_space(text, pos + 1)
    return spans, pos + 1


def _replace_numbers(text: str, spans: Sequence[tuple[int, int]], values: np.ndarray, where: str) -> str:
    """Puts values[i] into spans[i]; a span whose number already equals its value is left as spelt."""
    values = np.asarray(values, np.float64).reshape(-1)
    if len(spans) != values.size:
        raise ValueError(f"{where} holds {len(spans)} numbers, expected {values.size}")
    for (start, end), value in sorted(zip(spans, values.tolist()), reverse=True):
        if float(text[start:end]) != value:
            text = text[:start] + repr(value) + text[end:]
    return text


def _edit_json_matrix(text: str, keys: Sequence[str], values: np.ndarray, path: pathlib.Path,
                      counts: Sequence[int] | None = None) -> str:
    """The JSON text with the numbers of the array at ``keys`` replaced by the first of ``values``
    (row-major); ``counts``: the accepted numbers of entries (e.g. 12 or 16), default values.size."""
    spans, _ = _number_spans(text, _json_value_start(text, keys, path))
    values = np.asarray(values, np.float64).reshape(-1)
    if counts is not None and len(spans) in counts:
        values = values[: len(spans)]
    return _replace_numbers(text, spans, values, f"{'.'.join(keys)} in {path}")


def _edit_text_line(text: str, key: str, values: np.ndarray, path: pathlib.Path, counts: Sequence[int]) -> str:
    """The 'KEY: values' text with the (last) KEY line's numbers replaced by the first of ``values``."""
    lines = text.splitlines(keepends=True)
    index = max((i for i, line in enumerate(lines) if line.partition(":")[0].strip() == key and ":" in line),
                default=None)
    if index is None:
        raise KeyError(f"no {key}: line in {path}")
    head, _, rest = lines[index].partition(":")
    offset = len(head) + 1
    spans = [(offset + m.start(), offset + m.end()) for m in re.finditer(r"\S+", rest)]
    values = np.asarray(values, np.float64).reshape(-1)
    if len(spans) in counts:
        values = values[: len(spans)]
    lines[index] = _replace_numbers(lines[index], spans, values, f"the {key}: line of {path}")
    return "".join(lines)


# ---- per format ---------------------------------------------------------------------------------

def _opencalib_txt(text, path, camera, nominal, corrected):
    return _edit_text_line(text, "T", corrected, path, (12, 16))


def _kitti(text, path, camera, nominal, corrected):
    velo_to_cam = np.linalg.solve(kitti_rectification(parse_key_value_text(path), path), corrected)
    return _edit_text_line(text, "Tr_velo_to_cam", velo_to_cam[:3], path, (12,))


def _opencalib_json(text, path, camera, nominal, corrected):
    tree = load_json(path)
    if not isinstance(tree, Mapping) or len(tree) != 1:
        raise ValueError(f"expected one top-level object (OpenCalib calibration JSON) in {path}")
    return _edit_json_matrix(text, [next(iter(tree)), "param", "sensor_calib", "data"], corrected, path, (12, 16))


def _ours_json(text, path, camera, nominal, corrected):
    return _edit_json_matrix(text, ["lidar_to_camera"], corrected, path, (12, 16))


def _v2x_seq(text, path, camera, nominal, corrected):
    camera_link = _correction(nominal, corrected) @ read_dair_rigid(path)
    text = _edit_json_matrix(text, ["rotation"], camera_link[:3, :3], path)
    return _edit_json_matrix(text, ["translation"], camera_link[:3, 3], path)


def _tumtraf(text, path, camera, nominal, corrected):
    keys = ["openlabel", "coordinate_systems", camera, "pose_wrt_parent", "matrix4x4"]
    pose = as_matrix(get_key(load_json(path), keys, path), [(4, 4)], ".".join(keys), path)
    return _edit_json_matrix(text, keys, _correction(nominal, corrected) @ pose, path)


def _tumtraf_devkit(text, path, camera, nominal, corrected):
    key = f"projection_from_{ROADSIDE_LIDAR}"
    P = as_matrix(get_key(load_json(path), [key], path), [(3, 4)], key, path)
    K, R, centre = cv2.decomposeProjectionMatrix(P)[:3]
    centre = centre[:3, 0] / centre[3, 0]
    pose = _correction(nominal, corrected) @ rigid_transform(R, -R @ centre)
    return _edit_json_matrix(text, [key], K @ pose[:3], path)


_EDITORS = {"opencalib_txt": _opencalib_txt, "kitti": _kitti, "opencalib_json": _opencalib_json,
            "ours_json": _ours_json, "v2x_seq": _v2x_seq, "tumtraf": _tumtraf, "tumtraf_devkit": _tumtraf_devkit}


def write_corrected_calibration(record_or_source: FrameRecord | CalibrationSource, corrected_lidar_to_camera,
                                out_dir) -> pathlib.Path:
    """Writes the corrected extrinsic into a copy of the calibration file it was read from.

    Args:
      record_or_source: the FrameRecord (its calibration_source, nominal lidar_to_camera and camera
        name), or a CalibrationSource of a direct format (not v2x_seq / tumtraf / tumtraf_devkit).
      corrected_lidar_to_camera: [4, 4] rigid LiDAR -> camera transform, as the readers return it.
      out_dir: the folder to write into (created); the file keeps its name.

    Returns:
      the written path, out_dir / <name of the original>. Reading it in place of the original with
      the same reader gives corrected_lidar_to_camera and the same intrinsics (module docstring).

    Raises:
      ValueError: a record without calibration_source, a chained format from a bare source, a
        matrix that is not a 4x4 rigid transform, a target that is the original file itself, or a
        file whose extrinsic entry lacks or has the wrong number of values.
    """
    corrected = _checked_transform(corrected_lidar_to_camera, "corrected_lidar_to_camera")
    if isinstance(record_or_source, FrameRecord):
        source = record_or_source.calibration_source
        if source is None:
            raise ValueError(f"frame {record_or_source.frame_id} has no calibration_source to write back to")
        nominal = _checked_transform(record_or_source.lidar_to_camera, "lidar_to_camera")
        camera = record_or_source.camera_name
    else:
        source, nominal, camera = record_or_source, None, None
        if source.format in CHAINED_FORMATS:
            raise ValueError(f"a {source.format} file holds one link of a transform chain: pass the FrameRecord, "
                             f"not only its source {source.path}")
    out = pathlib.Path(out_dir) / source.path.name
    if out.resolve() == source.path.resolve():
        raise ValueError(f"refusing to overwrite the original calibration {source.path}: choose another out_dir")
    try:
        text = _EDITORS[source.format](source.path.read_text(), source.path, camera, nominal, corrected)
    except KeyError as exc:
        raise ValueError(f"cannot write back {source.format} file {source.path}: {exc.args[0]}") from None
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    return out


def write_camera_calibrations(records: Sequence[FrameRecord], correction, out_dir) -> list[pathlib.Path]:
    """Applies one camera's correction to every calibration file its frames were read from.

    Args:
      records: the frames of ONE camera (a TUMTraf label file holds every camera: one out_dir per camera).
      correction: [3, 3] rotation C or [4, 4] D; each frame's corrected extrinsic is D T_nominal.
      out_dir: the folder to write into.

    Returns:
      the written files, one per distinct calibration_source, in the order of the frames.

    Raises:
      ValueError: as write_corrected_calibration, or when two different files share a name.
    """
    correction = np.asarray(correction, np.float64)
    if correction.shape == (3, 3):
        correction = rigid_transform(correction, np.zeros(3))
    D = _checked_transform(correction, "correction")
    firsts: dict[pathlib.Path, FrameRecord] = {}
    for record in records:
        if record.calibration_source is None:
            raise ValueError(f"frame {record.frame_id} has no calibration_source to write back to")
        firsts.setdefault(record.calibration_source.path, record)
    names = [path.name for path in firsts]
    if len(set(names)) != len(names):
        raise ValueError(f"calibration files with the same name would overwrite each other in {out_dir}: "
                         f"{sorted(str(p) for p in firsts)}")
    return [write_corrected_calibration(record, D @ record.lidar_to_camera, out_dir) for record in firsts.values()]


# ---- the result file ----------------------------------------------------------------------------

@dataclasses.dataclass
class CameraResult:
    """One camera's answer for write_result_file.

    Attributes:
      nominal_lidar_to_camera: [4, 4] the extrinsic the data gave (of one frame of the camera).
      corrected_lidar_to_camera: [4, 4] the calibrated extrinsic.
      confidence: any JSON-serialisable fields (spread, halves, verdict, ...), stored as given.
      written_files: the corrected calibration files (write_camera_calibrations).
    """

    nominal_lidar_to_camera: np.ndarray
    corrected_lidar_to_camera: np.ndarray
    confidence: Mapping = dataclasses.field(default_factory=dict)
    written_files: Sequence[pathlib.Path] = ()


def correction_parameters(nominal_lidar_to_camera, corrected_lidar_to_camera) -> dict:
    """The correction D = T_corrected inv(T_nominal) in every parametrisation of CONVENTIONS.

    Args: both [4, 4] rigid. Returns: {"matrix" [3][3], "translation_m" [3], "quaternion_wxyz" [4],
    "axis" [3] or None, "angle_deg", "rotation_vector_deg" [3], "roll_pitch_yaw_deg" [3]}, float64.
    """
    corrected = _checked_transform(corrected_lidar_to_camera, "corrected_lidar_to_camera")
    D = _correction(_checked_transform(nominal_lidar_to_camera, "nominal_lidar_to_camera"), corrected)
    with jax.enable_x64(True):
        C = jnp.asarray(D[:3, :3], jnp.float64)
        q = np.asarray(matrix_to_quaternion(C), np.float64)
        rotation_vector = np.rad2deg(np.asarray(matrix_to_axis_angle(C), np.float64))
        roll_pitch_yaw = np.rad2deg(np.asarray(matrix_to_roll_pitch_yaw(C), np.float64))
    angle = np.linalg.norm(rotation_vector)  # from the quaternion: exact near 0, unlike the trace's arccos
    axis = rotation_vector / angle if angle > _NO_AXIS_BELOW_DEG else None
    return {
        "matrix": D[:3, :3].tolist(),
        "translation_m": D[:3, 3].tolist(),
        "quaternion_wxyz": q.tolist(),
        "axis": None if axis is None else axis.tolist(),
        "angle_deg": float(angle),
        "rotation_vector_deg": (np.zeros(3) if axis is None else rotation_vector).tolist(),
        "roll_pitch_yaw_deg": roll_pitch_yaw.tolist(),
    }


def _plain(value):
    """json.dump's fallback for NumPy scalars and arrays, and paths, in the caller's fields."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, pathlib.PurePath):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def write_result_file(path, cameras: Mapping[str, CameraResult]) -> pathlib.Path:
    """Writes one JSON with the conventions and, per camera, nominal and corrected extrinsics, the
    correction (correction_parameters) and the caller's confidence fields.

    Layout: {"conventions": CONVENTIONS, "cameras": {name: {"nominal_lidar_to_camera" 4x4,
    "corrected_lidar_to_camera" 4x4, "correction": {...}, "confidence": {...}, "written_files": [...]}}}.

    Raises: ValueError for a non-rigid matrix; TypeError for a confidence value JSON cannot hold.
    """
    body = {name: {
        "nominal_lidar_to_camera": np.asarray(result.nominal_lidar_to_camera, np.float64).tolist(),
        "corrected_lidar_to_camera": np.asarray(result.corrected_lidar_to_camera, np.float64).tolist(),
        "correction": correction_parameters(result.nominal_lidar_to_camera, result.corrected_lidar_to_camera),
        "confidence": dict(result.confidence),
        "written_files": [str(p) for p in result.written_files],
    } for name, result in cameras.items()}
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"conventions": CONVENTIONS, "cameras": body}, indent=2, default=_plain) + "\n")
    return path


# ---- overlays -----------------------------------------------------------------------------------

def draw_overlays(record: FrameRecord, nominal_lidar_to_camera, corrected_lidar_to_camera, out_path,
                  width: int = 960, max_depth: float = 80.0) -> pathlib.Path:
    """Writes the frame's LiDAR projected with the nominal (top) and the corrected (bottom) extrinsic.

    The image is undistorted first (keeping K), resized to ``width``; points are depth-coloured
    (visualize.overlay_points, 0..max_depth metres).

    Args:
      record: the frame (image, cloud, K, distortion).
      nominal_lidar_to_camera, corrected_lidar_to_camera: [4, 4].
      out_path: a .jpg or .png path (its folder is created).

    Returns:
      out_path; the picture is uint8 RGB [2 h, width, 3] with h = round(H width / W).
    """
    nominal = _checked_transform(nominal_lidar_to_camera, "nominal_lidar_to_camera")
    corrected = _checked_transform(corrected_lidar_to_camera, "corrected_lidar_to_camera")
    image = undistort_image(read_image(record.image_path, record.frame_id), record.intrinsics, record.distortion)
    image, K = resize_for_display(image, record.intrinsics, width)
    cloud = read_point_cloud(record.pointcloud_path, record.frame_id)
    angle = correction_parameters(nominal, corrected)["angle_deg"]
    views = [label(overlay_points(image, lidar_to_camera_points(cloud, nominal), K, max_depth), "nominal"),
             label(overlay_points(image, lidar_to_camera_points(cloud, corrected), K, max_depth),
                   f"corrected ({angle:.2f} deg)")]
    return save_image(out_path, np.concatenate(views, axis=0))
