"""Mirror augmentation: a mirrored training sample is an exact sample of the mirrored world.

Independent truth: the depth map the train step rasterises from the mirrored batch, and the flow its
perturbation induces, are the mirror images of the original batch's, pixel for pixel.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax import geometry as g
from mamv2xcalib_jax.pipeline.augment import mirror_drawn, mirror_samples
from mamv2xcalib_jax.pipeline.config import DataConfig
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import load_frames

CONFIG = DataConfig(height=32, width=64, max_points=512, batch_size=4, workers=1, cache_frames=True,
                    train_max_distance=None)
S = np.diag([-1.0, 1.0, 1.0]).astype(np.float32)


def _batch(frames, config, split="train", step=0):
    with BatchLoader(frames, config, split, seed=0, max_deg=15.0) as loader:
        return loader.batch(step)


@jax.jit
def _depth(batch):
    return g.perturbed_depth(batch["points"], batch["point_mask"], batch["rotation"], batch["intrinsics"],
                             CONFIG.height, CONFIG.width)


def test_a_mirrored_batch_is_the_mirror_image_of_the_batch_in_every_input_and_target(tiny_benchmark):
    frames = load_frames(tiny_benchmark, "train")
    plain = _batch(frames, CONFIG)
    mirrored = _batch(frames, dataclasses.replace(CONFIG, augment_mirror=1.0))
    assert plain["sample_mask"].sum() == CONFIG.batch_size
    np.testing.assert_array_equal(mirrored["sample_id"], plain["sample_id"])
    np.testing.assert_array_equal(mirrored["image"], plain["image"][:, :, ::-1])
    np.testing.assert_array_equal(mirrored["points"], plain["points"] * np.array([-1.0, 1.0, 1.0], np.float32))
    np.testing.assert_allclose(mirrored["intrinsics"][:, 0, 2], CONFIG.width - plain["intrinsics"][:, 0, 2], atol=1e-5)
    np.testing.assert_allclose(mirrored["rotation"], S @ plain["rotation"] @ S, atol=1e-6)
    np.testing.assert_allclose(mirrored["target"], plain["target"] * np.array([1.0, 1.0, -1.0, -1.0]), atol=1e-6)

    depth, mirrored_depth = np.asarray(_depth(plain)), np.asarray(_depth(mirrored))
    assert (depth > 0).mean() > 0.01
    np.testing.assert_array_equal(mirrored_depth, depth[:, :, ::-1])
    flow = jax.vmap(g.rotation_flow, in_axes=(0, 0, None, None))
    grid_K = g.scale_intrinsics(jnp.asarray(plain["intrinsics"]), 0.125, 0.125)
    plain_flow = np.asarray(flow(plain["rotation"], grid_K, 4, 8))
    mirrored_flow = np.asarray(flow(mirrored["rotation"], g.mirrored_intrinsics(grid_K, 8), 4, 8))
    np.testing.assert_allclose(mirrored_flow, plain_flow[:, :, ::-1] * np.array([-1.0, 1.0]), atol=1e-4)


def test_half_of_the_samples_are_mirrored_by_their_own_draw_and_never_outside_training(tiny_benchmark):
    config = dataclasses.replace(CONFIG, augment_mirror=0.5)
    draws = [mirror_drawn(config, 0, epoch, sample) for epoch in range(8) for sample in range(50)]
    assert 0.4 < np.mean(draws) < 0.6
    assert draws == [mirror_drawn(config, 0, epoch, sample) for epoch in range(8) for sample in range(50)]
    assert not any(mirror_drawn(CONFIG, 0, epoch, sample) for epoch in range(3) for sample in range(20))

    frames = load_frames(tiny_benchmark, "train")
    plain, half = _batch(frames, CONFIG), _batch(frames, config)
    for row, sample in enumerate(plain["sample_id"]):
        expected = plain["image"][row, :, ::-1] if mirror_drawn(config, 0, 0, int(sample)) else plain["image"][row]
        np.testing.assert_array_equal(half["image"][row], expected)

    val_frames = load_frames(tiny_benchmark, "val")
    np.testing.assert_array_equal(_batch(val_frames, dataclasses.replace(CONFIG, augment_mirror=1.0), "val")["image"],
                                  _batch(val_frames, CONFIG, "val")["image"])


def test_mirror_samples_mirrors_every_frame_of_the_chosen_samples_only():
    rng = np.random.default_rng(0)
    B, T = 3, 2
    image = rng.normal(size=(B, T, 4, 6, 3)).astype(np.float32)
    points = rng.normal(size=(B, T, 5, 3)).astype(np.float32)
    K = np.broadcast_to(np.array([[5.0, 0.2, 2.5], [0.0, 5.0, 2.0], [0.0, 0.0, 1.0]], np.float32), (B, T, 3, 3)).copy()
    angles = rng.uniform(-10, 10, (B, 3)).astype(np.float32)
    rows = np.array([True, False, True])
    out_image, out_points, out_K, out_angles = mirror_samples(image, points, K, angles, rows, width=6)
    np.testing.assert_array_equal(out_image[rows], image[rows][..., ::-1, :])
    np.testing.assert_array_equal(out_points[rows], points[rows] * np.array([-1.0, 1.0, 1.0], np.float32))
    np.testing.assert_allclose(out_K[rows][..., 0, :], np.broadcast_to([5.0, -0.2, 3.5], (2, T, 3)))
    np.testing.assert_array_equal(out_angles[rows], angles[rows] * np.array([1.0, -1.0, -1.0], np.float32))
    R = np.asarray(g.euler_xyz_to_matrix(jnp.deg2rad(angles)))
    np.testing.assert_allclose(np.asarray(g.euler_xyz_to_matrix(jnp.deg2rad(out_angles)))[rows], S @ R[rows] @ S, atol=1e-6)
    for got, original in ((out_image, image), (out_points, points), (out_K, K), (out_angles, angles)):
        np.testing.assert_array_equal(got[~rows], original[~rows])
    assert not np.array_equal(out_image, image)  # a copy: the inputs are untouched


def test_mirror_probability_out_of_range_or_with_the_release_preparation_is_refused():
    with pytest.raises(ValueError, match="augment_mirror"):
        DataConfig(augment_mirror=1.5)
    with pytest.raises(ValueError, match="preparation='ours'"):
        DataConfig(augment_mirror=0.5, preparation="release")
