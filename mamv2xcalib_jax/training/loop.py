"""The training loop of both stages: data, jitted steps over all devices, logging, validation,
Orbax checkpoints, resumption, interruption, and stage 2's freeze / unfreeze phases."""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import signal
import time
from pathlib import Path
from typing import Any, Iterator

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from mamv2xcalib_jax.checkpoints import RunCheckpoints, restore_variables
from mamv2xcalib_jax.config import to_dict
from mamv2xcalib_jax.datasets import TRAINING_DATA_FILE, training_data_record
from mamv2xcalib_jax.devices import data_mesh, replicate, shard_batch
from mamv2xcalib_jax.experiment import ExperimentConfig
from mamv2xcalib_jax.inference import CascadeStage, run_cascade
from mamv2xcalib_jax.models.network import build_model, init_variables
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers.records import FrameRecord
from mamv2xcalib_jax.training.optimizer import learning_rate_schedule, make_optimizer
from mamv2xcalib_jax.training.state import TrainState, create_train_state
from mamv2xcalib_jax.training.step import make_train_step

log = logging.getLogger(__name__)

# Stage 2 trains these first, with the flow network frozen.
TEMPORAL_MODULES = ("temporal_encoder", "temporal_head")
STAGE1_MODULES = ("rgb_encoder", "context_encoder", "depth_encoder", "update_block", "stage1_head",
                  "confidence_head")


@dataclasses.dataclass
class TrainResult:
    run_dir: Path
    step: int
    finished: bool            # reached the configured length (not stopped by time or a signal)
    stopped_by: str           # "done", "time_budget" or "signal"
    skipped_steps: int
    last_val_error: float | None
    train_seconds: float


def stage_run_dir(run_dir: Path, config: ExperimentConfig) -> Path:
    """runs/<preset>/stage<k>_<deg>deg: one folder per (stage, range) model."""
    return Path(run_dir) / f"stage{config.train.stage}_{config.train.max_deg:g}deg"


class _Interrupt:
    """SIGINT / SIGTERM set a flag; the loop saves a checkpoint and stops after the current step."""

    def __init__(self) -> None:
        self.received: int | None = None

    @contextlib.contextmanager
    def installed(self) -> Iterator["_Interrupt"]:
        previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            for sig in previous:
                signal.signal(sig, self._handle)
        except ValueError:  # not the main thread: no handlers, the loop still runs
            previous = {}
        try:
            yield self
        finally:
            for sig, handler in previous.items():
                signal.signal(sig, handler)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.received is not None:  # a second signal: stop now
            raise KeyboardInterrupt
        self.received = signum


class MetricsLog:
    """Appends one JSON object per line to ``metrics.jsonl`` (and TensorBoard if available).

    ``resume_step``: the step a run restarts from. Records after it (written before a hard kill,
    past the last checkpoint) are dropped, so a resumed run logs every step once.
    """

    def __init__(self, path: Path, resume_step: int = 0):
        self.path = path
        if path.exists():
            kept = [line for line in path.read_text().splitlines()
                    if line.strip() and json.loads(line).get("step", 0) <= resume_step]
            path.write_text("".join(line + "\n" for line in kept))
        self.file = open(path, "a", buffering=1)
        self.tensorboard = None
        try:  # optional: tensorboardX when installed
            from tensorboardX import SummaryWriter  # type: ignore[import-not-found]

            self.tensorboard = SummaryWriter(str(path.parent / "tensorboard"))
        except ImportError:
            pass

    def write(self, record: dict) -> None:
        self.file.write(json.dumps(record) + "\n")
        if self.tensorboard is not None:
            for key, value in record.items():
                if key != "step" and isinstance(value, (int, float)):
                    self.tensorboard.add_scalar(key, value, record["step"])

    def close(self) -> None:
        self.file.close()
        if self.tensorboard is not None:
            self.tensorboard.close()


class Trainer:
    """Holds what one run needs; ``run()`` trains until done, out of time, or interrupted."""

    def __init__(self, config: ExperimentConfig, run_dir: Path, train_frames: list[FrameRecord],
                 val_frames: list[FrameRecord], data_root: Path, progress: bool = True):
        self.config = config
        self.run_dir = stage_run_dir(run_dir, config)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.train_frames, self.val_frames = train_frames, val_frames
        self.data_root = data_root
        self.progress = progress
        self.mesh = data_mesh()
        self.devices = self.mesh.devices.size
        batch = config.data.batch_size
        if batch % self.devices:
            raise ValueError(f"data.batch_size {batch} must be a multiple of the {self.devices} devices")
        self.model = build_model(config.model, config.train.stage)
        self.steps_per_epoch = self.training_loader().steps_per_epoch
        train = config.train
        self.total_steps = train.max_steps if train.max_steps is not None else train.epochs * self.steps_per_epoch
        self.unfreeze_step = 0
        if train.stage == 2:
            if train.unfreeze_step is not None:
                self.unfreeze_step, source = train.unfreeze_step, "train.unfreeze_step"
            else:
                self.unfreeze_step = train.unfreeze_epoch * self.steps_per_epoch
                source = f"train.unfreeze_epoch {train.unfreeze_epoch} x {self.steps_per_epoch} steps per epoch"
            if self.unfreeze_step >= self.total_steps:
                log.warning("stage 2 never unfreezes: its unfreeze at step %d (%s) is not before the run's last "
                            "step, %d; only the temporal encoder and head train", self.unfreeze_step, source,
                            self.total_steps)
        self.checkpoints = RunCheckpoints(self.run_dir / "checkpoints", keep=train.keep_checkpoints)

    def training_loader(self, start_step: int = 0) -> BatchLoader:
        """The endless training batches from ``start_step``, perturbed as ``train`` says."""
        train = self.config.train
        return BatchLoader(self.train_frames, self.config.data, "train", train.seed, train.max_deg,
                           range_fractions=train.range_fractions, start_step=start_step)

    # --- phases -------------------------------------------------------------------------------
    def _phase(self, step: int) -> str:
        if self.config.train.stage == 1:
            return "all"
        return "frozen" if step < self.unfreeze_step else "unfrozen"

    def _freezes_batch_stats(self, phase: str) -> bool:
        """BatchNorm statistics stay fixed in stage 2's frozen phase, and after it unless
        ``train.unfreeze_batch_stats``."""
        return phase == "frozen" or (phase == "unfrozen" and not self.config.train.unfreeze_batch_stats)

    def _optimizer(self, phase: str):
        train = self.config.train
        base, start = (train.learning_rate, 0) if phase != "unfrozen" else (train.unfreeze_learning_rate,
                                                                            self.unfreeze_step)
        schedule = learning_rate_schedule(train, base, self.steps_per_epoch, self.total_steps, start)
        return make_optimizer(train), schedule, start

    def schedule_position(self, step: int, train_seconds: float) -> float:
        """The run's position in its schedule: ``step``, or, with ``train.schedule_follows_budget``
        and a time budget, once the warm-up's steps are done, the run's length times the share of the
        budget spent if that is further on (never past the end). The warm-up stays in steps, so that
        the first step's compile time does not use it up."""
        train = self.config.train
        if not (train.schedule_follows_budget and train.time_budget_minutes) or step < train.warmup_steps:
            return float(step)
        spent = train_seconds / (train.time_budget_minutes * 60)
        return min(max(float(step), spent * self.total_steps), float(self.total_steps))

    def _trainable_modules(self, phase: str, params: dict) -> tuple[str, ...] | None:
        """The modules that get gradients in ``phase`` (None: all), less ``train.frozen_modules``."""
        frozen = self.config.train.frozen_modules
        unknown = sorted(set(frozen) - set(params))
        if unknown:
            raise ValueError(f"train.frozen_modules names {unknown}, which this network lacks; it has {sorted(params)}")
        if phase != "frozen" and not frozen:
            return None
        names = TEMPORAL_MODULES if phase == "frozen" else tuple(sorted(params))
        trainable = tuple(name for name in names if name not in frozen)
        if not trainable:
            raise ValueError(f"train.frozen_modules {list(frozen)} leaves nothing to train in the {phase} phase")
        return trainable

    def _fresh_state(self, phase: str, variables: dict, step: int) -> TrainState:
        optimizer, _, _ = self._optimizer(phase)
        trainable = self._trainable_modules(phase, variables["params"])
        rng = jax.random.fold_in(jax.random.PRNGKey(self.config.train.seed), step)
        return create_train_state(variables, optimizer, rng, trainable, step=step)

    def _initial_variables(self) -> dict:
        config = self.config
        variables = init_variables(config.model, config.train.stage, jax.random.PRNGKey(config.train.seed))
        if config.train.stage == 1 and config.train.init_from:
            variables, _, _ = restore_variables(Path(config.train.init_from))
            log.info("stage 1 starts from the weights of %s", config.train.init_from)
        if config.train.stage == 2:
            source = config.train.stage1_checkpoint
            path = Path(source) if source else self.run_dir.parent / f"stage1_{config.train.max_deg:g}deg"
            stage1, _, _ = restore_variables(path)
            params = dict(variables["params"])
            batch_stats = dict(variables.get("batch_stats", {}))
            for name in STAGE1_MODULES:
                if name not in params:  # the per-frame heads: only with model.temporal_residual
                    continue
                if name not in stage1["params"]:
                    raise ValueError(f"the stage-1 model in {path} has no {name} for this stage 2 "
                                     f"(model.rotation_head={config.model.rotation_head!r}): train stage 2 with the "
                                     f"stage-1 model's rotation_head")
                params[name] = stage1["params"][name]
                if name in stage1["batch_stats"]:
                    batch_stats[name] = stage1["batch_stats"][name]
            variables = {"params": params, "batch_stats": batch_stats}
            log.info("stage 2 starts from the stage-1 model in %s", path)
        return variables

    def _restore_or_init(self) -> tuple[TrainState, dict]:
        record = self.checkpoints.record("last")
        if record is not None:
            phase = record["phase"]
            abstract_variables = jax.eval_shape(
                lambda: init_variables(self.config.model, self.config.train.stage, jax.random.PRNGKey(0)))
            abstract = jax.eval_shape(lambda v: self._fresh_state(phase, v, 0), abstract_variables)
            restored = self.checkpoints.restore(abstract, which="last")
            if restored is None:  # starting over would bury them: stop and say so
                newest = self.checkpoints.latest_step()
                self.checkpoints.close()
                raise RuntimeError(
                    f"{self.run_dir / 'checkpoints'} holds checkpoints (newest step {newest}) "
                    f"that this code and config cannot restore (see the warnings above: another version of "
                    f"mamv2xcalib-jax, or a config that splits or shapes the train state differently, e.g. "
                    f"train.frozen_modules); resume with the code and config that wrote them, or move that folder "
                    f"away to train from scratch")
            state, record, step = restored
            log.info("resumed from step %d in %s", step, self.run_dir)
            return state, record
        variables = self._initial_variables()
        return self._fresh_state(self._phase(0), variables, 0), {"train_seconds": 0.0, "last_val_error": None}

    # --- validation ---------------------------------------------------------------------------
    def validate(self, state: TrainState, max_batches: int | None) -> float | None:
        if not self.val_frames:
            return None
        loader = BatchLoader(self.val_frames, self.config.data, "val", self.config.train.seed,
                             self.config.train.max_deg, perturbation_dir=self.data_root / "perturbations",
                             pad_to_multiple=self.devices)
        stage = CascadeStage("model", self.model, {"params": state.params, "batch_stats": state.batch_stats},
                             self.config)
        with contextlib.closing(loader):
            result = run_cascade([stage], loader, self.mesh, max_batches=max_batches)
        return float(np.mean(result.errors["model"]["total"]))

    # --- the loop -----------------------------------------------------------------------------
    def run(self) -> TrainResult:
        config, train = self.config, self.config.train
        state, record = self._restore_or_init()  # first: a run that cannot resume keeps its files
        (self.run_dir / "config.json").write_text(json.dumps(to_dict(config), indent=2))
        (self.run_dir / TRAINING_DATA_FILE).write_text(
            json.dumps(training_data_record(self.data_root, self.train_frames), indent=1))
        start = int(state.step)
        train_seconds = float(record.get("train_seconds", 0.0))
        last_val = record.get("last_val_error")
        phase = self._phase(start)
        state = replicate(state, self.mesh)
        optimizer, schedule, phase_start = self._optimizer(phase)
        step_fn = make_train_step(self.model, config, optimizer, freeze_batch_stats=self._freezes_batch_stats(phase))
        metrics_log = MetricsLog(self.run_dir / "metrics.jsonl", resume_step=start)
        budget = train.time_budget_minutes * 60 if train.time_budget_minutes else None
        loader = self.training_loader(start)
        stopped_by = "done"
        bar = tqdm(total=self.total_steps, initial=start, desc=f"stage {train.stage} +-{train.max_deg:g}deg",
                   unit="step", disable=not self.progress, dynamic_ncols=True)
        step = start
        interrupt = _Interrupt()
        window: list[dict] = []
        tick = time.perf_counter()

        def save(step: int) -> None:
            self.checkpoints.save(step, state, {"phase": self._phase(step), "train_seconds": train_seconds,
                                                "last_val_error": last_val, "data_step": step,
                                                "config": to_dict(config)})

        try:
            with interrupt.installed(), contextlib.closing(loader):
                batches = iter(loader)
                while step < self.total_steps:
                    if self._phase(step) != phase:  # stage 2: unfreeze everything, fresh optimiser
                        phase = self._phase(step)
                        host = jax.device_get(state)
                        variables = {"params": host.params, "batch_stats": host.batch_stats}
                        state = replicate(self._fresh_state(phase, variables, step), self.mesh)
                        optimizer, schedule, phase_start = self._optimizer(phase)
                        step_fn = make_train_step(self.model, config, optimizer,
                                                  freeze_batch_stats=self._freezes_batch_stats(phase))
                        log.info("step %d: all parameters unfrozen", step)
                    batch = shard_batch(next(batches), self.mesh)
                    position = self.schedule_position(step, train_seconds + time.perf_counter() - tick)
                    learning_rate = schedule(position - phase_start)
                    state, measurements = step_fn(state, batch, learning_rate)
                    step += 1
                    window.append(measurements)
                    if step % train.log_every == 0 or step == self.total_steps:
                        values = jax.device_get(window)
                        now = time.perf_counter()
                        train_seconds += now - tick
                        entry = {
                            "step": step,
                            "loss": float(np.mean([v["loss"] for v in values])),
                            "error_deg": float(np.mean([v["error_deg"] for v in values])),
                            "grad_norm": float(np.mean([v["grad_norm"] for v in values])),
                            "flow_error": float(np.mean([v["flow_error"] for v in values])),
                            "lr": learning_rate,
                            "steps_per_sec": len(values) / max(now - tick, 1e-9),
                            "skipped_steps": int(state.skipped_steps),
                            "train_seconds": train_seconds,
                        }
                        tick = now
                        window = []
                        metrics_log.write(entry)
                        bar.set_postfix(loss=f"{entry['loss']:.4f}", err=f"{entry['error_deg']:.2f}deg",
                                        refresh=False)
                    bar.update(1)
                    if train.eval_every and step % train.eval_every == 0 and step < self.total_steps:
                        last_val = self._validate_and_keep_best(state, step, train_seconds, metrics_log)
                        tick = time.perf_counter()
                    if step % train.checkpoint_every == 0:
                        save(step)
                    if interrupt.received is not None:
                        stopped_by = "signal"
                        break
                    if budget is not None and train_seconds + (time.perf_counter() - tick) >= budget:
                        stopped_by = "time_budget"
                        break
            train_seconds += time.perf_counter() - tick
            tick = time.perf_counter()
            save(step)  # before the final validation, so that a failure there loses no training
            if stopped_by != "signal":
                last_val = self._validate_and_keep_best(state, step, train_seconds, metrics_log)
        finally:
            bar.close()
            metrics_log.close()
            self.checkpoints.close()
        skipped = int(state.skipped_steps)
        if skipped:
            log.warning("%d of %d steps had non-finite gradients and were skipped", skipped, step)
        return TrainResult(self.run_dir, step, step >= self.total_steps, stopped_by, skipped, last_val, train_seconds)

    def _validate_and_keep_best(self, state: TrainState, step: int, train_seconds: float,
                                metrics_log: MetricsLog) -> float | None:
        val_error = self.validate(state, self.config.train.eval_batches)
        if val_error is None:
            return None
        record = {"phase": self._phase(step), "train_seconds": train_seconds, "last_val_error": val_error,
                  "data_step": step, "config": to_dict(self.config)}
        improved = self.checkpoints.save_best(step, state, record, val_error)
        metrics_log.write({"step": step, "val_error_deg": val_error, "best": improved})
        tqdm.write(f"step {step}: validation mean error {val_error:.3f} deg{' (best)' if improved else ''}")
        return val_error
