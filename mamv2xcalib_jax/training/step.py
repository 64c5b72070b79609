"""The jit-compiled train step (the forward pass it shares with evaluation is in ``inference``)."""

from __future__ import annotations

from typing import Callable

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from mamv2xcalib_jax.experiment import ExperimentConfig
from mamv2xcalib_jax.geometry import rotation_flow
from mamv2xcalib_jax.inference import Batch, final_prediction, network_inputs
from mamv2xcalib_jax.losses import (
    calibration_loss,
    flow_sequence_loss,
    masked_mean,
    quaternion_angle,
    safe_norm,
    sequence_loss,
)
from mamv2xcalib_jax.models.heads import grid_intrinsics
from mamv2xcalib_jax.training.state import TrainState


def _loss_points(batch: Batch) -> tuple[jax.Array, jax.Array]:
    """Points [B, N, 3] and mask [B, N] for the point-cloud loss (all T frames of a sequence)."""
    points, mask = batch["points"], batch["point_mask"]
    batch_size = points.shape[0]
    return points.reshape(batch_size, -1, 3), mask.reshape(batch_size, -1)


def target_flow(batch: Batch, config: ExperimentConfig) -> jax.Array:
    """The flow the batch's perturbation induces on the network's feature grid, every cell's.

    Args: batch: "rotation" [B, 3, 3] (of the camera-frame points), "intrinsics" [B,(T,)3,3] at the
      input size. Returns: [B,(T,)h,w,2], the network's flow convention (geometry.flow).
    """
    h, w = config.model.feature_size
    intrinsics = batch["intrinsics"]
    rotation = batch["rotation"].reshape(batch["rotation"].shape[:1] + (1,) * (intrinsics.ndim - 3) + (3, 3))
    return rotation_flow(rotation, grid_intrinsics(intrinsics, config.model), h, w)


def make_train_step(model: nn.Module, config: ExperimentConfig, optimizer: optax.GradientTransformation,
                    freeze_batch_stats: bool = False) -> Callable[[TrainState, Batch, float], tuple[TrainState, dict]]:
    """A jitted ``step(state, batch, learning_rate) -> (state, measurements)`` with the state donated.

    ``optimizer`` gives the update direction (``training.optimizer.make_optimizer``); the step moves
    the parameters by minus ``learning_rate`` (a [] float, traced: a new rate does not recompile)
    times it.

    A step whose loss or gradients are not finite leaves parameters, statistics and optimiser
    state unchanged and increments ``skipped_steps``. The measurements: loss, grad_norm, error_deg
    (of the final rotation), flow_error (mean endpoint error, in cells, of the last iteration's
    flow against :func:`target_flow`) and finite.
    """
    train = config.train

    def loss_fn(trainable, state: TrainState, batch: Batch, dropout_key: jax.Array):
        image, depth = network_inputs(batch, batch["rotation"], config)
        variables = {"params": {**state.frozen, **trainable}, "batch_stats": state.batch_stats}
        output, updates = model.apply(variables, image, depth, train=True, freeze_batch_stats=freeze_batch_stats,
                                      intrinsics=batch["intrinsics"], mutable=["batch_stats"],
                                      rngs={"dropout": dropout_key})
        points, mask = _loss_points(batch)
        weights = batch["sample_mask"]
        if hasattr(output, "quaternions"):
            loss = sequence_loss(output.quaternions, batch["target"], points, mask, train.gamma,
                                 train.rotation_weight, train.point_weight, sample_weights=weights)
        else:
            per_sample = calibration_loss(output.quaternion, batch["target"], points, mask,
                                          train.rotation_weight, train.point_weight)
            loss = masked_mean(per_sample, weights)
        flow_target = target_flow(batch, config)
        if train.flow_weight:
            loss = loss + train.flow_weight * flow_sequence_loss(output.flows, flow_target, train.gamma, weights)
        return loss, (output, flow_target, updates.get("batch_stats", state.batch_stats))

    def step(state: TrainState, batch: Batch, learning_rate: jax.Array | float) -> tuple[TrainState, dict]:
        dropout_key, next_rng = jax.random.split(state.rng)
        (loss, (output, flow_target, batch_stats)), grads = jax.value_and_grad(loss_fn, has_aux=True)(
            state.trainable, state, batch, dropout_key)
        grad_norm = optax.tree.norm(grads)
        finite = jnp.isfinite(loss) & jnp.isfinite(grad_norm)
        direction, opt_state = optimizer.update(grads, state.opt_state, state.trainable)
        trainable = jax.tree.map(lambda p, d: p - learning_rate * d, state.trainable, direction)
        keep = lambda new, old: jax.tree.map(lambda n, o: jnp.where(finite, n, o), new, old)  # noqa: E731
        if freeze_batch_stats:
            batch_stats = state.batch_stats
        new_state = state.replace(
            step=state.step + 1,
            trainable=keep(trainable, state.trainable),
            batch_stats=keep(batch_stats, state.batch_stats),
            opt_state=keep(opt_state, state.opt_state),
            rng=next_rng,
            skipped_steps=state.skipped_steps + (~finite).astype(jnp.int32),
        )
        error = jnp.rad2deg(quaternion_angle(final_prediction(output), batch["target"]))
        endpoint_error = safe_norm(output.flows[-1] - flow_target)  # [B, (T,) h, w]
        weights = batch["sample_mask"]
        measurements = {
            "loss": loss,
            "grad_norm": grad_norm,
            "error_deg": masked_mean(error, weights),
            "flow_error": masked_mean(jnp.mean(endpoint_error.reshape(endpoint_error.shape[0], -1), axis=-1), weights),
            "finite": finite,
        }
        return new_state, measurements

    return jax.jit(step, donate_argnums=(0,))
