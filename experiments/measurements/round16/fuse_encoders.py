"""Two RGB trunks (RGB + context) separately vs one nn.vmap'd pair (grouped convs). fwd+bwd timing."""
import sys, time
import jax, jax.numpy as jnp, flax.linen as nn
from mamv2xcalib_jax.models.encoders import ResNetFPN

widths, out, B, H, W = {
    "cpu": ((16, 24, 32, 48), 48, 8, 64, 128),
    "paper": ((64, 128, 256, 512), 256, 1, 256, 512)}[sys.argv[1]]

class Separate(nn.Module):
    @nn.compact
    def __call__(self, x):
        a = ResNetFPN(widths, out, "rgb", name="a")(x, True)
        b = ResNetFPN(widths, out, "rgb", name="b")(x, True)
        return a, b

class Fused(nn.Module):
    @nn.compact
    def __call__(self, x):
        V = nn.vmap(ResNetFPN, variable_axes={"params": 0, "batch_stats": 0}, split_rngs={"params": True},
                    in_axes=(None, None), out_axes=0, axis_size=2)
        y = V(widths, out, "rgb", name="v")(x, True)
        return y[0], y[1]

x = jax.random.normal(jax.random.PRNGKey(0), (B, H, W, 3))
def make(m):
    v = m.init(jax.random.PRNGKey(1), x)
    def loss(p):
        (a, b), _ = m.apply({"params": p, "batch_stats": v["batch_stats"]}, x, mutable=["batch_stats"])
        return jnp.sum(a * a) + jnp.sum(b)
    f = jax.jit(jax.value_and_grad(loss))
    jax.block_until_ready(f(v["params"]))
    return f, v["params"]
fs = {"sep": make(Separate()), "fused": make(Fused())}
times = {k: [] for k in fs}
for r in range(int(sys.argv[2]) if len(sys.argv) > 2 else 15):
    for k, (f, p) in fs.items():
        t = time.perf_counter(); jax.block_until_ready(f(p)); times[k].append(time.perf_counter() - t)
import statistics
for k, v in times.items():
    print(k, "median ms %.1f" % (1000 * statistics.median(v)), "min %.1f" % (1000 * min(v)))
