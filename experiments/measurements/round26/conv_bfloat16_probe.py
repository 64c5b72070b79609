"""Round 26, issue 14: float32 against bfloat16 on this CPU (it has AVX512-BF16): a 2048^2 matmul and three of the
cpu preset's convolution shapes at batch 8, timed by `experiments/bench_model.measure`.
Run: `.venv/bin/python -m experiments.measurements.round26.conv_bfloat16_probe` (conv_bfloat16_probe.txt)."""

import jax
import jax.numpy as jnp

from experiments.bench_model import measure

REPEATS = 20
# (rows, cols, in channels, out channels, kernel) at batch 8: a layer-2 3x3, a GRU-like 5x5, the RGB stem's 7x7.
SHAPES = [(16, 32, 64, 64, 3), (8, 16, 96, 64, 5), (32, 64, 3, 32, 7)]


def conv(x, w):
    return jax.lax.conv_general_dilated(x, w, (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC"))


def weight_gradient(x, w):
    return jax.grad(lambda w: conv(x, w).astype(jnp.float32).sum())(w)


key = jax.random.key(0)
for dtype in (jnp.float32, jnp.bfloat16):
    a = jax.random.normal(key, (2048, 2048)).astype(dtype)
    ms = measure(jax.jit(lambda x: x @ x), (a,), REPEATS)["median_s"] * 1e3
    print(f"{jnp.dtype(dtype).name} matmul 2048: {ms:.1f} ms, {2 * 2048**3 / ms / 1e6:.0f} GFLOP/s")
    for rows, cols, cin, cout, k in SHAPES:
        x = jax.random.normal(key, (8, rows, cols, cin)).astype(dtype)
        w = jax.random.normal(key, (k, k, cin, cout)).astype(dtype)
        forward = measure(jax.jit(conv), (x, w), REPEATS)["median_s"] * 1e3
        gradient = measure(jax.jit(weight_gradient), (x, w), REPEATS)["median_s"] * 1e3
        gflop = 2 * 8 * rows * cols * cin * cout * k * k / 1e9
        print(f"  conv {rows}x{cols} {cin}->{cout} k{k}: forward {forward:.3f} ms ({gflop / forward * 1e3:.0f} GFLOP/s), "
              f"weight gradient {gradient:.3f} ms")
