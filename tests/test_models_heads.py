"""Quaternion heads: unit outputs; the identity initialisation predicts no correction."""

import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.models.heads import QuaternionHead


def test_identity_init_predicts_the_identity_and_still_learns():
    head = QuaternionHead((16, 8), identity_init=True)
    x = jax.random.normal(jax.random.PRNGKey(0), (5, 32))
    params = head.init(jax.random.PRNGKey(1), x)
    np.testing.assert_allclose(np.asarray(jax.jit(head.apply)(params, x)), np.tile([1.0, 0, 0, 0], (5, 1)), atol=2e-2)
    grads = jax.grad(lambda p: jnp.sum(head.apply(p, x)[:, 1]))(params)
    assert all(float(jnp.abs(g).sum()) > 0 for g in jax.tree.leaves(grads))


def test_release_init_gives_unit_quaternions_of_random_rotations():
    head = QuaternionHead((16, 8), identity_init=False)
    x = jax.random.normal(jax.random.PRNGKey(0), (5, 32))
    q = head.apply(head.init(jax.random.PRNGKey(1), x), x)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(q), axis=-1), 1.0, rtol=1e-5)
    assert np.abs(np.asarray(q)[:, 1:]).max() > 0.1


def test_residual_stage2_starts_at_the_mean_of_the_stage1_estimates():
    from mamv2xcalib_jax.config import override
    from mamv2xcalib_jax.geometry import mean_quaternion, quaternion_to_matrix
    from mamv2xcalib_jax.models.config import model_preset
    from mamv2xcalib_jax.models.network import build_model, init_variables

    config = override(model_preset("cpu"), [
        "height=32", "width=64", "iters_stage1=2", "iters_stage2=2", "frames=3", "encoder_widths=8,8,8,8",
        "feature_dim=8", "hidden_dim=8", "context_dim=8", "corr_levels=2", "corr_radius=2",
        "motion_dims=8,8,8,8,8", "flow_head_dim=8", "stage1_head_dims=8,8", "temporal_head_dims=8,8,8",
        "patch_size=4", "embed_dim=8", "mamba.depth=1", "mamba.d_state=2", "mamba.dt_rank=2", "temporal_residual=true",
        "rotation_head=regress"])  # the solver heads' stage 2 starts at the profile fusion instead (test_models_rotation_heads)
    one, two = init_variables(config, 1, jax.random.PRNGKey(0)), init_variables(config, 2, jax.random.PRNGKey(1))
    params = dict(two["params"])
    for name in ("rgb_encoder", "context_encoder", "depth_encoder", "update_block", "stage1_head"):
        params[name] = one["params"][name]
    last = dict(params["temporal_head"][max(params["temporal_head"])])
    last["kernel"] = jnp.zeros_like(last["kernel"])  # the temporal head exactly at the identity
    params["temporal_head"] = {**params["temporal_head"], max(params["temporal_head"]): last}
    image = jax.random.normal(jax.random.PRNGKey(2), (2, 3, 32, 64, 3))
    depth = jax.random.uniform(jax.random.PRNGKey(3), (2, 3, 32, 64, 1))
    stage2 = build_model(config, 2).apply({"params": params, "batch_stats": one["batch_stats"]}, image, depth)
    stage1 = build_model(config, 1).apply(one, image.reshape(6, 32, 64, 3), depth.reshape(6, 32, 64, 1))
    expected = mean_quaternion(stage1.quaternions[-1].reshape(2, 3, 4), axis=1)
    np.testing.assert_allclose(np.asarray(quaternion_to_matrix(stage2.quaternion)),
                               np.asarray(quaternion_to_matrix(expected)), atol=1e-5)
