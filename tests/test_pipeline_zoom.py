"""The zoom augmentation: a training sample seen through a narrower camera, exact in image and K."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mamv2xcalib_jax.pipeline.augment import zoom_drawn, zoom_sample
from mamv2xcalib_jax.pipeline.config import DataConfig
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import load_frames

CONFIG = DataConfig(height=32, width=64, max_points=512, batch_size=4, workers=1, cache_frames=True,
                    train_max_distance=None)
H, W = 24, 40
K = np.array([[30.0, 0.0, 21.0], [0.0, 28.0, 11.5], [0.0, 0.0, 1.0]], np.float32)


def linear_image(a: float, b: float, c: float) -> np.ndarray:
    """[H, W, 3]: a u + b v + c at each pixel centre (u, v) = (column + 0.5, row + 0.5), per channel."""
    v, u = np.mgrid[0:H, 0:W] + 0.5
    return np.stack([a * u + b * v + c, -a * u + c, b * v], axis=-1).astype(np.float32)


@pytest.mark.parametrize("window", [(0.1, 0.2, 0.7), (0.0, 0.0, 0.85), (0.25, 0.25, 0.75)])
def test_a_zoomed_pixel_shows_what_the_camera_saw_where_its_intrinsics_say(window):
    top, left, side = window
    image = linear_image(0.7, -0.4, 3.0)
    (zoomed,), (zoomed_K,) = zoom_sample([image], [K], window)
    # Bilinear interpolation of a linear image is exact: each pixel of the zoomed image holds the
    # value at the point of the original it comes from (away from the border, which is replicated).
    v, u = np.mgrid[0:H, 0:W] + 0.5
    u0, v0 = left * W + u * side, top * H + v * side
    expected = np.stack([0.7 * u0 - 0.4 * v0 + 3.0, -0.7 * u0 + 3.0, -0.4 * v0], axis=-1)
    inner = (u0 > 0.5) & (u0 < W - 0.5) & (v0 > 0.5) & (v0 < H - 0.5)
    assert inner.mean() > 0.8
    np.testing.assert_allclose(zoomed[inner], expected[inner], atol=1e-4)
    # A camera-frame point lands at the zoomed K's projection exactly where its original pixel moved.
    points = np.random.default_rng(0).uniform([-5, -3, 4], [5, 3, 30], (100, 3))
    project = lambda K_: (points @ np.asarray(K_, np.float64).T)[:, :2] / points[:, 2:]  # noqa: E731
    np.testing.assert_allclose(project(zoomed_K), (project(K) - [left * W, top * H]) / side, rtol=1e-5, atol=1e-4)


def test_the_whole_window_changes_nothing():
    image = np.random.default_rng(1).normal(size=(H, W, 3)).astype(np.float32)
    (same,), (same_K,) = zoom_sample([image], [K], (0.0, 0.0, 1.0))
    np.testing.assert_allclose(same, image, atol=1e-6)
    np.testing.assert_allclose(same_K, K, atol=1e-6)


def test_zoom_draws_are_their_own_stream_within_bounds_and_only_in_training(tiny_benchmark):
    config = dataclasses.replace(CONFIG, augment_zoom=0.5, augment_zoom_min=0.6)
    draws = [zoom_drawn(config, 0, epoch, sample) for epoch in range(6) for sample in range(50)]
    assert 0.4 < np.mean([d is not None for d in draws]) < 0.6
    assert draws == [zoom_drawn(config, 0, epoch, sample) for epoch in range(6) for sample in range(50)]
    for top, left, side in (d for d in draws if d is not None):
        assert 0.6 <= side <= 1.0 and 0 <= top <= 1 - side and 0 <= left <= 1 - side
    assert all(zoom_drawn(CONFIG, 0, 0, sample) is None for sample in range(20))

    frames = load_frames(tiny_benchmark, "train")
    with BatchLoader(frames, CONFIG, "train", seed=0, max_deg=15.0) as loader:
        plain = loader.batch(0)
    always = dataclasses.replace(CONFIG, augment_zoom=1.0)
    with BatchLoader(frames, always, "train", seed=0, max_deg=15.0) as loader:
        zoomed = loader.batch(0)
    for name in ("points", "point_mask", "rotation", "target", "sample_id"):
        np.testing.assert_array_equal(zoomed[name], plain[name])
    for row, sample in enumerate(plain["sample_id"]):
        window = zoom_drawn(always, 0, 0, int(sample))
        (image,), (intrinsics,) = zoom_sample([plain["image"][row]], [plain["intrinsics"][row]], window)
        np.testing.assert_array_equal(zoomed["image"][row], image)
        np.testing.assert_array_equal(zoomed["intrinsics"][row], intrinsics)
        assert zoomed["intrinsics"][row, 0, 0] > plain["intrinsics"][row, 0, 0]

    val = load_frames(tiny_benchmark, "val")
    with BatchLoader(val, always, "val", seed=0, max_deg=15.0) as a, BatchLoader(val, CONFIG, "val", seed=0, max_deg=15.0) as b:
        first, second = a.batch(0), b.batch(0)
    np.testing.assert_array_equal(first["image"], second["image"])
    np.testing.assert_array_equal(first["intrinsics"], second["intrinsics"])


def test_zoom_settings_out_of_range_or_with_the_release_preparation_are_refused():
    for fields in ({"augment_zoom": 1.5}, {"augment_zoom": 0.5, "augment_zoom_min": 0.0}, {"augment_zoom_min": 1.2}):
        with pytest.raises(ValueError, match="augment_zoom"):
            DataConfig(**fields)
    with pytest.raises(ValueError, match="preparation='ours'"):
        DataConfig(augment_zoom=0.5, preparation="release")
