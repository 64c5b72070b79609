"""Round 12: three routes of each convolution shape of the cpu preset (batch 8), forward and forward +
backward (gradients of sum(sin(conv)) with respect to input and kernel), median of 60 jitted runs.

Run from the project root: PYTHONPATH=. .venv/bin/python experiments/measurements/round12/conv_routes.py
(output: conv_routes.txt beside this file)."""
import statistics
import time

import jax
import jax.numpy as jnp

from mamv2xcalib_jax.models.layers import conv_with_tap_weight_gradient, _nhwc_conv

def im2col_conv(x, k, strides, padding):
    kh, kw, c, o = k.shape
    sh, sw = strides
    p = jnp.pad(x, ((0,0), padding[0], padding[1], (0,0)))
    oh = (p.shape[1] - kh)//sh + 1; ow = (p.shape[2] - kw)//sw + 1
    cols = [p[:, i:i+(oh-1)*sh+1:sh, j:j+(ow-1)*sw+1:sw] for i in range(kh) for j in range(kw)]
    patches = jnp.concatenate(cols, -1) if len(cols) > 1 else cols[0]
    return jnp.einsum("bhwc,co->bhwo", patches, k.reshape(kh*kw*c, o))

VARIANTS = {"xla": lambda x,k,s,p: _nhwc_conv(x,k,s,p), "taps": conv_with_tap_weight_gradient, "im2col": im2col_conv}
def t(fn, *a, n=60):
    f = jax.jit(fn); jax.block_until_ready(f(*a))
    r=[]
    for _ in range(n):
        s=time.perf_counter(); jax.block_until_ready(f(*a)); r.append(time.perf_counter()-s)
    return statistics.median(r)*1e3
cases = [  # name, x shape, kernel shape, strides
 ("gru 1x5 64->32", (8,8,16,64), (1,5,64,32), (1,1)),
 ("gru 5x1 64->32", (8,8,16,64), (5,1,64,32), (1,1)),
 ("gru ctx 1x5 32->32", (8,8,16,32), (1,5,32,32), (1,1)),
 ("motion c2 3x3 48->32", (8,8,16,48), (3,3,48,32), (1,1)),
 ("motion f1 7x7 2->32", (8,8,16,2), (7,7,2,32), (1,1)),
 ("motion f2 3x3 32->16", (8,8,16,32), (3,3,32,16), (1,1)),
 ("motion conv 3x3 48->30", (8,8,16,48), (3,3,48,30), (1,1)),
 ("flowhead 3x3 32->48", (8,8,16,32), (3,3,32,48), (1,1)),
 ("flowhead 3x3 48->2", (8,8,16,48), (3,3,48,2), (1,1)),
 ("enc stem 7x7/2 3->16", (8,64,128,3), (7,7,3,16), (2,2)),
 ("enc l1 3x3 16->16", (8,16,32,16), (3,3,16,16), (1,1)),
 ("enc l2a 3x3/2 16->24", (8,16,32,16), (3,3,16,24), (2,2)),
 ("enc l2 3x3 24->24", (8,8,16,24), (3,3,24,24), (1,1)),
 ("enc l3 3x3 32->32", (8,4,8,32), (3,3,32,32), (1,1)),
 ("enc l4 3x3 48->48", (8,2,4,48), (3,3,48,48), (1,1)),
]
key = jax.random.key(0)
print(f"{'case':<24}" + "".join(f"{v+' fwd':>12}{v+' f+b':>12}" for v in VARIANTS))
for name, xs, ks, st in cases:
    x = jax.random.normal(key, xs); k = jax.random.normal(key, ks) * 0.1
    pad = tuple((kk//2, kk//2) for kk in ks[:2])
    row = f"{name:<24}"
    ref = None
    for v, fn in VARIANTS.items():
        fwd = lambda x,k,fn=fn: fn(x,k,st,pad)
        y = jax.jit(fwd)(x,k)
        if ref is None: ref = y
        assert jnp.allclose(y, ref, atol=1e-3, rtol=1e-3), (name, v)
        g = jax.grad(lambda x,k,fn=fn: jnp.sum(jnp.sin(fn(x,k,st,pad))), argnums=(0,1))
        row += f"{t(fwd,x,k):>12.3f}{t(g,x,k):>12.3f}"
    print(row, flush=True)
