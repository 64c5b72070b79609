"""Inference: the network's inputs from a batch, its final prediction, the compiled predictor of
one trained model, and the cascade (20 -> 10 -> 5 -> 2 -> 1 deg) that training's validation,
``eval`` and ``calibrate`` all run.

Each stage sees the depth map re-projected with what is left of the perturbation after the
stages before it; the RGB stays. Stage k predicts a correction C_k; the running estimate is
C_k ... C_1 (the last stage's correction applied last), so the points of the initial projection
p_init = R_err p are corrected to C_k ... C_1 R_err p. The final error compares C_k ... C_1 with
the true correction R_err^T.

The loop is the same on one device or N, in one process or several: each batch is sharded over
the "data" axis of a mesh (with several processes, each loads its share of the rows), the last
partial batch is padded by the loader and masked here, so every sample counts once; every process
gets the errors of all samples.
"""

from __future__ import annotations

import dataclasses
import functools
import re
from pathlib import Path
from typing import Any, Callable, Iterable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import Mesh
from tqdm import tqdm

from mamv2xcalib_jax.checkpoints import restore_variables
from mamv2xcalib_jax.config import from_dict
from mamv2xcalib_jax.devices import replicate, shard_batch, to_host
from mamv2xcalib_jax.experiment import ExperimentConfig
from mamv2xcalib_jax.geometry import (matrix_to_quaternion, mean_quaternion, mirrored_intrinsics, perturbed_depth,
                                     quaternion_to_matrix)
from mamv2xcalib_jax.metrics import rotation_errors
from mamv2xcalib_jax.models.heads import fuse_frame_corrections, grid_intrinsics
from mamv2xcalib_jax.models.network import build_model
from mamv2xcalib_jax.release.inputs import release_network_depth

Batch = dict[str, jax.Array]


def network_inputs(batch: Batch, rotation: jax.Array, config: ExperimentConfig) -> tuple[jax.Array, jax.Array]:
    """(image, depth) for the network, the depth projected with ``rotation`` applied to the points.

    Args: batch: a pipeline batch ("image" [B,(T,)H,W,3], "points" [B,(T,)P,3], "point_mask",
      "intrinsics", "image_size"); rotation: [B, 3, 3], the rotation of the camera-frame points (the
      perturbation, or what is left of it after a cascade stage).
    Returns: image [B,(T,)H,W,3], depth [B,(T,)H,W,1]: ours (``perturbed_depth``) or, with
      ``data.preparation="release"``, the release's (``release.inputs.release_network_depth``).
    """
    data = config.data
    rasterise = None
    if data.preparation == "release":
        rasterise = lambda p, K, valid, size: release_network_depth(  # noqa: E731
            p, K, size, data.height, data.width, tuple(data.release_canvas), data.max_depth, valid)
    depth = perturbed_depth(batch["points"], batch["point_mask"], rotation, batch["intrinsics"], data.height,
                            data.width, data.max_depth, rasterise, batch.get("image_size"))
    return batch["image"], depth


def final_prediction(output: Any) -> jax.Array:
    """The network's rotation estimate [B, 4]: the last iteration in stage 1, the sequence's in stage 2."""
    return output.quaternions[-1] if hasattr(output, "quaternions") else output.quaternion


_FUSION_LABELS = {"last": ", last frame", "mean": ", mean of T frames", "profile": ", solver on T frames' profiles"}
FUSIONS = tuple(_FUSION_LABELS)


@dataclasses.dataclass(frozen=True)
class CascadeStage:
    """One trained model of a cascade: its label (e.g. "20deg stage 1"), network and variables.

    ``fusion`` runs a single-frame model on T-frame samples, the baselines of the paper's fusion
    table: "last" keeps the last frame's estimate, "mean" averages the T estimates, "profile" (a
    solver head only) solves once on the T frames' summed attitude profiles
    (``models.heads.fuse_frame_corrections``).

    ``mirror`` also runs the network on the left-right mirrored inputs and averages the two
    estimates (:func:`mirror_averaged`).
    """

    label: str
    model: nn.Module
    variables: dict
    config: ExperimentConfig
    fusion: str | None = None
    mirror: bool = False

    def __post_init__(self) -> None:
        if self.fusion is not None and self.fusion not in FUSIONS:
            raise ValueError(f"fusion must be one of {FUSIONS} or None, got {self.fusion!r}")
        if self.mirror and self.fusion is not None:
            raise ValueError(f"mirror averaging runs on the network's own samples, not with fusion {self.fusion!r}")
        if self.fusion == "profile" and self.config.model.rotation_head == "regress":
            raise ValueError(f"fusion 'profile' needs a solver rotation head; {self.label} has 'regress'")


def make_stage_predictor(stage: CascadeStage) -> Callable[[dict, dict, jax.Array], jax.Array]:
    """A jitted ``predict(variables, batch, rotation) -> correction [B, 3, 3]`` in inference mode.

    ``rotation`` [B, 3, 3] is the rotation of the camera-frame points the depth map is built with.
    The function is cached per (network, config, fusion, mirror), so that repeated validations during
    training reuse one compilation.
    """
    return _predictor(stage.model, stage.config, stage.fusion, stage.mirror)


_rotation_errors = jax.jit(rotation_errors)


def mirror_averaged(estimate: Callable[[jax.Array, jax.Array, jax.Array], jax.Array], image: jax.Array,
                    depth: jax.Array, intrinsics: jax.Array) -> jax.Array:
    """The mean of a rotation estimate on the inputs and on their left-right mirror image.

    Mirroring the image and depth map is the same scene with x negated (S = diag(-1, 1, 1)) seen
    through :func:`mirrored_intrinsics`; a rotation R of the points becomes S R S there, whose
    quaternion (w, x, y, z) is (w, x, -y, -z). So the mirrored estimate, mapped back, estimates the
    same correction from another view of the data, and errors that are not mirror-symmetric cancel
    in the mean (``geometry.mean_quaternion``).

    Args: estimate: (image [N,H,W,3], depth [N,H,W,1], intrinsics [N,3,3]) -> unit quaternions [N, 4];
      image, depth, intrinsics as it takes them. Returns: [N, 4] unit (w, x, y, z).
    """
    direct = estimate(image, depth, intrinsics)
    mirrored = estimate(image[..., ::-1, :], depth[..., ::-1, :], mirrored_intrinsics(intrinsics, image.shape[-2]))
    back = mirrored * jnp.array([1.0, 1.0, -1.0, -1.0], mirrored.dtype)
    return mean_quaternion(jnp.stack([direct, back]), axis=0)


def _estimate(model: nn.Module, variables: dict, image: jax.Array, depth: jax.Array,
              intrinsics: jax.Array) -> jax.Array:
    """The network's final quaternion [B, 4] in inference mode."""
    return final_prediction(model.apply(variables, image, depth, train=False, intrinsics=intrinsics))


@functools.lru_cache(maxsize=32)
def _predictor(model: nn.Module, config: ExperimentConfig, fusion: str | None, mirror: bool):
    def predict(variables: dict, batch: dict, rotation: jax.Array) -> jax.Array:
        image, depth = network_inputs(batch, rotation, config)
        if fusion is None:
            estimate = functools.partial(_estimate, model, variables)
            if mirror:
                return quaternion_to_matrix(mirror_averaged(estimate, image, depth, batch["intrinsics"]))
            return quaternion_to_matrix(estimate(image, depth, batch["intrinsics"]))
        batch_size, frames = image.shape[:2]
        fold = lambda x: x.reshape((batch_size * frames,) + x.shape[2:])  # noqa: E731
        output = model.apply(variables, fold(image), fold(depth), train=False, intrinsics=fold(batch["intrinsics"]))
        unfold = lambda x: x.reshape((batch_size, frames) + x.shape[1:])  # noqa: E731
        per_frame = unfold(final_prediction(output))
        if fusion == "last":
            fused = per_frame[:, -1]
        elif fusion == "mean":
            fused = fuse_frame_corrections(per_frame)
        else:
            fused = fuse_frame_corrections(per_frame, unfold(output.flows[-1]), unfold(output.weights[-1]),
                                           grid_intrinsics(batch["intrinsics"], config.model))
        return quaternion_to_matrix(fused)

    return jax.jit(predict)


def repeat_cascade(stages: Sequence[CascadeStage], passes: int) -> list[CascadeStage]:
    """``stages`` run ``passes`` times in a row, each pass from the previous estimate; the stages of
    pass k > 1 are labelled ", pass k" (run_cascade needs distinct labels)."""
    if passes < 1:
        raise ValueError(f"passes must be at least 1, got {passes}")
    return list(stages) + [dataclasses.replace(stage, label=f"{stage.label}, pass {k}")
                           for k in range(2, passes + 1) for stage in stages]


@dataclasses.dataclass
class CascadeResult:
    """Per-stage errors of every real sample, in loader order.

    errors[label] = {"total", "roll", "pitch", "yaw"} -> [num_samples] degrees after that stage;
    "initial" holds the errors before any correction. perturbations: [num_samples, 3, 3] the
    rotation R_err of each sample; corrections: [num_samples, 3, 3] the final estimate;
    sample_ids: [num_samples].
    """

    errors: dict[str, dict[str, np.ndarray]]
    perturbations: np.ndarray
    corrections: np.ndarray
    sample_ids: np.ndarray


def run_cascade(stages: Sequence[CascadeStage], batches: Iterable[dict], mesh: Mesh,
                total: int | None = None, progress: bool = False, max_batches: int | None = None) -> CascadeResult:
    """Evaluate ``stages`` in order over ``batches`` (pipeline batches with "rotation" and "target")."""
    predictors = [make_stage_predictor(stage) for stage in stages]
    replicated = {}  # a repeated cascade's passes share their variables: each copied to the devices once
    for stage in stages:
        if id(stage.variables) not in replicated:
            replicated[id(stage.variables)] = replicate(stage.variables, mesh)
    variables = [replicated[id(stage.variables)] for stage in stages]
    labels = ["initial"] + [stage.label for stage in stages]
    if len(set(labels)) != len(labels):
        raise ValueError(f"cascade stage labels must be unique (and not 'initial'): {labels[1:]}")
    collected: dict[str, list[dict[str, np.ndarray]]] = {label: [] for label in labels}
    perturbations, corrections, ids = [], [], []
    iterator = tqdm(batches, total=total, desc="eval", unit="batch", disable=not progress, dynamic_ncols=True)
    for index, host_batch in enumerate(iterator):
        if max_batches is not None and index >= max_batches:
            break
        batch = shard_batch(host_batch, mesh)
        # The global batch's rows (every process's) on every process; the errors of all samples
        # are computed on each (a few numbers per sample).
        real = to_host(batch["sample_mask"]) > 0
        target = to_host(batch["target"])
        estimate = jnp.broadcast_to(jnp.eye(3, dtype=jnp.float32), batch["rotation"].shape)

        def record(label: str, estimate: jax.Array) -> None:
            errors = _rotation_errors(matrix_to_quaternion(to_host(estimate)), target)
            collected[label].append({k: np.asarray(v)[real] for k, v in errors.items()})

        record("initial", estimate)
        for stage, predict, stage_variables in zip(stages, predictors, variables):
            correction = predict(stage_variables, batch, estimate @ batch["rotation"])
            estimate = correction @ estimate
            record(stage.label, estimate)
        perturbations.append(to_host(batch["rotation"])[real])
        corrections.append(to_host(estimate)[real])
        ids.append(to_host(batch["sample_id"])[real])
    if not ids:
        raise ValueError("the evaluation saw no batch: is the split empty after filtering?")
    errors = {label: {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
              for label, chunks in collected.items()}
    return CascadeResult(errors=errors, perturbations=np.concatenate(perturbations),
                         corrections=np.concatenate(corrections), sample_ids=np.concatenate(ids))


_STAGE_DIR = re.compile(r"^stage(?P<stage>[12])_(?P<deg>[0-9.]+)deg$")


def find_stage_runs(run_dir: Path, stage: int) -> list[Path]:
    """The ``stage<stage>_<deg>deg`` folders of ``run_dir`` that hold checkpoints, largest range first."""
    found = []
    for path in Path(run_dir).glob(f"stage{stage}_*deg"):
        match = _STAGE_DIR.match(path.name)
        if match and (path / "checkpoints").exists():
            found.append((float(match["deg"]), path))
    return [path for _, path in sorted(found, reverse=True)]


def restore_stage(path: Path, eval_config: ExperimentConfig, which: str = "best",
                  fusion: str | None = None, mirror: bool = False) -> CascadeStage:
    """A cascade stage from a run folder: the network of its own config, its best (or last)
    checkpoint, and the evaluation's data settings at that network's input size and with its input
    preparation (``data.preparation``). ``fusion`` runs a stage-1 model on sequences, ``mirror``
    averages it with its mirrored view (see ``CascadeStage``)."""
    variables, record, step = restore_variables(path, which)
    trained = from_dict(ExperimentConfig, record["config"])
    # The network sees its inputs prepared as it was trained (or imported) with.
    data = dataclasses.replace(eval_config.data, preparation=trained.data.preparation,
                               release_canvas=trained.data.release_canvas)
    config = dataclasses.replace(eval_config, model=trained.model, train=trained.train, data=data).resolve()
    label = f"stage {trained.train.stage} +-{trained.train.max_deg:g}deg (step {step})"
    if mirror:
        label += ", mirror-averaged"
    stage = CascadeStage(label, build_model(trained.model, trained.train.stage), variables, config, mirror=mirror)
    return stage if fusion is None else fused_stage(stage, fusion)



def fused_stage(stage: CascadeStage, fusion: str) -> CascadeStage:
    """The single-frame model of ``stage`` run on T-frame samples with ``fusion`` (see ``CascadeStage``),
    its label naming the fusion; the variables are shared, not restored again."""
    if fusion not in _FUSION_LABELS:
        raise ValueError(f"fusion must be one of {FUSIONS}, got {fusion!r}")
    return dataclasses.replace(stage, label=stage.label + _FUSION_LABELS[fusion], fusion=fusion)
