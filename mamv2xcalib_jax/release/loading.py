"""Loading the release's checkpoints (or any state dict of its keys) into our Flax networks."""

from __future__ import annotations

from pathlib import Path
from typing import Mapping

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.models.config import ModelConfig, release
from mamv2xcalib_jax.models.network import build_model
from mamv2xcalib_jax.models.summary import abstract_variables
from mamv2xcalib_jax.release.mapping import state_dict_to_variables
from mamv2xcalib_jax.release.pth_reader import read_checkpoint


def read_state_dict(source: str | Path | Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``{key: array}`` from a state dict, an ``.npz`` of one, or a ``torch.save`` file (``.tar``/``.pth``).

    Torch files go through the torch-free reader (:mod:`mamv2xcalib_jax.release.pth_reader`);
    ``.npz`` files are read without pickle.
    """
    if isinstance(source, Mapping):
        return {str(key): np.asarray(value) for key, value in source.items()}
    path = Path(source)
    if path.suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            return {key: data[key] for key in data.files}
    return read_checkpoint(path).state_dict


def load_release_checkpoint(source: str | Path | Mapping[str, np.ndarray], stage: int,
                            config: ModelConfig | None = None) -> tuple[nn.Module, dict]:
    """The stage-``stage`` network and its variables from a release checkpoint.

    Args:
      source: a ``torch.save`` file (the release's ``checkpoint_*.tar``, or a bare state dict),
        an ``.npz`` state dict, or a ``{key: array}`` mapping, with the release's keys and layouts.
      stage: 1 (the release's ``RAFT``) or 2 (its ``mamraft``).
      config: the network's sizes and switches; default :func:`models.config.release`.

    Returns:
      ``(model, variables)``: ``model.apply(variables, image, depth, train=False)`` with the
      release's own input tensors moved to NHWC (stage 1: image [B, 256, 512, 3] in its BGR
      order and normalisation, depth [B, 256, 512, 1]; stage 2: [B, 5, ...]) returns
      ``Stage1Output`` (a quaternion per iteration) or ``Stage2Output`` (one per sequence).

    Raises ``ReleaseMappingError`` naming every missing, unexpected or mis-shaped key.
    """
    config = release() if config is None else config
    variables = state_dict_to_variables(read_state_dict(source), abstract_variables(config, stage))
    return build_model(config, stage), jax.tree.map(jnp.asarray, variables)
