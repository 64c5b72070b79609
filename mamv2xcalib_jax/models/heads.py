"""Rotation heads: the quaternion regression MLP (LeakyReLU(0.1), ending in an L2-normalised
4-vector), the Wahba solver's rotation of a flow, and the fusion of T frames' estimates."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from mamv2xcalib_jax.geometry.flow import flow_attitude_profile, rotation_from_flow
from mamv2xcalib_jax.geometry.projection import scale_intrinsics
from mamv2xcalib_jax.geometry.rotations import (
    mean_quaternion,
    normalize_quaternion,
    quaternion_conjugate,
    quaternion_multiply,
)
from mamv2xcalib_jax.geometry.wahba import fuse_attitude_profiles
from mamv2xcalib_jax.models.config import ModelConfig
from mamv2xcalib_jax.models.layers import torch_default_init


def _identity_bias(key: jax.Array, shape: tuple[int, ...], dtype=jnp.float32) -> jax.Array:
    del key
    return jnp.zeros(shape, dtype).at[0].set(1.0)


class QuaternionHead(nn.Module):
    """[..., F] -> Dense(h) LeakyReLU(0.1) for each h in ``hidden_dims`` -> Dense(4) -> unit (w,x,y,z).

    With ``identity_init`` the last layer starts at tiny weights (std 1e-3, so every layer still gets
    gradients) and bias (1, 0, 0, 0): a fresh network predicts "no correction" (an error the size
    of the perturbation) instead of a random rotation (the release's PyTorch-default init starts
    near 120 deg of error).
    """

    hidden_dims: tuple[int, ...] = (512, 256)
    identity_init: bool = True

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for index, width in enumerate(self.hidden_dims):
            x = nn.leaky_relu(nn.Dense(width, kernel_init=torch_default_init, name=f"fc{index + 1}")(x), 0.1)
        last = dict(kernel_init=nn.initializers.normal(1e-3), bias_init=_identity_bias) if self.identity_init else dict(
            kernel_init=torch_default_init)
        q = nn.Dense(4, name=f"fc{len(self.hidden_dims) + 1}", **last)(x)
        return normalize_quaternion(q, canonical=False)


def grid_intrinsics(intrinsics: jax.Array, config: ModelConfig) -> jax.Array:
    """K [..., 3, 3] at the network's input size (height x width) -> K at its flow grid
    (``config.feature_size``), where the solver and the flow loss read the flow."""
    h, w = config.feature_size
    return scale_intrinsics(intrinsics, w / config.width, h / config.height)


def solver_correction(flow: jax.Array, weights: jax.Array, grid_intrinsics: jax.Array) -> jax.Array:
    """The network's correction quaternion from a flow by the weighted Wahba solver.

    The flow goes from RGB to depth features, so it is the flow of the perturbation R (applied to the
    points, ``geometry.flow``); the correction is R^T, the conjugate of the solver's quaternion.
    Args: flow: [..., h, w, 2]; weights: [..., h, w]; grid_intrinsics: [..., 3, 3] at the flow's grid.
    Returns: [..., 4] (w, x, y, z), unit, w >= 0.
    """
    return quaternion_conjugate(rotation_from_flow(flow, grid_intrinsics, weights).quaternion)


def fuse_frame_corrections(per_frame: jax.Array, flows: jax.Array | None = None, weights: jax.Array | None = None,
                           grid_intrinsics: jax.Array | None = None) -> jax.Array:
    """One correction from the estimates of T frames that share one perturbation.

    Without flows (the "regress" head): the rotation mean of the T quaternions
    (``geometry.mean_quaternion``, the paper's averaging). With the flows and the solver's weights
    (the "solver" and "regress+solver" heads): the Wahba solver on the T frames' summed attitude
    profile matrices, so a frame counts by its cells' confidence, then the mean over frames of
    what each frame's estimate adds to its own solver rotation (the FC residual of
    "regress+solver"; the identity for "solver").
    Args: per_frame: [B, T, 4] each frame's correction quaternion; flows: [B, T, h, w, 2] the flows
      they came from; weights: [B, T, h, w]; grid_intrinsics: [B, T, 3, 3] at the flow's grid.
    Returns: [B, 4] unit (w, x, y, z).
    """
    if flows is None:
        return mean_quaternion(per_frame, axis=1)
    frame_solver = solver_correction(flows, weights, grid_intrinsics)  # [B, T, 4]
    residual = mean_quaternion(quaternion_multiply(per_frame, quaternion_conjugate(frame_solver)), axis=1)
    profiles = flow_attitude_profile(flows, grid_intrinsics, weights)  # [B, T, 3, 3]
    fused = quaternion_conjugate(fuse_attitude_profiles(profiles, axis=1).quaternion)
    return normalize_quaternion(quaternion_multiply(residual, fused), canonical=False)
