"""Round 12: rotate_points as a matmul or as three broadcast multiply-adds, 64 rotations vmapped over one
20,000-point cloud (the refinement's kind of call): forward and gradient, median of 30 jitted runs.

Run: .venv/bin/python experiments/measurements/round12/rotate_points_grad.py"""
import jax, jax.numpy as jnp, time, statistics
def t(f,*a,n=30):
    f=jax.jit(f); jax.block_until_ready(f(*a)); r=[]
    for _ in range(n):
        s=time.perf_counter(); jax.block_until_ready(f(*a)); r.append(time.perf_counter()-s)
    return statistics.median(r)*1e3
mat = lambda R, p: p @ jnp.swapaxes(R, -1, -2)
def ew(R, p):
    R = R[..., None, :, :]; return sum(p[..., j:j+1] * R[..., j] for j in range(3))
k=jax.random.key(0); p=jax.random.normal(k,(20000,3)); R=jnp.tile(jnp.eye(3),(64,1,1))
for name,f in [("matmul",mat),("elementwise",ew)]:
    obj=lambda R: jnp.sum(jnp.tanh(jax.vmap(f, in_axes=(0,None))(R, p)))
    print(name, "vmap64 fwd %.2f ms"%t(obj,R), "grad %.2f ms"%t(jax.grad(obj),R), "single grad %.2f ms"%t(jax.grad(lambda r: jnp.sum(jnp.tanh(f(r,p)))), R[0]))
