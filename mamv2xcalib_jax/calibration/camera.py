"""The whole calibration of one camera from its frames: the trained cascade's estimate (optional),
then the train-free refinement (optional), from a given start extrinsic.

Convention: a camera's frames carry their nominal LiDAR -> camera extrinsics T_i (p_cam = R p + t).
A start rotation S (the identity for a real calibration; a known perturbation in the self-test)
makes the extrinsic the method starts from [S 0; 0 1] T_i. The method returns one correction C for
the camera, a rotation about the camera centre applied last: the corrected extrinsic is
[C 0; 0 1] [S 0; 0 1] T_i (R' = C S R, t' = C S t). In the self-test, C S is the error left.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import time
from typing import Sequence

import numpy as np
from jax.sharding import Mesh

from mamv2xcalib_jax.calibration.network_estimate import Calibration, calibrate
from mamv2xcalib_jax.experiment import ExperimentConfig
from mamv2xcalib_jax.inference import CascadeStage
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import DataError, FrameRecord
from mamv2xcalib_jax.readers.calibration import corrected_extrinsic
from mamv2xcalib_jax.refinement import (CameraFrame, CameraScene, RefineConfig, RefinementResult, frame_from_record,
                                        prepare_refinement, refine_rotation)

log = logging.getLogger(__name__)


@dataclasses.dataclass(frozen=True)
class Method:
    """What a calibration runs: the cascade ``stages`` (empty: none) then, if ``refine`` is set,
    the refinement from the cascade's estimate (or from the start extrinsic without a cascade)."""

    stages: tuple[CascadeStage, ...] = ()
    refine: RefineConfig | None = None

    def __post_init__(self) -> None:
        if not self.stages and self.refine is None:
            raise ValueError("a calibration needs trained models (--models), the refinement (--refine), or both")

    @property
    def name(self) -> str:
        parts = (["network"] if self.stages else []) + (["refine"] if self.refine is not None else [])
        return "+".join(parts)


@dataclasses.dataclass
class CameraData:
    """One camera's usable frames, read once: ``records``, the network's host ``batches`` (with a
    placeholder rotation) and the refinement's ``frames``; ``skipped`` (frame id, reason) for every
    frame that could not be read. ``scenes``: the refinement's extrinsic-independent preprocessing
    of ``frames`` per RefineConfig, made by the first calibration that needs it and reused by the
    others (restarts, self-test trials)."""

    name: str
    records: list[FrameRecord]
    batches: list[dict]
    frames: list[CameraFrame]
    skipped: list[tuple[str, str]]
    scenes: dict[RefineConfig, CameraScene] = dataclasses.field(default_factory=dict, repr=False)


@dataclasses.dataclass
class CameraResult:
    """correction: [3, 3] C (see the module docstring); network: the cascade's per-frame estimates
    (None without a cascade); refinement: the refinement's result (None without); seconds: wall time."""

    correction: np.ndarray
    network: Calibration | None
    refinement: RefinementResult | None
    seconds: float


def load_camera(name: str, records: Sequence[FrameRecord], config: ExperimentConfig | None, method: Method,
                mesh: Mesh | None, strict: bool = False, progress: bool = False) -> CameraData:
    """Read a camera's frames for ``method``. A frame that cannot be read is skipped and counted
    (``strict``: raised). ``config`` and ``mesh`` are needed only with a cascade."""
    usable, frames, skipped = [], [], []
    for record in records:
        if method.refine is None:
            usable.append(record)
            continue
        try:
            frames.append(frame_from_record(record))
            usable.append(record)
        except (DataError, OSError, ValueError) as error:
            if strict:
                raise
            skipped.append((record.frame_id, str(error)))
            log.warning("camera %s: frame %s skipped: %s", name, record.frame_id, error)
    return _with_batches(name, usable, frames, skipped, config, method, mesh, strict, progress)


def camera_halves(data: CameraData, config: ExperimentConfig | None, method: Method, mesh: Mesh | None,
                  strict: bool = False) -> tuple[CameraData, CameraData]:
    """The even and the odd frames of a loaded camera (the halves check). The refinement's frames
    are sliced from ``data``, not read again; only the cascade's batches are rebuilt, as they group
    the half's records."""
    return tuple(_with_batches(data.name, data.records[i::2], data.frames[i::2], [], config, method, mesh, strict)
                 for i in (0, 1))


def _with_batches(name: str, usable: list[FrameRecord], frames: list[CameraFrame], skipped: list[tuple[str, str]],
                  config: ExperimentConfig | None, method: Method, mesh: Mesh | None, strict: bool,
                  progress: bool = False) -> CameraData:
    """The CameraData of ``usable`` records (and their refinement ``frames``) with the cascade's batches."""
    batches = []
    if method.stages and usable:
        # Calibration uses every frame it is given: no distance bound, no stored perturbations.
        data = dataclasses.replace(config.data, eval_max_distance=None, skip_bad_files=not strict)
        loader = BatchLoader(usable, data, "test", 0, config.train.max_deg, pad_to_multiple=mesh.devices.size,
                             progress=progress)
        with contextlib.closing(loader):
            batches = list(loader)
        skipped += list(loader.stats.skipped.items())
    if not usable or (method.stages and not batches):
        raise DataError(f"camera {name}: no usable frame ({len(skipped)} skipped: {skipped[:3]})")
    return CameraData(name, usable, batches, frames, skipped)


def calibrate_camera(data: CameraData, method: Method, mesh: Mesh | None, start: np.ndarray | None = None,
                     progress: bool = False) -> CameraResult:
    """Calibrate one camera from the start rotation ``start`` [3, 3] (default: the identity)."""
    began = time.perf_counter()
    start = np.eye(3) if start is None else np.asarray(start, np.float64)
    correction, network, refinement = np.eye(3), None, None
    if method.stages:
        network = calibrate(method.stages, data.batches, mesh, rotation=start, progress=progress)
        correction = network.correction
    if method.refine is not None:
        initial = correction @ start
        frames = [frame._replace(lidar_to_camera=corrected_extrinsic(initial, frame.lidar_to_camera))
                  for frame in data.frames]
        if method.refine not in data.scenes:
            data.scenes[method.refine] = prepare_refinement(data.frames, method.refine)
        refinement = refine_rotation(frames, method.refine, data.scenes[method.refine])
        correction = refinement.correction @ correction
    return CameraResult(correction, network, refinement, time.perf_counter() - began)
