"""VideoMamba's bidirectional ("v2") Mamba block, [batch, L, d_model] -> same.

The forward and backward directions share in_proj (x and the gate z) and out_proj; each has its
own depthwise causal conv1d, x_proj, dt_proj, A_log and D. The backward direction runs on the
time-flipped x and z (flipped before its conv), so its output at t depends only on steps >= t:
``out = out_proj(y_forward + flip(y_backward))``.
"""

from __future__ import annotations

import math

import flax.linen as nn
import jax
import jax.numpy as jnp

from mamv2xcalib_jax import ssm
from mamv2xcalib_jax.models.config import MambaConfig
from mamv2xcalib_jax.models.layers import drop_path, torch_default_init, trunc_normal_init


def inverse_softplus_dt_bias(dt_min: float = 1e-3, dt_max: float = 0.1, floor: float = 1e-4):
    """Mamba's dt-bias init: softplus(bias) = dt, dt log-uniform in [dt_min, dt_max] (>= floor)."""

    def init(key, shape, dtype=jnp.float32):
        u = jax.random.uniform(key, shape, jnp.float32)
        dt = jnp.exp(u * (math.log(dt_max) - math.log(dt_min)) + math.log(dt_min))
        dt = jnp.maximum(dt, floor)
        return (dt + jnp.log(-jnp.expm1(-dt))).astype(dtype)

    return init


class RMSNorm(nn.Module):
    """x * rsqrt(mean(x^2) + eps) * weight over the last axis (weight only, no bias)."""

    eps: float = 1e-5

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        weight = self.param("weight", nn.initializers.ones, (x.shape[-1],))
        x32 = x.astype(jnp.float32)
        normed = x32 * jax.lax.rsqrt(jnp.mean(x32 * x32, axis=-1, keepdims=True) + self.eps)
        return (normed * weight).astype(x.dtype)


class SSMBranch(nn.Module):
    """One direction of the mixer: conv1d, SiLU, x_proj, dt_proj, selective scan gated by silu(z).

    x, z [batch, L, d_inner] -> y [batch, L, d_inner].
    """

    config: MambaConfig

    @nn.compact
    def __call__(self, x: jax.Array, z: jax.Array) -> jax.Array:
        sizes = self.config
        d_inner = x.shape[-1]
        # PyTorch Conv1d default init: uniform(+-1/sqrt(fan_in)), fan_in = d_conv (depthwise).
        bound = 1.0 / math.sqrt(sizes.d_conv)
        uniform = lambda key, shape: jax.random.uniform(key, shape, jnp.float32, -bound, bound)  # noqa: E731
        conv_weight = self.param("conv1d_weight", uniform, (sizes.d_conv, d_inner))
        conv_bias = self.param("conv1d_bias", uniform, (d_inner,))
        x = nn.silu(ssm.causal_conv1d(x, conv_weight, conv_bias))
        x_dbl = nn.Dense(sizes.dt_rank + 2 * sizes.d_state, use_bias=False, kernel_init=trunc_normal_init,
                         name="x_proj")(x)
        dt, b, c = jnp.split(x_dbl, [sizes.dt_rank, sizes.dt_rank + sizes.d_state], axis=-1)
        dt = nn.Dense(d_inner, use_bias=False, kernel_init=trunc_normal_init, name="dt_proj")(dt)
        bias_init = inverse_softplus_dt_bias() if sizes.dt_bias_init == "inverse_softplus" else nn.initializers.zeros
        dt_bias = self.param("dt_proj_bias", bias_init, (d_inner,))
        a_log = self.param(
            "A_log",
            lambda key, shape: jnp.log(jnp.broadcast_to(jnp.arange(1, shape[1] + 1, dtype=jnp.float32), shape)),
            (d_inner, sizes.d_state),
        )
        d_skip = self.param("D", nn.initializers.ones, (d_inner,))
        return ssm.selective_scan(
            x, dt, -jnp.exp(a_log), b, c, D=d_skip, z=z, delta_bias=dt_bias, delta_softplus=True,
            method=sizes.scan_method,
        )


class BiMambaMixer(nn.Module):
    """Bidirectional Mamba mixer. [batch, L, d_model] -> [batch, L, d_model].

    ``config.depth`` (the number of blocks) scales out_proj's init by 1/sqrt(depth), as VideoMamba does.
    """

    config: MambaConfig = MambaConfig()

    @nn.compact
    def __call__(self, hidden: jax.Array) -> jax.Array:
        d_model = hidden.shape[-1]
        d_inner = self.config.expand * d_model
        xz = nn.Dense(2 * d_inner, use_bias=False, kernel_init=trunc_normal_init, name="in_proj")(hidden)
        x, z = jnp.split(xz, 2, axis=-1)
        y_forward = SSMBranch(self.config, name="forward")(x, z)
        y_backward = SSMBranch(self.config, name="backward")(jnp.flip(x, axis=1), jnp.flip(z, axis=1))
        depth = self.config.depth
        scaled = lambda key, shape, dtype=jnp.float32: torch_default_init(key, shape, dtype) / math.sqrt(depth)  # noqa: E731
        return nn.Dense(d_model, use_bias=False, kernel_init=scaled, name="out_proj")(
            y_forward + jnp.flip(y_backward, axis=1)
        )


class MambaBlock(nn.Module):
    """Pre-norm residual block (scanned over depth): residual + drop_path(mixer(RMSNorm(residual))).

    residual [batch, L, d_model] (kept in float32), drop-path ``rate`` -> (residual, None).
    """

    config: MambaConfig
    deterministic: bool

    @nn.compact
    def __call__(self, residual: jax.Array, rate: jax.Array):
        hidden = BiMambaMixer(self.config, name="mixer")(RMSNorm(name="norm")(residual))
        return residual + drop_path(self, hidden, rate, self.deterministic), None
