"""One frame -> network inputs (NumPy): resized normalised RGB, padded camera-frame points, scaled K.

Also PipelineStats, the counters of everything the pipeline filters, drops or skips, so that
nothing is left out silently.
"""

from __future__ import annotations

import collections
import dataclasses
import threading
import zlib
from typing import Sequence

import cv2
import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.geometry import cropped_intrinsics, scale_intrinsics
from mamv2xcalib_jax.pipeline.config import DataConfig
from mamv2xcalib_jax.readers.images import read_image, undistort_image
from mamv2xcalib_jax.readers.pointcloud import filter_range, read_point_cloud_with_count
from mamv2xcalib_jax.readers.records import DataError, FrameRecord, data_error
from mamv2xcalib_jax.release.inputs import release_image

IMAGENET_MEAN = np.array([0.485, 0.456, 0.406], np.float32)
IMAGENET_STD = np.array([0.229, 0.224, 0.225], np.float32)

NO_POINT_IN_VIEW = "no point in view"
BAD_FILE = "bad file"


class FrameSkipped(DataError):
    """A frame that cannot make a sample (e.g. no point in view); the loader counts it and goes on.

    Attributes: frame_id; reason: a short category (NO_POINT_IN_VIEW, BAD_FILE).
    """

    def __init__(self, message: str, frame_id: str, reason: str):
        super().__init__(message)
        self.frame_id = frame_id
        self.reason = reason


@dataclasses.dataclass(frozen=True)
class PreparedFrame:
    """Network inputs of one frame, at the network resolution.

    Attributes:
      frame_id: the record's frame id.
      image: [H, W, 3] float32, RGB, ImageNet mean/std normalised (with
        ``preparation="release"``: the release's BGR image, see ``release.inputs``).
      points: [P, 3] float32, TRUE camera frame; rows past num_points are 0.
      point_mask: [P] bool, True for real points.
      intrinsics: [3, 3] float32, K at the resolution the depth map is rasterised at: scaled to
        (H, W), or the raw image's K with ``preparation="release"`` (the release rasterises at the
        raw size, padded to its canvas, and resizes the map).
      image_size: [2] int32, (height, width) of the raw image.
      num_points: real points kept (<= P).
      points_in_view: points inside the true (unwidened) view, before subsampling.
      dropped_nan_rows: non-finite rows the reader dropped.
      truncated_points: points beyond P removed by the subsampling.
    """

    frame_id: str
    image: np.ndarray
    points: np.ndarray
    point_mask: np.ndarray
    intrinsics: np.ndarray
    image_size: np.ndarray
    num_points: int
    points_in_view: int
    dropped_nan_rows: int
    truncated_points: int


def on_host():
    """Context in which the pipeline's few JAX calls run on the CPU.

    On an accelerator they would queue behind the running training step on its stream and stall
    the decode threads until the step ends. (jax.default_device is thread-local.) This process's
    own CPU: with several processes, ``jax.devices("cpu")[0]`` belongs to process 0.
    """
    return jax.default_device(jax.local_devices(backend="cpu")[0])


def view_sine(points: np.ndarray, K: np.ndarray, height: int, width: int) -> np.ndarray:
    """Sine of each point's angle inside the camera's view (negative: outside by that angle).

    The view is bounded by the four planes through the camera centre and the image edges
    (u = 0, u = width, v = 0, v = height); the value is the smallest sine of the angle between the
    point's direction and those planes, positive on the inner side; -inf for points with z <= 0.
    So ``view_sine >= 0`` is the image, and ``view_sine >= -sin(margin)`` the view widened by
    margin on every side: it holds every point that a rotation of up to margin carries into the
    image.

    Args: points: [N, 3] camera frame; K: [3, 3]; height, width: image size the K belongs to.
    Returns: [N] float64.
    """
    K = np.asarray(K, np.float64)
    normals = np.stack([K[0], width * K[2] - K[0], K[1], height * K[2] - K[1]])  # [4, 3], pointing inside
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    p = np.asarray(points, np.float64)
    # einsum, not @: BLAS matmul with an inner size of 3 is many times slower here.
    sine = np.einsum("nj,kj->nk", p, normals).min(axis=1) / np.maximum(np.sqrt(np.einsum("nj,nj->n", p, p)), 1e-12)
    return np.where(p[:, 2] > 0, sine, -np.inf)


def crop_window(image_size: Sequence[int], crop: Sequence[float]) -> tuple[int, int, int, int]:
    """The pixel window (top, left, bottom, right) of fractions ``crop`` (top, left, bottom, right) of
    an image of ``image_size`` (height, width), rounded to whole pixels, at least one pixel each way."""
    height, width = int(image_size[0]), int(image_size[1])
    top, bottom = round(crop[0] * height), round(crop[2] * height)
    left, right = round(crop[1] * width), round(crop[3] * width)
    return top, left, max(bottom, top + 1), max(right, left + 1)


def network_intrinsics(intrinsics: np.ndarray, image_size: Sequence[int], config: DataConfig) -> np.ndarray:
    """K [3, 3] float32 at the network input: the raw ``intrinsics`` [3, 3] of an image of
    ``image_size`` (height, width), shifted to ``config.view_crop``'s window if set (the principal
    point moves by the window's corner), then scaled to (config.height, config.width)."""
    height0, width0 = int(image_size[0]), int(image_size[1])
    with on_host():
        K = jnp.asarray(intrinsics, jnp.float32)
        if config.view_crop is not None:
            top, left, bottom, right = crop_window(image_size, config.view_crop)
            K = cropped_intrinsics(K, left, top)
            height0, width0 = bottom - top, right - left
        return np.asarray(scale_intrinsics(K, config.width / width0, config.height / height0), np.float32)


def _frame_seed(frame_id: str) -> int:
    return zlib.crc32(frame_id.encode("utf-8"))


def _prepare_image(record: FrameRecord, config: DataConfig) -> np.ndarray:
    image = read_image(record.image_path, record.frame_id)
    if image.shape[:2] != tuple(record.image_size):
        raise data_error(
            f"image is {image.shape[0]}x{image.shape[1]} but the record's calibration is for "
            f"{record.image_size[0]}x{record.image_size[1]}",
            record.image_path,
            record.frame_id,
        )
    if config.preparation == "release":
        try:
            return release_image(image, config.height, config.width, tuple(config.release_canvas))
        except ValueError as error:
            raise data_error(str(error), record.image_path, record.frame_id) from None
    image = undistort_image(image, record.intrinsics, record.distortion)
    if config.view_crop is not None:
        top, left, bottom, right = crop_window(record.image_size, config.view_crop)
        image = image[top:bottom, left:right]
    image = cv2.resize(image, (config.width, config.height), interpolation=cv2.INTER_AREA)
    return ((image.astype(np.float32) / 255.0 - IMAGENET_MEAN) / IMAGENET_STD).astype(np.float32)


def prepare_frame(record: FrameRecord, config: DataConfig) -> PreparedFrame:
    """Reads one frame and turns it into fixed-shape network inputs.

    Image: decoded as RGB; undistorted (readers.images.undistort_image, keeping K) if record.distortion has a
    non-zero coefficient; cut to ``config.view_crop``'s window if set (``crop_window``); resized once
    to (config.height, config.width) with cv2.INTER_AREA;
    ImageNet mean/std normalised. With ``config.preparation == "release"``: the release's
    preparation instead (``release.inputs.release_image``; no undistortion, as in the release).
    Points: carried into the TRUE camera frame with record.lidar_to_camera; kept if within
    [range_min, range_max] of the LiDAR, in front of the camera and inside the view widened by
    config.view_margin_deg; randomly subsampled (seeded by frame_id) to config.max_points if
    more; zero-padded to [max_points, 3] with a mask.
    Intrinsics: K at the network input (``network_intrinsics``: shifted to the crop, scaled); the raw K with
    ``preparation="release"``.

    Args: record: the frame; config: sizes and filters.
    Returns: PreparedFrame with image [H, W, 3], points [P, 3], point_mask [P], intrinsics [3, 3].

    Raises:
      DataError: naming file and frame, for a missing / truncated / unreadable image or cloud,
        or an image whose size differs from record.image_size.
      FrameSkipped: if no point lands in the true view.
    """
    cloud, dropped = read_point_cloud_with_count(record.pointcloud_path, record.frame_id)
    xyz = cloud[:, :3]
    if config.range_min is not None or config.range_max is not None:
        low = -np.inf if config.range_min is None else config.range_min
        xyz, _ = filter_range(xyz, low, np.inf if config.range_max is None else config.range_max)
    T = record.lidar_to_camera
    camera = np.einsum("nj,ij->ni", xyz.astype(np.float64), T[:3, :3]) + T[:3, 3]

    K = network_intrinsics(record.intrinsics, record.image_size, config)
    sine = view_sine(camera, K, config.height, config.width)
    in_view = int(np.count_nonzero(sine >= 0))
    if in_view == 0:
        raise FrameSkipped(
            f"{NO_POINT_IN_VIEW}: none of {len(cloud)} points lands in the image "
            f"(file {record.pointcloud_path}, frame {record.frame_id})",
            record.frame_id,
            NO_POINT_IN_VIEW,
        )
    camera = camera[sine >= -np.sin(np.deg2rad(config.view_margin_deg))]

    truncated = max(0, len(camera) - config.max_points)
    if truncated:
        chosen = np.random.default_rng(_frame_seed(record.frame_id)).choice(len(camera), config.max_points, replace=False)
        camera = camera[np.sort(chosen)]
    points = np.zeros((config.max_points, 3), np.float32)
    points[: len(camera)] = camera
    mask = np.zeros(config.max_points, bool)
    mask[: len(camera)] = True
    return PreparedFrame(
        frame_id=record.frame_id,
        image=_prepare_image(record, config),
        points=points,
        point_mask=mask,
        intrinsics=record.intrinsics.astype(np.float32) if config.preparation == "release" else K,
        image_size=np.asarray(record.image_size, np.int32),
        num_points=len(camera),
        points_in_view=in_view,
        dropped_nan_rows=dropped,
        truncated_points=truncated,
    )


class PipelineStats:
    """Thread-safe counters of a loader: what was filtered, dropped, truncated or skipped.

    Per-frame counts are taken once per distinct frame, however often it is read.

    Attributes:
      frames_in: frames given to the loader.
      filtered_distance: frames left out by the distance filter.
      max_distance: the filter's bound (metres) or None.
      unused_frames: frames that belong to no sample (short drives for T > 1, the remainder of
        the random grouping).
      samples: samples of the split.
      prepared: distinct frames prepared.
      skipped: frame_id -> reason ("category: detail") of every skipped frame.
      nan_rows_dropped: non-finite cloud rows dropped by the reader.
      points_truncated, frames_truncated: points removed by the max_points subsampling, and in how
        many frames.
      masked_samples: sample slots emitted with sample_mask 0 because a frame of theirs was skipped.
    """

    def __init__(self, frames_in: int = 0, filtered_distance: int = 0, max_distance: float | None = None):
        self.frames_in = frames_in
        self.filtered_distance = filtered_distance
        self.max_distance = max_distance
        self.unused_frames = 0
        self.samples = 0
        self.prepared = 0
        self.skipped: dict[str, str] = {}
        self.nan_rows_dropped = 0
        self.points_truncated = 0
        self.frames_truncated = 0
        self.masked_samples = 0
        self._seen: set[str] = set()
        self._lock = threading.Lock()

    def record_prepared(self, frame: PreparedFrame) -> None:
        """Counts a prepared frame (once per frame_id)."""
        with self._lock:
            if frame.frame_id in self._seen:
                return
            self._seen.add(frame.frame_id)
            self.prepared += 1
            self.nan_rows_dropped += frame.dropped_nan_rows
            self.points_truncated += frame.truncated_points
            self.frames_truncated += int(frame.truncated_points > 0)

    def record_skip(self, frame_id: str, reason: str) -> None:
        """Counts a skipped frame (once per frame_id); reason is "category: detail"."""
        with self._lock:
            self.skipped.setdefault(frame_id, reason)

    def record_masked(self, count: int) -> None:
        """Counts sample slots emitted with sample_mask 0 because of a skipped frame."""
        with self._lock:
            self.masked_samples += count

    def skip_counts(self) -> dict[str, int]:
        """Number of skipped frames per reason category."""
        with self._lock:
            return dict(collections.Counter(reason.split(":")[0] for reason in self.skipped.values()))

    def as_dict(self) -> dict:
        """The counters as a JSON-ready dict."""
        with self._lock:
            fields = {k: v for k, v in vars(self).items() if not k.startswith("_")}
            fields["skipped"] = dict(self.skipped)
        fields["skip_counts"] = self.skip_counts()
        return fields

    def summary(self) -> str:
        """One line for logs: every filter and skip with its count."""
        counts = self.skip_counts()
        skips = ", ".join(f"{reason}: {n}" for reason, n in sorted(counts.items())) or "none"
        bound = "off" if self.max_distance is None else f"> {self.max_distance:g} m"
        return (
            f"frames {self.frames_in} (filtered by distance {bound}: {self.filtered_distance}, "
            f"in no sample: {self.unused_frames}), samples {self.samples}, prepared {self.prepared}, "
            f"skipped {sum(counts.values())} ({skips}), masked sample slots {self.masked_samples}, "
            f"NaN rows dropped {self.nan_rows_dropped}, points truncated {self.points_truncated} "
            f"in {self.frames_truncated} frames"
        )

    def __repr__(self) -> str:
        return f"PipelineStats({self.summary()})"
