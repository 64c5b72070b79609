"""The MamV2XCalib network, both stages, as Flax linen modules.

Stage 1 (one frame): RGB, context and depth encoders (ResNet-18 + FPN, 1/8 resolution), the
correlation of RGB with depth features, ``iters`` RAFT update steps, and a rotation head on
every iteration's cumulative flow (``ModelConfig.rotation_head``: a regressed quaternion, the
Wahba solver on the flow with learned per-cell weights, or both). Stage 2 (T frames): the same
flow trunk per frame, the iterations' flows concatenated along width, a temporal encoder and a
quaternion head, one rotation per sequence. The shared parts have the same names and structure in both stages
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
from mamv2xcalib_jax.geometry import normalize_quaternion, quaternion_multiply
from mamv2xcalib_jax.models.config import ModelConfig
from mamv2xcalib_jax.models.encoders import ResNetFPN
from mamv2xcalib_jax.models.heads import QuaternionHead, fuse_frame_corrections, grid_intrinsics, solver_correction
from mamv2xcalib_jax.models.temporal import TemporalEncoder
from mamv2xcalib_jax.models.update import ConfidenceHead, UpdateBlock


class Stage1Output(NamedTuple):
    quaternions: jax.Array  # [iters, B, 4] unit (w, x, y, z), one per GRU iteration
    flows: jax.Array  # [iters, B, h, w, 2] cumulative flow after each iteration
    weights: jax.Array | None = None  # [iters, B, h, w] the solver's cell weights (None for "regress")


class Stage2Output(NamedTuple):
    quaternion: jax.Array  # [B, 4] unit (w, x, y, z), one per sequence
    flows: jax.Array  # [iters, B, T, h, w, 2]


def _check_input(name: str, x: jax.Array, shape: tuple[int, ...]) -> None:
    if x.shape[1:] != shape:
        raise ValueError(f"{name} must be [B, {', '.join(map(str, shape))}], got {x.shape}")


class _FlowNetwork(nn.Module):
    """Encoders, the refinement loop and the per-frame rotation head shared by both stages."""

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
        self.update_block = UpdateBlock(
            c.motion_dims, c.hidden_dim, c.context_dim, c.flow_head_dim, corr_mode, c.corr_levels, c.corr_radius,
            c.iters(self.stage), c.gru_unroll,
        )
        if self.has_frame_head:
            if c.rotation_head != "solver":
                self.stage1_head = QuaternionHead(c.stage1_head_dims, c.identity_head_init)
            if c.rotation_head != "regress":
                self.confidence_head = ConfidenceHead(c.flow_head_dim)

    @property
    def has_frame_head(self) -> bool:
        """Whether this network turns single frames' flows into rotations (stage 1, residual stage 2)."""
        return self.stage == 1 or self.config.temporal_residual

    @property
    def needs_intrinsics(self) -> bool:
        return self.has_frame_head and self.config.rotation_head != "regress"

    def refine(self, image: jax.Array, depth: jax.Array, bn_train: bool) -> tuple[jax.Array, jax.Array]:
        """image [N, H, W, 3], depth [N, H, W, 1] -> (cumulative flows [iters, N, H/8, W/8, 2],
        GRU states [iters, N, H/8, W/8, hidden])."""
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
        _, (flows, hidden) = self.update_block(net, coords0, context, corr_source)
        return flows, hidden

    def cell_weights(self, hidden: jax.Array) -> jax.Array | None:
        """The solver's per-cell weights from the GRU states: hidden [iters, N, h, w, hidden_dim] ->
        [iters, N, h, w] in (0, 1); None for the "regress" head."""
        if self.config.rotation_head == "regress":
            return None
        return self.confidence_head(hidden.reshape((-1,) + hidden.shape[2:])).reshape(hidden.shape[:4])

    def rotations(self, flows: jax.Array, weights: jax.Array | None, intrinsics: jax.Array | None) -> jax.Array:
        """The rotation head (``config.rotation_head``) on each iteration's flow.

        Args: flows: [iters, N, h, w, 2]; weights: [iters, N, h, w] (:meth:`cell_weights`; None for
          "regress"); intrinsics: [N, 3, 3] at the input size (height x width), or None for
          "regress". Returns: correction quaternions [iters, N, 4] (w, x, y, z), unit.
        """
        c = self.config
        iters, n = flows.shape[:2]
        quaternion = None
        if c.rotation_head != "regress":
            quaternion = solver_correction(flows, weights, grid_intrinsics(intrinsics, c))
        if c.rotation_head != "solver":
            regressed = self.stage1_head(jnp.moveaxis(flows, -1, 2).reshape(iters, n, -1))  # C, H, W order
            quaternion = regressed if quaternion is None else normalize_quaternion(
                quaternion_multiply(regressed, quaternion), canonical=False)
        return quaternion

    def _check_intrinsics(self, intrinsics: jax.Array | None, lead: tuple[int, ...]) -> None:
        if not self.needs_intrinsics:
            return
        shape = "[" + ", ".join(["B", "T"][: len(lead)]) + ", 3, 3]"
        if intrinsics is None:
            raise ValueError(f"model.rotation_head={self.config.rotation_head!r} needs intrinsics {shape} "
                             f"(at the input size)")
        if intrinsics.shape != lead + (3, 3):
            raise ValueError(f"intrinsics must be {shape} = {lead + (3, 3)}, got {intrinsics.shape}")


class Stage1Network(_FlowNetwork):
    """Single-frame network. See :func:`build_model` for the call signature."""

    def __call__(self, image: jax.Array, depth: jax.Array, train: bool = False,
                 freeze_batch_stats: bool = False, intrinsics: jax.Array | None = None) -> Stage1Output:
        c = self.config
        _check_input("image", image, (c.height, c.width, 3))
        _check_input("depth", depth, (c.height, c.width, 1))
        self._check_intrinsics(intrinsics, image.shape[:1])
        flows, hidden = self.refine(image, depth, train and not freeze_batch_stats)
        weights = self.cell_weights(hidden)
        return Stage1Output(quaternions=self.rotations(flows, weights, intrinsics), flows=flows, weights=weights)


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

    def __call__(self, image: jax.Array, depth: jax.Array, train: bool = False,
                 freeze_batch_stats: bool = False, intrinsics: jax.Array | None = None) -> Stage2Output:
        c = self.config
        _check_input("image", image, (c.frames, c.height, c.width, 3))
        _check_input("depth", depth, (c.frames, c.height, c.width, 1))
        self._check_intrinsics(intrinsics, image.shape[:2])
        batch, frames = image.shape[:2]
        fold = lambda x: x.reshape((batch * frames,) + x.shape[2:])  # noqa: E731
        flows, hidden = self.refine(fold(image), fold(depth), train and not freeze_batch_stats)
        iters, _, h, w, _ = flows.shape
        # Each frame's iteration flows side by side along width: [B, T, h, iters*w, 2].
        wide = jnp.transpose(flows.reshape(iters, batch, frames, h, w, 2), (1, 2, 3, 0, 4, 5))
        feature = self.temporal_encoder(wide.reshape(batch, frames, h, iters * w, 2), train)
        quaternion = self.temporal_head(feature)
        if c.temporal_residual:
            # The temporal head corrects the training-free fusion of the per-frame estimates.
            weights = self.cell_weights(hidden[-1:])
            intrinsics = None if intrinsics is None else fold(intrinsics)
            per_frame = self.rotations(flows[-1:], weights, intrinsics)[0]
            unfold = lambda x: x.reshape((batch, frames) + x.shape[1:])  # noqa: E731
            solver_inputs = () if weights is None else (
                unfold(flows[-1]), unfold(weights[0]), unfold(grid_intrinsics(intrinsics, c)))
            quaternion = quaternion_multiply(quaternion, fuse_frame_corrections(unfold(per_frame), *solver_inputs))
        return Stage2Output(quaternion=quaternion, flows=flows.reshape(iters, batch, frames, h, w, 2))


def build_model(config: ModelConfig, stage: int) -> nn.Module:
    """The stage-``stage`` network for ``config``.

    Stage 1: ``apply(variables, image [B,H,W,3], depth [B,H,W,1], train=bool,
    mutable=["batch_stats"] if train else False, rngs={"dropout": key})`` -> :class:`Stage1Output`.
    Stage 2: image [B,T,H,W,3], depth [B,T,H,W,1] -> :class:`Stage2Output`.
    ``freeze_batch_stats=True`` (with train=True) keeps BatchNorm on its running statistics,
    for the frozen phase of stage 2. ``intrinsics=`` [B,(T,)3,3], the camera matrix at the input
    size, is required when ``config.rotation_head`` uses the solver (stage 1, or stage 2 with
    ``temporal_residual``) and ignored otherwise.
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


def example_intrinsics(config: ModelConfig, stage: int, batch: int = 1) -> jax.Array:
    """A pinhole camera matrix at the input size (focal length = width, centred), [B,(T,)3,3]."""
    lead = (batch,) if stage == 1 else (batch, config.frames)
    K = jnp.array([[config.width, 0.0, config.width / 2], [0.0, config.width, config.height / 2], [0.0, 0.0, 1.0]])
    return jnp.broadcast_to(K, lead + (3, 3))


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
    return build_model(config, stage).init({"params": params_key, "dropout": dropout_key}, image, depth, train=False,
                                           intrinsics=example_intrinsics(config, stage))
