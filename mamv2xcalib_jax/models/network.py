"""The MamV2XCalib network, both stages, as Flax linen modules.

Stage 1 (one frame): RGB, context and depth encoders (ResNet-18 + FPN, 1/8 resolution), the
correlation of RGB with depth features, ``iters`` RAFT update steps, and a quaternion head on
every iteration's cumulative flow. Stage 2 (T frames): the same flow trunk per frame, the
iterations' flows concatenated along width, a temporal encoder and a quaternion head, one
rotation per sequence. The shared parts have the same names and structure in both stages
(``rgb_encoder``, ``context_encoder``, ``depth_encoder``, ``update_block``), so stage-1
parameters drop into a stage-2 tree by name.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from mamv2xcalib_jax import correlation
from mamv2xcalib_jax.geometry import mean_quaternion, quaternion_multiply
from mamv2xcalib_jax.models.config import ModelConfig
from mamv2xcalib_jax.models.encoders import ResNetFPN
from mamv2xcalib_jax.models.heads import QuaternionHead
from mamv2xcalib_jax.models.temporal import TemporalEncoder
from mamv2xcalib_jax.models.update import update_loop


class Stage1Output(NamedTuple):
    quaternions: jax.Array  # [iters, B, 4] unit (w, x, y, z), one per GRU iteration
    flows: jax.Array  # [iters, B, h, w, 2] cumulative flow after each iteration


class Stage2Output(NamedTuple):
    quaternion: jax.Array  # [B, 4] unit (w, x, y, z), one per sequence
    flows: jax.Array  # [iters, B, T, h, w, 2]


def _check_input(name: str, x: jax.Array, shape: tuple[int, ...]) -> None:
    if x.shape[1:] != shape:
        raise ValueError(f"{name} must be [B, {', '.join(map(str, shape))}], got {x.shape}")


class _FlowNetwork(nn.Module):
    """Encoders and the refinement loop shared by both stages (no head)."""

    config: ModelConfig
    stage: int

    def setup(self) -> None:
        c = self.config
        self.rgb_encoder = ResNetFPN(c.encoder_widths, c.feature_dim, "rgb")
        self.context_encoder = ResNetFPN(c.encoder_widths, c.hidden_dim + c.context_dim, "rgb")
        self.depth_encoder = ResNetFPN(c.encoder_widths, c.feature_dim, "depth")
        if c.cost_volume == "lccnet3d":
            corr_mode = "static"
        else:
            corr_mode = "pyramid" if c.correlation == "materialised" else "on_demand"
        self.corr_mode = corr_mode
        self.update_block = update_loop(
            c.motion_dims, c.hidden_dim, c.flow_head_dim, corr_mode, c.corr_levels, c.corr_radius,
            c.iters(self.stage), c.gru_unroll,
        )

    def flows(self, image: jax.Array, depth: jax.Array, bn_train: bool) -> jax.Array:
        """image [N, H, W, 3], depth [N, H, W, 1] -> cumulative flows [iters, N, H/8, W/8, 2]."""
        c = self.config
        if c.rgb_encoder_input_norm is not None:
            mean, std = c.rgb_encoder_input_norm
            image = (image - mean) / std
        fmap1 = self.rgb_encoder(image, bn_train)  # [N, h, w, D]
        fmap2 = self.depth_encoder(depth, bn_train)  # [N, h, w, D]
        context = self.context_encoder(image, bn_train)  # [N, h, w, hidden + context]
        net = jnp.tanh(context[..., : c.hidden_dim])
        context = nn.relu(context[..., c.hidden_dim :])
        n, h, w = fmap1.shape[:3]
        coords0 = correlation.coords_grid(n, h, w)
        if self.corr_mode == "pyramid":
            corr_source = correlation.correlation_pyramid(fmap1, fmap2, c.corr_levels)
        elif self.corr_mode == "on_demand":
            corr_source = (fmap1, fmap2)
        else:
            # LCCNet-style 3D volume: one level of matching costs around the initial projection,
            # computed once and given unchanged to every iteration.
            corr_source = correlation.on_demand_lookup(fmap1, fmap2, coords0, 1, c.corr_radius)
        _, flows = self.update_block((net, coords0), context, coords0, corr_source)
        return flows


class Stage1Network(_FlowNetwork):
    """Single-frame network. See :func:`build_model` for the call signature."""

    def setup(self) -> None:
        super().setup()
        self.stage1_head = QuaternionHead(self.config.stage1_head_dims, self.config.identity_head_init)

    def __call__(self, image: jax.Array, depth: jax.Array, train: bool = False,
                 freeze_batch_stats: bool = False) -> Stage1Output:
        c = self.config
        _check_input("image", image, (c.height, c.width, 3))
        _check_input("depth", depth, (c.height, c.width, 1))
        flows = self.flows(image, depth, train and not freeze_batch_stats)
        iters, batch = flows.shape[:2]
        flat = jnp.moveaxis(flows, -1, 2).reshape(iters, batch, -1)  # C, H, W order
        return Stage1Output(quaternions=self.stage1_head(flat), flows=flows)


class Stage2Network(_FlowNetwork):
    """Sequence network (T frames, one rotation). See :func:`build_model`."""

    def setup(self) -> None:
        super().setup()
        c = self.config
        self.temporal_encoder = TemporalEncoder(
            c.temporal, c.patch_size, c.embed_dim, c.temporal_depth, c.temporal_head_dims[0], c.drop_path,
            mamba=c.mamba, heads=c.attention_heads, mlp_ratio=c.mlp_ratio,
        )
        self.temporal_head = QuaternionHead(c.temporal_head_dims[1:], c.identity_head_init)
        if c.temporal_residual:
            self.stage1_head = QuaternionHead(c.stage1_head_dims, c.identity_head_init)

    def __call__(self, image: jax.Array, depth: jax.Array, train: bool = False,
                 freeze_batch_stats: bool = False) -> Stage2Output:
        c = self.config
        _check_input("image", image, (c.frames, c.height, c.width, 3))
        _check_input("depth", depth, (c.frames, c.height, c.width, 1))
        batch, frames = image.shape[:2]
        fold = lambda x: x.reshape((batch * frames,) + x.shape[2:])  # noqa: E731
        flows = self.flows(fold(image), fold(depth), train and not freeze_batch_stats)
        iters, _, h, w, _ = flows.shape
        flows = flows.reshape(iters, batch, frames, h, w, 2)
        # Each frame's iteration flows side by side along width: [B, T, h, iters*w, 2].
        wide = jnp.transpose(flows, (1, 2, 3, 0, 4, 5)).reshape(batch, frames, h, iters * w, 2)
        feature = self.temporal_encoder(wide, train)
        quaternion = self.temporal_head(feature)
        if c.temporal_residual:
            last = jnp.moveaxis(flows[-1], -1, 2).reshape(batch, frames, -1)  # C, H, W order
            fused = mean_quaternion(self.stage1_head(last), axis=1)  # [B, T, 4] -> [B, 4]
            quaternion = quaternion_multiply(quaternion, fused)
        return Stage2Output(quaternion=quaternion, flows=flows)


def build_model(config: ModelConfig, stage: int) -> nn.Module:
    """The stage-``stage`` network for ``config``.

    Stage 1: ``apply(variables, image [B,H,W,3], depth [B,H,W,1], train=bool,
    mutable=["batch_stats"] if train else False, rngs={"dropout": key})`` -> :class:`Stage1Output`.
    Stage 2: image [B,T,H,W,3], depth [B,T,H,W,1] -> :class:`Stage2Output`.
    ``freeze_batch_stats=True`` (with train=True) keeps BatchNorm on its running statistics,
    for the frozen phase of stage 2.
    """
    if stage == 1:
        return Stage1Network(config, 1)
    if stage == 2:
        if config.temporal == "none":
            raise ValueError("temporal='none' is the stage-1 network (no temporal encoder): use stage 1")
        return Stage2Network(config, 2)
    raise ValueError(f"stage must be 1 or 2, got {stage}")


def example_inputs(config: ModelConfig, stage: int, batch: int = 1) -> tuple[jax.Array, jax.Array]:
    """Zero (image, depth) of the shapes stage ``stage`` expects."""
    lead = (batch,) if stage == 1 else (batch, config.frames)
    return (jnp.zeros(lead + (config.height, config.width, 3), jnp.float32),
            jnp.zeros(lead + (config.height, config.width, 1), jnp.float32))


def init_variables(config: ModelConfig, stage: int, key: jax.Array) -> dict:
    """``{"params": ..., "batch_stats": ...}`` of the stage-``stage`` network, initialised from ``key``.

    The initialisers draw from an "rbg" key derived from ``key``: XLA:CPU compiles ~100 threefry
    initialisers 5-10x slower (tens of seconds for the three ResNets). Runs jitted, traced and
    compiled once per (config, stage, key type): later calls with other keys reuse it.
    """
    return dict(_jitted_init(config, stage, key))


@functools.partial(jax.jit, static_argnums=(0, 1))
def _jitted_init(config: ModelConfig, stage: int, key: jax.Array) -> dict:
    image, depth = example_inputs(config, stage)
    rbg = jax.random.wrap_key_data(jax.random.bits(key, (4,), jnp.uint32), impl="rbg")
    params_key, dropout_key = jax.random.split(rbg)
    return build_model(config, stage).init({"params": params_key, "dropout": dropout_key}, image, depth, train=False)
