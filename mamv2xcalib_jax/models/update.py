"""RAFT's basic update block and the iteration loop around it (NHWC, 1/8 resolution).

The loop is one update step run through ``nn.scan`` with its parameters broadcast, so it is
traced once for any number of iterations; each step restarts the gradient at the coordinates
(``stop_gradient``) as RAFT does, and the scan returns every iteration's cumulative flow. The
context's share of the GRU convolutions is computed once, before the loop.
"""

from __future__ import annotations

from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp

from mamv2xcalib_jax import correlation
from mamv2xcalib_jax.models.layers import conv_general_dilated, torch_default_init


def _conv(features: int, kernel: tuple[int, int], name: str) -> nn.Conv:
    padding = tuple((k // 2, k // 2) for k in kernel)
    return nn.Conv(features, kernel, padding=padding, kernel_init=torch_default_init,
                   conv_general_dilated=conv_general_dilated, name=name)


class MotionEncoder(nn.Module):
    """RAFT BasicMotionEncoder: (flow [B,h,w,2], corr [B,h,w,C]) -> [B,h,w,dims[4]] (last 2 = flow)."""

    dims: tuple[int, ...] = (256, 192, 128, 64, 128)

    @nn.compact
    def __call__(self, flow: jax.Array, corr: jax.Array) -> jax.Array:
        c1, c2, f1, f2, out = self.dims
        cor = nn.relu(_conv(c1, (1, 1), "convc1")(corr))
        cor = nn.relu(_conv(c2, (3, 3), "convc2")(cor))
        flo = nn.relu(_conv(f1, (7, 7), "convf1")(flow))
        flo = nn.relu(_conv(f2, (3, 3), "convf2")(flo))
        motion = nn.relu(_conv(out - 2, (3, 3), "conv")(jnp.concatenate([cor, flo], axis=-1)))
        return jnp.concatenate([motion, flow], axis=-1)


class _ConvWeights(nn.Module):
    """The kernel [kh, kw, in, out] and bias [out] of one convolution, named as ``nn.Conv`` names them."""

    kernel_size: tuple[int, int]
    in_features: int
    features: int

    @nn.compact
    def __call__(self) -> tuple[jax.Array, jax.Array]:
        kernel = self.param("kernel", torch_default_init, (*self.kernel_size, self.in_features, self.features))
        return kernel, self.param("bias", nn.initializers.zeros, (self.features,))


def _same_conv(x: jax.Array, kernel: jax.Array) -> jax.Array:
    """Stride-1 'same' convolution of [B, h, w, C] with [kh, kw, C, O] (odd kh, kw) -> [B, h, w, O]."""
    kh, kw = kernel.shape[:2]
    padding = ((kh // 2, kh // 2), (kw // 2, kw // 2))
    numbers = jax.lax.conv_dimension_numbers(x.shape, kernel.shape, ("NHWC", "HWIO", "NHWC"))
    return conv_general_dilated(x, kernel, (1, 1), padding, dimension_numbers=numbers)


class SepConvGRU(nn.Module):
    """Separable ConvGRU: a 1x5 then a 5x1 GRU update of h [B,h,w,hidden] from x [B,h,w,input_dim].

    The input is [fixed, varying]: its first ``fixed_dim`` channels (the context) are the same in
    every iteration, so their share of the six convolutions (and the biases) is computed once by
    :meth:`fixed_input_terms` and passed to each step; this is exact, the convolutions being
    linear. The kernels are [k, input rows [h, fixed, varying], hidden], as in RAFT.
    """

    hidden_dim: int = 128
    fixed_dim: int = 128
    input_dim: int = 256

    def setup(self) -> None:
        rows = self.hidden_dim + self.input_dim
        self.convz1, self.convr1, self.convq1 = (_ConvWeights((1, 5), rows, self.hidden_dim) for _ in range(3))
        self.convz2, self.convr2, self.convq2 = (_ConvWeights((5, 1), rows, self.hidden_dim) for _ in range(3))

    def _gates(self):
        return ((self.convz1, self.convr1, self.convq1), (self.convz2, self.convr2, self.convq2))

    def fixed_input_terms(self, fixed: jax.Array) -> tuple[jax.Array, ...]:
        """fixed [B,h,w,fixed_dim] -> six [B,h,w,hidden] terms (z, r, q of each direction), biases included."""
        rows = slice(self.hidden_dim, self.hidden_dim + self.fixed_dim)
        return tuple(_same_conv(fixed, kernel[:, :, rows]) + bias
                     for convs in self._gates() for kernel, bias in (conv() for conv in convs))

    def __call__(self, h: jax.Array, varying: jax.Array, fixed_terms: tuple[jax.Array, ...]) -> jax.Array:
        """h [B,h,w,hidden], varying [B,h,w,input_dim - fixed_dim], fixed_terms from
        :meth:`fixed_input_terms` -> the new h."""
        hidden, fixed = self.hidden_dim, self.fixed_dim
        without_fixed = lambda kernel: jnp.concatenate([kernel[:, :, :hidden], kernel[:, :, hidden + fixed:]], 2)  # noqa: E731
        for direction, convs in enumerate(self._gates()):
            (kz, _), (kr, _), (kq, _) = (conv() for conv in convs)
            tz, tr, tq = fixed_terms[3 * direction : 3 * direction + 3]
            hx = jnp.concatenate([h, varying], axis=-1)
            z = nn.sigmoid(_same_conv(hx, without_fixed(kz)) + tz)
            r = nn.sigmoid(_same_conv(hx, without_fixed(kr)) + tr)
            q = jnp.tanh(_same_conv(jnp.concatenate([r * h, varying], axis=-1), without_fixed(kq)) + tq)
            h = (1.0 - z) * h + z * q
        return h


class FlowHead(nn.Module):
    """3x3 conv, ReLU, 3x3 conv to 2 channels: [B,h,w,hidden] -> flow delta [B,h,w,2]."""

    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return _conv(2, (3, 3), "conv2")(nn.relu(_conv(self.hidden, (3, 3), "conv1")(x)))


class ConfidenceHead(nn.Module):
    """The flow head's shape ending in one sigmoid channel: [B,h,w,hidden] -> weights [B,h,w] in (0, 1).

    The per-cell weight of the Wahba solver that turns a flow into a rotation.
    """

    hidden: int = 256

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        return nn.sigmoid(_conv(1, (3, 3), "conv2")(nn.relu(_conv(self.hidden, (3, 3), "conv1")(x))))[..., 0]


class UpdateBlock(nn.Module):
    """The ``iters``-step refinement: RAFT's update cell (:meth:`step`) scanned with its parameters
    broadcast, so it is traced once for any number of iterations.

    Call with ``(net [B,h,w,hidden], coords0 [B,h,w,2], context [B,h,w,context_dim],
    corr_source)``; ``corr_source`` is what the correlation mode needs: ``pyramid`` (list of
    volumes), ``on_demand`` (fmap1, fmap2) or ``static`` (a fixed [B,h,w,C] cost volume). Returns
    ``((net, coords1), (flows, hidden))``: flows [iters, B, h, w, 2], each iteration's cumulative
    flow, and hidden [iters, B, h, w, hidden], the GRU state it came from (for the solver's
    confidence head). Each step restarts the gradient at the coordinates (``stop_gradient``) as
    RAFT does. ``unroll`` None unrolls on the CPU backend (see ModelConfig.gru_unroll).
    """

    motion_dims: tuple[int, ...]
    hidden_dim: int
    context_dim: int
    flow_head_dim: int
    corr_mode: Literal["pyramid", "on_demand", "static"]
    corr_levels: int
    corr_radius: int
    iters: int
    unroll: bool | None = None

    def setup(self) -> None:
        self.motion_encoder = MotionEncoder(self.motion_dims)
        self.gru = SepConvGRU(self.hidden_dim, self.context_dim, self.context_dim + self.motion_dims[-1])
        self.flow_head = FlowHead(self.flow_head_dim)

    def step(self, carry, context_terms: tuple[jax.Array, ...], coords0: jax.Array, corr_source):
        """One iteration. carry (net, coords1 [B,h,w,2]); context_terms from
        ``gru.fixed_input_terms(context)`` -> (new carry, (coords1 - coords0, net))."""
        net, coords1 = carry
        coords1 = jax.lax.stop_gradient(coords1)
        if self.corr_mode == "pyramid":
            corr = correlation.lookup(list(corr_source), coords1, self.corr_radius)
        elif self.corr_mode == "on_demand":
            corr = correlation.on_demand_lookup(*corr_source, coords1, self.corr_levels, self.corr_radius)
        else:
            corr = corr_source
        self.sow("intermediates", "corr", corr)  # [B, h, w, C], kept only when "intermediates" is mutable
        flow = coords1 - coords0
        net = self.gru(net, self.motion_encoder(flow, corr), context_terms)
        coords1 = coords1 + self.flow_head(net)
        return (net, coords1), (coords1 - coords0, net)

    def __call__(self, net: jax.Array, coords0: jax.Array, context: jax.Array, corr_source):
        unroll = jax.default_backend() == "cpu" if self.unroll is None else self.unroll
        scanned = nn.scan(
            UpdateBlock.step,
            variable_broadcast="params",
            variable_axes={"intermediates": 0},
            split_rngs={"params": False},
            in_axes=(nn.broadcast, nn.broadcast, nn.broadcast),
            length=self.iters,
            unroll=self.iters if unroll else 1,
        )
        return scanned(self, (net, coords0), self.gru.fixed_input_terms(context), coords0, corr_source)
