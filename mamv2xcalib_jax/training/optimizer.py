"""Learning-rate schedules and the optimiser (clip -> L2 weight decay -> Adam); the train step
scales the optimiser's direction by the rate the loop reads off the schedule."""

from __future__ import annotations

import math
from typing import Callable

import optax

from mamv2xcalib_jax.experiment import TrainConfig


def learning_rate_schedule(config: TrainConfig, base_rate: float, steps_per_epoch: int, total_steps: int,
                           start_step: int = 0) -> Callable[[float], float]:
    """Learning rate as a function of the position in the schedule, counted from this optimiser's
    start (a step count, or a fractional one: ``Trainer.schedule_position``).

    Plain Python on the host, so that reading the rate every step never waits for the device.
    ``start_step`` is the global step at which this optimiser starts (stage 2's fresh optimiser
    after unfreezing), so epoch boundaries stay in global epochs. "cosine" is optax's
    ``warmup_cosine_decay_schedule`` (linear from 0 over ``warmup_steps``, then a cosine to
    ``final_lr_fraction`` of the rate at ``total_steps``).
    """
    if config.schedule == "constant":
        return lambda position: base_rate
    if config.schedule == "halving":
        boundaries = sorted({max(epoch * steps_per_epoch - start_step, 1) for epoch in config.halving_epochs
                             if epoch * steps_per_epoch > start_step})
        return lambda position: base_rate * 0.5 ** sum(position >= boundary for boundary in boundaries)
    decay_steps = max(total_steps - start_step, 1)
    warmup = min(config.warmup_steps, decay_steps - 1)
    end_rate = base_rate * config.final_lr_fraction

    def cosine(position: float) -> float:
        if position < warmup:
            return base_rate * position / warmup
        progress = min(max(position - warmup, 0.0), decay_steps - warmup) / (decay_steps - warmup)
        return end_rate + (base_rate - end_rate) * 0.5 * (1.0 + math.cos(math.pi * progress))

    return cosine


def make_optimizer(config: TrainConfig) -> optax.GradientTransformation:
    """Global-norm clipping, then PyTorch-style Adam weight decay (added to the gradient), then Adam's
    step direction. The learning rate is not in it: the train step multiplies the direction by minus
    the rate it is given (``training.step.make_train_step``), so the loop can set the rate from the
    time spent as well as the step."""
    return optax.chain(
        optax.clip_by_global_norm(config.grad_clip),
        optax.add_decayed_weights(config.weight_decay),
        optax.scale_by_adam(),
    )
