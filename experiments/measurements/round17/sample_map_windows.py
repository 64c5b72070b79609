"""The refinement's bilinear lookup (objective.sample_map) read as one 2x2 window per lookup (a gather of slices)
instead of four corner gathers: the same values and pixel gradients bit for bit, timed on the gradient of
32 x 4,096 lookups into a 4 x 1200 x 1920 map. Run: .venv/bin/python experiments/measurements/round17/sample_map_windows.py"""
import jax, jax.numpy as jnp, numpy as np, time
from mamv2xcalib_jax.refinement.objective import sample_map as old

def new(values, pixels, channel=None):
    if values.ndim == 2:
        values, channel = values[None], jnp.zeros(pixels.shape[:-1], jnp.int32)
    _, h, w = values.shape
    if h < 2 or w < 2:
        values = jnp.pad(values, ((0, 0), (0, max(0, 2 - h)), (0, max(0, 2 - w))))
        h, w = values.shape[1:]
    x = pixels[..., 0] - 0.5
    y = pixels[..., 1] - 0.5
    x0 = jnp.floor(x)
    y0 = jnp.floor(y)
    fx = x - x0
    fy = y - y0
    x0 = x0.astype(jnp.int32)
    y0 = y0.astype(jnp.int32)
    row = jnp.clip(y0, 0, h - 2)
    col = jnp.clip(x0, 0, w - 2)
    window = lambda c, r, k: jax.lax.dynamic_slice(values, (c, r, k), (1, 2, 2))[0]
    windows = jax.vmap(window)(channel.reshape(-1), row.reshape(-1), col.reshape(-1)).reshape(row.shape + (2, 2))

    def corner(dy, dx):
        r, c = y0 + dy, x0 + dx
        inside = (r >= 0) & (r < h) & (c >= 0) & (c < w)
        top, bottom = (jnp.where(c - col == 0, windows[..., i, 0], windows[..., i, 1]) for i in (0, 1))
        return jnp.where(inside, jnp.where(r - row == 0, top, bottom), 0.0)

    top = corner(0, 0) * (1 - fx) + corner(0, 1) * fx
    bottom = corner(1, 0) * (1 - fx) + corner(1, 1) * fx
    return top * (1 - fy) + bottom * fy

rng = np.random.default_rng(0)
for (C, h, w) in ((4, 1200, 1920), (1, 1, 5), (2, 3, 1), (4, 80, 128)):
    values = jnp.asarray(rng.normal(size=(C, h, w)), jnp.float32)
    n = 100000
    pixels = jnp.asarray(np.stack([rng.uniform(-3, w + 3, n), rng.uniform(-3, h + 3, n)], -1), jnp.float32)
    ch = jnp.asarray(rng.integers(0, C, n), jnp.int32)
    a = jax.jit(old)(values, pixels, ch); b = jax.jit(new)(values, pixels, ch)
    ga = jax.jit(jax.grad(lambda p: old(values, p, ch).sum()))(pixels); gb = jax.jit(jax.grad(lambda p: new(values, p, ch).sum()))(pixels)
    gva = jax.jit(jax.grad(lambda v: old(v, pixels, ch).sum()))(values); gvb = jax.jit(jax.grad(lambda v: new(v, pixels, ch).sum()))(values)
    print((C, h, w), "values equal", bool(jnp.all(a == b)), "grad px equal", bool(jnp.all(ga == gb)), "grad values max diff", float(jnp.max(jnp.abs(gva - gvb))))
values = jnp.asarray(rng.normal(size=(4, 1200, 1920)), jnp.float32)
for name, f in (("old", old), ("new", new)):
    g = jax.jit(jax.vmap(jax.grad(lambda p: f(values, p, ch).sum()), in_axes=0))
    P = jnp.asarray(np.stack([rng.uniform(0, 1920, (32, 4096)), rng.uniform(0, 1200, (32, 4096))], -1), jnp.float32)
    ch = jnp.asarray(rng.integers(0, 4, (32, 4096)), jnp.int32)
    g = jax.jit(jax.grad(lambda p: f(values, p, ch).sum()))
    jax.block_until_ready(g(P)); t = time.perf_counter()
    for _ in range(20): jax.block_until_ready(g(P))
    print(name, "grad of 32x4096 lookups: %.2f ms" % ((time.perf_counter() - t) / 20 * 1e3))
