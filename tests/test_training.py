"""Training: real steps lower the loss; stage 2 freezes what it should; kill-and-resume is exact."""

from __future__ import annotations

import json
import logging

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from conftest import TINY_MODEL, terminate_after_steps
from mamv2xcalib_jax.checkpoints import restore_variables
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.geometry import matrix_to_euler_xyz
from mamv2xcalib_jax.models.network import build_model, init_variables
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.training import loop
from mamv2xcalib_jax.training.optimizer import learning_rate_schedule, make_optimizer
from mamv2xcalib_jax.training.state import create_train_state
from mamv2xcalib_jax.training.step import make_train_step


def tiny_config(stage: int, *extra: str):
    return experiment_preset("cpu", stage, [*TINY_MODEL, "train.schedule=constant", "train.learning_rate=1e-3",
                                            "train.log_every=1", *extra])


def fixed_batch(root, config):
    loader = BatchLoader(load_frames(root, "train"), config.data, "train", seed=0, max_deg=config.train.max_deg)
    with loader:
        return next(iter(loader))


def leaves_equal(a, b) -> bool:
    return all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


@pytest.mark.parametrize("stage", [1, 2])
def test_train_steps_change_parameters_and_lower_the_loss(tiny_benchmark, stage):
    config = tiny_config(stage)
    assert config.model.rotation_head == "regress+solver" and config.train.flow_weight > 0  # the cpu preset's recipe
    batch = fixed_batch(tiny_benchmark, config)
    model = build_model(config.model, stage)
    variables = init_variables(config.model, stage, jax.random.PRNGKey(0))
    optimizer = make_optimizer(config.train)
    frozen_phase = stage == 2
    trainable = loop.TEMPORAL_MODULES if frozen_phase else None
    state = create_train_state(variables, optimizer, jax.random.PRNGKey(1), trainable)
    initial = jax.device_get(state)
    step = make_train_step(model, config, optimizer, freeze_batch_stats=frozen_phase)
    losses = []
    for _ in range(6):
        state, measurements = step(state, batch, 1e-3)
        assert bool(measurements["finite"])
        assert np.isfinite(float(measurements["flow_error"])) and float(measurements["flow_error"]) > 0
        losses.append(float(measurements["loss"]))
    assert losses[-1] < losses[0], losses
    assert not leaves_equal(state.trainable, initial.trainable)
    if frozen_phase:
        assert set(state.trainable) == set(loop.TEMPORAL_MODULES)
        assert leaves_equal(state.frozen, initial.frozen)
        assert leaves_equal(state.batch_stats, initial.batch_stats)
    else:
        assert not leaves_equal(state.batch_stats, initial.batch_stats)


def test_non_finite_gradients_skip_the_step(tiny_benchmark):
    config = tiny_config(1)
    batch = fixed_batch(tiny_benchmark, config)
    batch["points"] = batch["points"].copy()
    batch["points"][0, 0] = np.nan
    batch["point_mask"][0, 0] = True
    model = build_model(config.model, 1)
    optimizer = make_optimizer(config.train)
    state = create_train_state(init_variables(config.model, 1, jax.random.PRNGKey(0)), optimizer,
                               jax.random.PRNGKey(1))
    before = jax.device_get(state)
    state, measurements = make_train_step(model, config, optimizer)(state, batch, 1e-3)
    assert not bool(measurements["finite"])
    assert int(state.skipped_steps) == 1 and int(state.step) == 1
    assert leaves_equal(state.trainable, before.trainable)


@pytest.mark.parametrize("overrides", [("train.schedule=cosine", "train.warmup_steps=30"),
                                       ("train.schedule=cosine", "train.warmup_steps=0"),
                                       ("train.schedule=halving", "train.halving_epochs=2,5,5"), ()])
@pytest.mark.parametrize("start", [0, 20])
def test_the_host_schedule_gives_optax_s_rates(overrides, start):
    train = tiny_config(1, *overrides).train
    base, steps_per_epoch, total = 1e-3, 10, 100
    if train.schedule == "cosine":
        reference = optax.warmup_cosine_decay_schedule(
            init_value=0.0 if train.warmup_steps else base, peak_value=base,
            warmup_steps=min(train.warmup_steps, total - start - 1), decay_steps=total - start,
            end_value=base * train.final_lr_fraction)
    elif train.schedule == "halving":
        reference = optax.piecewise_constant_schedule(base, {max(e * steps_per_epoch - start, 1): 0.5 for e in (2, 5)
                                                         if e * steps_per_epoch > start})
    else:
        reference = optax.constant_schedule(base)
    ours = learning_rate_schedule(train, base, steps_per_epoch, total, start)
    positions = np.arange(0, total - start + 5)
    np.testing.assert_allclose([ours(float(p)) for p in positions], jax.vmap(reference)(positions), rtol=1e-5, atol=1e-12)
    # A fractional position (the time budget's) lies between its neighbours' rates.
    if train.schedule == "cosine":
        assert ours(50.0) > ours(50.5) > ours(51.0)
        assert (ours(10.0) < ours(10.5) < ours(11.0)) == bool(train.warmup_steps)


def test_the_schedule_follows_the_time_budget_when_it_binds(tiny_benchmark, tmp_path):
    frames = load_frames(tiny_benchmark, "train")

    def position(step, seconds, *extra):
        config = tiny_config(1, "train.max_steps=100", "train.time_budget_minutes=10", "train.warmup_steps=5",
                             "train.schedule_follows_budget=true", *extra)
        trainer = loop.Trainer(config, tmp_path, frames, [], tiny_benchmark, progress=False)
        trainer.checkpoints.close()
        return trainer.schedule_position(step, seconds)

    assert position(10, 60.0) == 10.0        # a tenth of the steps in a tenth of the budget
    assert position(10, 300.0) == 50.0       # half the budget spent: half the schedule, whatever the step
    assert position(60, 300.0) == 60.0       # ahead of the clock: the step
    assert position(10, 900.0) == 100.0      # never past the end
    assert position(4, 300.0) == 4.0          # the warm-up is in steps (the first step's compile is no warm-up)
    assert position(10, 300.0, "train.schedule_follows_budget=false") == 10.0
    assert position(10, 300.0, "train.time_budget_minutes=none") == 10.0


def run_trainer(config, run_dir, root, stop_after: int | None = None, monkeypatch=None):
    """Train; with ``stop_after``, send this process SIGTERM right after that many steps."""
    if stop_after is not None:
        terminate_after_steps(monkeypatch, stop_after)
    trainer = loop.Trainer(config, run_dir, load_frames(root, "train"), [], root, progress=False)
    result = trainer.run()
    restored = restore_variables(result.run_dir)[0]
    return result, restored


def test_kill_and_resume_gives_the_uninterrupted_parameters(tiny_benchmark, tmp_path, monkeypatch):
    config = tiny_config(1, "train.max_steps=6", "train.checkpoint_every=2", "train.time_budget_minutes=none")
    straight, straight_vars = run_trainer(config, tmp_path / "straight", tiny_benchmark)
    assert straight.stopped_by == "done" and straight.step == 6

    killed, _ = run_trainer(config, tmp_path / "resumed", tiny_benchmark, stop_after=3, monkeypatch=monkeypatch)
    assert killed.stopped_by == "signal" and killed.step == 3
    resumed, resumed_vars = run_trainer(config, tmp_path / "resumed", tiny_benchmark)
    assert resumed.stopped_by == "done" and resumed.step == 6
    for a, b in zip(jax.tree.leaves(straight_vars), jax.tree.leaves(resumed_vars)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-6, atol=1e-7)
    lines = (tmp_path / "resumed" / "stage1_20deg" / "metrics.jsonl").read_text().splitlines()
    assert len([line for line in lines if '"loss"' in line]) == 6


def test_a_cascade_model_starts_from_the_weights_it_is_given(tiny_benchmark, tmp_path):
    source, source_vars = run_trainer(tiny_config(1, "train.max_steps=2"), tmp_path, tiny_benchmark)
    config = tiny_config(1, "train.max_deg=10", f"train.init_from={source.run_dir}")
    trainer = loop.Trainer(config, tmp_path, load_frames(tiny_benchmark, "train"), [], tiny_benchmark,
                           progress=False)
    assert trainer.run_dir.name == "stage1_10deg"
    start = trainer._initial_variables()
    for a, b in zip(jax.tree.leaves(start), jax.tree.leaves(source_vars)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    trainer.checkpoints.close()


def test_frozen_modules_keep_their_weights_while_the_rest_trains(tiny_benchmark, tmp_path):
    source, source_vars = run_trainer(tiny_config(1, "train.max_steps=1"), tmp_path, tiny_benchmark)
    encoders = ("rgb_encoder", "context_encoder", "depth_encoder")
    config = tiny_config(1, "train.max_deg=10", "train.max_steps=2", f"train.init_from={source.run_dir}",
                         "train.frozen_modules=" + ",".join(encoders))
    assert config.train.frozen_modules == encoders
    result, tuned = run_trainer(config, tmp_path, tiny_benchmark)
    assert result.step == 2
    for name, params in source_vars["params"].items():
        assert leaves_equal(params, tuned["params"][name]) == (name in encoders), name
    trainer = loop.Trainer(tiny_config(1, "train.frozen_modules=temporal_head"), tmp_path / "bad",
                           load_frames(tiny_benchmark, "train"), [], tiny_benchmark, progress=False)
    with pytest.raises(ValueError, match="lacks"):
        trainer._trainable_modules("all", source_vars["params"])
    trainer.checkpoints.close()


def test_a_run_whose_checkpoints_do_not_restore_stops_rather_than_starting_over(tiny_benchmark, tmp_path):
    run_trainer(tiny_config(1, "train.max_steps=1"), tmp_path, tiny_benchmark)
    written = (tmp_path / "stage1_20deg" / "config.json").read_text()
    other_split = tiny_config(1, "train.max_steps=2", "train.frozen_modules=rgb_encoder")  # another train state
    trainer = loop.Trainer(other_split, tmp_path, load_frames(tiny_benchmark, "train"), [], tiny_benchmark,
                           progress=False)
    with pytest.raises(RuntimeError, match="newest step 1.*cannot restore"):
        trainer.run()
    assert (tmp_path / "stage1_20deg" / "checkpoints" / "last" / "1").exists()
    assert (tmp_path / "stage1_20deg" / "config.json").read_text() == written


def test_stage2_on_a_solver_head_starts_from_every_stage1_module_and_refuses_another_head(tiny_benchmark, tmp_path):
    _, stage1 = run_trainer(tiny_config(1, "train.max_steps=1", "model.rotation_head=regress+solver"), tmp_path,
                            tiny_benchmark)
    frames = load_frames(tiny_benchmark, "train")
    trainer = loop.Trainer(tiny_config(2, "model.rotation_head=regress+solver"), tmp_path, frames, [],
                           tiny_benchmark, progress=False)
    start = trainer._initial_variables()
    trainer.checkpoints.close()
    assert {"stage1_head", "confidence_head"} <= set(stage1["params"])
    for name, params in stage1["params"].items():
        assert leaves_equal(params, start["params"][name]), name
    # A regress stage-1 model lacks the confidence head a solver stage 2 needs.
    run_trainer(tiny_config(1, "train.max_steps=1", "model.rotation_head=regress"), tmp_path / "regress", tiny_benchmark)
    config = tiny_config(2, "model.rotation_head=solver", f"train.stage1_checkpoint={tmp_path / 'regress' / 'stage1_20deg'}")
    trainer = loop.Trainer(config, tmp_path / "solver", frames, [], tiny_benchmark, progress=False)
    with pytest.raises(ValueError, match="has no confidence_head"):
        trainer._initial_variables()
    trainer.checkpoints.close()


@pytest.mark.parametrize("unfreeze_batch_stats", [True, False])
def test_stage2_unfreezes_everything_and_batch_stats_only_when_asked(tiny_benchmark, tmp_path, unfreeze_batch_stats):
    _, stage1 = run_trainer(tiny_config(1, "train.max_steps=1"), tmp_path, tiny_benchmark)
    by_epoch = ("train.unfreeze_step=none", "train.unfreeze_epoch=1")
    config = tiny_config(2, *by_epoch, f"train.unfreeze_batch_stats={unfreeze_batch_stats}")
    trainer = loop.Trainer(config, tmp_path, load_frames(tiny_benchmark, "train"), [], tiny_benchmark,
                           progress=False)
    steps = trainer.unfreeze_step + 2
    trainer.checkpoints.close()
    result, stage2 = run_trainer(tiny_config(2, *by_epoch, f"train.max_steps={steps}",
                                             f"train.unfreeze_batch_stats={unfreeze_batch_stats}"),
                                 tmp_path, tiny_benchmark)
    assert result.step == steps
    # After the unfreeze every stage-1 module trains; BatchNorm statistics move only if asked.
    for name, params in stage1["params"].items():
        assert not leaves_equal(params, stage2["params"][name]), name
    assert leaves_equal(stage1["batch_stats"], stage2["batch_stats"]) != unfreeze_batch_stats


def test_stage2_unfreeze_step_wins_over_the_epoch_and_a_run_that_never_unfreezes_says_so(tiny_benchmark, tmp_path,
                                                                                         caplog):
    frames = load_frames(tiny_benchmark, "train")

    def trainer(name, *extra):
        made = loop.Trainer(tiny_config(2, *extra), tmp_path / name, frames, [], tiny_benchmark, progress=False)
        made.checkpoints.close()
        return made

    by_epoch = trainer("epoch", "train.unfreeze_step=none", "train.unfreeze_epoch=2", "train.max_steps=1000")
    assert by_epoch.unfreeze_step == 2 * by_epoch.steps_per_epoch
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        by_step = trainer("step", "train.unfreeze_epoch=2", "train.unfreeze_step=3", "train.max_steps=5")
        assert [by_step._phase(step) for step in range(5)] == ["frozen"] * 3 + ["unfrozen"] * 2
        assert "never unfreezes" not in caplog.text
        trainer("never", "train.unfreeze_step=5", "train.max_steps=5")
    assert "never unfreezes: its unfreeze at step 5" in caplog.text and "last step, 5" in caplog.text
    with pytest.raises(ValueError, match="unfreeze_step must be >= 0"):
        tiny_config(2, "train.unfreeze_step=-1")


def test_the_trainer_perturbs_its_batches_within_its_range_fractions(tiny_benchmark, tmp_path):
    frames = load_frames(tiny_benchmark, "train")
    trainer = loop.Trainer(tiny_config(1, "train.max_deg=20", "train.range_fractions=0.05"), tmp_path, frames, [],
                           tiny_benchmark, progress=False)
    trainer.checkpoints.close()
    with trainer.training_loader() as loader:
        rotation = jnp.asarray(next(iter(loader))["rotation"])
    angles = np.degrees(np.asarray(matrix_to_euler_xyz(rotation)))
    assert np.all(np.abs(angles) <= 1.0 + 1e-3) and np.abs(angles).max() > 0.1
    with pytest.raises(ValueError, match="range fractions"):
        tiny_config(1, "train.range_fractions=0.5,2")


def test_metrics_log_of_a_resumed_run_drops_the_steps_after_its_checkpoint(tmp_path):
    path = tmp_path / "metrics.jsonl"
    log = loop.MetricsLog(path)
    for step in range(1, 11):
        log.write({"step": step, "loss": 1.0 / step})
    log.write({"step": 10, "val_error_deg": 3.0, "best": True})
    log.close()
    # A hard kill after step 10 with the last checkpoint at step 6: the rerun resumes from 6.
    log = loop.MetricsLog(path, resume_step=6)
    log.write({"step": 7, "loss": 0.5})
    log.close()
    steps = [json.loads(line)["step"] for line in path.read_text().splitlines()]
    assert steps == [1, 2, 3, 4, 5, 6, 7]
