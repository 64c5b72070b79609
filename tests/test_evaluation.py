"""Evaluation: the cascade's composition order, the fusion of a single-frame model's T estimates, and
identical metrics on 1 and 4 devices."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

import pytest

from conftest import TINY_MODEL
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.geometry import (
    euler_xyz_to_matrix,
    matrix_to_quaternion,
    rotation_angle,
    rotation_flow,
    scale_intrinsics,
)
from mamv2xcalib_jax.inference import CascadeStage, repeat_cascade, run_cascade
from mamv2xcalib_jax.models.heads import solver_correction
from mamv2xcalib_jax.models.network import Stage1Output


class _Output(NamedTuple):
    quaternions: jax.Array


class FixedCorrection(nn.Module):
    """Predicts the same correction for every sample, whatever it sees."""

    quaternion: tuple[float, float, float, float]

    def __call__(self, image, depth, train=False, intrinsics=None):
        q = jnp.broadcast_to(jnp.asarray(self.quaternion, jnp.float32), (1, image.shape[0], 4))
        return _Output(quaternions=q)


def test_cascade_applies_each_correction_after_the_previous_ones():
    config = experiment_preset("cpu", 1, TINY_MODEL)
    H, W = config.data.height, config.data.width
    perturbation = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.array([12.0, -7.0, 15.0]))))
    # Stage 1 removes part of the error, stage 2 the rest: only C2 @ C1 is the exact inverse.
    C1 = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.array([-10.0, 5.0, 3.0]))))
    C2 = (C1 @ perturbation).T
    assert float(rotation_angle(jnp.asarray(C1 @ C2 @ perturbation))) > 0.05  # the other order is wrong
    batch = {
        "image": np.zeros((2, H, W, 3), np.float32),
        "points": np.ones((2, 8, 3), np.float32), "point_mask": np.ones((2, 8), bool),
        "intrinsics": np.tile(np.eye(3, dtype=np.float32), (2, 1, 1)),
        "rotation": np.tile(perturbation.astype(np.float32), (2, 1, 1)),
        "target": np.tile(np.asarray(matrix_to_quaternion(jnp.asarray(perturbation.T, jnp.float32))), (2, 1)),
        "sample_mask": np.array([1.0, 0.0], np.float32), "sample_id": np.array([0, -1], np.int32),
    }
    stages = [CascadeStage(f"s{i}", FixedCorrection(tuple(map(float, matrix_to_quaternion(jnp.asarray(C))))), {},
                           config) for i, C in enumerate((C1, C2))]
    result = run_cascade(stages, [batch], data_mesh(jax.devices()[:1]))
    assert result.errors["initial"]["total"].shape == (1,)  # the padding sample is not counted
    np.testing.assert_allclose(result.errors["initial"]["total"],
                               np.rad2deg(float(rotation_angle(jnp.asarray(perturbation)))), atol=1e-3)
    assert result.errors["s0"]["total"][0] > 1.0
    assert result.errors["s1"]["total"][0] < 0.05
    np.testing.assert_allclose(result.corrections[0], C2 @ C1, atol=1e-5)


def test_a_repeated_cascade_applies_its_stages_again_from_each_pass_estimate():
    config = experiment_preset("cpu", 1, TINY_MODEL)
    H, W = config.data.height, config.data.width
    perturbation = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.array([9.0, -6.0, 12.0]))))
    C = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.array([-3.0, 2.0, -4.0]))))
    batch = {
        "image": np.zeros((1, H, W, 3), np.float32),
        "points": np.ones((1, 8, 3), np.float32), "point_mask": np.ones((1, 8), bool),
        "intrinsics": np.eye(3, dtype=np.float32)[None], "rotation": perturbation.astype(np.float32)[None],
        "target": np.asarray(matrix_to_quaternion(jnp.asarray(perturbation.T, jnp.float32)))[None],
        "sample_mask": np.ones(1, np.float32), "sample_id": np.zeros(1, np.int32),
    }
    stage = CascadeStage("s", FixedCorrection(tuple(map(float, matrix_to_quaternion(jnp.asarray(C))))), {}, config)
    stages = repeat_cascade([stage], 3)
    assert [s.label for s in stages] == ["s", "s, pass 2", "s, pass 3"]
    result = run_cascade(stages, [batch], data_mesh(jax.devices()[:1]))
    np.testing.assert_allclose(result.corrections[0], C @ C @ C, atol=1e-5)
    for label, applied in (("s", C), ("s, pass 2", C @ C), ("s, pass 3", C @ C @ C)):
        expected = np.rad2deg(float(rotation_angle(jnp.asarray(applied @ perturbation))))
        np.testing.assert_allclose(result.errors[label]["total"][0], expected, atol=1e-3)
    assert repeat_cascade([stage], 1) == [stage]
    with pytest.raises(ValueError, match="at least 1"):
        repeat_cascade([stage], 0)


class FlowOfARotation(nn.Module):
    """A solver-head stand-in: every frame's flow is the one ``rotation`` induces, except in frames whose
    image is all ones, whose flow is that of ``decoy`` and whose cells all have weight 0."""

    rotation: tuple[float, ...]
    decoy: tuple[float, ...]

    def __call__(self, image, depth, train=False, intrinsics=None):
        n, h, w = image.shape[0], image.shape[1] // 8, image.shape[2] // 8
        grid = scale_intrinsics(intrinsics, 1 / 8, 1 / 8)
        is_decoy = jnp.all(image == 1.0, axis=(1, 2, 3))
        rotation = jnp.where(is_decoy[:, None, None], jnp.reshape(jnp.asarray(self.decoy), (3, 3)),
                             jnp.reshape(jnp.asarray(self.rotation), (3, 3)))
        flows = rotation_flow(rotation, grid, h, w)[None]  # [1, n, h, w, 2]
        weights = jnp.broadcast_to(jnp.where(is_decoy, 0.0, 1.0)[None, :, None, None], flows.shape[:-1])
        return Stage1Output(solver_correction(flows, weights, grid[None]), flows, weights)


def test_profile_fusion_of_a_solver_head_weights_frames_by_their_cells():
    config = experiment_preset("cpu", 1, TINY_MODEL + ["model.rotation_head=solver"])
    H, W, T = config.data.height, config.data.width, 3
    perturbation = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.array([6.0, -9.0, 4.0]))), np.float32)
    decoy = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.array([-15.0, 10.0, 0.0]))), np.float32)
    K = np.array([[0.8 * W, 0, W / 2], [0, 0.8 * W, H / 2], [0, 0, 1]], np.float32)
    image = np.zeros((1, T, H, W, 3), np.float32)
    image[:, 1] = 1.0  # the middle frame is the decoy
    batch = {
        "image": image, "points": np.ones((1, T, 8, 3), np.float32), "point_mask": np.ones((1, T, 8), bool),
        "intrinsics": np.broadcast_to(K, (1, T, 3, 3)).copy(), "rotation": perturbation[None],
        "target": np.asarray(matrix_to_quaternion(jnp.asarray(perturbation.T)))[None],
        "sample_mask": np.ones(1, np.float32), "sample_id": np.zeros(1, np.int32),
    }
    # The stand-in sees the flow of the points' rotation, which is the sample's perturbation.
    model = FlowOfARotation(tuple(perturbation.ravel().tolist()), tuple(decoy.ravel().tolist()))
    stages = [CascadeStage(fusion, model, {}, config, fusion) for fusion in ("mean", "profile")]
    errors = {stage.label: run_cascade([stage], [batch], data_mesh(jax.devices()[:1])).errors[stage.label]["total"][0]
              for stage in stages}
    assert errors["profile"] < 0.01, errors  # the decoy frame's cells weigh nothing
    assert errors["mean"] > 3.0, errors  # averaging counts the decoy frame's estimate as much as the others
    with pytest.raises(ValueError, match="needs a solver rotation head"):
        CascadeStage("x", model, {}, experiment_preset("cpu", 1, TINY_MODEL + ["model.rotation_head=regress"]), "profile")


SCRIPT = """
import json, sys
import jax, numpy as np
sys.path.insert(0, sys.argv[2])
from conftest import TINY_MODEL
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.inference import CascadeStage, run_cascade
from mamv2xcalib_jax.models.network import build_model, init_variables
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import load_frames

assert len(jax.devices()) == 4, jax.devices()
config = experiment_preset("cpu", 1, TINY_MODEL + ["data.batch_size=3"])
frames = load_frames(sys.argv[1], "test")
model, variables = build_model(config.model, 1), init_variables(config.model, 1, jax.random.PRNGKey(0))
stages = [CascadeStage(label, model, variables, config) for label in ("first", "second")]
out = {}
for devices in (1, 4):
    mesh = data_mesh(jax.devices()[:devices])
    loader = BatchLoader(frames, config.data, "test", 0, 20.0, pad_to_multiple=devices)
    with loader:
        result = run_cascade(stages, loader, mesh)
    out[devices] = {"ids": result.sample_ids.tolist(), "batch": loader.batch_size, "frames": len(frames),
                    "errors": {k: {m: v.tolist() for m, v in e.items()} for k, e in result.errors.items()}}
print("RESULT" + json.dumps(out))
"""


def test_metrics_on_four_devices_equal_one_device_and_count_each_sample_once(tiny_benchmark):
    env = dict(os.environ, XLA_FLAGS=f"{os.environ.get('XLA_FLAGS', '')} --xla_force_host_platform_device_count=4",
               JAX_PLATFORMS="cpu")
    tests_dir = str(Path(__file__).parent)
    completed = subprocess.run([sys.executable, "-c", SCRIPT, str(tiny_benchmark), tests_dir], env=env,
                               capture_output=True, text=True, timeout=600)
    assert completed.returncode == 0, completed.stderr[-3000:]
    out = json.loads(completed.stdout.split("RESULT", 1)[1])
    one, four = out["1"], out["4"]
    assert one["batch"] == 3 and four["batch"] == 4
    # Batches of 3 on one device, of 4 (the last one padded) on four devices.
    for run in (one, four):
        assert sorted(run["ids"]) == list(range(run["frames"]))
    assert one["ids"] == four["ids"]
    for label, errors in one["errors"].items():
        for name, values in errors.items():
            np.testing.assert_allclose(four["errors"][label][name], values, rtol=1e-5, atol=1e-4)
