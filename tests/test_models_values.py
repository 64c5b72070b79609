"""Model blocks against NumPy references written from the architecture doc and the release's
semantics (RAFT, torchvision ResNet, VideoMamba, TimeSformer), at small shapes.

Each test takes the Flax module's variable tree, fills it with random values (biases and BN
statistics included), runs the module and the reference on the same values and compares to 1e-5.
A parameter count cannot tell a swapped gate or concatenation order; these tests can.
"""

import math

import jax
import numpy as np
import pytest

from mamv2xcalib_jax.models.encoders import BasicBlock, ResNetFPN
from mamv2xcalib_jax.models.temporal import VideoTokens
from mamv2xcalib_jax.models.timesformer import DividedSpaceTimeBlock
from mamv2xcalib_jax.models.update import FlowHead, MotionEncoder, SepConvGRU

TOLERANCE = dict(rtol=1e-5, atol=1e-5)


# NumPy building blocks (float64) --------------------------------------------------------------


def conv(x, kernel, bias=None, stride=1, padding=None):
    """Cross-correlation, NHWC x [kh, kw, C, O], zero padding (kh//2, kw//2) unless given."""
    kh, kw = kernel.shape[:2]
    ph, pw = (kh // 2, kw // 2) if padding is None else padding
    x = np.pad(x, ((0, 0), (ph, ph), (pw, pw), (0, 0)))
    height = (x.shape[1] - kh) // stride + 1
    width = (x.shape[2] - kw) // stride + 1
    out = np.zeros((x.shape[0], height, width, kernel.shape[3]))
    for i in range(kh):
        for j in range(kw):
            window = x[:, i : i + stride * (height - 1) + 1 : stride, j : j + stride * (width - 1) + 1 : stride]
            out += window @ kernel[i, j]
    return out if bias is None else out + bias


def conv_layer(x, params, **kwargs):
    return conv(x, params["kernel"], params.get("bias"), **kwargs)


def dense(x, params):
    return x @ params["kernel"] + params["bias"]


def batch_norm_inference(x, params, stats, eps=1e-5):
    return (x - stats["mean"]) / np.sqrt(stats["var"] + eps) * params["scale"] + params["bias"]


def layer_norm(x, params, eps=1e-6):
    mean = x.mean(-1, keepdims=True)
    var = ((x - mean) ** 2).mean(-1, keepdims=True)
    return (x - mean) / np.sqrt(var + eps) * params["scale"] + params["bias"]


def relu(x):
    return np.maximum(x, 0.0)


def sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def max_pool_3x3_stride2(x):
    x = np.pad(x, ((0, 0), (1, 1), (1, 1), (0, 0)), constant_values=-np.inf)
    height, width = (x.shape[1] - 3) // 2 + 1, (x.shape[2] - 3) // 2 + 1
    return np.max([x[:, i : i + 2 * height - 1 : 2, j : j + 2 * width - 1 : 2] for i in range(3) for j in range(3)],
                  axis=0)


def upsample_align_corners(x, height, width):
    """Bilinear, align_corners=True, one output pixel at a time."""
    out = np.zeros((x.shape[0], height, width, x.shape[3]))
    source = lambda i, n_in, n_out: i * (n_in - 1) / (n_out - 1) if n_out > 1 else 0.0  # noqa: E731
    for r in range(height):
        y = source(r, x.shape[1], height)
        y0 = int(np.floor(y)); y1 = min(y0 + 1, x.shape[1] - 1); fy = y - y0  # noqa: E702
        for c in range(width):
            s = source(c, x.shape[2], width)
            x0 = int(np.floor(s)); x1 = min(x0 + 1, x.shape[2] - 1); fx = s - x0  # noqa: E702
            out[:, r, c] = ((1 - fy) * ((1 - fx) * x[:, y0, x0] + fx * x[:, y0, x1])
                            + fy * ((1 - fx) * x[:, y1, x0] + fx * x[:, y1, x1]))
    return out


def softmax(x):
    e = np.exp(x - x.max(-1, keepdims=True))
    return e / e.sum(-1, keepdims=True)


def attention(x, params, heads):
    """timm's Attention over axis -2: qkv split as [q | k | v], each [heads, dim / heads]."""
    dim = x.shape[-1]
    qkv = dense(x, params["qkv"])
    q, k, v = (qkv[..., i * dim : (i + 1) * dim].reshape(x.shape[:-1] + (heads, dim // heads)) for i in range(3))
    logits = np.einsum("...qhd,...khd->...hqk", q, k) / math.sqrt(dim // heads)
    out = np.einsum("...hqk,...khd->...qhd", softmax(logits), v).reshape(x.shape)
    return dense(out, params["proj"])


gelu = np.vectorize(lambda v: 0.5 * v * (1.0 + math.erf(v / math.sqrt(2.0))))


# Parameters -----------------------------------------------------------------------------------


def random_variables(module, seed, *inputs, **kwargs):
    """The module's variable tree (names and shapes from ``module.init``), every value drawn at
    random: kernels ~ N(0, 1 / fan_in), BN variances and scales positive, the rest N(0, 0.25).

    Not the initialisers' values: those leave biases, BN statistics and some layers at 0 or 1,
    where a swapped bias or an unused branch would go unseen (and XLA:CPU compiles the ResNet's
    initialisers slowly).
    """
    shapes = jax.eval_shape(lambda *a: module.init(jax.random.key(0), *a, **kwargs), *inputs)
    rng = np.random.default_rng(seed)

    def draw(path, leaf):
        name = path[-1].key
        if name == "kernel":
            return rng.normal(0.0, 1.0 / math.sqrt(math.prod(leaf.shape[:-1])), leaf.shape)
        if name in ("var", "scale"):
            return rng.uniform(0.5, 2.0, leaf.shape)
        return rng.normal(0.0, 0.5, leaf.shape)

    return jax.tree_util.tree_map_with_path(draw, shapes)


def run(module, variables, *inputs, **kwargs):
    """The Flax module in float32 at the highest matmul precision, as float64 NumPy."""
    as32 = jax.tree.map(lambda v: np.asarray(v, np.float32), variables)
    with jax.default_matmul_precision("highest"):
        out = jax.jit(lambda v, *a: module.apply(v, *a, **kwargs))(as32, *(np.asarray(a, np.float32) for a in inputs))
    return jax.tree.map(lambda v: np.asarray(v, np.float64), out)


def normal(rng, *shape):
    return rng.normal(size=shape).astype(np.float32).astype(np.float64)


# ResNet-18 + FPN ------------------------------------------------------------------------------


def reference_basic_block(x, params, stats, strides):
    y = relu(batch_norm_inference(conv_layer(x, params["conv1"], stride=strides), params["bn1"], stats["bn1"]))
    y = batch_norm_inference(conv_layer(y, params["conv2"]), params["bn2"], stats["bn2"])
    if "downsample_conv" in params:
        x = batch_norm_inference(conv_layer(x, params["downsample_conv"], stride=strides), params["downsample_bn"],
                                 stats["downsample_bn"])
    return relu(x + y)


@pytest.mark.parametrize("cin, features, strides", [(6, 6, 1), (4, 6, 2), (4, 6, 1)])
def test_basic_block_in_inference_mode_matches_numpy(cin, features, strides):
    rng = np.random.default_rng(0)
    x = normal(rng, 2, 8, 10, cin)
    block = BasicBlock(features, strides)
    variables = random_variables(block, 1, x, train=False)
    assert ("downsample_conv" in variables["params"]) == (strides != 1 or cin != features)
    got = run(block, variables, x, train=False)
    expected = reference_basic_block(x, variables["params"], variables["batch_stats"], strides)
    assert got.shape == expected.shape == (2, 8 // strides, 10 // strides, features)
    np.testing.assert_allclose(got, expected, **TOLERANCE)


@pytest.mark.parametrize("stem", ["rgb", "depth"])
def test_resnet_fpn_matches_numpy(stem):
    rng = np.random.default_rng(2)
    widths, out_dim = (4, 6, 8, 10), 5
    x = normal(rng, 2, 64, 48, 3 if stem == "rgb" else 1)
    encoder = ResNetFPN(widths, out_dim, stem)
    variables = random_variables(encoder, 3, x, train=False)
    params, stats = variables["params"], variables.get("batch_stats", {})
    # Stem: 7x7/2 conv (rgb: no bias, BN, ReLU; depth: bias, LeakyReLU 0.1), 3x3/2 max-pool.
    y = conv_layer(x, params["conv1"], stride=2)
    if stem == "rgb":
        assert "bias" not in params["conv1"]
        y = relu(batch_norm_inference(y, params["bn1"], stats["bn1"]))
    else:
        assert "bn1" not in params
        y = np.where(y > 0, y, 0.1 * y)
    y = max_pool_3x3_stride2(y)
    levels = []
    for index in range(4):
        for block in range(2):
            name = f"layer{index + 1}_{block}"
            y = reference_basic_block(y, params[name], stats[name], 2 if index > 0 and block == 0 else 1)
        levels.append(y)
    # FPN: 1x1 laterals with bias, top-down sums, output at layer2 (1/8).
    top = conv_layer(levels[3], params["fpn_l4"])
    for level in (2, 1):
        skip = conv_layer(levels[level], params[f"fpn_l{level + 1}"])
        top = upsample_align_corners(top, skip.shape[1], skip.shape[2]) + skip
    got = run(encoder, variables, x, train=False)
    assert got.shape == top.shape == (2, 8, 6, out_dim)
    np.testing.assert_allclose(got, top, **TOLERANCE)


# RAFT update block ----------------------------------------------------------------------------


def test_motion_encoder_matches_numpy():
    rng = np.random.default_rng(4)
    dims = (7, 6, 5, 4, 9)
    flow, corr = normal(rng, 2, 6, 8, 2), normal(rng, 2, 6, 8, 11)
    encoder = MotionEncoder(dims)
    params = random_variables(encoder, 5, flow, corr)["params"]
    cor = relu(conv_layer(relu(conv_layer(corr, params["convc1"])), params["convc2"]))
    flo = relu(conv_layer(relu(conv_layer(flow, params["convf1"])), params["convf2"]))
    assert params["convf1"]["kernel"].shape[:2] == (7, 7) and params["convc1"]["kernel"].shape[:2] == (1, 1)
    motion = relu(conv_layer(np.concatenate([cor, flo], -1), params["conv"]))  # correlation first
    expected = np.concatenate([motion, flow], -1)  # the flow itself is the last two channels
    got = run(encoder, {"params": params}, flow, corr)
    assert got.shape == (2, 6, 8, 9)
    np.testing.assert_allclose(got, expected, **TOLERANCE)


def test_sep_conv_gru_matches_numpy():
    rng = np.random.default_rng(6)
    hidden, fixed = 5, 4
    h, x = np.tanh(normal(rng, 2, 7, 9, hidden)), normal(rng, 2, 7, 9, 6)
    gru = SepConvGRU(hidden, fixed, x.shape[-1])

    def step(module, h_, x_):  # the fixed (context) share computed apart, as the update loop does
        return module(h_, x_[..., fixed:], module.fixed_input_terms(x_[..., :fixed]))

    params = random_variables(gru, 7, h, x, method=step)["params"]
    expected = h
    # Horizontal (1x5) then vertical (5x1); z, r from [h, x]; q from [r * h, x].
    for suffix, kernel in (("1", (1, 5)), ("2", (5, 1))):
        for gate in "zrq":
            assert params[f"conv{gate}{suffix}"]["kernel"].shape[:2] == kernel
        hx = np.concatenate([expected, x], -1)
        z = sigmoid(conv_layer(hx, params[f"convz{suffix}"]))
        r = sigmoid(conv_layer(hx, params[f"convr{suffix}"]))
        q = np.tanh(conv_layer(np.concatenate([r * expected, x], -1), params[f"convq{suffix}"]))
        expected = (1 - z) * expected + z * q
    got = run(gru, {"params": params}, h, x, method=step)
    np.testing.assert_allclose(got, expected, **TOLERANCE)


def test_flow_head_matches_numpy():
    rng = np.random.default_rng(8)
    x = normal(rng, 2, 5, 6, 4)
    head = FlowHead(7)
    params = random_variables(head, 9, x)["params"]
    expected = conv_layer(relu(conv_layer(x, params["conv1"])), params["conv2"])
    got = run(head, {"params": params}, x)
    assert got.shape == (2, 5, 6, 2)
    np.testing.assert_allclose(got, expected, **TOLERANCE)


# Stage-2 temporal encoder pieces --------------------------------------------------------------


def test_video_tokens_match_numpy():
    rng = np.random.default_rng(10)
    batch, frames, height, width, p, dim = 2, 3, 8, 12, 4, 6
    flows = normal(rng, batch, frames, height, width, 2)
    tokens = VideoTokens(p, dim)
    params = random_variables(tokens, 11, flows)["params"]
    # Non-overlapping p x p patches, row-major within a frame; a dot product with the kernel.
    patches = flows.reshape(batch, frames, height // p, p, width // p, p, 2)
    kernel, bias = params["patch_embed"]["kernel"], params["patch_embed"]["bias"]
    embedded = np.einsum("xtiajbc,abcd->xtijd", patches, kernel) + bias
    n = (height // p) * (width // p)
    embedded = embedded.reshape(batch, frames, n, dim)
    pos, time, cls = params["pos_embed"], params["temporal_pos_embed"], params["cls_token"]
    assert pos.shape == (1 + n, dim) and time.shape == (frames, dim)
    expected = [np.broadcast_to(cls + pos[0], (batch, 1, dim))]
    for t in range(frames):  # time-major: all of frame 0's patches, then frame 1's ...
        expected.append(embedded[:, t] + pos[1:] + time[t])
    expected = np.concatenate(expected, axis=1)
    got = run(tokens, {"params": params}, flows)
    assert got.shape == (batch, 1 + frames * n, dim)
    np.testing.assert_allclose(got, expected, **TOLERANCE)


def reference_timesformer_block(x, params, frames, heads):
    """TimeSformer's divided space-time block (drop-path off) on time-major tokens."""
    batch, length, dim = x.shape
    n = (length - 1) // frames
    cls, patches = x[:, :1], x[:, 1:].reshape(batch, frames, n, dim)
    over_time = patches.transpose(0, 2, 1, 3)  # [batch, n, T, dim]: each patch position over time
    res_t = attention(layer_norm(over_time, params["temporal_norm1"]), params["temporal_attn"], heads)
    patches = patches + dense(res_t, params["temporal_fc"]).transpose(0, 2, 1, 3)
    spatial = np.concatenate([np.broadcast_to(cls[:, None], (batch, frames, 1, dim)), patches], axis=2)
    res_s = attention(layer_norm(spatial, params["norm1"]), params["attn"], heads)  # [batch, T, 1 + n, dim]
    cls = cls + res_s[:, :, 0].mean(axis=1, keepdims=True)  # the cls updates averaged over frames
    x = np.concatenate([cls, (patches + res_s[:, :, 1:]).reshape(batch, frames * n, dim)], axis=1)
    return x + dense(gelu(dense(layer_norm(x, params["norm2"]), params["fc1"])), params["fc2"])


def test_timesformer_block_matches_numpy():
    rng = np.random.default_rng(12)
    batch, frames, n, dim, heads = 2, 3, 4, 8, 2
    x = normal(rng, batch, 1 + frames * n, dim)
    block = DividedSpaceTimeBlock(frames, heads, mlp_ratio=2, deterministic=True)
    params = random_variables(block, 13, x, 0.0)["params"]
    got, _ = run(block, {"params": params}, x, 0.0)
    np.testing.assert_allclose(got, reference_timesformer_block(x, params, frames, heads), **TOLERANCE)
