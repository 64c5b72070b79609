"""The release key mapping: coverage of the release's keys, refusals naming keys, layer order."""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from mamv2xcalib_jax.models.config import MambaConfig, release
from mamv2xcalib_jax.models.summary import abstract_variables
from mamv2xcalib_jax.release import ReleaseMappingError, load_release_checkpoint
from mamv2xcalib_jax.release.mapping import release_keys, state_dict_to_variables

FIXTURE = Path(__file__).resolve().parents[1].parent / "shared" / "parity" / "release_a05fd5d"

# The release's layer structure at toy widths (the mapping does not depend on the sizes).
SMALL = dataclasses.replace(
    release(), height=32, width=64, iters_stage1=2, iters_stage2=2, frames=2, encoder_widths=(8, 8, 12, 16),
    feature_dim=8, hidden_dim=8, context_dim=8, corr_levels=2, corr_radius=2, motion_dims=(8, 8, 8, 8, 8),
    flow_head_dim=8, stage1_head_dims=(8, 8), temporal_head_dims=(16, 8, 8), patch_size=4, embed_dim=16,
    mamba=MambaConfig(depth=3, d_state=4, dt_rank=2, dt_bias_init="zero"))
UNUSED = {"fnet1.encoder.fc.weight": (5, 16), "cnet.encoder.fc.bias": (5,), "conv_out.weight": (4, 8, 3, 3),
          "update_block.mask.0.weight": (4, 8, 3, 3), "update_block.mask.2.bias": (9,),
          "fnet1.encoder.bn1.num_batches_tracked": ()}


@functools.lru_cache(maxsize=None)
def _shapes(stage: int, config=SMALL):
    return abstract_variables(config, stage)


def _state_dict(stage: int) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(stage)
    keys = release_keys(_shapes(stage))
    return {key: rng.standard_normal(shape).astype(np.float32) for key, shape in keys.items()}


@pytest.mark.parametrize("stage", [1, 2])
def test_mapping_reads_exactly_the_releases_keys(stage):
    """Against the real network's key list: every key read once with its shape, the rest never-used."""
    keys_file = FIXTURE / f"stage{stage}" / "keys.json"
    if not keys_file.exists():
        pytest.skip(f"no {keys_file}")
    theirs = {key: tuple(shape) for key, shape, _dtype in json.loads(keys_file.read_text())}
    ours = release_keys(_shapes(stage, release()))
    assert {key: theirs.get(key) for key in ours} == ours
    unread = sorted(set(theirs) - set(ours))
    leaves = {key.split(".")[-1] for key in unread}
    modules = {key.rsplit(".", 1)[0] for key in unread if not key.endswith("num_batches_tracked")}
    assert leaves == {"weight", "bias", "num_batches_tracked"}
    expected_unused = {"fnet1.encoder.fc", "cnet.encoder.fc", "conv_out", "update_block.mask.0", "update_block.mask.2"}
    if stage == 1:
        expected_unused |= {"fc1_trasl", "fc2_trasl"}
    assert modules == expected_unused


@pytest.mark.parametrize("stage", [1, 2])
def test_state_dict_fills_every_variable(stage):
    shapes = _shapes(stage)
    state_dict = _state_dict(stage)
    variables = state_dict_to_variables({**state_dict, **{k: np.zeros(s, np.float32) for k, s in UNUSED.items()}},
                                        shapes)
    assert [np.shape(v) for v in _leaves(variables)] == [tuple(v.shape) for v in _leaves(shapes)]
    # Each release tensor lands somewhere exactly once: the sizes and the sums of all values agree.
    assert sum(math.prod(np.shape(v)) for v in _leaves(variables)) == sum(v.size for v in state_dict.values())
    np.testing.assert_allclose(sum(float(np.sum(v, dtype=np.float64)) for v in _leaves(variables)),
                               sum(float(np.sum(v, dtype=np.float64)) for v in state_dict.values()), rtol=1e-6)


def _leaves(tree):
    if isinstance(tree, dict):
        for value in tree.values():
            yield from _leaves(value)
    else:
        yield tree


def test_mamba_layers_stack_in_order_and_directions_stay_apart():
    state_dict = _state_dict(2)
    for layer in range(SMALL.mamba.depth):
        state_dict[f"vmamba.layers.{layer}.mixer.D"][:] = layer
        state_dict[f"vmamba.layers.{layer}.mixer.D_b"][:] = -layer
    mixer = state_dict_to_variables(state_dict, _shapes(2))["params"]["temporal_encoder"]["blocks"]["mixer"]
    np.testing.assert_array_equal(mixer["forward"]["D"][:, 0], np.arange(SMALL.mamba.depth))
    np.testing.assert_array_equal(mixer["backward"]["D"][:, 0], -np.arange(SMALL.mamba.depth))
    torch_conv = state_dict["vmamba.layers.1.mixer.conv1d_b.weight"]  # [C, 1, k]
    np.testing.assert_array_equal(mixer["backward"]["conv1d_weight"][1], torch_conv[:, 0, :].T)


def test_refusals_name_the_keys():
    state_dict = _state_dict(1)
    shapes = _shapes(1)
    broken = dict(state_dict)
    del broken["update_block.gru.convz1.weight"]
    broken["stage1_head.surplus"] = np.zeros(3, np.float32)
    broken["layer2_lidar.0.conv1.weight"] = np.zeros((1, 2, 3, 3), np.float32)
    broken["not_a_bn.num_batches_tracked"] = np.zeros((), np.int64)  # only a read BatchNorm's counter is dropped
    with pytest.raises(ReleaseMappingError) as error:
        state_dict_to_variables(broken, shapes)
    message = str(error.value)
    for expected in ("missing 1: update_block.gru.convz1.weight", "stage1_head.surplus", "not_a_bn.num_batches_tracked",
                     "mis-shaped 1: layer2_lidar.0.conv1.weight (1, 2, 3, 3) (expected (8, 8, 3, 3))"):
        assert expected in message


def test_a_stage2_checkpoint_is_not_a_stage1_one():
    with pytest.raises(ReleaseMappingError, match="missing .*fc1.bias"):
        load_release_checkpoint(_state_dict(2), stage=1, config=SMALL)


def test_data_parallel_prefix_and_npz_files(tmp_path):
    state_dict = _state_dict(1)
    np.savez(tmp_path / "state.npz", **{f"module.{k}": v for k, v in state_dict.items()})
    model, variables = load_release_checkpoint(tmp_path / "state.npz", stage=1, config=SMALL)
    assert model.config == SMALL
    np.testing.assert_array_equal(np.asarray(variables["params"]["stage1_head"]["fc1"]["kernel"]),
                                  state_dict["fc1.weight"].T)
    np.testing.assert_array_equal(np.asarray(variables["batch_stats"]["depth_encoder"]["layer1_0"]["bn2"]["var"]),
                                  state_dict["layer1_lidar.0.bn2.running_var"])
