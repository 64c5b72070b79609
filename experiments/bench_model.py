"""Time the whole network on this CPU: forward and train step, compile time, achieved GFLOP/s.

Cases (batch 1 unless --batch, float32, jitted; compile timed apart from the runs; median of the runs after a
warm-up call, each ended with ``block_until_ready``):
- stage-1 forward and train step (forward, the project's iteration-weighted loss, backward,
  Adam with gradient clipping);
- stage-2 forward (one sequence of T frames), the frozen-phase train step (only the temporal
  encoder and head trainable, BatchNorm statistics frozen) and the all-parameters train step (the
  phase after the unfreeze: every parameter trainable, BatchNorm statistics updated).
GFLOP/s is XLA's ``cost_analysis()["flops"]`` of the compiled function divided by its median
time; a large float32 matmul reached about 270 GFLOP/s on the machine of the release's figures, and
the script times one first (on 2026-12-17 this machine kind gave 122: compare ratios only there).

Run: ``.venv/bin/python experiments/bench_model.py [--presets cpu paper] [--stages 1 2]
[--repeats 5] [--paper-repeats 2] [--batch 1] [--set field=value ...]``. The release's numbers are
../shared/reference/performance.md's (same machine kind, 2 threads, batch 1).
"""

from __future__ import annotations

import argparse
import statistics
import time

import jax
import jax.numpy as jnp
import optax

from mamv2xcalib_jax.config import override
from mamv2xcalib_jax.losses import calibration_loss, sequence_loss
from mamv2xcalib_jax.models.config import model_preset
from mamv2xcalib_jax.models.network import build_model, example_inputs, example_intrinsics, init_variables

MATMUL_CEILING_GFLOPS = 270.0
# (preset, case) -> the release's seconds on this machine kind, 2 threads, batch 1: the
# side-by-side run of performance.md where it has one, else its first table (a busier machine).
# The cpu preset is smaller than any release case, so its rows have no release figure.
RELEASE_S = {
    ("paper", "stage-1 forward"): 0.92,
    ("paper", "stage-1 train step"): 2.68,
    ("paper", "stage-2 forward"): 5.45,
    ("paper", "stage-2 train step (frozen phase)"): 56.0,
    ("paper", "stage-2 train step (all parameters)"): 177.0,
}
FROZEN_PHASE_TRAINABLE = ("temporal_encoder", "temporal_head")


def _flops(compiled) -> float:
    analysis = compiled.cost_analysis()
    if isinstance(analysis, (list, tuple)):
        analysis = analysis[0]
    return float(analysis.get("flops", 0.0)) if analysis else 0.0


def measure(fn, args, repeats: int) -> dict:
    """Compile ``fn`` (jitted) for ``args``, warm up once, time ``repeats`` runs; ``output`` is the warm-up's."""
    start = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - start
    output = jax.block_until_ready(compiled(*args))
    runs = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        runs.append(time.perf_counter() - start)
    median = statistics.median(runs)
    flops = _flops(compiled)
    return {"compile_s": compile_s, "median_s": median, "gflops": flops / 1e9, "gflop_per_s": flops / 1e9 / median,
            "output": output}


def _batch(config, stage: int, batch: int):
    """Random (image, depth, intrinsics, unit target quaternion) of the stage's input shapes."""
    image, depth = example_inputs(config, stage, batch=batch)
    keys = jax.random.split(jax.random.key(1), 3)
    target = jax.random.normal(keys[2], (batch, 4))
    return (jax.random.normal(keys[0], image.shape), jax.random.uniform(keys[1], depth.shape),
            example_intrinsics(config, stage, batch), target / jnp.linalg.norm(target, axis=-1, keepdims=True))


def cases(config, stage: int, batch: int = 1):
    """Yield (name, jitted function, args) for the stage's forward and train step at ``batch``."""
    model = build_model(config, stage)
    variables = init_variables(config, stage, jax.random.key(0))
    image, depth, intrinsics, target = _batch(config, stage, batch)
    optimizer = optax.chain(optax.clip_by_global_norm(1.0), optax.adam(1e-4))

    # The solver heads (the cpu preset's regress+solver) need the camera matrix; the others ignore it.
    forward = jax.jit(lambda v, i, d, k: model.apply(v, i, d, train=False, intrinsics=k))
    yield f"stage-{stage} forward", forward, (variables, image, depth, intrinsics)

    def train_step_case(name, loss_fn, trainable):
        def train_step(params, opt_state, batch_stats, i, d, k, key):
            (loss, batch_stats), grads = jax.value_and_grad(loss_fn, has_aux=True)(params, batch_stats, i, d, k, key)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            return optax.apply_updates(params, updates), opt_state, batch_stats, loss

        args = (trainable, optimizer.init(trainable), variables["batch_stats"], image, depth, intrinsics,
                jax.random.key(2))
        return name, jax.jit(train_step), args

    if stage == 1:
        def loss_fn(params, batch_stats, i, d, k, key):
            out, state = model.apply({"params": params, "batch_stats": batch_stats}, i, d, train=True,
                                     intrinsics=k, mutable=["batch_stats"], rngs={"dropout": key})
            return sequence_loss(out.quaternions, target), state["batch_stats"]

        yield train_step_case("stage-1 train step", loss_fn, variables["params"])
        return

    def stage2_loss(frozen: dict, freeze_batch_stats: bool):
        def loss_fn(params, batch_stats, i, d, k, key):
            out, state = model.apply({"params": {**frozen, **params}, "batch_stats": batch_stats}, i, d, train=True,
                                     freeze_batch_stats=freeze_batch_stats, intrinsics=k, mutable=["batch_stats"],
                                     rngs={"dropout": key})
            return jnp.mean(calibration_loss(out.quaternion, target)), state["batch_stats"]
        return loss_fn

    frozen = {k: v for k, v in variables["params"].items() if k not in FROZEN_PHASE_TRAINABLE}
    yield train_step_case("stage-2 train step (frozen phase)", stage2_loss(frozen, True),
                          {k: variables["params"][k] for k in FROZEN_PHASE_TRAINABLE})
    yield train_step_case("stage-2 train step (all parameters)", stage2_loss({}, False), variables["params"])


def matmul_gflop_per_s(size: int = 2048, repeats: int = 5) -> float:
    """This machine's float32 matmul rate (a [size, size] square), to tell a slow machine from slow code."""
    a = jax.random.normal(jax.random.key(0), (size, size))
    return 2 * size**3 / 1e9 / measure(jax.jit(lambda x: x @ x), (a,), repeats)["median_s"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["cpu", "paper"])
    parser.add_argument("--stages", nargs="+", type=int, default=[1, 2])
    parser.add_argument("--repeats", type=int, default=5, help="timed runs per case (cpu preset)")
    parser.add_argument("--paper-repeats", type=int, default=2, help="timed runs per case (paper preset)")
    parser.add_argument("--set", nargs="*", default=[], help="ModelConfig overrides for every preset")
    parser.add_argument("--batch", type=int, default=1, help="samples per call (the release's figures are batch 1)")
    args = parser.parse_args()
    print(f"jax {jax.__version__}, backend {jax.default_backend()}, batch {args.batch}, float32; "
          f"a 2048^2 matmul runs at {matmul_gflop_per_s():.0f} GFLOP/s here (~{MATMUL_CEILING_GFLOPS:.0f} on the "
          f"machine of the release's figures)")
    header = (f"{'preset':<7} {'case':<36} {'compile s':>9} {'median s':>9} {'GFLOP':>8} {'GFLOP/s':>8} "
              f"{'release s':>9} {'speed-up':>8}")
    print(header)
    for preset in args.presets:
        config = override(model_preset(preset), args.set)
        repeats = args.paper_repeats if preset == "paper" else args.repeats
        for stage in args.stages:
            for name, fn, fn_args in cases(config, stage, args.batch):
                r = measure(fn, fn_args, repeats)
                release = RELEASE_S.get((preset, name)) if args.batch == 1 else None
                ratio = f"{release / r['median_s']:.2f}x" if release else ""
                print(f"{preset:<7} {name:<36} {r['compile_s']:>9.1f} {r['median_s']:>9.3f} {r['gflops']:>8.1f} "
                      f"{r['gflop_per_s']:>8.1f} {release if release else '':>9} {ratio:>8}", flush=True)
    print("(the speed-up against the release is only meaningful where the matmul rate above is near the reference's)")


if __name__ == "__main__":
    main()
