"""BatchLoader: frames -> fixed-shape batches of NumPy arrays, prefetched by a thread pool.

Samples are single frames (T = 1) or T frames sharing one perturbation: T consecutive frames of
one drive (data.sequences.consecutive_sequences) or, in "random" mode, T random frames (the
release's stage-2 behaviour). Everything random is a function of the seed (and, in training, the
epoch and sample index), so a run resumed at a step sees the same batches as one that never
stopped.

Batch (T = 1; for T > 1 the per-frame arrays gain a T axis after B):
  "image" [B, H, W, 3] float32 (RGB, ImageNet-normalised), "points" [B, P, 3] float32 (true camera
  frame), "point_mask" [B, P] bool, "intrinsics" [B, 3, 3] float32 (network resolution; the raw
  image's with data.preparation="release"), "image_size" [B, 2] int32 (the raw image's height, width),
  "rotation" [B, 3, 3] float32 (R_error, one per sample), "target" [B, 4] float32 (quaternion of
  R_error^T), "sample_mask" [B] float32, "sample_id" [B] int32.
sample_mask is 0 for the padding of the last val/test batch (sample_id -1) and for samples with a
skipped frame (sample_id kept; the skip is in PipelineStats). The depth map is made on device with
geometry.projection.perturbed_depth. Training images get the photometric augmentation of the
config's augment_* fields (pipeline.augment; off by default), drawn from (seed, epoch, sample); with
augment_mirror, a drawn share of training samples is the exact mirror image of the sample; with
augment_zoom, a drawn share is seen through a narrower camera (a window magnified, K alike).
"""

from __future__ import annotations

import collections
import functools
import itertools
import logging
import math
import queue
import sys
import threading
from collections.abc import Iterator, Sequence
from concurrent.futures import Future, ThreadPoolExecutor

import jax
import numpy as np
from tqdm import tqdm

from mamv2xcalib_jax.pipeline.augment import (augment_images, augment_rng, augmentation_enabled, mirror_drawn,
                                              mirror_samples, zoom_drawn, zoom_sample)
from mamv2xcalib_jax.pipeline.config import DataConfig, check_range_fractions
from mamv2xcalib_jax.pipeline.perturbations import (
    eval_angles,
    largest_rotation_deg,
    rotation_and_target,
    training_angles,
)
from mamv2xcalib_jax.pipeline.samples import BAD_FILE, FrameSkipped, PipelineStats, PreparedFrame, on_host, prepare_frame
from mamv2xcalib_jax.pipeline.sequences import consecutive_sequences
from mamv2xcalib_jax.readers.records import DataError, FrameRecord, data_error

SPLITS = ("train", "val", "test")
_PERMUTATION_STREAM, _GROUPING_STREAM = 2, 3
_END = object()
_log = logging.getLogger(__name__)

Sample = tuple[int, ...]  # indices into BatchLoader.frames, in time order


class _Failure:
    def __init__(self, error: BaseException):
        self.error = error


class _Slot:
    """One row of a batch: a sample id (-1: padding), its frame indices, its angles (degrees) and
    its training epoch (None outside training)."""

    def __init__(self, sample_id: int, frames: Sample, angles: np.ndarray, epoch: int | None = None):
        self.sample_id, self.frames, self.angles, self.epoch = sample_id, frames, angles, epoch


_PADDING = _Slot(-1, (), np.zeros(3))


@functools.lru_cache(maxsize=4)
def _permutation(seed: int, epoch: int, count: int) -> np.ndarray:
    order = np.random.default_rng([seed, _PERMUTATION_STREAM, epoch]).permutation(count)
    order.setflags(write=False)
    return order


@functools.lru_cache(maxsize=4)
def _random_groups(seed: int, epoch: int, num_frames: int, length: int) -> tuple[Sample, ...]:
    order = np.random.default_rng([seed, _GROUPING_STREAM, epoch]).permutation(num_frames)
    usable = num_frames // length * length
    return tuple(tuple(int(i) for i in group) for group in order[:usable].reshape(-1, length))


class _Prefetcher:
    """A producer thread that keeps `prefetch` batches decoding in the pool and `prefetch` ready."""

    def __init__(self, loader: BatchLoader, steps: Iterator[int]):
        self._queue: queue.Queue = queue.Queue(maxsize=loader.config.prefetch)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._produce, args=(loader, steps), name="BatchLoader", daemon=True)
        self._thread.start()

    def _put(self, item) -> bool:
        while not self._stop.is_set():
            try:
                self._queue.put(item, timeout=0.05)
                return True
            except queue.Full:
                continue
        return False

    def _produce(self, loader: BatchLoader, steps: Iterator[int]) -> None:
        pending: collections.deque = collections.deque()
        try:
            for step in steps:
                if self._stop.is_set():
                    return
                pending.append(loader._submit(step))
                if len(pending) >= loader.config.prefetch and not self._put(loader._collect(pending.popleft())):
                    return
            while pending:
                if not self._put(loader._collect(pending.popleft())):
                    return
            self._put(_END)
        except BaseException as error:  # handed to the consumer, which re-raises it
            self._put(_Failure(error))
        finally:
            for _, futures in pending:
                for future in futures.values():
                    future.cancel()

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        while not self._stop.is_set():
            try:
                item = self._queue.get(timeout=0.05)
            except queue.Empty:
                continue
            if item is _END:
                return
            if isinstance(item, _Failure):
                raise item.error
            yield item

    def close(self) -> None:
        if not self._stop.is_set():
            self._stop.set()
            self._thread.join()


class BatchLoader:
    """Fixed-shape batches of one split with seeded perturbations and background prefetch.

    Train: an endless iterator from start_step; step s is batch s % steps_per_epoch of epoch
    s // steps_per_epoch, a permutation of the samples drawn from (seed, epoch), the last partial
    batch dropped; each sample's perturbation is drawn from (seed, epoch, sample index).
    Val/test: one pass in order over all samples, the last batch padded (sample_mask 0,
    sample_id -1); perturbations fixed by (seed, split) and stored in perturbation_dir.
    Frames farther than the split's distance bound (config.train_max_distance /
    eval_max_distance) are left out and counted in `stats`.
    With several JAX processes (``jax.distributed``) every process plans the same global batches
    and assembles only its contiguous share of the rows, in process order, so that the global
    batch that ``devices.shard_batch`` builds from the shares holds each sample once.

    Use as a context manager (or call close()) to stop the threads when leaving a pass early.

    Args:
      frames: the split's records (e.g. load_frames(root, split)).
      config: DataConfig.
      split: "train", "val" or "test".
      seed: non-negative int.
      max_deg: perturbation bound (degrees) of each Euler angle.
      range_fractions: training only: each sample's bound is max_deg times one of these, chosen
        per sample (perturbations.training_angles); val/test stay at max_deg.
      start_step: first training step (resume).
      perturbation_dir: where val/test perturbation files live (DATA/perturbations); None draws
        the same perturbations from the seed without storing them.
      pad_to_multiple: the batch size is rounded up to a multiple of this (the device count).
      progress: a tqdm bar for val/test passes.
      one_pass: evaluate a train split: one fixed pass as for val/test (stored perturbations,
        the evaluation distance bound, no augmentation) instead of the endless training iterator.
      process_index, process_count: this process's rank and the number of processes (default:
        ``jax.process_index()``, ``jax.process_count()``); the batch size must divide among them.

    Attributes: frames (after the distance filter), batch_size (global), local_batch_size (the
      rows this process assembles), steps_per_epoch (train), stats (of this process's rows).
    """

    def __init__(
        self,
        frames: Sequence[FrameRecord],
        config: DataConfig,
        split: str,
        seed: int,
        max_deg: float,
        range_fractions: tuple[float, ...] = (1.0,),
        start_step: int = 0,
        perturbation_dir=None,
        pad_to_multiple: int = 1,
        progress: bool = False,
        one_pass: bool = False,
        process_index: int | None = None,
        process_count: int | None = None,
    ):
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        if seed < 0 or start_step < 0 or pad_to_multiple < 1 or not max_deg > 0:
            raise ValueError(
                f"need seed >= 0, start_step >= 0, pad_to_multiple >= 1, max_deg > 0; got {seed}, {start_step}, "
                f"{pad_to_multiple}, {max_deg}"
            )
        check_range_fractions(range_fractions)
        self.config, self.split, self.seed, self.max_deg = config, split, int(seed), float(max_deg)
        self.range_fractions = tuple(float(f) for f in range_fractions)
        self.start_step, self.progress = int(start_step), progress
        self.training = split == "train" and not one_pass
        bound = config.train_max_distance if self.training else config.eval_max_distance
        self.frames = [f for f in frames if bound is None or f.lidar_to_camera_distance <= bound]
        self.stats = PipelineStats(len(frames), len(frames) - len(self.frames), bound)
        if not self.frames:
            raise data_error(f"no {split} frame left: {len(frames)} frames, all beyond the distance bound {bound} m")
        self.batch_size = math.ceil(config.batch_size / pad_to_multiple) * pad_to_multiple
        process_index = jax.process_index() if process_index is None else process_index
        process_count = jax.process_count() if process_count is None else process_count
        if not 0 <= process_index < process_count or self.batch_size % process_count:
            raise ValueError(
                f"process {process_index} of {process_count}: need 0 <= index < count and a batch size "
                f"({self.batch_size}) that divides among the processes"
            )
        self.local_batch_size = self.batch_size // process_count
        self._rows = slice(process_index * self.local_batch_size, (process_index + 1) * self.local_batch_size)
        if config.view_margin_deg < largest_rotation_deg(max_deg):
            _log.warning(
                "view_margin_deg %g is below the largest rotation of a +-%g deg perturbation (%.1f deg): points "
                "that a perturbation carries into the image from farther out are missing", config.view_margin_deg,
                max_deg, largest_rotation_deg(max_deg),
            )

        T = config.frames
        if T > 1 and config.sequence_mode == "random":
            self._fixed_samples = None if self.training else _random_groups(self.seed, 0, len(self.frames), T)
            self.num_samples = len(self.frames) // T
            self.stats.unused_frames = len(self.frames) % T
        else:
            windows = [(i,) for i in range(len(self.frames))] if T == 1 else consecutive_sequences(self.frames, T, config.max_gap)
            self._fixed_samples = tuple(tuple(w) for w in windows)
            self.num_samples = len(self._fixed_samples)
            self.stats.unused_frames = len(self.frames) - len({i for w in self._fixed_samples for i in w})
        self.stats.samples = self.num_samples
        if self.num_samples == 0:
            raise data_error(f"the {split} split has no sample of {T} frames ({len(self.frames)} frames; mode {config.sequence_mode})")

        if self.training:
            self.steps_per_epoch = self.num_samples // self.batch_size
            if self.steps_per_epoch == 0:
                raise ValueError(f"{self.num_samples} training samples make no full batch of {self.batch_size}")
        else:
            kind = "" if T == 1 else f"T{T}_{config.sequence_mode}"
            self._angles = eval_angles(self.sample_keys(), split, self.max_deg, self.seed, perturbation_dir, kind)

        H, W = config.height, config.width
        # A valid camera for padding slots, so that code inverting K sees no singular matrix.
        self._placeholder_K = np.array([[W, 0, W / 2], [0, W, H / 2], [0, 0, 1]], np.float32)
        self._cache: dict[int, PreparedFrame | FrameSkipped] = {}
        self._executor: ThreadPoolExecutor | None = None
        self._executor_lock = threading.Lock()
        self._prefetchers: set[_Prefetcher] = set()

    # Samples.
    def epoch_samples(self, epoch: int = 0) -> Sequence[Sample]:
        """The samples of an epoch (the same every epoch, except training in "random" mode)."""
        if self._fixed_samples is None:
            return _random_groups(self.seed, epoch, len(self.frames), self.config.frames)
        return self._fixed_samples

    def sample_key(self, sample_id: int, epoch: int = 0) -> str:
        """A sample's frame ids joined by "|" (the id in perturbation files)."""
        return "|".join(self.frames[i].frame_id for i in self.epoch_samples(epoch)[sample_id])

    def sample_keys(self, epoch: int = 0) -> list[str]:
        """sample_key of every sample of an epoch, by sample_id."""
        return [self.sample_key(i, epoch) for i in range(self.num_samples)]

    def sample_frames(self, sample_id: int, epoch: int = 0) -> list[FrameRecord]:
        """The records of a sample, in time order."""
        return [self.frames[i] for i in self.epoch_samples(epoch)[sample_id]]

    def __len__(self) -> int:
        """Number of val/test batches (the last one padded)."""
        if self.training:
            raise TypeError("a training BatchLoader is endless; see steps_per_epoch")
        return math.ceil(self.num_samples / self.batch_size)

    # Batches.
    def _plan(self, step: int) -> list[_Slot]:
        """This process's rows of global batch ``step``."""
        return self._global_plan(step)[self._rows]

    def _global_plan(self, step: int) -> list[_Slot]:
        B = self.batch_size
        if self.training:
            epoch, position = divmod(step, self.steps_per_epoch)
            samples = self.epoch_samples(epoch)
            angles = training_angles(self.seed, epoch, self.num_samples, self.max_deg, self.range_fractions)
            chosen = _permutation(self.seed, epoch, self.num_samples)[position * B : (position + 1) * B]
            return [_Slot(int(i), samples[i], angles[i], epoch) for i in chosen]
        if not 0 <= step < len(self):
            raise IndexError(f"batch {step} out of range: the {self.split} pass has {len(self)} batches")
        ids = range(step * B, min((step + 1) * B, self.num_samples))
        slots = [_Slot(i, self._fixed_samples[i], self._angles[i]) for i in ids]
        return slots + [_PADDING] * (B - len(slots))

    def _frame(self, index: int) -> PreparedFrame | FrameSkipped:
        cached = self._cache.get(index)
        if cached is not None:
            return cached
        record = self.frames[index]
        try:
            result = prepare_frame(record, self.config)
            self.stats.record_prepared(result)
        except FrameSkipped as skip:
            result = skip
        except DataError as error:
            if not self.config.skip_bad_files:
                raise
            result = FrameSkipped(str(error), record.frame_id, BAD_FILE)
        except Exception as error:
            raise RuntimeError(
                f"preparing frame {record.frame_id} (image {record.image_path}, cloud {record.pointcloud_path}) "
                f"failed: {type(error).__name__}: {error}"
            ) from error
        if isinstance(result, FrameSkipped):
            self.stats.record_skip(record.frame_id, f"{result.reason}: {result}")
        if self.config.cache_frames or isinstance(result, FrameSkipped):
            self._cache[index] = result
        return result

    def _assemble(self, slots: list[_Slot], prepared: dict[int, PreparedFrame | FrameSkipped]) -> dict[str, np.ndarray]:
        c = self.config
        B = len(slots)
        lead = (B, c.frames) if c.frames > 1 else (B,)
        image = np.zeros(lead + (c.height, c.width, 3), np.float32)
        points = np.zeros(lead + (c.max_points, 3), np.float32)
        point_mask = np.zeros(lead + (c.max_points,), bool)
        intrinsics = np.broadcast_to(self._placeholder_K, lead + (3, 3)).copy()
        image_size = np.broadcast_to(np.array([c.height, c.width], np.int32), lead + (2,)).copy()
        angles = np.zeros((B, 3), np.float32)
        sample_mask = np.zeros(B, np.float32)
        sample_id = np.full(B, -1, np.int32)
        mirrored = np.zeros(B, bool)
        masked = 0
        for b, slot in enumerate(slots):
            sample_id[b] = slot.sample_id
            frames = [prepared[i] for i in slot.frames]
            if slot.sample_id < 0:
                continue
            if any(isinstance(f, FrameSkipped) for f in frames):
                masked += 1
                continue
            sample_mask[b] = 1.0
            angles[b] = slot.angles
            images = [frame.image for frame in frames]
            if slot.epoch is not None and augmentation_enabled(c):
                images = augment_images(images, c, augment_rng(self.seed, slot.epoch, slot.sample_id))
            mirrored[b] = slot.epoch is not None and mirror_drawn(c, self.seed, slot.epoch, slot.sample_id)
            frame_intrinsics = [frame.intrinsics for frame in frames]
            window = zoom_drawn(c, self.seed, slot.epoch, slot.sample_id) if slot.epoch is not None else None
            if window is not None:
                images, frame_intrinsics = zoom_sample(images, frame_intrinsics, window)
            for t, frame in enumerate(frames):
                at = (b, t) if c.frames > 1 else (b,)
                image[at] = images[t]
                points[at] = frame.points
                point_mask[at] = frame.point_mask
                intrinsics[at] = frame_intrinsics[t]
                image_size[at] = frame.image_size
        if masked:
            self.stats.record_masked(masked)
        with on_host():
            if mirrored.any():
                image, points, intrinsics, angles = mirror_samples(image, points, intrinsics, angles, mirrored, c.width)
            rotation, target = rotation_and_target(angles)
        return {
            "image": image,
            "points": points,
            "point_mask": point_mask,
            "intrinsics": intrinsics,
            "image_size": image_size,
            "rotation": np.asarray(rotation, np.float32),
            "target": np.asarray(target, np.float32),
            "sample_mask": sample_mask,
            "sample_id": sample_id,
        }

    def batch(self, step: int) -> dict[str, np.ndarray]:
        """Batch `step` (train: the global step; val/test: the batch index), built in this thread."""
        slots = self._plan(step)
        return self._assemble(slots, {i: self._frame(i) for slot in slots for i in slot.frames})

    def _submit(self, step: int) -> tuple[list[_Slot], dict[int, Future]]:
        slots = self._plan(step)
        with self._executor_lock:
            if self._executor is None:
                self._executor = ThreadPoolExecutor(self.config.workers, thread_name_prefix="prepare_frame")
            executor = self._executor
        futures = {i: executor.submit(self._frame, i) for slot in slots for i in slot.frames}
        return slots, futures

    def _collect(self, submitted: tuple[list[_Slot], dict[int, Future]]) -> dict[str, np.ndarray]:
        slots, futures = submitted
        return self._assemble(slots, {i: future.result() for i, future in futures.items()})

    def __iter__(self) -> Iterator[dict[str, np.ndarray]]:
        """Train: endless batches from start_step. Val/test: one pass; stats printed at its end."""
        steps = itertools.count(self.start_step) if self.training else iter(range(len(self)))
        prefetcher = _Prefetcher(self, steps)
        self._prefetchers.add(prefetcher)
        bar = tqdm(total=len(self), desc=self.split, unit="batch") if self.progress and not self.training else None
        try:
            for batch in prefetcher:
                yield batch
                if bar is not None:
                    bar.update(1)
            if not self.training:
                self._report_pass()
        finally:
            if bar is not None:
                bar.close()
            prefetcher.close()
            self._prefetchers.discard(prefetcher)

    def _report_pass(self) -> None:
        summary = f"{self.split} pass: {self.stats.summary()}"
        _log.info(summary)
        if self.progress or self.stats.skipped:
            print(summary, file=sys.stderr)

    def close(self) -> None:
        """Stops every running pass and the decode threads."""
        for prefetcher in list(self._prefetchers):
            prefetcher.close()
        with self._executor_lock:
            if self._executor is not None:
                self._executor.shutdown(wait=True, cancel_futures=True)
                self._executor = None

    def __enter__(self) -> BatchLoader:
        return self

    def __exit__(self, *exc_info) -> None:
        self.close()
