"""The release's state-dict keys and tensor layouts <-> this package's Flax variables.

Every Flax variable of the stage-1 or stage-2 network has exactly one release tensor (the Mamba
blocks' stacked variables one per layer, ``vmamba.layers.<i>.``), converted from torch's layout:
Conv2d [out, in, kh, kw] -> HWIO; the patch embedding's Conv3d [out, in, 1, kh, kw] -> HWIO;
Linear [out, in] -> [in, out]; the depthwise Conv1d [C, 1, k] -> [k, C]; BatchNorm weight / bias /
running_mean / running_var -> scale / bias and the ``batch_stats`` mean / var. Module names:

====================================  ===========================================================
release                               ours
====================================  ===========================================================
``fnet1.encoder.*``, ``fnet1.conv_lK_1x1``  ``rgb_encoder`` (``layerI.B`` -> ``layerI_B``, ``fpn_lK``)
``cnet.encoder.*``, ``cnet.conv_lK_1x1``    ``context_encoder``
``conv1_lidar``, ``layerI_lidar.B``, ``conv_lK_1x1``  ``depth_encoder``
``downsample.0`` / ``downsample.1``   ``downsample_conv`` / ``downsample_bn``
``update_block.encoder`` / ``.gru`` / ``.flow_head``  ``update_block/motion_encoder`` / ``gru`` / ``flow_head``
``fc1``, ``fc1_rot``, ``fc2_rot``     ``stage1_head/fc1..fc3`` (stage 1)
``f1``, ``f1_rot``, ``f2_rot``        ``temporal_head/fc1..fc3`` (stage 2)
``vmamba.{cls_token, pos_embed, temporal_pos_embedding, patch_embed.proj}``  ``temporal_encoder/tokens``
``vmamba.layers.I.mixer.{conv1d, x_proj, dt_proj, A_log, D}``  ``blocks/mixer/forward`` (layer I)
``vmamba.layers.I.mixer.{conv1d_b, x_proj_b, dt_proj_b, A_b_log, D_b}``  ``blocks/mixer/backward``
``vmamba.layers.I.mixer.{in_proj, out_proj}``, ``.norm``, ``vmamba.norm_f``, ``vmamba.head``  the same names
====================================  ===========================================================

The release's never-used tensors are accepted and dropped (they may also be absent): the ResNet
``fc`` of fnet1 and cnet, ``conv_out``, ``fc1_trasl``/``fc2_trasl`` and ``update_block.mask.*``,
and the ``num_batches_tracked`` counter of each BatchNorm the network reads. Anything else missing, extra or of the wrong shape is
refused with the keys named.
"""

from __future__ import annotations

import re
from typing import Callable, Mapping

import jax
import numpy as np

# Never read by the release's forward pass (or only by training bookkeeping).
IGNORED_PATTERNS = (
    r"(fnet1|cnet)\.encoder\.fc\.(weight|bias)",
    r"conv_out\.(weight|bias)",
    r"fc[12]_trasl\.(weight|bias)",
    r"update_block\.mask\.\d+\.(weight|bias)",
)
_IGNORED = re.compile("|".join(f"(?:{p})" for p in IGNORED_PATTERNS))


class ReleaseMappingError(ValueError):
    """A state dict that does not fit the network: missing, unexpected or mis-shaped keys (named)."""


# A layout: (torch array -> flax array, flax shape -> the torch shape it comes from).
_Layout = tuple[Callable[[np.ndarray], np.ndarray], Callable[[tuple[int, ...]], tuple[int, ...]]]
_CONV: _Layout = (lambda x: x.transpose(2, 3, 1, 0), lambda s: (s[3], s[2], s[0], s[1]))
_CONV3D_ONE_FRAME: _Layout = (lambda x: x[:, :, 0].transpose(2, 3, 1, 0), lambda s: (s[3], s[2], 1, s[0], s[1]))
_LINEAR: _Layout = (lambda x: x.T, lambda s: (s[1], s[0]))
_DEPTHWISE_CONV1D: _Layout = (lambda x: x[:, 0, :].T, lambda s: (s[1], 1, s[0]))
_SAME: _Layout = (lambda x: x, lambda s: s)


def _leading_ones(count: int) -> _Layout:
    return (lambda x: x.reshape(x.shape[count:]), lambda s: (1,) * count + s)


_BATCH_NORMS = ("bn1", "bn2", "downsample_bn")
_BN_LEAVES = {"scale": "weight", "bias": "bias", "mean": "running_mean", "var": "running_var"}


_RGB_PREFIX = {"rgb_encoder": "fnet1.encoder.", "context_encoder": "cnet.encoder."}


def _encoder_key(encoder: str, names: tuple[str, ...]) -> str:
    """Release key prefix of a module inside one of our ResNetFPN encoders."""
    head, rest = names[0], names[1:]
    if head.startswith("fpn_l"):
        module = f"conv_l{head[len('fpn_l'):]}_1x1"
        return {"rgb_encoder": "fnet1.", "context_encoder": "cnet.", "depth_encoder": ""}[encoder] + module
    match = re.fullmatch(r"layer(\d)_(\d)", head)
    if match:
        inner = {"downsample_conv": "downsample.0", "downsample_bn": "downsample.1"}.get(rest[0], rest[0])
        if encoder == "depth_encoder":
            return f"layer{match[1]}_lidar.{match[2]}.{inner}"
        return f"{_RGB_PREFIX[encoder]}layer{match[1]}.{match[2]}.{inner}"
    if encoder == "depth_encoder":
        return {"conv1": "conv1_lidar"}[head]
    return f"{_RGB_PREFIX[encoder]}{head}"


_HEADS = {"stage1_head": ("fc1", "fc1_rot", "fc2_rot"), "temporal_head": ("f1", "f1_rot", "f2_rot")}
_BRANCH_SUFFIX = {"forward": "", "backward": "_b"}


def _mixer_leaf(names: tuple[str, ...]) -> tuple[str, _Layout]:
    """Release name (under ``vmamba.layers.<i>.``) and layout of one leaf of a Mamba block."""
    if names[0] == "norm":
        return "norm.weight", _SAME
    names = names[1:]  # under "mixer"
    if names[0] in ("in_proj", "out_proj"):
        return f"mixer.{names[0]}.weight", _LINEAR
    suffix = _BRANCH_SUFFIX[names[0]]
    leaf = names[1:]
    table = {
        ("conv1d_weight",): (f"conv1d{suffix}.weight", _DEPTHWISE_CONV1D),
        ("conv1d_bias",): (f"conv1d{suffix}.bias", _SAME),
        ("x_proj", "kernel"): (f"x_proj{suffix}.weight", _LINEAR),
        ("dt_proj", "kernel"): (f"dt_proj{suffix}.weight", _LINEAR),
        ("dt_proj_bias",): (f"dt_proj{suffix}.bias", _SAME),
        ("A_log",): ("A_b_log" if suffix else "A_log", _SAME),
        ("D",): (f"D{suffix}", _SAME),
    }
    name, layout = table[leaf]
    return f"mixer.{name}", layout


def _temporal_leaf(names: tuple[str, ...]) -> tuple[str, _Layout]:
    """Release key and layout of a non-block leaf of our temporal encoder."""
    table = {
        ("tokens", "cls_token"): ("vmamba.cls_token", _leading_ones(2)),
        ("tokens", "pos_embed"): ("vmamba.pos_embed", _leading_ones(1)),
        ("tokens", "temporal_pos_embed"): ("vmamba.temporal_pos_embedding", _leading_ones(1)),
        ("tokens", "patch_embed", "kernel"): ("vmamba.patch_embed.proj.weight", _CONV3D_ONE_FRAME),
        ("tokens", "patch_embed", "bias"): ("vmamba.patch_embed.proj.bias", _SAME),
        ("norm_f", "weight"): ("vmamba.norm_f.weight", _SAME),
        ("head", "kernel"): ("vmamba.head.weight", _LINEAR),
        ("head", "bias"): ("vmamba.head.bias", _SAME),
    }
    return table[names]


def _leaf_rule(collection: str, path: tuple[str, ...], ndim: int) -> tuple[str, _Layout]:
    """(release key, layout) of one unstacked Flax leaf at ``path`` (module names..., leaf)."""
    *modules, leaf = path
    top = modules[0]
    if top == "temporal_encoder":
        return _temporal_leaf(tuple(path[1:]))
    if modules[-1] in _BATCH_NORMS:
        prefix = _encoder_key(top, tuple(modules[1:]))
        return f"{prefix}.{_BN_LEAVES[leaf]}", _SAME
    if top in _HEADS:
        index = int(modules[1][len("fc"):]) - 1
        prefix = _HEADS[top][index]
    elif top == "update_block":
        module = {"motion_encoder": "encoder"}.get(modules[1], modules[1])
        prefix = f"update_block.{module}.{modules[2]}"
    else:
        prefix = _encoder_key(top, tuple(modules[1:]))
    if leaf == "bias":
        return f"{prefix}.bias", _SAME
    return f"{prefix}.weight", _CONV if ndim == 4 else _LINEAR


def _flat_variables(tree: Mapping) -> dict[tuple[str, ...], tuple[int, ...]]:
    flat = jax.tree_util.tree_flatten_with_path(tree)[0]
    return {tuple(str(k.key) for k in path): tuple(leaf.shape) for path, leaf in flat}


def release_keys(variable_shapes: Mapping) -> dict[str, tuple[int, ...]]:
    """The release's ``{key: torch shape}`` that the network with these variables reads.

    ``variable_shapes``: ``{"params": ..., "batch_stats": ...}`` of arrays or ShapeDtypeStructs.
    """
    keys: dict[str, tuple[int, ...]] = {}
    for (collection, *path), shape in _flat_variables(variable_shapes).items():
        for key, _layout, torch_shape, _index in _rules(collection, tuple(path), shape):
            keys[key] = torch_shape
    return keys


def _rules(collection: str, path: tuple[str, ...], shape: tuple[int, ...]):
    """(release key, layout, torch shape, layer index or None) for each tensor behind one Flax leaf."""
    if path[:2] == ("temporal_encoder", "blocks"):
        name, layout = _mixer_leaf(path[2:])
        for layer in range(shape[0]):
            yield f"vmamba.layers.{layer}.{name}", layout, layout[1](shape[1:]), layer
        return
    key, layout = _leaf_rule(collection, path, len(shape))
    yield key, layout, layout[1](shape), None


def strip_data_parallel_prefix(state_dict: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Drop the ``module.`` prefix that ``nn.DataParallel`` puts on every key (if all keys have it)."""
    if state_dict and all(key.startswith("module.") for key in state_dict):
        return {key[len("module."):]: value for key, value in state_dict.items()}
    return dict(state_dict)


def _describe(keys, limit: int = 12) -> str:
    keys = sorted(keys)
    shown = ", ".join(keys[:limit])
    return shown + (f", ... ({len(keys)} in all)" if len(keys) > limit else "")


def _ignored(key: str, expected: Mapping[str, tuple[int, ...]]) -> bool:
    module, _, leaf = key.rpartition(".")
    if leaf == "num_batches_tracked":
        return f"{module}.running_mean" in expected
    return bool(_IGNORED.fullmatch(key))


def check_state_dict(state_dict: Mapping[str, np.ndarray], expected: Mapping[str, tuple[int, ...]]) -> None:
    """Raise :class:`ReleaseMappingError` naming missing, unexpected and mis-shaped keys."""
    present = set(state_dict)
    missing = set(expected) - present
    extra = {key for key in present - set(expected) if not _ignored(key, expected)}
    misshaped = [f"{key} {tuple(np.shape(state_dict[key]))} (expected {tuple(expected[key])})"
                 for key in sorted(present & set(expected)) if tuple(np.shape(state_dict[key])) != tuple(expected[key])]
    problems = []
    if missing:
        problems.append(f"missing {len(missing)}: {_describe(missing)}")
    if extra:
        problems.append(f"unexpected {len(extra)}: {_describe(extra)}")
    if misshaped:
        problems.append(f"mis-shaped {len(misshaped)}: {'; '.join(misshaped[:12])}")
    if problems:
        raise ReleaseMappingError("the state dict does not fit the network: " + " | ".join(problems))


def state_dict_to_variables(state_dict: Mapping[str, np.ndarray], variable_shapes: Mapping) -> dict:
    """The Flax variables (``params`` and ``batch_stats``, float32 NumPy) from a release state dict.

    ``variable_shapes`` gives the target tree (e.g. ``jax.eval_shape`` of the network's init).
    Checks the whole state dict first (:func:`check_state_dict`), so a refusal names every bad key.
    """
    state_dict = strip_data_parallel_prefix(state_dict)
    check_state_dict(state_dict, release_keys(variable_shapes))
    variables: dict = {}
    for (collection, *path), shape in _flat_variables(variable_shapes).items():
        rules = list(_rules(collection, tuple(path), shape))
        tensors = [layout[0](np.asarray(state_dict[key], np.float32)) for key, layout, _shape, _layer in rules]
        value = np.stack(tensors) if rules[0][3] is not None else tensors[0]
        node = variables.setdefault(collection, {})
        for name in path[:-1]:
            node = node.setdefault(name, {})
        node[path[-1]] = np.ascontiguousarray(value)
    return variables
