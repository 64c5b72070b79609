"""Learning-rate schedules and the optimiser (clip -> L2 weight decay -> Adam)."""

from __future__ import annotations

import optax

from mamv2xcalib_jax.experiment import TrainConfig


def learning_rate_schedule(config: TrainConfig, base_rate: float, steps_per_epoch: int, total_steps: int,
                           start_step: int = 0) -> optax.Schedule:
    """Learning rate as a function of the optimiser's own step count.

    ``start_step`` is the global step at which this optimiser starts (stage 2's fresh optimiser
    after unfreezing), so epoch boundaries stay in global epochs.
    """
    if config.schedule == "constant":
        return optax.constant_schedule(base_rate)
    if config.schedule == "halving":
        boundaries = {max(epoch * steps_per_epoch - start_step, 1): 0.5 for epoch in config.halving_epochs
                      if epoch * steps_per_epoch > start_step}
        return optax.piecewise_constant_schedule(base_rate, boundaries)
    decay_steps = max(total_steps - start_step, 1)
    return optax.warmup_cosine_decay_schedule(
        init_value=0.0 if config.warmup_steps else base_rate,
        peak_value=base_rate,
        warmup_steps=min(config.warmup_steps, decay_steps - 1),
        decay_steps=decay_steps,
        end_value=base_rate * config.final_lr_fraction,
    )


def make_optimizer(config: TrainConfig, schedule: optax.Schedule) -> optax.GradientTransformation:
    """Global-norm clipping, then PyTorch-style Adam weight decay (added to the gradient), then Adam."""
    return optax.chain(
        optax.clip_by_global_norm(config.grad_clip),
        optax.add_decayed_weights(config.weight_decay),
        optax.scale_by_adam(),
        optax.scale_by_learning_rate(schedule),
    )
