"""Round 26, issue 14: the correlation lookup as two small matmuls per pixel (separable bilinear weights) against
the gather-and-blend of `correlation.lookup`, at the cpu and paper shapes: values, gradients, times.
Run: `.venv/bin/python experiments/measurements/round26/lookup_as_matmul.py`."""
import time

import jax
import jax.numpy as jnp

from mamv2xcalib_jax import correlation as C

def _axis_weights(c, size, radius):
    """c [...]: centres -> [..., 2r+1, size] bilinear weights of each window offset over the axis."""
    c0 = jnp.floor(c)
    f = (c - c0)[..., None, None]
    pos = jnp.arange(size, dtype=c.dtype)
    start = c0[..., None] + jnp.arange(-radius, radius + 1, dtype=c.dtype)  # [..., 2r+1]
    d = pos - start[..., None]  # [..., 2r+1, size]
    return jnp.where(d == 0, 1 - f, 0.0) + jnp.where(d == 1, f, 0.0)

def lookup_mm(pyramid, coords, radius):
    b, h, w = pyramid[0].shape[:3]
    out = []
    for level, corr in enumerate(pyramid):
        hl, wl = corr.shape[3:]
        cl = coords / 2**level
        wx = _axis_weights(cl[..., 0], wl, radius)  # [b,h,w,K,wl]
        wy = _axis_weights(cl[..., 1], hl, radius)  # [b,h,w,K,hl]
        t = jnp.einsum("bijyx,bijax->bijya", corr, wx)  # [b,h,w,hl,Kx]
        o = jnp.einsum("bijcy,bijya->bijac", wy, t)  # [b,h,w,Kx,Ky]
        out.append(o.reshape(b, h, w, -1))
    return jnp.concatenate(out, -1)

def timeit(f, *a, n=30):
    jax.block_until_ready(f(*a)); ts=[]
    for _ in range(n):
        s=time.perf_counter(); jax.block_until_ready(f(*a)); ts.append(time.perf_counter()-s)
    return sorted(ts)[n//2]*1e3

for name,(B,H,W,D,L,r) in {"cpu":(8,8,16,48,3,3),"paper":(1,32,64,256,4,4)}.items():
    k=jax.random.PRNGKey(0)
    f1=jax.random.normal(k,(B,H,W,D)); f2=jax.random.normal(jax.random.PRNGKey(1),(B,H,W,D))
    pyr=C.correlation_pyramid(f1,f2,L)
    coords=C.coords_grid(B,H,W)+jax.random.normal(jax.random.PRNGKey(2),(B,H,W,2))*3
    a=jax.jit(lambda p,c: C.lookup(p,c,r))(pyr,coords); m=jax.jit(lambda p,c: lookup_mm(p,c,r))(pyr,coords)
    print(name, "max diff", float(jnp.abs(a-m).max()), "scale", float(jnp.abs(a).max()))
    for lab,fn in (("gather",C.lookup),("matmul",lookup_mm)):
        fwd=jax.jit(lambda p,c,fn=fn: fn(p,c,r))
        g=jax.jit(lambda p,c,fn=fn: jax.grad(lambda p: (fn(p,c,r)**2).sum())(p))
        gc=jax.jit(lambda p,c,fn=fn: jax.grad(lambda c: (fn(p,c,r)**2).sum())(c))
        print(f"  {lab}: fwd {timeit(fwd,pyr,coords):.3f} ms, grad wrt pyramid {timeit(g,pyr,coords):.3f} ms")
    ga=jax.jit(lambda p,c: jax.grad(lambda p,c: (C.lookup(p,c,r)**2).sum(), argnums=(0,1))(p,c))(pyr,coords)
    gm=jax.jit(lambda p,c: jax.grad(lambda p,c: (lookup_mm(p,c,r)**2).sum(), argnums=(0,1))(p,c))(pyr,coords)
    print("  grad diffs", [float(jnp.abs(x-y).max()) for x,y in zip(jax.tree.leaves(ga), jax.tree.leaves(gm))])
