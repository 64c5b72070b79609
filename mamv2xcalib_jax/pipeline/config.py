"""DataConfig: how frames become network samples (input size, point capacity, filters, batching).

Presets: ``paper`` (256x512, the paper's batch of 40), ``cpu`` (64x128, small batches, cached
frames, half of the training samples mirrored) and ``release`` (``paper`` with the release's own
input preparation, to run its checkpoints). The cpu input size matches
``models.config.model_preset("cpu")``; the trainer keeps the two consistent.
"""

from __future__ import annotations

import dataclasses

SEQUENCE_MODES = ("consecutive", "random")
PREPARATIONS = ("ours", "release")


def check_range_fractions(range_fractions) -> None:
    """Raises ValueError unless ``range_fractions`` (the shares of a perturbation bound that training
    samples are drawn within, ``TrainConfig.range_fractions``) is a non-empty sequence of numbers in (0, 1]."""
    if len(range_fractions) == 0 or not all(0.0 < f <= 1.0 for f in range_fractions):
        raise ValueError(f"range fractions must be a non-empty list of numbers in (0, 1], got {tuple(range_fractions)}")


@dataclasses.dataclass(frozen=True)
class DataConfig:
    """Sample pipeline settings.

    Attributes:
      height, width: network input size; the image is resized to it once and K is scaled to it.
      max_points: capacity P of the padded point arrays [P, 3]; larger clouds are subsampled.
      max_depth: depth (metres) that maps to 1.0 in the depth map.
      train_max_distance: frames whose vehicle-LiDAR -> camera distance (metres) exceeds this are
        left out of training (paper: 50 m); None keeps all.
      eval_max_distance: the same for val/test (the paper uses 10 m on V2X-Seq); None keeps all.
      frames: T, frames per sample (1 for stage 1, 5 for stage 2).
      sequence_mode: "consecutive" (T consecutive frames of one drive, the paper's intent) or
        "random" (T random frames sharing one perturbation, the release's stage-2 behaviour).
      max_gap: for "consecutive": the largest time step (s) inside a window; None uses the
        readers' median rule (see data.sequences.consecutive_sequences).
      batch_size: samples per batch.
      prefetch: batches prepared ahead of the consumer.
      workers: threads decoding frames in parallel.
      cache_frames: keep prepared frames in memory (fits for the synthetic benchmark).
      range_min, range_max: keep points whose distance from the LiDAR is within these (metres;
        TUMTraf: 2 and 120); None disables that bound.
      view_margin_deg: points are kept inside the camera frustum widened by this angle on every
        side, so that points a perturbation rotates into view exist; it should be at least the
        largest rotation of the perturbation range (36.4 deg for +-20 deg, see
        perturbations.largest_rotation_deg); the loader warns when it is not.
      skip_bad_files: a missing / truncated / unreadable file becomes a counted skip instead of an
        error (frames with no point in view are always counted skips).
      preparation: "ours" (RGB, one ImageNet normalisation, INTER_AREA resize, undistortion; a
        z-buffered depth map rendered at the network size, clipped to [0, 1]) or "release" (the
        release's inputs exactly, see ``release.inputs``: BGR, padding to ``release_canvas``,
        bilinear resize; its depth map at the canvas, last point wins, not clipped, resized alike).
        With "release", keep ``max_points`` above the clouds' size: the release drops no point.
      release_canvas: (height, width) the release pads images and depth maps to (its img_shape).
      augment_*: photometric augmentation of training images only (pipeline.augment; all 0: off).
        Each operation is applied with probability augment_probability, at a magnitude drawn
        uniformly within its bound: augment_blur: Gaussian sigma up to this (pixels of the network
        image); augment_noise: Gaussian noise of std up to this (0..1 intensity scale);
        augment_brightness: gain 1 + u, |u| <= this; augment_contrast: contrast about the mean
        times 1 + u, |u| <= this; augment_gamma: exponent exp(u), |u| <= this;
        augment_jpeg_quality: > 0: JPEG re-compression at a quality in [this, 95].
      augment_mirror: probability that a training sample is mirrored left-right (pipeline.augment.mirror_samples:
        the image flipped, the points' x negated, cx -> width - cx, the perturbation
        angles (rx, ry, rz) -> (rx, -ry, -rz)); exact, so the sample stays a true one of a mirrored
        world. 0: off. Not with preparation="release" (its depth map is rasterised on a padded canvas).
      augment_zoom: probability that a training sample is seen through a narrower camera
        (pipeline.augment.zoom_sample: a window of the network image, side uniform in
        [augment_zoom_min, 1] of the image's, placed uniformly, magnified to the whole image, K
        scaled and shifted alike; exact up to the image's interpolation). 0: off.
      view_crop: (top, left, bottom, right), fractions of the (undistorted) image: the network sees
        that window of every frame, resized to (height, width), with K shifted and scaled to it (the
        camera frame, so the rotation to estimate, stays the same); None: the whole image. E.g. to keep
        a vehicle's hood or a burnt-in overlay out of the network's view (RESULTS.md, Round 18: averaging
        the network's estimates over several windows did not help).
    """

    height: int = 256
    width: int = 512
    max_points: int = 16384
    max_depth: float = 80.0
    train_max_distance: float | None = 50.0
    eval_max_distance: float | None = None
    frames: int = 1
    sequence_mode: str = "consecutive"
    max_gap: float | None = None
    batch_size: int = 40
    prefetch: int = 2
    workers: int = 4
    cache_frames: bool = False
    range_min: float | None = None
    range_max: float | None = None
    view_margin_deg: float = 40.0
    skip_bad_files: bool = False
    preparation: str = "ours"
    release_canvas: tuple[int, int] = (1080, 1920)
    augment_probability: float = 0.5
    augment_blur: float = 0.0
    augment_noise: float = 0.0
    augment_brightness: float = 0.0
    augment_contrast: float = 0.0
    augment_gamma: float = 0.0
    augment_jpeg_quality: int = 0
    augment_mirror: float = 0.0
    augment_zoom: float = 0.0
    augment_zoom_min: float = 0.7
    view_crop: tuple[float, float, float, float] | None = None

    def __post_init__(self):
        positive = {
            "height": self.height,
            "width": self.width,
            "max_points": self.max_points,
            "frames": self.frames,
            "batch_size": self.batch_size,
            "prefetch": self.prefetch,
            "workers": self.workers,
        }
        for name, value in positive.items():
            if value < 1:
                raise ValueError(f"DataConfig.{name} must be >= 1, got {value}")
        if self.max_depth <= 0:
            raise ValueError(f"DataConfig.max_depth must be > 0, got {self.max_depth}")
        if self.sequence_mode not in SEQUENCE_MODES:
            raise ValueError(f"DataConfig.sequence_mode must be one of {SEQUENCE_MODES}, got {self.sequence_mode!r}")
        if self.preparation not in PREPARATIONS:
            raise ValueError(f"DataConfig.preparation must be one of {PREPARATIONS}, got {self.preparation!r}")
        if len(self.release_canvas) != 2 or min(self.release_canvas) < 1:
            raise ValueError(f"DataConfig.release_canvas must be (height, width) >= 1, got {self.release_canvas}")
        if not 0.0 <= self.view_margin_deg < 90.0:
            raise ValueError(f"DataConfig.view_margin_deg must be in [0, 90), got {self.view_margin_deg}")
        if self.range_min is not None and self.range_max is not None and self.range_min >= self.range_max:
            raise ValueError(f"DataConfig.range_min ({self.range_min}) must be < range_max ({self.range_max})")
        if not 0.0 <= self.augment_mirror <= 1.0:
            raise ValueError(f"DataConfig.augment_mirror must be in [0, 1], got {self.augment_mirror}")
        if self.augment_mirror > 0 and self.preparation == "release":
            raise ValueError("DataConfig.augment_mirror needs preparation='ours' (the release's depth map is "
                             "rasterised on a padded canvas that a mirror image does not map onto)")
        if not 0.0 <= self.augment_zoom <= 1.0 or not 0.0 < self.augment_zoom_min <= 1.0:
            raise ValueError(f"DataConfig.augment_zoom must be in [0, 1] and augment_zoom_min in (0, 1], got "
                             f"{self.augment_zoom} and {self.augment_zoom_min}")
        if self.augment_zoom > 0 and self.preparation == "release":
            raise ValueError("DataConfig.augment_zoom needs preparation='ours' (the release's depth map is "
                             "rasterised on a padded canvas)")
        if self.view_crop is not None:
            top, left, bottom, right = self.view_crop
            if not (0.0 <= top < bottom <= 1.0 and 0.0 <= left < right <= 1.0):
                raise ValueError(f"DataConfig.view_crop must be (top, left, bottom, right) with 0 <= top < bottom <= 1 "
                                 f"and 0 <= left < right <= 1, got {self.view_crop}")
            if self.preparation == "release":
                raise ValueError("DataConfig.view_crop needs preparation='ours' (the release pads whole images)")
        if not 0.0 <= self.augment_probability <= 1.0:
            raise ValueError(f"DataConfig.augment_probability must be in [0, 1], got {self.augment_probability}")
        for name in ("augment_blur", "augment_noise", "augment_brightness", "augment_contrast", "augment_gamma"):
            if getattr(self, name) < 0:
                raise ValueError(f"DataConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0.0 <= self.augment_brightness < 1.0 or not 0.0 <= self.augment_contrast < 1.0:
            raise ValueError("DataConfig.augment_brightness and augment_contrast must be in [0, 1)")
        if not 0 <= self.augment_jpeg_quality <= 95:
            raise ValueError(f"DataConfig.augment_jpeg_quality must be in [0, 95] (0: off), got {self.augment_jpeg_quality}")


def paper() -> DataConfig:
    """The paper's setting: 256x512 input, batch 40, training frames within 50 m."""
    return DataConfig()


def cpu() -> DataConfig:
    """A small setting for a 2-core CPU: 64x128 input (model_preset("cpu")), 4096 points, batch 4, half of
    the training samples mirrored (two runs of it beat four runs without on every synthetic split and
    tied them on the real frames: RESULTS.md, Round 13)."""
    return DataConfig(height=64, width=128, max_points=4096, batch_size=4, workers=2, cache_frames=True,
                      augment_mirror=0.5)


def release() -> DataConfig:
    """The paper's setting with the release's input preparation (to run the release's checkpoints);
    no point is subsampled away (the release keeps every point)."""
    return dataclasses.replace(paper(), preparation="release", max_points=262144)


PRESETS = {"paper": paper, "cpu": cpu, "release": release}


def data_preset(name: str) -> DataConfig:
    """The named preset ("paper", "cpu" or "release")."""
    if name not in PRESETS:
        raise KeyError(f"unknown data preset {name!r}; choose from {sorted(PRESETS)}")
    return PRESETS[name]()
