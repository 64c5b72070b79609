"""Forward parity with the PyTorch release (commit a05fd5d), without torch.

The fixture in ../shared/parity/release_a05fd5d/ holds the release's outputs and intermediates for
a state dict regenerated here from a NumPy rule of its keys (../shared/parity/seeded_weights.py).
The state dict goes through ``load_release_checkpoint`` (the key mapping and layout conversions)
into the ``release`` preset, runs on the fixture's input tensors (NCHW -> NHWC), and every stored
tensor is compared, so a mismatch names the module: the encoders, the correlation lookup, each
iteration's flow and quaternion, the Mamba tokens, layer 0, the final feature and the head. The
intermediates are read with ``capture_intermediates`` and the update cell's sown lookup.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax.release import load_release_checkpoint

PARITY = Path(__file__).resolve().parents[1].parent / "shared" / "parity"
FIXTURE = PARITY / "release_a05fd5d"

# Module outputs captured by flax, by the fixture's name.
CAPTURED = {
    "fmap1": ("rgb_encoder",),
    "cnet": ("context_encoder",),
    "fmap2": ("depth_encoder",),
    "tokens": ("temporal_encoder", "tokens"),
    "layer0_out": ("temporal_encoder", "blocks", "mixer"),
    "feat": ("temporal_encoder", "norm_f"),
    "head_out": ("temporal_encoder", "head"),
}
# Absolute tolerances, float32; about 10x the differences measured (the tensors reach ~47 in the
# RGB encoders, ~18 in the correlation and tokens, ~14 px in the flows).
TOLERANCE = {"fmap1": 4e-4, "cnet": 4e-4, "fmap2": 2e-5, "corr_iter0": 3e-4, "flow": 4e-4,
             "tokens": 3e-4, "layer0_out": 2e-4, "feat": 1e-3, "head_out": 1.5e-3, "rot": 1e-4}


def _seeded_weights():
    spec = importlib.util.spec_from_file_location("seeded_weights", PARITY / "seeded_weights.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _nchw(x) -> np.ndarray:
    return np.moveaxis(np.asarray(x), -1, -3)


def _run(stage: int) -> tuple[dict, dict]:
    """(ours, the release's) for the fixture of ``stage``: {fixture name: array in its layout}."""
    root = FIXTURE / f"stage{stage}"
    if not (root / "outputs.npz").exists():
        pytest.skip(f"the parity fixture is not at {root}")
    seeded = _seeded_weights()
    model, variables = load_release_checkpoint(seeded.seeded_state_dict(seeded.load_keys(root / "keys.json")), stage)
    with np.load(root / "inputs.npz") as inputs:
        image = np.moveaxis(inputs["image1"], 1, -1)  # [N, 256, 512, 3], BGR as the release has it
        depth = np.moveaxis(inputs["image2"], 1, -1)  # [N, 256, 512, 1]
    with np.load(root / "outputs.npz") as outputs:
        theirs = {key: outputs[key] for key in outputs.files}
    if stage == 2:  # the release's batch of 5 frames is one sequence
        image, depth = image[None], depth[None]
    wanted = set(CAPTURED.values())
    apply = jax.jit(lambda v, i, d: model.apply(
        v, i, d, train=False, mutable=["intermediates"],
        capture_intermediates=lambda module, method: method == "__call__" and module.path in wanted))
    result, state = apply(variables, jnp.asarray(image), jnp.asarray(depth))
    captured = state["intermediates"]
    frame = int(theirs["intermediate_frame"][0])
    ours = {}
    for name, path in CAPTURED.items():
        node = captured
        for part in path:
            node = node.get(part, {})
        if node:
            ours[name] = np.asarray(node["__call__"][0])
    for name in ("fmap1", "cnet", "fmap2"):
        ours[name] = _nchw(ours[name][frame:frame + 1])
    # The update cell sows its lookup each iteration: [iters, N, h, w, 324].
    ours["corr_iter0"] = _nchw(np.asarray(captured["update_block"]["corr"][0][0])[frame:frame + 1])
    if stage == 1:
        ours["flow"] = np.moveaxis(np.asarray(result.flows), -1, 2)  # [12, 1, 2, 32, 64]
        ours["rot_iters"] = np.asarray(result.quaternions)  # [12, 1, 4]
        ours["rot"] = ours["rot_iters"][-1]
    else:
        ours["flow"] = np.moveaxis(np.asarray(result.flows)[:, 0], -1, 2)  # [10, 5, 2, 32, 64]
        ours["layer0_out"] = ours["layer0_out"][0]  # the scanned blocks' first layer
        # The release repeats its one quaternion per sequence for each of the 5 frames.
        ours["rot"] = np.repeat(np.asarray(result.quaternion), theirs["rot"].shape[0], axis=0)
    return ours, theirs


@pytest.fixture(scope="module")
def stage1():
    return _run(1)


@pytest.fixture(scope="module")
def stage2():
    return _run(2)


def _compare(run, name: str, tolerance: float) -> float:
    ours, theirs = run
    assert ours[name].shape == theirs[name].shape, name
    difference = float(np.max(np.abs(ours[name] - theirs[name])))
    print(f"{name}: largest difference {difference:.3g}")
    assert difference <= tolerance, f"{name} differs from the release by {difference:.3g} (> {tolerance})"
    return difference


@pytest.mark.parametrize("name", ["fmap1", "cnet", "fmap2", "corr_iter0", "flow", "rot"])
def test_stage1_intermediates(stage1, name):
    _compare(stage1, name, TOLERANCE[name])


def test_stage1_quaternion_of_every_iteration(stage1):
    ours, theirs = stage1
    for iteration in range(theirs["rot_iters"].shape[0]):
        difference = np.max(np.abs(ours["rot_iters"][iteration] - theirs["rot_iters"][iteration]))
        assert difference <= 1e-4, f"iteration {iteration}: quaternion differs by {difference:.3g}"
    # The iterations do refine: a model that repeated one answer would not pass by accident.
    assert np.max(np.abs(np.diff(theirs["rot_iters"], axis=0))) > 1e-3


@pytest.mark.parametrize("name", ["fmap1", "cnet", "fmap2", "corr_iter0", "flow", "tokens", "layer0_out",
                                  "feat", "head_out", "rot"])
def test_stage2_intermediates(stage2, name):
    _compare(stage2, name, TOLERANCE[name])
