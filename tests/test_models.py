"""The network: parameter counts against closed forms and the release, shapes, traces, train steps."""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.extend
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from mamv2xcalib_jax.cli import main
from mamv2xcalib_jax.config import override
from mamv2xcalib_jax.models.config import MambaConfig, ModelConfig, model_preset
from mamv2xcalib_jax.models.network import build_model, example_inputs, example_intrinsics, init_variables
from mamv2xcalib_jax.models.summary import abstract_variables, count

TINY = ModelConfig(
    height=32, width=64, iters_stage1=2, iters_stage2=2, frames=2,
    encoder_widths=(8, 8, 12, 16), feature_dim=8, hidden_dim=8, context_dim=8,
    corr_levels=2, corr_radius=2, motion_dims=(8, 8, 8, 8, 8), flow_head_dim=8,
    stage1_head_dims=(8, 8), temporal_head_dims=(16, 8, 8), patch_size=4, embed_dim=16, mamba=MambaConfig(depth=2, d_state=4, dt_rank=2),
    timesformer_depth=1, attention_heads=2, gru_unroll=False,
)


# ---- closed-form parameter counts (written from the layer list, not from the code) ----------

def conv(kh, kw, cin, cout, bias=True):
    return kh * kw * cin * cout + (cout if bias else 0)


def resnet_fpn(widths, out, stem):
    rgb = stem == "rgb"
    total = conv(7, 7, 3 if rgb else 1, widths[0], bias=not rgb) + (2 * widths[0] if rgb else 0)
    cin = widths[0]
    for index, width in enumerate(widths):
        for block in range(2):
            total += conv(3, 3, cin, width, False) + conv(3, 3, width, width, False) + 4 * width
            if index > 0 and block == 0:
                total += conv(1, 1, cin, width, False) + 2 * width
            cin = width
    return total + sum(conv(1, 1, w, out) for w in widths[1:])


def update_block(c: ModelConfig):
    corr = (c.corr_levels if c.cost_volume == "4d" else 1) * (2 * c.corr_radius + 1) ** 2
    c1, c2, f1, f2, out = c.motion_dims
    motion = conv(1, 1, corr, c1) + conv(3, 3, c1, c2) + conv(7, 7, 2, f1) + conv(3, 3, f1, f2)
    motion += conv(3, 3, c2 + f2, out - 2)
    gru = 6 * conv(1, 5, c.hidden_dim + c.context_dim + out, c.hidden_dim)  # over [h, context, motion]
    flow_head = conv(3, 3, c.hidden_dim, c.flow_head_dim) + conv(3, 3, c.flow_head_dim, 2)
    return motion + gru + flow_head


def mlp(sizes):
    return sum(a * b + b for a, b in zip(sizes[:-1], sizes[1:]))


def temporal_encoder(c: ModelConfig):
    d, di = c.embed_dim, c.d_inner
    h, w = c.feature_size
    n = (h // c.patch_size) * (c.iters_stage2 * w // c.patch_size)
    tokens = conv(c.patch_size, c.patch_size, 2, d) + (1 + n) * d + c.frames * d + d
    if c.temporal == "mamba":
        m = c.mamba
        direction = di * m.d_conv + di + di * (m.dt_rank + 2 * m.d_state) + m.dt_rank * di + di + di * m.d_state + di
        block = d * 2 * di + di * d + 2 * direction + d
        blocks, norm = m.depth * block, d
    else:
        attention = mlp([d, 3 * d]) + mlp([d, d])
        block = 3 * 2 * d + 2 * attention + mlp([d, d]) + mlp([d, c.mlp_ratio * d, d])
        blocks, norm = c.timesformer_depth * block, 2 * d
    return tokens + blocks + norm + mlp([d, c.temporal_head_dims[0]])


def expected_counts(c: ModelConfig, stage: int) -> dict[str, int]:
    counts = {
        "rgb_encoder": resnet_fpn(c.encoder_widths, c.feature_dim, "rgb"),
        "context_encoder": resnet_fpn(c.encoder_widths, c.hidden_dim + c.context_dim, "rgb"),
        "depth_encoder": resnet_fpn(c.encoder_widths, c.feature_dim, "depth"),
        "update_block": update_block(c),
    }
    h, w = c.feature_size
    if stage == 1 or c.temporal_residual:
        if c.rotation_head != "solver":
            counts["stage1_head"] = mlp([2 * h * w, *c.stage1_head_dims, 4])
        if c.rotation_head != "regress":
            counts["confidence_head"] = conv(3, 3, c.hidden_dim, c.flow_head_dim) + conv(3, 3, c.flow_head_dim, 1)
    if stage == 2:
        counts["temporal_encoder"] = temporal_encoder(c)
        counts["temporal_head"] = mlp([*c.temporal_head_dims, 4])
    return counts


@functools.cache
def tiny_variables(stage: int) -> dict:
    """Initialised TINY variables (the initialiser's compile is the slow part; shared by tests)."""
    return init_variables(TINY, stage, jax.random.key(0))


def module_counts(config, stage):
    params = abstract_variables(config, stage)["params"]
    return {name: count(tree) for name, tree in params.items()}


def test_paper_counts_match_the_release_without_its_unused_layers():
    paper = model_preset("paper")
    stage2 = module_counts(paper, 2)
    # The release's table minus ResNet fc (513,000 each), the unused 3x3 conv and the mask head.
    assert stage2 == {
        "rgb_encoder": 11_919_656 - 513_000, "context_encoder": 11_919_656 - 513_000,
        "depth_encoder": 11_400_320, "update_block": 3_120_960 - 443_200,
        "temporal_encoder": 7_279_808, "temporal_head": 1_181_444,
    }
    assert sum(stage2.values()) == 45_352_644
    assert stage2["temporal_encoder"] + stage2["temporal_head"] == 8_461_252  # frozen-phase trainables
    stage1 = module_counts(paper, 1)
    # Release stage 1 minus the fc layers, the 3x3 conv, the mask head and the translation head.
    assert stage1["stage1_head"] == 2_362_119 - (512 * 256 + 256) - (256 * 3 + 3)
    assert sum(stage1.values()) == 41_017_751 - 2 * 513_000 - 295_040 - 443_200 - 131_328 - 771


ABLATIONS = [[], ["temporal=timesformer"], ["cost_volume=lccnet3d"], ["iters_stage1=1", "iters_stage2=1"],
             ["correlation=on_demand"], ["rotation_head=solver"], ["rotation_head=regress+solver"]]


@pytest.mark.parametrize("preset", ["paper", "cpu"])
@pytest.mark.parametrize("changes", ABLATIONS, ids=lambda c: ",".join(c) or "full")
def test_counts_match_closed_forms(preset, changes):
    config = override(model_preset(preset), changes)
    for stage in (1, 2):
        assert module_counts(config, stage) == expected_counts(config, stage)


def test_stage1_parts_drop_into_stage2_by_name():
    one, two = abstract_variables(TINY, 1), abstract_variables(TINY, 2)
    for collection in ("params", "batch_stats"):
        for name in one[collection]:
            if name != "stage1_head":
                shapes = lambda t: jax.tree_util.tree_map(lambda x: x.shape, t)  # noqa: E731
                assert shapes(one[collection][name]) == shapes(two[collection][name])


@pytest.mark.parametrize("changes", ABLATIONS + [["temporal=timesformer", "cost_volume=lccnet3d"]],
                         ids=lambda c: ",".join(c) or "full")
def test_output_shapes_and_dtypes(changes):
    config = override(TINY, changes)
    h, w = config.feature_size
    for stage in (1, 2):
        model = build_model(config, stage)
        image, depth = example_inputs(config, stage, batch=3)
        intrinsics = example_intrinsics(config, stage, batch=3)
        variables = abstract_variables(config, stage)
        out = jax.eval_shape(lambda v, i, d, k: model.apply(v, i, d, intrinsics=k), variables, image, depth, intrinsics)
        iters = config.iters(stage)
        if stage == 1:
            assert out.quaternions.shape == (iters, 3, 4) and out.flows.shape == (iters, 3, h, w, 2)
            assert out.weights is None if config.rotation_head == "regress" else out.weights.shape == (iters, 3, h, w)
        else:
            assert out.quaternion.shape == (3, 4) and out.flows.shape == (iters, 3, config.frames, h, w, 2)
        assert all(x.dtype == jnp.float32 for x in out if x is not None)


def test_bad_inputs_and_configs_raise_clear_errors():
    with pytest.raises(ValueError, match="temporal"):
        ModelConfig(temporal="lstm")
    with pytest.raises(ValueError, match="stage-1 network"):
        build_model(dataclasses.replace(TINY, temporal="none"), 2)
    model = build_model(TINY, 1)
    image, depth = example_inputs(TINY, 1)
    with pytest.raises(ValueError, match="depth must be"):
        jax.eval_shape(lambda v: model.apply(v, image, image), abstract_variables(TINY, 1))
    with pytest.raises(ValueError, match="patch_size"):
        abstract_variables(dataclasses.replace(TINY, patch_size=3), 2)


def _equation_count(jaxpr) -> int:
    total = 0
    for eqn in jaxpr.eqns:
        total += 1
        for sub in jax.extend.core.jaxprs_in_params(eqn.params):
            total += _equation_count(sub)
    return total


@pytest.mark.parametrize("unroll", [True, False])
def test_update_loop_is_traced_once_for_any_iteration_count(unroll):
    sizes = []
    for iters in (1, 4):
        config = dataclasses.replace(TINY, iters_stage1=iters, gru_unroll=unroll)
        model = build_model(config, 1)
        image, depth = example_inputs(config, 1)
        jaxpr = jax.make_jaxpr(lambda v: model.apply(v, image, depth))(abstract_variables(config, 1))
        sizes.append(_equation_count(jaxpr.jaxpr))
    assert sizes[0] == sizes[1]


def _inputs(config, stage, batch, seed):
    image, depth = example_inputs(config, stage, batch)
    k1, k2 = jax.random.split(jax.random.key(seed))
    return jax.random.normal(k1, image.shape), jax.random.uniform(k2, depth.shape)


def test_jitted_apply_traces_once_frozen_bn_is_eval_and_unrolled_equals_rolled():
    model = build_model(TINY, 1)
    variables = tiny_variables(1)
    traces = []

    def frozen_forward(v, i, d):
        traces.append(1)
        return model.apply(v, i, d, train=True, freeze_batch_stats=True, mutable=["batch_stats"])

    jitted = jax.jit(frozen_forward)
    first, _ = jitted(variables, *_inputs(TINY, 1, 2, 1))
    second, state = jitted(variables, *_inputs(TINY, 1, 2, 2))
    assert len(traces) == 1
    assert not np.allclose(first.flows, second.flows)
    same = jax.tree_util.tree_map(lambda a, b: bool(jnp.all(a == b)), state["batch_stats"], variables["batch_stats"])
    assert all(jax.tree_util.tree_leaves(same))
    unrolled = build_model(dataclasses.replace(TINY, gru_unroll=True), 1)
    evaluated = jax.jit(unrolled.apply)(variables, *_inputs(TINY, 1, 2, 2))
    np.testing.assert_allclose(evaluated.flows, second.flows, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(evaluated.quaternions, second.quaternions, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(second.quaternions, axis=-1), 1.0, rtol=1e-6)


def _loss(quaternions):
    # 1 - <q, identity>^2: zero at the identity rotation, either sign.
    return jnp.mean(1.0 - quaternions[..., 0] ** 2)


@pytest.mark.parametrize("stage", [1, 2])
def test_one_jitted_train_step_updates_every_module(stage):
    config = TINY
    model = build_model(config, stage)
    variables = tiny_variables(stage)
    optimizer = optax.adam(1e-3)
    opt_state = optimizer.init(variables["params"])

    @jax.jit
    def step(params, batch_stats, opt_state, image, depth, key):
        def loss_fn(p):
            out, state = model.apply({"params": p, "batch_stats": batch_stats}, image, depth, train=True,
                                     mutable=["batch_stats"], rngs={"dropout": key})
            return _loss(out.quaternions if stage == 1 else out.quaternion), state

        (loss, state), grads = jax.value_and_grad(loss_fn, has_aux=True)(params)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), state["batch_stats"], opt_state, loss, grads

    image, depth = _inputs(config, stage, 2, 3)
    params, stats, _, loss, grads = step(variables["params"], variables["batch_stats"], opt_state,
                                         image, depth, jax.random.key(4))
    assert np.isfinite(loss)
    for name in grads:
        norm = optax.tree.norm(grads[name])
        assert np.isfinite(norm) and norm > 0, name
    changed = jax.tree_util.tree_map(lambda a, b: bool(jnp.any(a != b)), stats, variables["batch_stats"])
    assert all(jax.tree_util.tree_leaves(changed))


def test_info_prints_the_table_and_total(capsys):
    assert main(["info", "--preset", "paper", "--stage", "2", "--depth", "1"]) == 0
    out = capsys.readouterr().out
    assert "temporal_encoder" in out and "7,279,808" in out and "45,352,644" in out
    assert main(["info", "--preset", "cpu", "--stage", "1", "--set", "temporal=none", "iters_stage1=1"]) == 0
    config = override(model_preset("cpu"), ["iters_stage1=1"])
    assert f"{sum(expected_counts(config, 1).values()):,}" in capsys.readouterr().out
