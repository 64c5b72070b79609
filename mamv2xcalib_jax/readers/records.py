"""The record a reader returns per (frame, camera), and the error every reader raises."""

from __future__ import annotations

import dataclasses
import pathlib

import numpy as np


class DataError(Exception):
    """A dataset file is missing, unreadable, truncated or lacks a key; the message names file and frame."""


def data_error(message: str, path: pathlib.Path | str | None = None, frame: str | None = None) -> DataError:
    """Builds a DataError whose message ends with the file and the frame it concerns.

    Args:
      message: what is wrong.
      path: the file involved, if any.
      frame: the frame id involved, if any.
    """
    where = []
    if path is not None:
        where.append(f"file {path}")
    if frame is not None:
        where.append(f"frame {frame}")
    return DataError(message + (f" ({', '.join(where)})" if where else ""))


CALIBRATION_FORMATS = {
    "opencalib_txt": "OpenCalib calib.txt: K:, D:, T: (LiDAR -> camera) lines",
    "kitti": "KITTI calib text: P2, R0_rect, Tr_velo_to_cam",
    "opencalib_json": "OpenCalib '<lidar>-to-<camera>-extrinsic.json' (param.sensor_calib.data) + intrinsic JSON",
    "ours_json": "JSON {K, lidar_to_camera, distortion}",
    "v2x_seq": "V2X-Seq / DAIR-V2X virtuallidar_to_camera JSON (the camera's link of the transform chain)",
    "tumtraf": "TUMTraf-V2X OpenLABEL label file: coordinate_systems.<camera>.pose_wrt_parent",
    "tumtraf_devkit": "TUMTraf dev-kit <camera>.json: projection_from_s110_lidar_ouster_south",
}


@dataclasses.dataclass(frozen=True)
class CalibrationSource:
    """Where a record's extrinsic was read from: the file whose numbers give the camera's pose.

    Attributes:
      path: the file (for a pair of files or a chain of transforms, the one holding the camera's
        extrinsic: the OpenCalib *-extrinsic.json, the V2X-Seq virtuallidar_to_camera JSON, the
        TUMTraf label or dev-kit file).
      format: a key of CALIBRATION_FORMATS.
    """

    path: pathlib.Path
    format: str

    def __post_init__(self):
        if self.format not in CALIBRATION_FORMATS:
            raise ValueError(f"unknown calibration format {self.format!r}, expected one of {sorted(CALIBRATION_FORMATS)}")
        object.__setattr__(self, "path", pathlib.Path(self.path))


@dataclasses.dataclass(frozen=True)
class FrameRecord:
    """One camera image paired with one LiDAR cloud and the true LiDAR -> camera extrinsic.

    Attributes:
      frame_id: unique within the dataset (V2X-Seq: the vehicle frame id; TUMTraf: frame and camera).
      sequence_id: one drive / recording; consecutive frames share it.
      timestamp: seconds.
      image_path: the (roadside) camera image.
      pointcloud_path: the (vehicle) LiDAR cloud.
      intrinsics: [3, 3] float64, K of the image as stored on disk.
      lidar_to_camera: [4, 4] float64, true extrinsic: points of pointcloud_path -> camera frame.
      image_size: (height, width) of the stored image.
      distortion: OpenCV distortion coefficients [k] float64, if any.
      camera_name: name of the camera; frames of one camera share one calibration (see the readers).
      lidar_to_camera_distance: norm of the translation of lidar_to_camera, metres.
      calibration_source: the file and format the extrinsic came from, None if unknown.
    """

    frame_id: str
    sequence_id: str
    timestamp: float
    image_path: pathlib.Path
    pointcloud_path: pathlib.Path
    intrinsics: np.ndarray
    lidar_to_camera: np.ndarray
    image_size: tuple[int, int]
    distortion: np.ndarray | None = None
    camera_name: str = "camera"
    lidar_to_camera_distance: float = 0.0
    calibration_source: CalibrationSource | None = None


def make_record(
    *,
    frame_id: str,
    sequence_id: str,
    timestamp: float,
    image_path: pathlib.Path,
    pointcloud_path: pathlib.Path,
    intrinsics: np.ndarray,
    lidar_to_camera: np.ndarray,
    image_size: tuple[int, int],
    distortion: np.ndarray | None = None,
    camera_name: str = "camera",
    calibration_source: CalibrationSource | None = None,
) -> FrameRecord:
    """Builds a FrameRecord with checked shapes, float64 arrays and the distance filled in.

    Args:
      intrinsics: [3, 3]; lidar_to_camera: [4, 4]; distortion: [k] or None. Others as FrameRecord.

    Raises:
      DataError: naming the frame, if a matrix has the wrong shape or is not finite.
    """
    K = np.asarray(intrinsics, dtype=np.float64)
    T = np.asarray(lidar_to_camera, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)):
        raise data_error(f"intrinsics must be a finite 3x3 matrix, got shape {K.shape}", frame=frame_id)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise data_error(f"lidar_to_camera must be a finite 4x4 matrix, got shape {T.shape}", frame=frame_id)
    D = None if distortion is None else np.asarray(distortion, dtype=np.float64).reshape(-1)
    return FrameRecord(
        frame_id=str(frame_id),
        sequence_id=str(sequence_id),
        timestamp=float(timestamp),
        image_path=pathlib.Path(image_path),
        pointcloud_path=pathlib.Path(pointcloud_path),
        intrinsics=K,
        lidar_to_camera=T,
        image_size=(int(image_size[0]), int(image_size[1])),
        distortion=D,
        camera_name=str(camera_name),
        lidar_to_camera_distance=float(np.linalg.norm(T[:3, 3])),
        calibration_source=calibration_source,
    )
