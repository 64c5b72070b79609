"""The network's configuration: one frozen dataclass and its presets.

``paper`` holds exactly the sizes of the paper and its release (see
``../shared/reference/architecture.md``); ``cpu`` is a small, fast variant for training on a 2-core
CPU. Every field can be overridden with ``mamv2xcalib_jax.config.override``.
"""

from __future__ import annotations

import dataclasses
from typing import Literal


@dataclasses.dataclass(frozen=True)
class MambaConfig:
    """Sizes of the bidirectional Mamba blocks of the temporal encoder (VideoMamba-Tiny by default).

    depth: blocks; d_state, d_conv, expand, dt_rank: Mamba sizes (d_inner = expand * embed_dim).
    dt_bias_init: "inverse_softplus" (Mamba's dt in [dt_min, dt_max]) or "zero" (the release).
    scan_method: selective scan algorithm, "auto" = sequential on CPU, associative elsewhere.
    """

    depth: int = 24
    d_state: int = 16
    d_conv: int = 4
    expand: int = 2
    dt_rank: int = 12
    dt_bias_init: Literal["inverse_softplus", "zero"] = "inverse_softplus"
    scan_method: Literal["auto", "scan", "associative"] = "auto"

    def __post_init__(self) -> None:
        for name, allowed in {"dt_bias_init": ("inverse_softplus", "zero"),
                              "scan_method": ("auto", "scan", "associative")}.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"MambaConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if min(self.depth, self.d_state, self.d_conv, self.expand, self.dt_rank) < 1:
            raise ValueError(f"MambaConfig sizes must be >= 1, got {self}")


@dataclasses.dataclass(frozen=True)
class ModelConfig:
    """Sizes and switches of the MamV2XCalib network (both stages).

    Input and iterations:
      height, width: input image size (multiple of 8; the features are at 1/8).
      iters_stage1, iters_stage2: GRU iterations per frame in stage 1 / stage 2 (1 = "no iteration").
      frames: T, frames per stage-2 sequence.
    Encoders (ResNet-18 + FPN, three separate trunks):
      encoder_widths: channels of layer1..layer4 (ResNet-18: 64, 128, 256, 512); the stem has
        ``encoder_widths[0]`` channels.
      feature_dim: FPN output channels of the RGB and depth encoders (D of the correlation).
      hidden_dim, context_dim: GRU hidden and context channels (the context encoder outputs their sum).
      rgb_encoder_input_norm: (mean, std) the RGB and context encoders apply to the image first,
        ``(x - mean) / std``; None (ours) passes the prepared image unchanged. The release applies
        (0.45, 0.225) on top of its ImageNet normalisation.
    Correlation:
      cost_volume: "4d" (RAFT's all-pairs pyramid, looked up each iteration) or "lccnet3d" (one
        (2r+1)^2-channel local matching volume around the initial projection, computed once).
      correlation: "materialised" (build the h*w*h*w volume) or "on_demand" (dot products at the
        looked-up points only; for large inputs).
      corr_levels, corr_radius: pyramid levels and window radius.
    Update block (RAFT basic):
      motion_dims: (corr 1x1, corr 3x3, flow 7x7, flow 3x3, output incl. the 2 flow channels).
      flow_head_dim: hidden channels of the flow head.
      gru_unroll: unroll the iteration scan; None = unroll when the backend is CPU (differentiating
        a rolled scan of convolutions is ~18x slower on XLA:CPU).
    Heads:
      rotation_head: how each GRU iteration's flow becomes a rotation (stage 1, and stage 2's
        per-frame estimates with ``temporal_residual``): "regress" (the release's fully connected
        head on the flattened flow), "solver" (the weighted Wahba solver on the flow, the weights
        from a confidence head on the GRU state; geometry.flow), "regress+solver" (the solver's
        rotation corrected by the fully connected head's, which starts at the identity).
      stage1_head_dims: hidden sizes of the per-iteration quaternion head (flattened flow in).
      temporal_head_dims: (encoder output, hidden...): the temporal encoder's cls token is mapped to
        ``temporal_head_dims[0]`` (VideoMamba's head) and then through the rest to 4.
      temporal_residual (stage 2): the temporal head predicts a correction applied after the mean
        of the stage-1 head's per-frame estimates (the paper's "averaging" fusion), so stage 2
        starts where averaging ends; False is the paper's network (the temporal head alone).
      identity_head_init: start both heads at the identity rotation (zero last-layer weights, bias
        (1, 0, 0, 0)); False is the release's random init.
    Temporal encoder (stage 2):
      temporal: "mamba", "timesformer" or "none" (the stage-1 network; no stage 2).
      patch_size, embed_dim: patch size on the width-concatenated flows, token width.
      mamba: the Mamba blocks' sizes (:class:`MambaConfig`, passed whole to the encoder).
      timesformer_depth: Timesformer blocks (the ablation).
      drop_path: the stochastic-depth rate of the last block (linear from 0 over depth).
      attention_heads, mlp_ratio: Timesformer ablation.
    """

    height: int = 256
    width: int = 512
    iters_stage1: int = 12
    iters_stage2: int = 10
    frames: int = 5

    encoder_widths: tuple[int, ...] = (64, 128, 256, 512)
    feature_dim: int = 256
    hidden_dim: int = 128
    context_dim: int = 128
    rgb_encoder_input_norm: tuple[float, float] | None = None

    cost_volume: Literal["4d", "lccnet3d"] = "4d"
    correlation: Literal["materialised", "on_demand"] = "materialised"
    corr_levels: int = 4
    corr_radius: int = 4

    motion_dims: tuple[int, ...] = (256, 192, 128, 64, 128)
    flow_head_dim: int = 256
    gru_unroll: bool | None = None

    rotation_head: Literal["regress", "solver", "regress+solver"] = "regress"
    stage1_head_dims: tuple[int, ...] = (512, 256)
    temporal_head_dims: tuple[int, ...] = (2048, 512, 256)
    identity_head_init: bool = True
    temporal_residual: bool = False

    temporal: Literal["mamba", "timesformer", "none"] = "mamba"
    patch_size: int = 16
    embed_dim: int = 192
    mamba: MambaConfig = MambaConfig()
    drop_path: float = 0.1
    timesformer_depth: int = 12
    attention_heads: int = 8
    mlp_ratio: int = 4

    def __post_init__(self) -> None:
        choices = {
            "cost_volume": ("4d", "lccnet3d"),
            "correlation": ("materialised", "on_demand"),
            "temporal": ("mamba", "timesformer", "none"),
            "rotation_head": ("regress", "solver", "regress+solver"),
        }
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise ValueError(f"ModelConfig.{name} must be one of {allowed}, got {getattr(self, name)!r}")
        if self.height % 8 or self.width % 8:
            raise ValueError(f"ModelConfig height and width must be multiples of 8, got {self.height}x{self.width}")
        if len(self.encoder_widths) != 4:
            raise ValueError(f"ModelConfig.encoder_widths needs 4 values (layer1..4), got {self.encoder_widths}")
        if len(self.motion_dims) != 5 or self.motion_dims[4] <= 2:
            raise ValueError(f"ModelConfig.motion_dims needs 5 values, the last > 2, got {self.motion_dims}")
        if self.rgb_encoder_input_norm is not None and (
                len(self.rgb_encoder_input_norm) != 2 or self.rgb_encoder_input_norm[1] <= 0):
            raise ValueError(
                f"ModelConfig.rgb_encoder_input_norm must be (mean, std > 0) or None, got {self.rgb_encoder_input_norm}")
        if min(self.iters_stage1, self.iters_stage2, self.frames) < 1:
            raise ValueError("ModelConfig iters_stage1, iters_stage2 and frames must be >= 1")
        if self.temporal == "timesformer" and self.embed_dim % self.attention_heads:
            raise ValueError(
                f"ModelConfig.embed_dim {self.embed_dim} must divide by attention_heads {self.attention_heads}"
            )

    @property
    def feature_size(self) -> tuple[int, int]:
        """(h, w) of the 1/8 feature maps and flows."""
        return self.height // 8, self.width // 8

    @property
    def d_inner(self) -> int:
        return self.mamba.expand * self.embed_dim

    @property
    def temporal_depth(self) -> int:
        """Blocks of the selected temporal encoder."""
        return self.timesformer_depth if self.temporal == "timesformer" else self.mamba.depth

    @classmethod
    def upgrade_fields(cls, values: dict) -> dict:
        """Config dicts written before the Mamba sizes moved into ``mamba`` (older run folders):
        their flat ``depth``, ``d_state``, ... keys become the ``mamba`` sub-dict."""
        legacy = [f.name for f in dataclasses.fields(MambaConfig) if f.name in values]
        if not legacy:
            return values
        values = dict(values)
        values["mamba"] = {**values.get("mamba", {}), **{name: values.pop(name) for name in legacy}}
        return values

    def iters(self, stage: int) -> int:
        """GRU iterations of ``stage`` (1 or 2)."""
        if stage not in (1, 2):
            raise ValueError(f"stage must be 1 or 2, got {stage}")
        return self.iters_stage1 if stage == 1 else self.iters_stage2


def paper() -> ModelConfig:
    """The paper's network: 256x512 input, 12/10 iterations, T = 5, VideoMamba-Tiny (24 x 192)."""
    return ModelConfig()


def cpu() -> ModelConfig:
    """A small network for 2-core CPU training: 64x128 input, 8x16 features, narrow trunks, and the
    rotation solved from the flow then refined by the FC head (``regress+solver``; experiments/RESULTS.md,
    Round 11)."""
    return ModelConfig(
        rotation_head="regress+solver",
        height=64,
        width=128,
        iters_stage1=4,
        iters_stage2=4,
        frames=3,
        encoder_widths=(16, 24, 32, 48),
        feature_dim=48,
        hidden_dim=32,
        context_dim=32,
        corr_levels=3,
        corr_radius=3,
        motion_dims=(48, 32, 32, 16, 32),
        flow_head_dim=48,
        stage1_head_dims=(128, 64),
        temporal_head_dims=(256, 128, 64),
        patch_size=8,
        embed_dim=64,
        mamba=MambaConfig(depth=4, dt_rank=4),
        timesformer_depth=2,
        attention_heads=4,
        temporal_residual=True,
    )


def release() -> ModelConfig:
    """The public release's network exactly, to run its checkpoints: the paper's sizes with the
    release's PyTorch-default head init, zero dt bias, and its second image normalisation
    (x - 0.45) / 0.225 at the RGB and context encoders' input."""
    return dataclasses.replace(paper(), identity_head_init=False, mamba=MambaConfig(dt_bias_init="zero"),
                               rgb_encoder_input_norm=(0.45, 0.225))


PRESETS = {"paper": paper, "cpu": cpu, "release": release}


def model_preset(name: str) -> ModelConfig:
    """The named preset ("paper", "cpu" or "release")."""
    if name not in PRESETS:
        raise KeyError(f"unknown model preset {name!r}; choose from {', '.join(PRESETS)}")
    return PRESETS[name]()
