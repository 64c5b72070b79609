"""Training with every rotation head and the flow loss: the ground-truth flow is where the perturbation
moves the projected points; a real train step runs with each head."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax import geometry as g
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.models.network import build_model, init_variables
from mamv2xcalib_jax.training import loop
from mamv2xcalib_jax.training.optimizer import make_optimizer
from mamv2xcalib_jax.training.state import create_train_state
from mamv2xcalib_jax.training.step import make_train_step, target_flow
from tests.test_training import fixed_batch, leaves_equal, tiny_config


@pytest.mark.parametrize("stage", [1, 2])
def test_target_flow_is_where_the_perturbation_moves_the_projected_points(tiny_benchmark, stage):
    config = tiny_config(stage)
    batch = fixed_batch(tiny_benchmark, config)
    flow = np.asarray(jax.jit(target_flow, static_argnums=1)(batch, config))
    h, w = config.model.feature_size
    lead = batch["intrinsics"].shape[:-2]
    assert flow.shape == lead + (h, w, 2)
    # Each point's pixel on the grid before and after the perturbation, against the flow of its cell.
    K = np.asarray(g.scale_intrinsics(batch["intrinsics"], 1 / 8, 1 / 8)).reshape(-1, 3, 3)
    rotations = np.broadcast_to(batch["rotation"].reshape(lead[:1] + (1,) * (len(lead) - 1) + (3, 3)), lead + (3, 3))
    points, masks = batch["points"].reshape((-1,) + batch["points"].shape[-2:]), batch["point_mask"].reshape(len(K), -1)
    cells = flow.reshape(len(K), h, w, 2)
    errors, lengths = [], []
    for K_i, R_i, cloud, mask, cell_flow in zip(K, rotations.reshape(-1, 3, 3), points, masks, cells):
        before = cloud[mask] @ K_i.T
        after = cloud[mask] @ R_i.T @ K_i.T
        before, after = before[:, :2] / before[:, 2:], after[:, :2] / after[:, 2:]
        col, row = np.floor(before[:, 0]).astype(int), np.floor(before[:, 1]).astype(int)
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        errors.append(np.linalg.norm(cell_flow[row[inside], col[inside]] - (after - before)[inside], axis=1))
        lengths.append(np.linalg.norm((after - before)[inside], axis=1))
    errors, lengths = np.concatenate(errors), np.concatenate(lengths)
    assert len(errors) > 100
    # The flow varies within a cell (the point is not at its centre): a few tenths of a cell at most.
    assert np.median(errors) < 0.15 * np.median(lengths), (np.median(errors), np.median(lengths))


# The cpu preset's own head (regress+solver, flow loss on) trains at both stages in test_training.py.
@pytest.mark.parametrize("head,stage", [("regress", 1), ("solver", 1), ("solver", 2)])
def test_a_train_step_runs_with_each_head_and_the_flow_loss(tiny_benchmark, head, stage):
    config = tiny_config(stage, f"model.rotation_head={head}", "train.flow_weight=0.5")
    assert config.model.temporal_residual  # the cpu preset: stage 2 fuses the per-frame head's estimates
    batch = fixed_batch(tiny_benchmark, config)
    model = build_model(config.model, stage)
    optimizer = make_optimizer(config.train)
    trainable = loop.TEMPORAL_MODULES if stage == 2 else None
    state = create_train_state(init_variables(config.model, stage, jax.random.PRNGKey(0)), optimizer,
                               jax.random.PRNGKey(1), trainable)
    initial = jax.device_get(state)
    step = make_train_step(model, config, optimizer, freeze_batch_stats=stage == 2)
    losses = []
    for _ in range(3):
        state, measurements = step(state, batch, 1e-3)
        assert bool(measurements["finite"])
        assert np.isfinite(float(measurements["flow_error"])) and float(measurements["flow_error"]) > 0
        losses.append(float(measurements["loss"]))
    assert not leaves_equal(state.trainable, initial.trainable)
    if stage == 1:
        assert losses[-1] < losses[0], losses


def test_the_paper_preset_train_step_builds_with_the_solver_heads_and_the_flow_loss():
    config = experiment_preset("paper", 1, ["model.rotation_head=regress+solver", "train.flow_weight=1.0"])
    c, batch_size = config.data, 2
    batch = {
        "image": jax.ShapeDtypeStruct((batch_size, c.height, c.width, 3), jnp.float32),
        "points": jax.ShapeDtypeStruct((batch_size, c.max_points, 3), jnp.float32),
        "point_mask": jax.ShapeDtypeStruct((batch_size, c.max_points), jnp.bool_),
        "intrinsics": jax.ShapeDtypeStruct((batch_size, 3, 3), jnp.float32),
        "rotation": jax.ShapeDtypeStruct((batch_size, 3, 3), jnp.float32),
        "target": jax.ShapeDtypeStruct((batch_size, 4), jnp.float32),
        "sample_mask": jax.ShapeDtypeStruct((batch_size,), jnp.float32),
    }
    optimizer = make_optimizer(config.train)
    state = jax.eval_shape(lambda key: create_train_state(init_variables(config.model, 1, key), optimizer, key),
                           jax.random.PRNGKey(0))
    step = make_train_step(build_model(config.model, 1), config, optimizer)
    new_state, measurements = jax.eval_shape(step, state, batch, 1e-4)  # traces the whole step: no compile, no memory
    assert jax.tree.map(lambda x: x.shape, new_state.trainable) == jax.tree.map(lambda x: x.shape, state.trainable)
    assert "confidence_head" in state.trainable and "stage1_head" in state.trainable
    assert measurements["flow_error"].shape == ()
