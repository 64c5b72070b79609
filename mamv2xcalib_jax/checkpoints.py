"""Orbax checkpoints of a run: the last k saves plus the best by validation error.

Each checkpoint holds the train state and a JSON record (data position, phase, elapsed
training time, the config). Orbax writes a step to a temporary folder and renames it when the
write is complete, so a kill during a save leaves no half-written step behind that
``latest_step`` would return; if a committed step still fails to restore, ``restore`` says so
and falls back to the one before.
"""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import orbax.checkpoint as ocp

log = logging.getLogger(__name__)


class RunCheckpoints:
    """Two Orbax ``CheckpointManager``s under ``directory``: ``last/`` and ``best/``."""

    def __init__(self, directory: Path, keep: int = 3):
        directory = Path(directory).absolute()
        self.last = ocp.CheckpointManager(
            directory / "last", options=ocp.CheckpointManagerOptions(max_to_keep=keep, create=True))
        self.best = ocp.CheckpointManager(
            directory / "best",
            options=ocp.CheckpointManagerOptions(max_to_keep=1, create=True, best_fn=lambda m: m["val_error"],
                                                 best_mode="min", keep_checkpoints_without_metrics=False))

    @staticmethod
    def _save_args(state: Any, record: dict) -> ocp.args.Composite:
        return ocp.args.Composite(state=ocp.args.StandardSave(state), record=ocp.args.JsonSave(record))

    def save(self, step: int, state: Any, record: dict) -> None:
        """Save to ``last/`` (asynchronously; ``wait`` before exiting)."""
        if step in self.last.all_steps():
            return
        self.last.save(step, args=self._save_args(state, record), force=True)

    def save_best(self, step: int, state: Any, record: dict, val_error: float) -> bool:
        """Save to ``best/`` if ``val_error`` beats the best so far; returns whether it did."""
        self.best.wait_until_finished()
        best_step = self.best.best_step()
        if best_step is not None:
            best = self.best.metrics(best_step) or {}
            if best.get("val_error", float("inf")) <= val_error:
                return False
        self.best.save(step, args=self._save_args(state, record), metrics={"val_error": float(val_error)}, force=True)
        return True

    def latest_step(self) -> int | None:
        return self.last.latest_step()

    def restore(self, abstract_state: Any | None = None, which: str = "last",
                step: int | None = None) -> tuple[Any, dict, int] | None:
        """(state, record, step) of the newest restorable checkpoint, or None if there is none.

        ``abstract_state`` (e.g. from ``jax.eval_shape``) gives the structure and shardings; with
        None the state comes back as a plain nested dict.
        """
        manager = self.last if which == "last" else self.best
        steps = [step] if step is not None else sorted(manager.all_steps(), reverse=True)
        if which == "best" and step is None and manager.best_step() is not None:
            steps = [manager.best_step()]
        for candidate in steps:
            try:
                restored = manager.restore(candidate, args=ocp.args.Composite(
                    state=ocp.args.StandardRestore(abstract_state), record=ocp.args.JsonRestore()))
            except Exception as error:  # noqa: BLE001 - any unreadable checkpoint: try the previous one
                log.warning("checkpoint step %s in %s cannot be restored (%s); trying the previous one",
                            candidate, manager.directory, error)
                continue
            return restored["state"], dict(restored["record"]), candidate
        return None

    def record(self, which: str = "last", step: int | None = None) -> dict | None:
        """Only the JSON record of a checkpoint (cheap: to learn its phase and config)."""
        manager = self.last if which == "last" else self.best
        if step is None:
            step = manager.best_step() if which == "best" else manager.latest_step()
        if step is None:
            return None
        restored = manager.restore(step, args=ocp.args.Composite(record=ocp.args.JsonRestore()))
        return dict(restored["record"])

    def wait(self) -> None:
        self.last.wait_until_finished()
        self.best.wait_until_finished()

    def close(self) -> None:
        self.wait()
        self.last.close()
        self.best.close()


def restore_variables(run_dir: Path, which: str = "best") -> tuple[dict, dict, int]:
    """The network variables of a trained model: ``({"params", "batch_stats"}, record, step)``.

    ``run_dir`` is a model's run folder (holding ``checkpoints/``) or its ``checkpoints/`` folder.
    ``which="best"`` takes the best checkpoint by validation error, else the last (a run without
    validation has no best); ``"last"`` takes the newest. Frozen and trainable parameters are
    merged here, the one place that does it for a restored state. Raises FileNotFoundError
    naming the folder when nothing can be restored.
    """
    if which not in ("best", "last"):
        raise ValueError(f"which must be 'best' or 'last', got {which!r}")
    run_dir = Path(run_dir)
    directory = run_dir / "checkpoints" if (run_dir / "checkpoints").exists() else run_dir
    if not (directory / "last").exists() and not (directory / "best").exists():
        raise FileNotFoundError(f"no checkpoints under {run_dir}: train this model first (make train-stage1)")
    checkpoints = RunCheckpoints(directory)
    try:
        restored = checkpoints.restore(None, which=which)
        if restored is None and which == "best":
            restored = checkpoints.restore(None, which="last")
    finally:
        checkpoints.close()
    if restored is None:
        raise FileNotFoundError(f"no restorable checkpoint in {directory}")
    state, record, step = restored
    variables = {"params": {**state["frozen"], **state["trainable"]}, "batch_stats": state["batch_stats"]}
    return variables, record, step
