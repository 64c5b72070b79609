"""Selective scan and causal conv1d against plain NumPy loops, finite differences and each other."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads

from mamv2xcalib_jax.ssm import causal_conv1d, resolve_scan_method, selective_scan

METHODS = ("scan", "associative")


def make_inputs(seed=0, batch=2, length=9, d_inner=5, d_state=3, dtype=np.float32):
    rng = np.random.default_rng(seed)

    def normal(*shape, scale=1.0):
        return (rng.normal(scale=scale, size=shape)).astype(dtype)

    return dict(
        u=normal(batch, length, d_inner),
        delta=normal(batch, length, d_inner, scale=0.7),
        A=-np.exp(normal(d_inner, d_state, scale=0.5)),
        B=normal(batch, length, d_state),
        C=normal(batch, length, d_state),
        D=normal(d_inner),
        z=normal(batch, length, d_inner),
        delta_bias=normal(d_inner, scale=0.3),
    )


def numpy_scan(u, delta, A, B, C, D=None, z=None, delta_bias=None, delta_softplus=False):
    """Mamba's reference recurrence, one scalar at a time, in float64."""
    u, delta, A, B, C = (np.asarray(v, np.float64) for v in (u, delta, A, B, C))
    batch, length, d_inner = u.shape
    d_state = A.shape[1]
    y = np.zeros((batch, length, d_inner))
    for b in range(batch):
        for d in range(d_inner):
            h = np.zeros(d_state)
            for t in range(length):
                dt = delta[b, t, d] + (delta_bias[d] if delta_bias is not None else 0.0)
                if delta_softplus:
                    dt = np.log1p(np.exp(dt))
                for n in range(d_state):
                    h[n] = np.exp(dt * A[d, n]) * h[n] + dt * B[b, t, n] * u[b, t, d]
                out = sum(C[b, t, n] * h[n] for n in range(d_state))
                if D is not None:
                    out += D[d] * u[b, t, d]
                if z is not None:
                    out *= z[b, t, d] / (1.0 + np.exp(-z[b, t, d]))
                y[b, t, d] = out
    return y


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("full", [True, False])
def test_matches_numpy_loop(method, full):
    x = make_inputs()
    if not full:
        x = {k: x[k] for k in ("u", "delta", "A", "B", "C")}
        x["delta"] = np.abs(x["delta"])
    fn = jax.jit(lambda **kw: selective_scan(**kw, delta_softplus=full, method=method))
    y = fn(**x)
    assert y.shape == x["u"].shape and y.dtype == jnp.float32
    np.testing.assert_allclose(y, numpy_scan(**x, delta_softplus=full), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("reverse", [False, True])
def test_scan_equals_associative(reverse):
    x = make_inputs(seed=1, batch=2, length=37, d_inner=8, d_state=4)
    ys = [
        selective_scan(**x, delta_softplus=True, reverse=reverse, method=m) for m in METHODS
    ]
    np.testing.assert_allclose(ys[0], ys[1], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("method", METHODS)
def test_reverse_equals_flipped_inputs(method):
    x = make_inputs(seed=2)
    flip = {k: (v[:, ::-1] if v.ndim == 3 else v) for k, v in x.items()}
    reverse = selective_scan(**x, delta_softplus=True, reverse=True, method=method)
    flipped = selective_scan(**flip, delta_softplus=True, method=method)[:, ::-1]
    np.testing.assert_allclose(reverse, flipped, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("reverse", [False, True])
def test_causality(method, reverse):
    x = make_inputs(seed=3, length=12)
    t0 = 6
    changed = dict(x, u=x["u"].copy())
    changed["u"][:, t0] += 1.0
    y0 = selective_scan(**x, delta_softplus=True, reverse=reverse, method=method)
    y1 = selective_scan(**changed, delta_softplus=True, reverse=reverse, method=method)
    before = slice(t0 + 1, None) if reverse else slice(0, t0)
    after = slice(0, t0 + 1) if reverse else slice(t0, None)
    np.testing.assert_array_equal(y0[:, before], y1[:, before])
    assert np.all(np.abs(y0[:, t0] - y1[:, t0]) > 0)
    assert np.abs(y0[:, after] - y1[:, after]).max() > 1e-3


@pytest.mark.parametrize("method", METHODS)
def test_vmap_matches_loop(method):
    xs = [make_inputs(seed=s) for s in range(3)]
    stacked = {k: np.stack([x[k] for x in xs]) for k in xs[0]}
    fn = jax.jit(jax.vmap(lambda **kw: selective_scan(**kw, delta_softplus=True, method=method)))
    y = fn(**stacked)
    for i, x in enumerate(xs):
        np.testing.assert_allclose(y[i], selective_scan(**x, delta_softplus=True, method=method),
                                   rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("reverse", [False, True])
def test_gradients_finite_differences(method, reverse):
    with jax.enable_x64(True):
        x = make_inputs(seed=4, batch=2, length=6, d_inner=3, d_state=2, dtype=np.float64)
        names = list(x)

        def f(*args):
            return selective_scan(**dict(zip(names, args)), delta_softplus=True, reverse=reverse,
                                  method=method)

        check_grads(jax.jit(f), tuple(x.values()), order=1, modes=["rev"], eps=1e-6,
                    atol=1e-6, rtol=1e-6)


def test_scan_gradient_equals_autodiff_of_associative():
    """The hand-written VJP of the sequential scan against JAX's autodiff, at float32."""
    x = make_inputs(seed=5, batch=2, length=50, d_inner=16, d_state=4)
    rng = np.random.default_rng(0)
    weights = rng.normal(size=x["u"].shape).astype(np.float32)

    def loss(method):
        def f(*args):
            y = selective_scan(*args, delta_softplus=True, method=method)
            return jnp.sum(y * weights)
        return jax.jit(jax.grad(f, argnums=tuple(range(8))))

    g_scan = loss("scan")(*x.values())
    g_assoc = loss("associative")(*x.values())
    for name, a, b in zip(x, g_scan, g_assoc):
        np.testing.assert_allclose(a, b, rtol=1e-4, atol=1e-4, err_msg=name)


def test_gradient_inside_scanned_layers_and_vmap():
    """The hand-written VJP composes with lax.scan over layers (as the Mamba stack) and vmap."""
    x = make_inputs(seed=9, batch=1, length=8, d_inner=4, d_state=2)
    layers = np.stack([x["A"], 1.5 * x["A"]])  # two layers' A

    def stacked(u, a_layers):
        def layer(h, a):
            return selective_scan(h, x["delta"], a, x["B"], x["C"], D=x["D"], delta_softplus=True), None
        return jnp.sum(jax.lax.scan(layer, u, a_layers)[0] ** 2)

    def unrolled(u, a_layers):
        for a in a_layers:
            u = selective_scan(u, x["delta"], a, x["B"], x["C"], D=x["D"], delta_softplus=True)
        return jnp.sum(u**2)

    us = np.stack([x["u"], 2.0 * x["u"]])
    got = jax.jit(jax.vmap(jax.grad(stacked, argnums=(0, 1)), in_axes=(0, None)))(us, layers)
    for i in range(2):
        want = jax.grad(unrolled, argnums=(0, 1))(us[i], layers)
        for g, w in zip(got, want):
            np.testing.assert_allclose(g[i], w, rtol=1e-5, atol=1e-5)


def test_low_precision_input_keeps_float32_state():
    x = make_inputs(seed=6, length=30)
    low = {k: jnp.asarray(v, jnp.bfloat16) for k, v in x.items()}
    y = selective_scan(**low, delta_softplus=True)
    assert y.dtype == jnp.bfloat16
    reference = numpy_scan(**{k: np.asarray(v, np.float32) for k, v in low.items()},
                           delta_softplus=True)
    np.testing.assert_allclose(np.asarray(y, np.float32), reference, rtol=2e-2, atol=2e-2)


@pytest.mark.parametrize("backend, expected", [("cpu", "scan"), ("gpu", "associative"), ("tpu", "associative")])
def test_auto_is_the_sequential_scan_on_cpu_only(monkeypatch, backend, expected):
    monkeypatch.setattr(jax, "default_backend", lambda: backend)
    assert resolve_scan_method("auto") == expected


def test_auto_matches_the_numpy_loop_on_this_backend():
    x = make_inputs(seed=7)
    y = jax.jit(lambda inputs: selective_scan(**inputs, method="auto", delta_softplus=True))(x)
    np.testing.assert_allclose(np.asarray(y), numpy_scan(**x, delta_softplus=True), rtol=1e-4, atol=1e-5)


def test_method_resolution_and_errors():
    assert resolve_scan_method("auto") in ("scan", "associative")
    assert resolve_scan_method("associative") == "associative"
    x = make_inputs()
    with pytest.raises(ValueError, match="scan method"):
        selective_scan(**x, method="parallel")
    with pytest.raises(ValueError, match="B must have shape"):
        selective_scan(**dict(x, B=x["B"][:, :, :2]))
    with pytest.raises(ValueError, match="A must be"):
        selective_scan(**dict(x, A=x["A"].T))


def numpy_causal_conv(x, weight, bias):
    """np.convolve per channel, truncated to the first L outputs (causal, zero history)."""
    batch, length, channels = x.shape
    y = np.zeros((batch, length, channels))
    for b in range(batch):
        for c in range(channels):
            y[b, :, c] = np.convolve(x[b, :, c], weight[::-1, c])[:length] + bias[c]
    return y


@pytest.mark.parametrize("kernel", [1, 4])
def test_causal_conv1d_matches_numpy(kernel):
    rng = np.random.default_rng(7)
    x = rng.normal(size=(2, 11, 6)).astype(np.float32)
    weight = rng.normal(size=(kernel, 6)).astype(np.float32)
    bias = rng.normal(size=6).astype(np.float32)
    y = jax.jit(causal_conv1d)(x, weight, bias)
    np.testing.assert_allclose(y, numpy_causal_conv(x, weight, bias), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(causal_conv1d(x, weight), y - bias, rtol=1e-5, atol=1e-5)
    batched = jax.vmap(causal_conv1d, in_axes=(0, None, None))(x[:, None], weight, bias)
    np.testing.assert_allclose(batched[:, 0], y, rtol=1e-6)


def test_causal_conv1d_causal_and_differentiable():
    rng = np.random.default_rng(8)
    x = rng.normal(size=(1, 10, 3))
    weight = rng.normal(size=(4, 3))
    changed = x.copy()
    changed[:, 5] += 1.0
    np.testing.assert_array_equal(causal_conv1d(x, weight)[:, :5], causal_conv1d(changed, weight)[:, :5])
    with jax.enable_x64(True):
        check_grads(causal_conv1d, (x, weight, rng.normal(size=3)), order=1, modes=["rev"])
    with pytest.raises(ValueError, match="weight"):
        causal_conv1d(x, weight.T)
