"""RAFT's basic update block and the iteration loop around it (NHWC, 1/8 resolution).

The loop is one update cell run through ``nn.scan`` with its parameters broadcast, so it is
traced once for any number of iterations; each step restarts the gradient at the coordinates
(``stop_gradient``) as RAFT does, and the scan returns every iteration's cumulative flow.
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


class SepConvGRU(nn.Module):
    """Separable ConvGRU: a 1x5 then a 5x1 GRU update. h [B,h,w,hidden], x [B,h,w,C] -> new h."""

    hidden_dim: int = 128

    @nn.compact
    def __call__(self, h: jax.Array, x: jax.Array) -> jax.Array:
        for suffix, kernel in (("1", (1, 5)), ("2", (5, 1))):
            hx = jnp.concatenate([h, x], axis=-1)
            z = nn.sigmoid(_conv(self.hidden_dim, kernel, f"convz{suffix}")(hx))
            r = nn.sigmoid(_conv(self.hidden_dim, kernel, f"convr{suffix}")(hx))
            q = jnp.tanh(_conv(self.hidden_dim, kernel, f"convq{suffix}")(jnp.concatenate([r * h, x], axis=-1)))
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


class UpdateCell(nn.Module):
    """One refinement iteration (scanned). Carry (net [B,h,w,hidden], coords1 [B,h,w,2]).

    ``corr_source`` is what the correlation mode needs: ``pyramid`` (list of volumes),
    ``on_demand`` (fmap1, fmap2) or ``static`` (a fixed [B,h,w,C] cost volume).
    Returns the new carry and (the cumulative flow coords1 - coords0 [B,h,w,2], the new hidden
    state net [B,h,w,hidden]).
    """

    motion_dims: tuple[int, ...]
    hidden_dim: int
    flow_head_dim: int
    corr_mode: Literal["pyramid", "on_demand", "static"]
    corr_levels: int
    corr_radius: int

    @nn.compact
    def __call__(self, carry, context: jax.Array, coords0: jax.Array, corr_source):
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
        motion = MotionEncoder(self.motion_dims, name="motion_encoder")(flow, corr)
        net = SepConvGRU(self.hidden_dim, name="gru")(net, jnp.concatenate([context, motion], axis=-1))
        coords1 = coords1 + FlowHead(self.flow_head_dim, name="flow_head")(net)
        return (net, coords1), (coords1 - coords0, net)


def update_loop(
    motion_dims: tuple[int, ...],
    hidden_dim: int,
    flow_head_dim: int,
    corr_mode: Literal["pyramid", "on_demand", "static"],
    corr_levels: int,
    corr_radius: int,
    iters: int,
    unroll: bool | None,
    name: str = "update_block",
) -> nn.Module:
    """The ``iters``-step refinement: an :class:`UpdateCell` scanned with broadcast parameters.

    Call the result with ``((net, coords0), context, coords0, corr_source)``; it returns
    ``((net, coords1), (flows, hidden))`` with flows [iters, B, h, w, 2], the cumulative flow of
    each iteration, and hidden [iters, B, h, w, hidden_dim], the GRU state it came from (for the
    solver's confidence head). ``unroll`` None unrolls on the CPU backend (see
    ModelConfig.gru_unroll); the loop is traced once either way.
    """
    if unroll is None:
        unroll = jax.default_backend() == "cpu"
    scanned = nn.scan(
        UpdateCell,
        variable_broadcast="params",
        variable_axes={"intermediates": 0},
        split_rngs={"params": False},
        in_axes=(nn.broadcast, nn.broadcast, nn.broadcast),
        length=iters,
        unroll=iters if unroll else 1,
    )
    return scanned(motion_dims, hidden_dim, flow_head_dim, corr_mode, corr_levels, corr_radius, name=name)
