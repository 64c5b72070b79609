import time, jax, jax.numpy as jnp, numpy as np
from mamv2xcalib_jax import correlation as C

def hat_weights(centre, size, radius):
    # centre [...]: sample centres; returns [..., 2r+1, size] bilinear weights of offsets -r..r
    offs = jnp.arange(-radius, radius + 1, dtype=centre.dtype)
    pos = jnp.arange(size, dtype=centre.dtype)
    s = centre[..., None] + offs  # [..., 2r+1]
    return jnp.maximum(0.0, 1.0 - jnp.abs(s[..., None] - pos))

def lookup_sep(pyramid, coords, radius):
    out = []
    for level, corr in enumerate(pyramid):
        h, w = corr.shape[3:]
        c = coords / 2**level
        wx = hat_weights(c[..., 0], w, radius)  # [B,H,W,K,w]
        wy = hat_weights(c[..., 1], h, radius)  # [B,H,W,K,h]
        tmp = (corr[..., None, :, :] * wx[..., :, None, :]).sum(-1)
        o = (tmp[..., :, None, :] * wy[..., None, :, :]).sum(-1)
        out.append(o.reshape(o.shape[:3] + (-1,)))
    return jnp.concatenate(out, -1)

rng = np.random.default_rng(0)
B,H,W,D = 8,8,16,64
f1 = jnp.asarray(rng.normal(size=(B,H,W,D)), jnp.float32); f2 = jnp.asarray(rng.normal(size=(B,H,W,D)), jnp.float32)
pyr = C.correlation_pyramid(f1, f2, 3)
coords = C.coords_grid(B,H,W) + jnp.asarray(rng.uniform(-6, 6, (B,H,W,2)), jnp.float32)
a = C.lookup(pyr, coords, 3); b = lookup_sep(pyr, coords, 3)
print("max diff", float(jnp.abs(a-b).max()), float(jnp.abs(a).max()))
for name, fn in (("gather", C.lookup), ("sep", lookup_sep)):
    def loss(p, fn=fn):
        return jnp.sum(jnp.sin(fn(p, coords, 3)))
    g = jax.jit(jax.grad(loss)); f = jax.jit(lambda p, fn=fn: fn(p, coords, 3))
    ga = g(pyr); jax.block_until_ready(ga)
    jax.block_until_ready(f(pyr))
    for rep in range(3):
        t=time.perf_counter()
        for _ in range(50): r = f(pyr)
        jax.block_until_ready(r); tf=(time.perf_counter()-t)/50
        t=time.perf_counter()
        for _ in range(50): r = g(pyr)
        jax.block_until_ready(r); tg=(time.perf_counter()-t)/50
        print(name, f"fwd {tf*1e3:.3f} ms  grad {tg*1e3:.3f} ms")
ga = jax.grad(lambda p: jnp.sum(jnp.sin(C.lookup(p, coords, 3))))(pyr)
gb = jax.grad(lambda p: jnp.sum(jnp.sin(lookup_sep(p, coords, 3))))(pyr)
print("grad diff", max(float(jnp.abs(x-y).max()) for x,y in zip(ga,gb)))
