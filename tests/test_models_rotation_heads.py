"""model.rotation_head: the solver head returns the rotation of a geometric flow; "regress" is today's
network; every head trains end to end."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from mamv2xcalib_jax import geometry as g
from mamv2xcalib_jax.models.config import model_preset
from mamv2xcalib_jax.models.heads import fuse_frame_corrections, solver_correction
from mamv2xcalib_jax.models.summary import abstract_variables, count
from mamv2xcalib_jax.models.network import build_model, example_inputs, example_intrinsics, init_variables
from tests.test_models import TINY


@functools.cache
def variables(head: str) -> dict:
    return init_variables(dataclasses.replace(TINY, rotation_head=head), 1, jax.random.key(0))


def shapes(tree):
    return jax.tree_util.tree_map(lambda x: x.shape, tree)


def test_regress_is_todays_network_and_the_solver_heads_add_only_the_confidence_head():
    paper = model_preset("paper")
    default = abstract_variables(paper, 1)["params"]
    regress = abstract_variables(dataclasses.replace(paper, rotation_head="regress"), 1)["params"]
    assert shapes(regress) == shapes(default)
    assert count(regress) == 41_017_751 - 2 * 513_000 - 295_040 - 443_200 - 131_328 - 771  # test_models' release count
    for head, fc in (("solver", False), ("regress+solver", True)):
        params = abstract_variables(dataclasses.replace(paper, rotation_head=head), 1)["params"]
        assert ("stage1_head" in params) == fc and "confidence_head" in params
        assert {k: shapes(v) for k, v in params.items() if k != "confidence_head"} == {
            k: shapes(v) for k, v in default.items() if fc or k != "stage1_head"}


@pytest.mark.parametrize("head", ["solver", "regress+solver"])
def test_the_head_returns_the_rotation_whose_flow_it_is_given(head):
    model = build_model(dataclasses.replace(TINY, rotation_head=head), 1)
    h, w = TINY.feature_size
    perturbations = g.euler_xyz_to_matrix(jnp.deg2rad(jnp.array([[5.0, -12.0, 18.0], [-20.0, 3.0, 7.0]])))
    K = example_intrinsics(TINY, 1, batch=2) * jnp.array([1.0, 1.3])[:, None, None]
    grid_K = g.scale_intrinsics(K, 1 / 8, 1 / 8)
    flows = jnp.stack([g.rotation_flow(perturbations, grid_K, h, w)] * TINY.iters_stage1)  # [iters, B, h, w, 2]
    weights = jax.random.uniform(jax.random.key(1), flows.shape[:-1], minval=0.1)  # any weights will do
    rotations = functools.partial(model.apply, method=model.rotations)
    # Only the head's parameters: the initialiser of the encoders is the slow part.
    init = jax.jit(functools.partial(model.init, method=model.rotations))
    params = init(jax.random.key(0), flows, weights, K).get("params", {})
    if head == "regress+solver":  # the regression residual exactly at the identity
        last = max(params["stage1_head"])
        params = {**params, "stage1_head": {**params["stage1_head"], last: {
            "kernel": jnp.zeros_like(params["stage1_head"][last]["kernel"]),
            "bias": jnp.array([1.0, 0.0, 0.0, 0.0])}}}
    quaternions = jax.jit(rotations)({"params": params}, flows, weights, K)
    assert quaternions.shape == (TINY.iters_stage1, 2, 4)
    corrections = jnp.swapaxes(perturbations, -1, -2)  # the network's target: R^T
    for step in range(TINY.iters_stage1):
        np.testing.assert_allclose(np.asarray(g.quaternion_to_matrix(quaternions[step])), np.asarray(corrections),
                                   atol=5e-5)


def test_solver_head_needs_intrinsics_of_the_batch():
    config = dataclasses.replace(TINY, rotation_head="solver")
    model, tree = build_model(config, 1), abstract_variables(config, 1)
    image, depth = example_inputs(TINY, 1, batch=2)
    with pytest.raises(ValueError, match="needs intrinsics"):
        jax.eval_shape(lambda v: model.apply(v, image, depth), tree)
    with pytest.raises(ValueError, match="intrinsics must be"):
        jax.eval_shape(lambda v: model.apply(v, image, depth, intrinsics=jnp.eye(3)), tree)


def test_gradients_reach_every_module_through_the_solver_alone():
    config = dataclasses.replace(TINY, rotation_head="solver")
    model = build_model(config, 1)
    start = variables("solver")
    keys = jax.random.split(jax.random.key(2), 2)
    image, depth = example_inputs(config, 1, batch=2)
    image, depth = jax.random.normal(keys[0], image.shape), jax.random.uniform(keys[1], depth.shape)
    intrinsics = example_intrinsics(config, 1, batch=2)
    target = g.matrix_to_quaternion(g.euler_xyz_to_matrix(jnp.array([0.1, -0.2, 0.15])))

    @jax.jit
    def loss_and_grads(params):
        def loss(p):
            out, _ = model.apply({"params": p, "batch_stats": start["batch_stats"]}, image, depth, train=True,
                                 intrinsics=intrinsics, mutable=["batch_stats"])
            return jnp.mean(1.0 - jnp.sum(out.quaternions * target, axis=-1) ** 2)
        return jax.value_and_grad(loss)(params)

    value, grads = loss_and_grads(start["params"])
    assert np.isfinite(value)
    for name in grads:
        norm = float(optax.tree.norm(grads[name]))
        assert np.isfinite(norm) and norm > 0, name


def test_residual_stage2_takes_the_per_frame_estimates_from_the_solver():
    config = dataclasses.replace(TINY, rotation_head="solver", temporal_residual=True)
    tree = abstract_variables(config, 2)["params"]
    assert "confidence_head" in tree and "stage1_head" not in tree
    model = build_model(config, 2)
    image, depth = example_inputs(config, 2, batch=2)
    out = jax.eval_shape(lambda v: model.apply(v, image, depth, intrinsics=example_intrinsics(config, 2, batch=2)),
                         abstract_variables(config, 2))
    assert out.quaternion.shape == (2, 4)
    with pytest.raises(ValueError, match=r"\[B, T, 3, 3\]"):
        jax.eval_shape(lambda v: model.apply(v, image, depth), abstract_variables(config, 2))


def _frame_problem(seed: int, batch: int = 2, frames: int = 3, h: int = 6, w: int = 10, noise: float = 0.3):
    """T frames sharing one rotation per sample, each with its own K and a noisy flow and weights."""
    keys = jax.random.split(jax.random.key(seed), 4)
    rotation = g.euler_xyz_to_matrix(jax.random.uniform(keys[0], (batch, 1, 3), minval=-0.3, maxval=0.3))
    fx = 8.0 * jax.random.uniform(keys[1], (batch, frames), minval=0.8, maxval=1.3)
    zero, one = jnp.zeros_like(fx), jnp.ones_like(fx)
    K = jnp.stack([jnp.stack([fx, zero, zero + w / 2], -1), jnp.stack([zero, fx, zero + h / 2], -1),
                   jnp.stack([zero, zero, one], -1)], -2)  # [B, T, 3, 3]
    flows = g.rotation_flow(jnp.broadcast_to(rotation, (batch, frames, 3, 3)), K, h, w)
    flows = flows + noise * jax.random.normal(keys[2], flows.shape)
    weights = jax.random.uniform(keys[3], flows.shape[:-1], minval=0.0, maxval=1.0)
    return rotation[:, 0], flows, weights, K


def test_profile_fusion_is_one_solve_on_all_frames_cells():
    rotation, flows, weights, K = _frame_problem(0)
    batch, frames, h, w = weights.shape
    per_frame = solver_correction(flows, weights, K)  # the "solver" head: no residual
    fused = jax.jit(fuse_frame_corrections)(per_frame, flows, weights, K)
    # Brute force: every frame's cells as one Wahba problem (bearings through each frame's own K).
    centres = g.cell_centres(h, w).reshape(-1, 2)
    source = g.pixel_bearings(jnp.broadcast_to(centres, (batch, frames, h * w, 2)), K)
    target = g.pixel_bearings(centres + flows.reshape(batch, frames, h * w, 2), K)
    joint = g.wahba(source.reshape(batch, -1, 3), target.reshape(batch, -1, 3), weights.reshape(batch, -1))
    np.testing.assert_allclose(np.asarray(g.quaternion_to_matrix(fused)),
                               np.asarray(jnp.swapaxes(joint.rotation, -1, -2)), atol=1e-5)
    # Noisy frames fuse closer to the truth than the average frame alone gets.
    # The correction is R^T, so correction @ R is the residual.
    alone = g.rotation_angle(g.quaternion_to_matrix(per_frame) @ rotation[:, None])
    together = g.rotation_angle(g.quaternion_to_matrix(fused) @ rotation)
    assert float(jnp.mean(together)) < float(jnp.mean(alone)), (together, alone)


def test_profile_fusion_applies_the_mean_regressed_residual_after_the_fused_solve():
    _, flows, weights, K = _frame_problem(1, noise=0.0)
    residual = g.matrix_to_quaternion(g.euler_xyz_to_matrix(jnp.array([[0.02, -0.01, 0.03], [-0.04, 0.0, 0.01]])))
    solver = solver_correction(flows, weights, K)  # [B, T, 4]
    per_frame = g.quaternion_multiply(residual[:, None], solver)  # what "regress+solver" returns per frame
    fused = fuse_frame_corrections(per_frame, flows, weights, K)
    expected = g.quaternion_to_matrix(residual) @ g.quaternion_to_matrix(solver[:, 0])  # noise-free: frames agree
    np.testing.assert_allclose(np.asarray(g.quaternion_to_matrix(fused)), np.asarray(expected), atol=2e-5)


def test_without_flows_the_fusion_is_the_rotation_mean_and_its_gradient_is_finite():
    _, flows, weights, K = _frame_problem(2)
    per_frame = solver_correction(flows, weights, K)
    np.testing.assert_allclose(np.asarray(fuse_frame_corrections(per_frame)),
                               np.asarray(g.mean_quaternion(per_frame, axis=1)), atol=1e-7)
    grads = jax.grad(lambda f, wt: jnp.sum(fuse_frame_corrections(per_frame, f, wt, K)[..., 1:] ** 2),
                     argnums=(0, 1))(flows, weights)
    assert all(np.isfinite(np.asarray(x)).all() and float(jnp.abs(x).max()) > 0 for x in grads)
    # All-zero weights: the identity solve (geometry.wahba), still finite.
    zero = fuse_frame_corrections(per_frame, flows, jnp.zeros_like(weights), K)
    assert np.isfinite(np.asarray(zero)).all()
