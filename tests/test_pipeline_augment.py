"""Photometric augmentation: each operation does what it says, only on training batches,
deterministically per (seed, epoch, sample), and the default config leaves batches unchanged."""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from mamv2xcalib_jax.pipeline.augment import augment_images, augment_rng, augmentation_enabled
from mamv2xcalib_jax.pipeline.config import DataConfig
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.pipeline.samples import IMAGENET_MEAN, IMAGENET_STD, prepare_frame
from mamv2xcalib_jax.readers import load_frames

CONFIG = DataConfig(height=32, width=64, max_points=512, batch_size=2, workers=1, cache_frames=True,
                    train_max_distance=None)
ALL_ON = dataclasses.replace(CONFIG, augment_probability=1.0, augment_blur=1.0, augment_noise=0.03,
                             augment_brightness=0.3, augment_contrast=0.3, augment_gamma=0.3, augment_jpeg_quality=30)
GEOMETRY = ("points", "point_mask", "intrinsics", "rotation", "target", "sample_mask", "sample_id")


def normalised(rgb: np.ndarray) -> np.ndarray:
    return ((rgb - IMAGENET_MEAN) / IMAGENET_STD).astype(np.float32)


def rgb_of(image: np.ndarray) -> np.ndarray:
    return image * IMAGENET_STD + IMAGENET_MEAN


def smooth_image(seed: int = 0) -> np.ndarray:
    """[32, 64, 3] RGB in [0.15, 0.75]: a gradient with mild texture (no clipping by the operations)."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[0:32, 0:64]
    base = 0.2 + 0.5 * (cols / 63.0)[..., None] * np.array([1.0, 0.8, 0.6]) + 0.1 * (rows / 31.0)[..., None]
    return np.clip(base + rng.uniform(-0.05, 0.05, (32, 64, 3)), 0.15, 0.75).astype(np.float32)


def only(**fields) -> DataConfig:
    return dataclasses.replace(CONFIG, augment_probability=1.0, **fields)


def test_off_by_default_and_any_field_turns_it_on():
    assert not augmentation_enabled(DataConfig())
    assert not augmentation_enabled(dataclasses.replace(ALL_ON, augment_probability=0.0))
    for name in ("augment_blur", "augment_noise", "augment_brightness", "augment_contrast", "augment_gamma"):
        assert augmentation_enabled(dataclasses.replace(CONFIG, **{name: 0.1}))
    assert augmentation_enabled(dataclasses.replace(CONFIG, augment_jpeg_quality=50))
    with pytest.raises(ValueError, match="augment_jpeg_quality"):
        DataConfig(augment_jpeg_quality=99)
    with pytest.raises(ValueError, match="augment_probability"):
        DataConfig(augment_probability=1.5)


@pytest.mark.parametrize("seed", range(4))
def test_brightness_is_one_gain_within_its_bound(seed):
    rgb = smooth_image(seed)
    (out,) = augment_images([normalised(rgb)], only(augment_brightness=0.3), augment_rng(seed, 0, 0))
    gain = rgb_of(out) / rgb
    assert np.ptp(gain) < 1e-4 and 0.7 - 1e-5 <= gain.mean() <= 1.3 + 1e-5 and abs(gain.mean() - 1) > 1e-4


@pytest.mark.parametrize("seed", range(4))
def test_contrast_scales_deviations_from_the_mean(seed):
    rgb = smooth_image(seed)
    (out,) = augment_images([normalised(rgb)], only(augment_contrast=0.3), augment_rng(seed, 0, 0))
    out = rgb_of(out)
    np.testing.assert_allclose(out.mean(), rgb.mean(), atol=1e-5)
    factor = np.sum((out - out.mean()) * (rgb - rgb.mean())) / np.sum((rgb - rgb.mean()) ** 2)
    np.testing.assert_allclose(out - out.mean(), factor * (rgb - rgb.mean()), atol=1e-5)
    assert 0.7 - 1e-5 <= factor <= 1.3 + 1e-5


@pytest.mark.parametrize("seed", range(4))
def test_gamma_is_one_power_within_its_bound(seed):
    rgb = smooth_image(seed)
    (out,) = augment_images([normalised(rgb)], only(augment_gamma=0.3), augment_rng(seed, 0, 0))
    exponent = np.log(rgb_of(out)) / np.log(rgb)
    assert np.ptp(exponent) < 1e-3 and np.exp(-0.3) - 1e-4 <= exponent.mean() <= np.exp(0.3) + 1e-4


def test_blur_is_a_gaussian_that_removes_fine_detail():
    rgb = smooth_image(1)
    (out,) = augment_images([normalised(rgb)], only(augment_blur=1.5), augment_rng(0, 0, 0))
    out = rgb_of(out)
    # It equals OpenCV's Gaussian blur of some sigma within the bound, and removes detail.
    errors = [np.abs(cv2.GaussianBlur(rgb, (0, 0), s) - out).max() for s in np.linspace(0.05, 1.5, 59)]
    assert min(errors) < 2e-3
    assert np.abs(np.diff(out, axis=1)).mean() < np.abs(np.diff(rgb, axis=1)).mean()


def test_noise_is_zero_mean_and_within_its_bound():
    rgb = np.full((32, 64, 3), 0.5, np.float32)
    (out,) = augment_images([normalised(rgb)], only(augment_noise=0.05), augment_rng(3, 0, 0))
    residual = rgb_of(out) - rgb
    assert 0.0 < residual.std() <= 0.05 * 1.05 and abs(residual.mean()) < 0.003


def test_jpeg_recompression_is_lossy_at_a_quality_within_its_bound():
    rgb = smooth_image(2)
    (out,) = augment_images([normalised(rgb)], only(augment_jpeg_quality=20), augment_rng(0, 0, 0))
    out = rgb_of(out)
    bgr = np.rint(rgb[..., ::-1] * 255).astype(np.uint8)
    decoded = {q: cv2.imdecode(cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, q])[1], cv2.IMREAD_COLOR)
               for q in range(20, 96)}
    matches = [q for q, image in decoded.items() if np.array_equal(image[..., ::-1], np.rint(out * 255).astype(np.uint8))]
    assert matches and np.abs(out - rgb).max() > 1.5 / 255


def test_frames_of_a_sample_share_the_tone_and_inputs_are_untouched():
    rgb = smooth_image(4)
    images = [normalised(rgb), normalised(rgb)]
    copies = [i.copy() for i in images]
    config = only(augment_brightness=0.3, augment_gamma=0.3)
    first, second = augment_images(images, config, augment_rng(0, 2, 5))
    np.testing.assert_array_equal(first, second)
    assert all(np.array_equal(a, b) for a, b in zip(images, copies))
    again = augment_images(images, config, augment_rng(0, 2, 5))[0]
    np.testing.assert_array_equal(first, again)
    assert not np.array_equal(first, augment_images(images, config, augment_rng(0, 3, 5))[0])  # another epoch


def _batch(frames, config, split, step=0):
    with BatchLoader(frames, config, split, seed=0, max_deg=10.0) as loader:
        return loader, loader.batch(step)


def _unaugmented_images(loader, batch, epoch=0):
    return np.stack([prepare_frame(loader.sample_frames(int(i), epoch)[0], loader.config).image for i in batch["sample_id"]])


def test_default_config_leaves_training_batches_unchanged(tiny_benchmark):
    frames = load_frames(tiny_benchmark, "train")
    loader, batch = _batch(frames, CONFIG, "train")
    np.testing.assert_array_equal(batch["image"], _unaugmented_images(loader, batch))


def test_augmentation_is_deterministic_on_train_only_and_keeps_the_geometry(tiny_benchmark):
    frames = load_frames(tiny_benchmark, "train")
    plain_loader, plain = _batch(frames, CONFIG, "train")
    loader, augmented = _batch(frames, ALL_ON, "train")
    _, again = _batch(frames, ALL_ON, "train")
    for key in GEOMETRY:
        np.testing.assert_array_equal(augmented[key], plain[key])
    np.testing.assert_array_equal(augmented["image"], again["image"])
    assert not np.array_equal(augmented["image"], plain["image"])
    np.testing.assert_array_equal(plain["image"], _unaugmented_images(plain_loader, plain))
    # The next epoch draws other augmentations for the same sample (every sample is in every epoch).
    sample = int(augmented["sample_id"][0])
    steps = range(loader.steps_per_epoch, 2 * loader.steps_per_epoch)
    later = [b["image"][r] for b in map(loader.batch, steps) for r in np.flatnonzero(b["sample_id"] == sample)]
    assert len(later) == 1 and not np.array_equal(later[0], augmented["image"][0])

    val_frames = load_frames(tiny_benchmark, "val")
    val_loader, val = _batch(val_frames, ALL_ON, "val")
    real = val["sample_id"] >= 0
    expected = np.stack([prepare_frame(val_loader.sample_frames(int(i))[0], ALL_ON).image for i in val["sample_id"][real]])
    np.testing.assert_array_equal(val["image"][real], expected)
