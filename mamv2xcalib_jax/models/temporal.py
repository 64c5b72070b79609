"""The stage-2 temporal encoder: flows of T frames -> one feature vector per sequence.

Input: each frame's iteration flows concatenated along width, [B, T, h, iters*w, 2]. A p x p
patch embedding gives n tokens per frame; each patch token gets a learned spatial embedding
(slot 0 of which belongs to the cls token) and a temporal embedding; tokens are laid out
time-major after one cls token: [B, 1 + T*n, dim]. The blocks (bidirectional Mamba, or the
Timesformer ablation) are ONE scanned layer with stacked parameters, so compile time does not
grow with depth. Drop-path rises linearly from 0 to ``drop_path`` over depth. The cls token's
final feature is mapped by a linear layer (VideoMamba's head) to ``out_dim``.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from mamv2xcalib_jax.models.config import MambaConfig
from mamv2xcalib_jax.models.layers import torch_default_init, trunc_normal_init
from mamv2xcalib_jax.models.mamba import MambaBlock, RMSNorm
from mamv2xcalib_jax.models.timesformer import DividedSpaceTimeBlock


class VideoTokens(nn.Module):
    """Patch, position and time embedding. flows [B, T, H, W, C] -> tokens [B, 1 + T*n, dim]."""

    patch_size: int
    dim: int

    @nn.compact
    def __call__(self, flows: jax.Array) -> jax.Array:
        batch, frames, height, width, channels = flows.shape
        p = self.patch_size
        if height % p or width % p:
            raise ValueError(
                f"temporal encoder input {height}x{width} (flow rows x iters*cols) is not divisible "
                f"by patch_size {p}"
            )
        patches = nn.Conv(self.dim, (p, p), (p, p), padding="VALID", kernel_init=torch_default_init,
                          name="patch_embed")(flows.reshape(batch * frames, height, width, channels))
        n = patches.shape[1] * patches.shape[2]
        pos = self.param("pos_embed", trunc_normal_init, (1 + n, self.dim))
        time = self.param("temporal_pos_embed", nn.initializers.zeros, (frames, self.dim))
        cls = self.param("cls_token", trunc_normal_init, (self.dim,))
        tokens = patches.reshape(batch, frames, n, self.dim) + pos[1:] + time[:, None]
        cls_tokens = jnp.broadcast_to(cls + pos[0], (batch, 1, self.dim))
        return jnp.concatenate([cls_tokens, tokens.reshape(batch, frames * n, self.dim)], axis=1)


class TemporalEncoder(nn.Module):
    """[B, T, h, iters*w, 2] flows -> [B, out_dim] sequence feature.

    Attributes: kind ("mamba" or "timesformer"), the sizes of ``ModelConfig`` (see there); ``depth``
    blocks of either kind; ``mamba`` the Mamba blocks' sizes.
    """

    kind: str
    patch_size: int
    dim: int
    depth: int
    out_dim: int
    drop_path: float
    mamba: MambaConfig = MambaConfig()
    heads: int = 8
    mlp_ratio: int = 4

    @nn.compact
    def __call__(self, flows: jax.Array, train: bool) -> jax.Array:
        frames = flows.shape[1]
        x = VideoTokens(self.patch_size, self.dim, name="tokens")(flows).astype(jnp.float32)
        if self.kind == "mamba":
            block, args = MambaBlock, (self.mamba,)
            final_norm = RMSNorm(name="norm_f")
        elif self.kind == "timesformer":
            block, args = DividedSpaceTimeBlock, (frames, self.heads, self.mlp_ratio)
            final_norm = nn.LayerNorm(epsilon=1e-6, name="norm_f")
        else:
            raise ValueError(f"unknown temporal encoder {self.kind!r}")
        blocks = nn.scan(
            block,
            variable_axes={"params": 0, "intermediates": 0},
            split_rngs={"params": True, "dropout": True},
            in_axes=0,
            length=self.depth,
        )(*args, deterministic=not train, name="blocks")
        x, _ = blocks(x, jnp.linspace(0.0, self.drop_path, self.depth))
        cls = final_norm(x[:, 0])
        return nn.Dense(self.out_dim, kernel_init=trunc_normal_init, name="head")(cls)
