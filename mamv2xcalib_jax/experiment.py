"""Training configuration and the experiment presets that tie model, data and training together.

``experiment_preset("cpu", stage=1)`` is what ``make train-stage1`` runs; ``"paper"`` holds the
paper's schedule; ``"release"`` is ``"paper"`` in the release-exact mode (its network switches and
its input preparation), the one to run or fine-tune the release's checkpoints with. Any field can be overridden: ``--set train.learning_rate=3e-4 model.iters_stage1=6``.
The data pipeline's input size and frame count follow the model (``resolve``), so they are set once.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Literal

from mamv2xcalib_jax.config import from_dict, override, to_dict
from mamv2xcalib_jax.models.config import ModelConfig, model_preset
from mamv2xcalib_jax.pipeline.config import DataConfig, check_range_fractions, data_preset


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Optimisation, schedule, checkpointing and logging of one training run.

    stage: 1 (single frame, per-iteration sequence loss) or 2 (temporal, from a stage-1 checkpoint).
    max_deg: the perturbation range this model is trained for (one model per range), and the
      range it is validated at.
    range_fractions: each training sample's perturbation bound is ``max_deg`` times one of these,
      chosen uniformly per sample; (1.0,) (the default): every sample at +-max_deg, the release's.
      E.g. (1.0, 0.5, 0.25) trains one model on the three ranges of the 20 -> 10 -> 5 deg cascade,
      to be applied several times in a row (``eval`` / ``calibrate --network-passes``).
    learning_rate, weight_decay, grad_clip: Adam with L2 weight decay (PyTorch's Adam
      ``weight_decay``), gradients clipped to this global norm first.
    schedule: "constant"; "halving" (halve at each of ``halving_epochs``); "cosine" (linear warm-up
      over ``warmup_steps``, then cosine decay to ``final_lr_fraction`` at the last step).
    epochs / max_steps: the run's length (max_steps wins when set). time_budget_minutes: stop
      (and checkpoint) when the run's total training time reaches this, whatever the step.
    schedule_follows_budget: with a time budget, the schedule after the warm-up runs over whichever
      ends the run first, its steps or its minutes (its position is the larger of the steps taken
      and the run's length times the share of the budget spent), so a run the budget stops on a
      slow machine still ends its cosine decay. False (the default): the position is the step
      alone, the same rates on any machine; on a slow machine the default run stopped at 6,680 of
      its 14,000 steps did better without the decay than with it (RESULTS.md, Round 25).
    unfreeze_epoch, unfreeze_learning_rate (stage 2): until this epoch only the temporal encoder
      and head train (BatchNorm statistics frozen); then all parameters, with a fresh optimiser.
    unfreeze_step (stage 2): the unfreeze's step instead of ``unfreeze_epoch``'s (it wins when
      set), so that a run of ``max_steps`` unfreezes at the same step whatever the dataset's size.
    unfreeze_batch_stats (stage 2): whether BatchNorm statistics update again after the unfreeze
      (False keeps the stage-1 statistics for the whole run).
    gamma, rotation_weight, point_weight: the losses' weights.
    flow_weight: weight of RAFT's flow loss, every iteration's flow against the flow the
      perturbation induces on the feature grid (geometry.rotation_flow), iteration-weighted by
      gamma like the rotation loss; 0 (the default) leaves it out. With any rotation head.
    stage1_checkpoint (stage 2): the stage-1 run folder to start from (default: the stage-1 run of
      the same range beside this one).
    init_from (stage 1): a stage-1 run folder whose weights initialise this run, e.g. the 20 deg
      model for the 10 deg model of a cascade (a warm start; the optimiser starts fresh).
    frozen_modules: top-level modules whose parameters stay fixed for the whole run (e.g. the three
      encoders in a cascade's warm-started runs); the backward pass does not enter them, so a step
      is cheaper. Their BatchNorm statistics still update unless stage 2's phases freeze them.
    checkpoint_every, keep_checkpoints: save every N steps, keep the last k (plus the best).
    eval_every: validate every N steps (0: only at the end); eval_batches: cap per validation.
    """

    stage: int = 1
    max_deg: float = 20.0
    range_fractions: tuple[float, ...] = (1.0,)
    seed: int = 0
    learning_rate: float = 1e-4
    weight_decay: float = 5e-6
    grad_clip: float = 1.0
    schedule: Literal["constant", "halving", "cosine"] = "constant"
    halving_epochs: tuple[int, ...] = ()
    warmup_steps: int = 0
    final_lr_fraction: float = 0.05
    epochs: int = 80
    max_steps: int | None = None
    time_budget_minutes: float | None = None
    schedule_follows_budget: bool = False
    unfreeze_epoch: int = 30
    unfreeze_step: int | None = None
    unfreeze_learning_rate: float = 2.5e-5
    unfreeze_batch_stats: bool = True
    gamma: float = 0.8
    rotation_weight: float = 0.9
    point_weight: float = 0.1
    flow_weight: float = 0.0
    checkpoint_every: int = 500
    keep_checkpoints: int = 3
    eval_every: int = 0
    eval_batches: int | None = None
    log_every: int = 10
    stage1_checkpoint: str | None = None
    init_from: str | None = None
    frozen_modules: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.stage not in (1, 2):
            raise ValueError(f"train.stage must be 1 or 2, got {self.stage}")
        if self.schedule not in ("constant", "halving", "cosine"):
            raise ValueError(f"train.schedule must be constant, halving or cosine, got {self.schedule!r}")
        if self.max_deg <= 0:
            raise ValueError(f"train.max_deg must be positive, got {self.max_deg}")
        check_range_fractions(self.range_fractions)
        if self.flow_weight < 0:
            raise ValueError(f"train.flow_weight must be >= 0, got {self.flow_weight}")
        if self.unfreeze_step is not None and self.unfreeze_step < 0:
            raise ValueError(f"train.unfreeze_step must be >= 0 (or none), got {self.unfreeze_step}")


@dataclasses.dataclass(frozen=True)
class ExperimentConfig:
    """Everything a run needs: the network, the data pipeline and the training."""

    model: ModelConfig
    data: DataConfig
    train: TrainConfig

    def resolve(self) -> "ExperimentConfig":
        """The data pipeline takes the model's input size, and T frames in stage 2 (1 in stage 1)."""
        frames = self.model.frames if self.train.stage == 2 else 1
        data = dataclasses.replace(self.data, height=self.model.height, width=self.model.width, frames=frames)
        return dataclasses.replace(self, data=data)


def _train_preset(name: str, stage: int) -> TrainConfig:
    if name in ("paper", "release"):
        if stage == 1:
            return TrainConfig(stage=1, epochs=80)
        return TrainConfig(stage=2, epochs=60, schedule="halving", halving_epochs=(10, 20), unfreeze_epoch=30)
    if name == "cpu":
        # Sized for ~30 minutes of stage 1 on a 2-core CPU (6-8.5 steps/s at batch 8; the time
        # budget stops a slower machine early), see experiments/RESULTS.md for the measured curve (a
        # shorter run leaving the cascade room in the same 30 minutes did worse on real frames, Round 24).
        # The flow loss makes the solver head's flow geometric (RESULTS.md, Rounds 5 and 11). A third of
        # the samples at each of +-20, +-10 and +-5 deg, so that one model applied twice does what the
        # cascade did on real frames without leaving +-5 deg starts worse (RESULTS.md, Round 27).
        if stage == 1:
            return TrainConfig(stage=1, learning_rate=5e-4, schedule="cosine", warmup_steps=300,
                               max_steps=14000, time_budget_minutes=30.0, checkpoint_every=1000, eval_every=2000,
                               log_every=20, flow_weight=0.5, range_fractions=(1.0, 0.5, 0.25))
        # Stage 2: 1,500 frozen-phase steps, then all parameters at the lower rate. (As 18 epochs, the
        # unfreeze of Rounds 1-25, it came after the run's end on the 320-drive benchmarks: RESULTS.md, Round 26.)
        return TrainConfig(stage=2, learning_rate=3e-4, schedule="cosine", warmup_steps=100, max_steps=3000,
                           unfreeze_step=1500, unfreeze_learning_rate=5e-5, time_budget_minutes=20.0,
                           checkpoint_every=500, eval_every=1000, log_every=20, flow_weight=0.5)
    raise KeyError(f"unknown preset {name!r}; choose from {', '.join(PRESET_NAMES)}")


PRESET_NAMES = ("cpu", "paper", "release")


# Samples per batch by (preset, stage): the paper's 40 frames, and 6 sequences of 5 in stage 2.
_BATCH_SIZES = {("paper", 1): 40, ("paper", 2): 6, ("release", 1): 40, ("release", 2): 6, ("cpu", 1): 8,
                ("cpu", 2): 4}


def experiment_preset(name: str, stage: int = 1, overrides: tuple[str, ...] | list[str] = ()) -> ExperimentConfig:
    """The named preset for ``stage`` with ``field=value`` overrides applied, resolved."""
    model, train = model_preset(name), _train_preset(name, stage)
    data = dataclasses.replace(data_preset(name), batch_size=_BATCH_SIZES[(name, stage)])
    config = ExperimentConfig(model=model, data=data, train=train)
    return override(config, overrides).resolve()


def experiment_from_file(path: Path, overrides: tuple[str, ...] | list[str] = ()) -> ExperimentConfig:
    """An experiment config from a JSON file (``to_dict`` output), with overrides applied, resolved."""
    try:
        values = json.loads(Path(path).read_text())
    except (OSError, ValueError) as error:
        raise ValueError(f"cannot read the config file {path}: {error}") from None
    return override(from_dict(ExperimentConfig, values), overrides).resolve()


# The runs of experiments/RESULTS.md, one source for their config files: experiments/<name>.json
# is ``to_dict(named_run(name))``, written by ``python -m mamv2xcalib_jax.experiment experiments``
# and tested equal. The cascade runs are those of ``make train-cascade`` (tested).
NAMED_RUNS: dict[str, tuple[str, int, tuple[str, ...]]] = {
    "cpu_stage1_20deg": ("cpu", 1, ()),
    "cpu_stage1_10deg": ("cpu", 1, ("train.max_deg=10", "train.max_steps=2500", "train.time_budget_minutes=15",
                                    "train.init_from=runs/cpu/stage1_20deg")),
    "cpu_stage1_5deg": ("cpu", 1, ("train.max_deg=5", "train.max_steps=5000", "train.time_budget_minutes=15",
                                   "train.init_from=runs/cpu/stage1_10deg")),
    "cpu_stage2_20deg": ("cpu", 2, ()),
    # The cpu preset before Round 11: the FC head (the release's) without the flow loss.
    "cpu_regress_stage1_20deg": ("cpu", 1, ("model.rotation_head=regress", "train.flow_weight=0.0",
                                            "data.augment_mirror=0.0", "train.range_fractions=1")),
    # With photometric augmentation (RESULTS.md, Round 5: A on the randomised benchmark):
    # mamv2xcalib train --config experiments/cpu_real_stage1_20deg.json --benchmark randomised \
    #   --benchmark-set scenes=320 --run-dir runs/real
    "cpu_real_stage1_20deg": ("cpu", 1, (
        "data.augment_brightness=0.3",
        "data.augment_contrast=0.3", "data.augment_gamma=0.3", "data.augment_blur=1.0", "data.augment_noise=0.03",
        "data.augment_jpeg_quality=40", "data.augment_mirror=0.0", "train.range_fractions=1")),
    "paper_stage1_20deg": ("paper", 1, ()),
    "paper_stage2_20deg": ("paper", 2, ()),
}


def named_run(name: str) -> ExperimentConfig:
    """The config of one of ``NAMED_RUNS``."""
    if name not in NAMED_RUNS:
        raise KeyError(f"unknown run {name!r}; choose from {', '.join(NAMED_RUNS)}")
    preset, stage, overrides = NAMED_RUNS[name]
    return experiment_preset(preset, stage, overrides)


def write_named_runs(directory: Path) -> list[Path]:
    """Write ``<directory>/<name>.json`` for every named run; returns the paths."""
    paths = []
    for name in NAMED_RUNS:
        path = Path(directory) / f"{name}.json"
        path.write_text(json.dumps(to_dict(named_run(name)), indent=2) + "\n")
        paths.append(path)
    return paths


if __name__ == "__main__":
    import sys

    for written in write_named_runs(Path(sys.argv[1] if len(sys.argv) > 1 else "experiments")):
        print(f"wrote {written}")
