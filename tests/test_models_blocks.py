"""Model building blocks: the bidirectional Mamba mixer's causality, the update loop's
cumulative outputs, align-corners upsampling, initialisers and drop-path."""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax import correlation
from mamv2xcalib_jax.models.config import MambaConfig
from mamv2xcalib_jax.models.encoders import resize_align_corners
from mamv2xcalib_jax.models.layers import drop_path
from mamv2xcalib_jax.models.mamba import BiMambaMixer
from mamv2xcalib_jax.models.update import UpdateBlock


def _mixer_outputs(zero_branch: str | None, position: int):
    mixer = BiMambaMixer(MambaConfig(d_state=4, d_conv=3, expand=2, dt_rank=2, depth=2, dt_bias_init="zero"))
    x = jax.random.normal(jax.random.key(0), (2, 9, 8))
    params = mixer.init(jax.random.key(1), x)["params"]
    # Larger B and C than the 0.02 init, so that the state carries a change far beyond the conv.
    params = {name: {**p, "x_proj": {"kernel": 25.0 * p["x_proj"]["kernel"]}} if "x_proj" in p else p
              for name, p in params.items()}
    if zero_branch:  # x_proj = 0 makes B = C = 0, D = 0 removes the skip: the branch outputs 0.
        branch = dict(params[zero_branch])
        branch["x_proj"] = {"kernel": jnp.zeros_like(branch["x_proj"]["kernel"])}
        branch["D"] = jnp.zeros_like(branch["D"])
        params = {**params, zero_branch: branch}
    apply = jax.jit(lambda inputs: mixer.apply({"params": params}, inputs))
    changed = np.abs(np.asarray(apply(x.at[:, position].add(1.0)) - apply(x))).max(axis=(0, 2))
    return changed > 1e-6 * changed.max()  # [L] which outputs moved


def test_backward_branch_depends_only_on_the_future_and_forward_only_on_the_past():
    s = 4
    backward_only = _mixer_outputs("forward", s)
    assert not backward_only[s + 1 :].any() and backward_only[: s + 1].all()
    forward_only = _mixer_outputs("backward", s)
    assert not forward_only[:s].any() and forward_only[s:].all()
    assert _mixer_outputs(None, s).all()


def test_update_loop_outputs_the_cumulative_flow_of_each_step():
    dims = dict(motion_dims=(8, 8, 8, 8, 8), hidden_dim=8, context_dim=8, flow_head_dim=8, corr_mode="pyramid",
                corr_levels=2, corr_radius=2)
    keys = jax.random.split(jax.random.key(0), 4)
    fmap1, fmap2 = (jax.random.normal(k, (1, 4, 8, 6)) for k in keys[:2])
    pyramid = correlation.correlation_pyramid(fmap1, fmap2, 2)
    net, context = jnp.tanh(jax.random.normal(keys[2], (1, 4, 8, 8))), jax.random.normal(keys[3], (1, 4, 8, 8))
    coords0 = correlation.coords_grid(1, 4, 8)
    loop = UpdateBlock(**dims, iters=3, unroll=False)
    variables = jax.jit(loop.init)(jax.random.key(5), net, coords0, context, pyramid)
    _, (flows, hidden) = jax.jit(loop.apply)(variables, net, coords0, context, pyramid)
    assert flows.shape == (3, 1, 4, 8, 2) and hidden.shape == (3, 1, 4, 8, 8)
    terms = loop.apply(variables, context, method=lambda block, c: block.gru.fixed_input_terms(c))
    step = jax.jit(lambda carry: loop.apply(variables, carry, terms, coords0, pyramid, method=UpdateBlock.step))
    carry = (net, coords0)
    for iteration in range(3):  # the same step taken by hand
        carry, _ = step(carry)
        np.testing.assert_allclose(flows[iteration], carry[1] - coords0, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(hidden[iteration], carry[0], rtol=1e-5, atol=1e-6)
    assert np.abs(np.diff(flows, axis=0)).max() > 1e-4


@pytest.mark.parametrize("size_in,size_out", [((4, 8), (8, 16)), ((5, 3), (9, 6)), ((1, 2), (2, 4))])
def test_resize_align_corners_matches_a_loop(size_in, size_out):
    x = np.random.default_rng(0).normal(size=(2, *size_in, 3)).astype(np.float32)
    expected = np.zeros((2, *size_out, 3), np.float32)
    for i in range(size_out[0]):
        for j in range(size_out[1]):
            y = i * (size_in[0] - 1) / (size_out[0] - 1) if size_out[0] > 1 else 0.0
            xx = j * (size_in[1] - 1) / (size_out[1] - 1) if size_out[1] > 1 else 0.0
            y0, x0 = min(int(y), max(size_in[0] - 2, 0)), min(int(xx), max(size_in[1] - 2, 0))
            y1, x1 = min(y0 + 1, size_in[0] - 1), min(x0 + 1, size_in[1] - 1)
            fy, fx = y - y0, xx - x0
            expected[:, i, j] = ((1 - fy) * (1 - fx) * x[:, y0, x0] + (1 - fy) * fx * x[:, y0, x1]
                                 + fy * (1 - fx) * x[:, y1, x0] + fy * fx * x[:, y1, x1])
    np.testing.assert_allclose(resize_align_corners(jnp.asarray(x), *size_out), expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("dt_bias_init", ["inverse_softplus", "zero"])
def test_mamba_initialisation(dt_bias_init):
    mixer = BiMambaMixer(MambaConfig(d_state=4, d_conv=4, expand=2, dt_rank=3, depth=24, dt_bias_init=dt_bias_init))
    params = jax.jit(mixer.init)(jax.random.key(0), jnp.zeros((1, 5, 16)))["params"]
    for branch in ("forward", "backward"):
        p = params[branch]
        np.testing.assert_allclose(p["A_log"], np.log(np.tile(np.arange(1, 5), (32, 1))), rtol=1e-6)
        np.testing.assert_array_equal(p["D"], np.ones(32))
        dt = np.log1p(np.exp(np.asarray(p["dt_proj_bias"])))
        if dt_bias_init == "zero":
            np.testing.assert_array_equal(p["dt_proj_bias"], 0.0)
        else:
            assert dt.min() >= 1e-3 * (1 - 1e-5) and dt.max() <= 0.1 * (1 + 1e-5) and dt.std() > 0
    assert not np.allclose(params["forward"]["x_proj"]["kernel"], params["backward"]["x_proj"]["kernel"])
    assert np.std(params["in_proj"]["kernel"]) == pytest.approx(0.02 * 0.88, rel=0.15)  # truncated at 2 sigma


def test_drop_path_drops_whole_samples_and_rescales():
    class Drop(nn.Module):
        deterministic: bool

        @nn.compact
        def __call__(self, x, rate):
            return drop_path(self, x, rate, self.deterministic)

    x = jnp.ones((4000, 3, 2))
    out = Drop(False).apply({}, x, 0.25, rngs={"dropout": jax.random.key(0)})
    per_sample = np.asarray(out).reshape(4000, -1)
    kept = per_sample[:, 0] != 0
    np.testing.assert_allclose(per_sample[kept], 1.0 / 0.75, rtol=1e-6)
    assert np.all(per_sample.min(axis=1) == per_sample.max(axis=1))
    assert np.mean(~kept) == pytest.approx(0.25, abs=0.03)
    np.testing.assert_array_equal(Drop(True).apply({}, x, 0.25), x)


def _numpy_conv(x: np.ndarray, kernel: np.ndarray, strides, padding) -> np.ndarray:
    """Brute-force NHWC x HWIO convolution (cross-correlation, as lax and PyTorch define it)."""
    (sh, sw), ((pt, pb), (pl, pr)) = strides, padding
    kh, kw = kernel.shape[:2]
    padded = np.pad(x, ((0, 0), (pt, pb), (pl, pr), (0, 0)))
    out_h, out_w = (padded.shape[1] - kh) // sh + 1, (padded.shape[2] - kw) // sw + 1
    out = np.zeros((x.shape[0], out_h, out_w, kernel.shape[3]))
    for r in range(out_h):
        for c in range(out_w):
            window = padded[:, r * sh : r * sh + kh, c * sw : c * sw + kw]  # [B, kh, kw, C]
            out[:, r, c] = np.einsum("bijc,ijco->bo", window, kernel)
    return out


@pytest.mark.parametrize("kernel_hw, strides, channels", [
    ((1, 1), (1, 1), 24), ((1, 1), (2, 2), 24), ((3, 3), (1, 1), 24), ((3, 3), (2, 2), 24),
    ((1, 5), (1, 1), 64), ((5, 1), (1, 1), 64), ((3, 3), (2, 2), 64), ((7, 7), (1, 1), 2),
])
def test_conv_routes_match_a_brute_force_convolution_and_xla_gradients(kernel_hw, strides, channels):
    from mamv2xcalib_jax.models.layers import conv_general_dilated

    kh, kw = kernel_hw
    padding = ((kh // 2, kh // 2), (kw // 2, kw // 2))
    x = jax.random.normal(jax.random.key(0), (2, 9, 10, channels))
    kernel = jax.random.normal(jax.random.key(1), (kh, kw, channels, 6)) / np.sqrt(kh * kw * channels)
    numbers = jax.lax.conv_dimension_numbers(x.shape, kernel.shape, ("NHWC", "HWIO", "NHWC"))
    ours = lambda x_, k_: conv_general_dilated(x_, k_, strides, padding, dimension_numbers=numbers)  # noqa: E731
    xla = lambda x_, k_: jax.lax.conv_general_dilated(x_, k_, strides, padding, dimension_numbers=numbers)  # noqa: E731
    np.testing.assert_allclose(jax.jit(ours)(x, kernel), _numpy_conv(np.asarray(x, np.float64),
                               np.asarray(kernel, np.float64), strides, padding), atol=2e-5)
    takes_tap_route = kernel_hw != (1, 1) and channels >= 64
    assert ("custom_vjp" in str(jax.make_jaxpr(ours)(x, kernel))) == takes_tap_route
    probe = jax.random.normal(jax.random.key(2), xla(x, kernel).shape)
    loss = lambda conv: lambda x_, k_: jnp.vdot(conv(x_, k_), probe)  # noqa: E731
    ours_grads = jax.jit(jax.grad(loss(ours), argnums=(0, 1)))(x, kernel)
    for got, want in zip(ours_grads, jax.grad(loss(xla), argnums=(0, 1))(x, kernel)):
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)
