"""The whole calibration of one camera from its frames: the trained cascade's estimate (optional),
then the train-free refinement (optional), from a given start extrinsic.

With both, the refinement runs from the cascade's estimate and, unless ``refine_start="network"``,
also from the start extrinsic itself, and keeps the answer with the better alignment score: a
network that moves a nearly calibrated camera away (a bias on images unlike its training data)
then costs a second refinement instead of the answer. ``network_passes`` > 1 runs the cascade
again from its own estimate; the refinement then also starts from each pass's estimate. On frames
unlike its training data the network's error grows with the error it is given, so a second pass
often lands where the refinement's search reaches the truth, and sometimes farther away: the
alignment score, not the pass, decides.

Without the refinement, ``alignment_gate`` keeps the network's answer only where it aligns the
image and LiDAR edges better than the start does (``refinement.alignment_score`` at each, a function
of the extrinsic alone); otherwise the start is kept: evidence from the images that the network's
answer is better, for the cost of two scores instead of a refinement.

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

from mamv2xcalib_jax.calibration.ground import fit_ground_plane, rotation_about
from mamv2xcalib_jax.calibration.network_estimate import Calibration, calibrate
from mamv2xcalib_jax.calibration.self_test import rotation_angle_deg
from mamv2xcalib_jax.experiment import ExperimentConfig
from mamv2xcalib_jax.inference import CascadeStage
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import DataError, FrameRecord
from mamv2xcalib_jax.readers.calibration import corrected_extrinsic
from mamv2xcalib_jax.refinement import (CameraFrame, CameraScene, RefineConfig, RefinementResult, alignment_score,
                                        frame_from_record, prepare_refinement, refine_rotation)
from mamv2xcalib_jax.visualize import lidar_to_camera_points

log = logging.getLogger(__name__)


REFINE_STARTS = ("both", "network")
PAN_AXES = ("ground", "camera-y")
GATE_CONFIG = RefineConfig()  # the alignment gate scores with the refinement's default edge points and maps


@dataclasses.dataclass(frozen=True)
class Method:
    """What a calibration runs: the cascade ``stages`` (empty: none) then, if ``refine`` is set,
    the refinement from the cascade's estimate (or from the start extrinsic without a cascade).
    ``refine_start`` (with both): "both" also refines from the start extrinsic and keeps the
    better score (``refinement.alignment_score``: a function of the answer alone, so the two
    compare fairly); "network" only from the cascade's estimate. ``network_passes``: the cascade
    runs this many times, each from the previous pass's estimate (the network's answer is the
    last); with the refinement, each pass's estimate is a start of its own. ``pan_starts_deg``
    (with the refinement and a cascade): the last pass's estimate also turned by +-each angle about
    ``pan_axis``, each a start of its own: the depth map shows pitch and roll against the ground,
    which a turn about the ground's normal leaves unchanged, and on real frames the networks leave
    the start's pan nearly uncorrected. ``pan_axis``: "ground", the normal of the ground plane
    fitted to the frames' points under that estimate (``ground.fit_ground_plane``; the camera's y
    axis where no ground is found), or "camera-y", the image's vertical: the same for a level
    camera, 20 deg apart on a pole camera pitched 20 deg down. ``alignment_gate``
    (a cascade without the refinement): the network's answer is kept only if its alignment score
    beats the start's (module docstring)."""

    stages: tuple[CascadeStage, ...] = ()
    refine: RefineConfig | None = None
    refine_start: str = "both"
    network_passes: int = 1
    alignment_gate: bool = False
    pan_starts_deg: tuple[float, ...] = ()
    pan_axis: str = "ground"

    def __post_init__(self) -> None:
        if not self.stages and self.refine is None:
            raise ValueError("a calibration needs trained models (--models), the refinement (not --no-refine), or both")
        if self.refine_start not in REFINE_STARTS:
            raise ValueError(f"refine_start must be one of {REFINE_STARTS}, got {self.refine_start!r}")
        if self.network_passes < 1:
            raise ValueError(f"network_passes must be at least 1, got {self.network_passes}")
        if self.pan_starts_deg and (not self.stages or self.refine is None):
            raise ValueError("pan starts turn the network's estimate for the refinement: give --models and the refinement")
        if any(not 0.0 < angle <= 90.0 for angle in self.pan_starts_deg):
            raise ValueError(f"pan starts must be angles in (0, 90] deg, got {self.pan_starts_deg}")
        if self.pan_axis not in PAN_AXES:
            raise ValueError(f"pan_axis must be one of {PAN_AXES}, got {self.pan_axis!r}")
        if self.alignment_gate and (not self.stages or self.refine is not None):
            raise ValueError("the alignment gate checks a network's answer without the refinement (which keeps "
                             "the best-scoring start itself): give --models and leave out --refine")

    @property
    def needs_frames(self) -> bool:
        """Whether the camera's full-resolution frames are read (for the refinement or the gate)."""
        return self.refine is not None or self.alignment_gate

    @property
    def name(self) -> str:
        parts = ((["network"] if self.stages else []) + (["alignment gate"] if self.alignment_gate else [])
                 + (["refine"] if self.refine is not None else []))
        mirrored = any(isinstance(stage, CascadeStage) and stage.mirror for stage in self.stages)
        return "+".join(parts) + (" (mirror-averaged)" if mirrored else "")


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
    """correction: [3, 3] C (see the module docstring); passes: the cascade's per-frame estimates,
    one Calibration per network pass, each correction relative to the start (empty without a
    cascade); refinement: the kept refinement's result (None without); seconds: wall time;
    refinement_scores: the final score of the refinement from each start it ran from ("network",
    "network pass 2", ..., "start"; a pass whose estimate repeats an earlier start is not refined
    again); gate_scores: with the alignment gate, the alignment score of the "network" answer and
    of the "start" (the larger is kept); pan_axis: with pan starts, the unit axis [3] they turned
    about (camera frame of the last pass's estimate) and where it came from ("ground" or
    "camera-y")."""

    correction: np.ndarray
    passes: list[Calibration]
    refinement: RefinementResult | None
    seconds: float
    refinement_scores: dict[str, float] = dataclasses.field(default_factory=dict)
    gate_scores: dict[str, float] = dataclasses.field(default_factory=dict)
    pan_axis: tuple[np.ndarray, str] | None = None

    @property
    def network(self) -> Calibration | None:
        """The network's answer: the last pass (None without a cascade)."""
        return self.passes[-1] if self.passes else None

    @property
    def gate_kept(self) -> str | None:
        """What the alignment gate kept: "network" (its answer scored higher) or "start" (None without the gate)."""
        if not self.gate_scores:
            return None
        return "network" if self.gate_scores["network"] > self.gate_scores["start"] else "start"

    @property
    def refinement_start(self) -> str | None:
        """The start the kept refinement ran from (a key of ``refinement_scores``; None without one)."""
        if not self.refinement_scores:
            return None
        return max(self.refinement_scores, key=self.refinement_scores.get)


def load_camera(name: str, records: Sequence[FrameRecord], config: ExperimentConfig | None, method: Method,
                mesh: Mesh | None, strict: bool = False, progress: bool = False) -> CameraData:
    """Read a camera's frames for ``method``. A frame that cannot be read is skipped and counted
    (``strict``: raised). ``config`` and ``mesh`` are needed only with a cascade."""
    usable, frames, skipped = [], [], []
    for record in records:
        if not method.needs_frames:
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


def cascade_passes(data: CameraData, method: Method, mesh: Mesh | None, start: np.ndarray,
                   progress: bool = False) -> list[Calibration]:
    """The cascade run ``method.network_passes`` times, each from the previous estimate. start: [3, 3].
    Returns one Calibration per pass, its correction (and per-sample corrections) composed with the
    earlier passes', so each is relative to ``start``."""
    passes, total = [], np.eye(3)
    for _ in range(method.network_passes):
        network = calibrate(method.stages, data.batches, mesh, rotation=total @ start, progress=progress)
        passes.append(dataclasses.replace(network, correction=network.correction @ total,
                                          per_sample=network.per_sample @ total))
        total = passes[-1].correction
    return passes


def _refinement_starts(method: Method, passes: list[Calibration], separation_deg: float,
                       pan_axis: np.ndarray | None) -> dict[str, np.ndarray]:
    """Label -> start correction [3, 3] of each refinement: each pass's estimate (or the start
    without a cascade), the last one turned about ``pan_axis`` [3] by each of
    ``method.pan_starts_deg``, then the start itself with ``refine_start="both"``; a start within
    ``separation_deg`` of an earlier one is left out (its search would cover the same grid)."""
    candidates = [("network" if i == 0 else f"network pass {i + 1}", p.correction) for i, p in enumerate(passes)]
    for angle in method.pan_starts_deg:
        for sign in (1.0, -1.0):
            turn = rotation_about(pan_axis, sign * angle)
            candidates.append((f"network pan {sign * angle:+g} deg", turn @ passes[-1].correction))
    if not passes or method.refine_start == "both":
        candidates.append(("start", np.eye(3)))
    starts = {}
    for label, correction in candidates:
        if all(rotation_angle_deg(correction.T @ other) > separation_deg for other in starts.values()):
            starts[label] = correction
    return starts


def pan_axis_of(frames: Sequence[CameraFrame], method: Method) -> tuple[np.ndarray, str]:
    """The axis [3] (camera frame of ``frames``' extrinsics) the pan starts turn about, and where it
    came from: the ground plane's normal fitted to all frames' points (``method.pan_axis="ground"``)
    or, without one found or asked for, the camera's y axis ("camera-y")."""
    if method.pan_axis == "ground":
        points = [lidar_to_camera_points(frame.points[:: max(1, len(frame.points) // 20000)], frame.lidar_to_camera)
                  for frame in frames]
        plane = fit_ground_plane(np.concatenate(points)) if points else None
        if plane is not None:
            return plane.normal, "ground"
        log.info("no ground plane found in the points: the pan starts turn about the camera's y axis")
    return np.array([0.0, 1.0, 0.0]), "camera-y"


def calibrate_camera(data: CameraData, method: Method, mesh: Mesh | None, start: np.ndarray | None = None,
                     progress: bool = False) -> CameraResult:
    """Calibrate one camera from the start rotation ``start`` [3, 3] (default: the identity)."""
    began = time.perf_counter()
    start = np.eye(3) if start is None else np.asarray(start, np.float64)
    passes = cascade_passes(data, method, mesh, start, progress) if method.stages else []
    correction, refinement, scores, gate = (passes[-1].correction if passes else np.eye(3)), None, {}, {}
    pan_axis = None

    def at(initial: np.ndarray) -> list[CameraFrame]:
        return [frame._replace(lidar_to_camera=corrected_extrinsic(initial @ start, frame.lidar_to_camera))
                for frame in data.frames]

    def scene_of(config: RefineConfig) -> CameraScene:
        if config not in data.scenes:
            data.scenes[config] = prepare_refinement(data.frames, config)
        return data.scenes[config]

    if method.alignment_gate:
        scene = scene_of(GATE_CONFIG)
        gate = {label: alignment_score(at(initial), GATE_CONFIG, scene)[0]
                for label, initial in (("network", correction), ("start", np.eye(3)))}
        if gate["start"] >= gate["network"]:
            correction = np.eye(3)
    if method.refine is not None:
        scene = scene_of(method.refine)
        pan_axis = pan_axis_of(at(passes[-1].correction), method) if method.pan_starts_deg else None
        best = None
        axis = None if pan_axis is None else pan_axis[0]
        starts = _refinement_starts(method, passes, np.rad2deg(scene.sigmas[0]), axis)
        for label, initial in starts.items():
            candidate = refine_rotation(at(initial), method.refine, scene)
            scores[label] = candidate.score_after
            if best is None or candidate.score_after > best[1].score_after:
                best = (initial, candidate)
        initial, refinement = best
        correction = refinement.correction @ initial
    return CameraResult(correction, passes, refinement, time.perf_counter() - began, scores, gate, pan_axis)
