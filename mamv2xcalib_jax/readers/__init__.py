"""Readers: dataset layouts and file formats -> frame records (LiDAR cloud, image, calibration).

Re-exports only; the sample pipeline that turns records into batches is ``mamv2xcalib_jax.pipeline``.
"""

from mamv2xcalib_jax.readers.frame_folder import read_frame_folder
from mamv2xcalib_jax.readers.images import read_image, read_image_size, undistort_image
from mamv2xcalib_jax.readers.layout import detect_layout, load_frames
from mamv2xcalib_jax.readers.pointcloud import (filter_range, read_point_cloud, read_point_cloud_with_count,
                                              read_point_cloud_with_rings, write_pcd)
from mamv2xcalib_jax.readers.records import CALIBRATION_FORMATS, CalibrationSource, DataError, FrameRecord, make_record
from mamv2xcalib_jax.readers.tumtraf import TUMTRAF_RANGE, read_tumtraf
from mamv2xcalib_jax.readers.v2x_seq import compose_vehicle_lidar_to_camera, read_v2x_seq

__all__ = [
    "CALIBRATION_FORMATS", "CalibrationSource", "DataError", "FrameRecord", "TUMTRAF_RANGE",
    "compose_vehicle_lidar_to_camera", "detect_layout", "filter_range", "load_frames", "make_record",
    "read_frame_folder", "read_image", "read_image_size", "read_point_cloud", "read_point_cloud_with_count",
    "read_point_cloud_with_rings",
    "read_tumtraf", "read_v2x_seq", "undistort_image", "write_pcd",
]
