"""Where a stage-1 train step's time goes: each part of the flow network jitted on its own.

Parts: the three encoders (ResNet-18 + FPN), the update loop (correlation lookup, motion
encoder, ConvGRU, flow head, ``iters`` times) and the correlation pyramid; for each, the forward
and the forward + backward (gradients of a sum of squares with respect to the part's
parameters and inputs), median of ``--repeats`` runs after a warm-up, inputs drawn at random at
the preset's sizes.

Run (from the project root): ``.venv/bin/python -m experiments.profile_train_step [--preset paper] [--batch 1]
[--repeats 3] [--set field=value ...]``. The numbers are in experiments/RESULTS.md ("Round 4").
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp

from experiments.bench_model import measure
from mamv2xcalib_jax import correlation
from mamv2xcalib_jax.config import override
from mamv2xcalib_jax.models.config import model_preset
from mamv2xcalib_jax.models.encoders import ResNetFPN
from mamv2xcalib_jax.models.update import UpdateBlock


def squares(fn, arity: int):
    """The gradient of sum(fn(...)**2) with respect to its first ``arity`` arguments."""
    return jax.grad(lambda *args: sum(jnp.sum(x**2) for x in jax.tree.leaves(fn(*args))), argnums=tuple(range(arity)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper")
    parser.add_argument("--batch", type=int, default=1)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--set", nargs="*", default=[], help="ModelConfig overrides")
    args = parser.parse_args()
    c = override(model_preset(args.preset), args.set)
    keys = iter(jax.random.split(jax.random.key(0), 12))
    n, h, w = args.batch, c.height // 8, c.width // 8
    image = jax.random.normal(next(keys), (n, c.height, c.width, 3))
    depth = jax.random.uniform(next(keys), (n, c.height, c.width, 1))
    print(f"{args.preset} preset, batch {n}, {c.height}x{c.width}, {c.iters(1)} iterations")

    def report(name: str, forward, *inputs) -> None:
        seconds = [measure(jax.jit(fn), inputs, args.repeats)["median_s"] for fn in (forward, squares(forward, len(inputs)))]
        print(f"{name:<16} forward {seconds[0]:.3f} s   forward+backward {seconds[1]:.3f} s", flush=True)

    for name, encoder, x in [("rgb encoder", ResNetFPN(c.encoder_widths, c.feature_dim, "rgb"), image),
                             ("context encoder", ResNetFPN(c.encoder_widths, c.hidden_dim + c.context_dim, "rgb"), image),
                             ("depth encoder", ResNetFPN(c.encoder_widths, c.feature_dim, "depth"), depth)]:
        variables = encoder.init(next(keys), x, False)

        def encode(params, x_, encoder=encoder, stats=variables.get("batch_stats", {})):
            return encoder.apply({"params": params, "batch_stats": stats}, x_, True, mutable=["batch_stats"])[0]

        report(name, encode, variables["params"], x)

    fmap1, fmap2 = (jax.random.normal(next(keys), (n, h, w, c.feature_dim)) for _ in range(2))
    context = jax.random.normal(next(keys), (n, h, w, c.context_dim))
    net = jnp.tanh(jax.random.normal(next(keys), (n, h, w, c.hidden_dim)))
    coords0 = correlation.coords_grid(n, h, w)
    mode = "pyramid" if c.correlation == "materialised" else "on_demand"
    loop = UpdateBlock(c.motion_dims, c.hidden_dim, c.context_dim, c.flow_head_dim, mode, c.corr_levels,
                       c.corr_radius, c.iters(1), c.gru_unroll)

    def corr_source(f1, f2):
        return correlation.correlation_pyramid(f1, f2, c.corr_levels) if mode == "pyramid" else (f1, f2)

    def refine(params, f1, f2, context_, net_):
        return loop.apply({"params": params}, net_, coords0, context_, corr_source(f1, f2))[1][0]

    params = loop.init(next(keys), net, coords0, context, corr_source(fmap1, fmap2))["params"]
    report(f"update loop ({mode})", refine, params, fmap1, fmap2, context, net)
    report("corr pyramid", lambda f1, f2: correlation.correlation_pyramid(f1, f2, c.corr_levels), fmap1, fmap2)


if __name__ == "__main__":
    main()
