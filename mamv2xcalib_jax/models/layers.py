"""Initialisers, the drop-path helper and the convolution routes shared by the model modules."""

from __future__ import annotations

import functools

import flax.linen as nn
import jax
import jax.numpy as jnp

# PyTorch's default conv/linear init (kaiming uniform, a = sqrt(5)): uniform with variance 1/(3 fan_in).
torch_default_init = nn.initializers.variance_scaling(1.0 / 3.0, "fan_in", "uniform")
# timm / VideoMamba linear init.
trunc_normal_init = nn.initializers.truncated_normal(0.02)


def drop_path(module: nn.Module, x: jax.Array, rate: jax.Array, deterministic: bool) -> jax.Array:
    """Stochastic depth: zero a whole sample's residual with probability ``rate``, scale by 1/(1-rate).

    x [batch, ...]; ``rate`` a scalar (may be traced, e.g. scanned over depth); draws from the
    module's "dropout" rng when not ``deterministic``.
    """
    if deterministic:
        return x
    keep = 1.0 - rate
    mask = jax.random.bernoulli(module.make_rng("dropout"), keep, (x.shape[0],) + (1,) * (x.ndim - 1))
    return jnp.where(mask, x / keep, 0.0)


_NHWC_HWIO = ((0, 3, 1, 2), (3, 2, 0, 1), (0, 3, 1, 2))
# Below this many input channels the per-tap matmuls are too thin: at the cpu preset (32-48
# channels, batch 8) XLA's own weight gradient was as fast or faster.
_TAPS_MIN_CHANNELS = 64


def conv_general_dilated(lhs, rhs, window_strides, padding, lhs_dilation=None, rhs_dilation=None,
                         dimension_numbers=None, feature_group_count=1, precision=None):
    """``lax.conv_general_dilated`` for ``nn.Conv(conv_general_dilated=...)``, NHWC x HWIO.

    Plain (undilated, ungrouped) NHWC convolutions take faster routes on XLA:CPU, exact up to
    float summation order:
    - a 1x1 kernel runs as a strided slice and a matmul (the conv op's forward + backward took
      2.6x the matmul's: 10.4 vs 4.0 ms, 32x64, 128 -> 256 channels);
    - a larger kernel on at least 64 input channels keeps XLA's convolution forward and input
      gradient, but its weight gradient is a sum of one matmul per kernel tap (:func:`conv_with_tap_weight_gradient`): XLA:CPU's
      own filter gradient took 4x as long on the update block's 5x1 GRU kernels.
    Other convolutions pass through unchanged.
    """
    plain = (
        all(d == 1 for d in (lhs_dilation or ()) + (rhs_dilation or ()))
        and feature_group_count == 1
        and lhs.ndim == 4
        and tuple(dimension_numbers) == _NHWC_HWIO
    )
    padding = tuple(tuple(p) for p in padding) if not isinstance(padding, str) else padding
    if plain and rhs.shape[:2] == (1, 1) and padding == ((0, 0), (0, 0)):
        sh, sw = window_strides
        return jnp.einsum("bhwc,co->bhwo", lhs[:, ::sh, ::sw], rhs[0, 0], precision=precision)
    if plain and not isinstance(padding, str) and lhs.shape[-1] >= _TAPS_MIN_CHANNELS and precision is None:
        return conv_with_tap_weight_gradient(lhs, rhs, tuple(window_strides), padding)
    return jax.lax.conv_general_dilated(
        lhs, rhs, window_strides, padding, lhs_dilation=lhs_dilation, rhs_dilation=rhs_dilation,
        dimension_numbers=dimension_numbers, feature_group_count=feature_group_count,
        precision=precision,
    )


def _nhwc_conv(x: jax.Array, kernel: jax.Array, strides: tuple[int, int], padding) -> jax.Array:
    return jax.lax.conv_general_dilated(x, kernel, strides, padding, dimension_numbers=("NHWC", "HWIO", "NHWC"))


@functools.partial(jax.custom_vjp, nondiff_argnums=(2, 3))
def conv_with_tap_weight_gradient(x: jax.Array, kernel: jax.Array, strides: tuple[int, int],
                                  padding: tuple[tuple[int, int], tuple[int, int]]) -> jax.Array:
    """A 2-D convolution whose weight gradient is one matmul per kernel tap.

    Args: x [B, H, W, C]; kernel [kh, kw, C, O]; strides (sh, sw); padding ((top, bottom),
    (left, right)). Returns [B, H', W', O], XLA's convolution. Its gradient: the input's is XLA's
    (a transposed convolution), the kernel's is d kernel[i, j] = sum over b, h, w of
    x_padded[b, h*sh + i, w*sw + j, :]^T dy[b, h, w, :].
    """
    return _nhwc_conv(x, kernel, strides, padding)


def _tap_forward(x, kernel, strides, padding):
    return _nhwc_conv(x, kernel, strides, padding), (x, kernel)


def _tap_backward(strides, padding, residuals, dy):
    x, kernel = residuals
    kh, kw = kernel.shape[:2]
    (sh, sw), (out_h, out_w) = strides, dy.shape[1:3]
    dx = jax.vjp(lambda x_: _nhwc_conv(x_, kernel, strides, padding), x)[1](dy)[0]
    padded = jnp.pad(x, ((0, 0), padding[0], padding[1], (0, 0)))
    taps = [
        jnp.einsum("bhwc,bhwo->co", padded[:, i : i + (out_h - 1) * sh + 1 : sh, j : j + (out_w - 1) * sw + 1 : sw], dy)
        for i in range(kh) for j in range(kw)
    ]
    return dx, jnp.stack(taps).reshape(kernel.shape)


conv_with_tap_weight_gradient.defvjp(_tap_forward, _tap_backward)
