"""Round 26, issue 14: float32 against bfloat16 on this CPU (it has AVX512-BF16): a 2048^2 matmul and three of the
cpu preset's convolution shapes at batch 8. Run: `.venv/bin/python experiments/measurements/round26/conv_bfloat16_probe.py`."""
import time, jax, jax.numpy as jnp
def t(f, *a, n=20):
    f(*a).block_until_ready()
    ts=[]
    for _ in range(n):
        s=time.perf_counter(); f(*a).block_until_ready(); ts.append(time.perf_counter()-s)
    ts.sort(); return ts[n//2]*1e3
k=jax.random.PRNGKey(0)
for dt in (jnp.float32, jnp.bfloat16):
    a=jax.random.normal(k,(2048,2048)).astype(dt)
    ms=t(jax.jit(lambda x:x@x),a)
    print(dt.__name__ if hasattr(dt,'__name__') else dt, "matmul 2048", f"{ms:.1f} ms {2*2048**3/ms/1e6:.0f} GFLOP/s")
    for (h,w,c,o,kk) in [(16,32,64,64,3),(8,16,96,64,5),(32,64,3,32,7)]:
        x=jax.random.normal(k,(8,h,w,c)).astype(dt); W=jax.random.normal(k,(kk,kk,c,o)).astype(dt)
        conv=lambda x,W: jax.lax.conv_general_dilated(x,W,(1,1),'SAME',dimension_numbers=('NHWC','HWIO','NHWC'))
        f=jax.jit(conv); g=jax.jit(jax.grad(lambda x,W: conv(x,W).astype(jnp.float32).sum(), argnums=(0,1)))
        fl=2*8*h*w*c*o*kk*kk
        m1=t(f,x,W); m2=t(lambda x,W: g(x,W)[1],x,W)
        print(f"  conv {h}x{w} {c}->{o} k{kk}: fwd {m1:.3f} ms ({fl/m1/1e6:.0f} GFLOP/s), fwd+bwd {m2:.3f} ms")
