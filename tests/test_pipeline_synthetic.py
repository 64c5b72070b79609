"""The sample pipeline on a tiny generated V2X benchmark: generate -> load_frames -> BatchLoader."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from mamv2xcalib_jax.geometry import perturbed_depth
from mamv2xcalib_jax.pipeline import BatchLoader, DataConfig
from mamv2xcalib_jax.pipeline.perturbations import perturbation_file_path
from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.synthetic.config import BenchmarkConfig
from mamv2xcalib_jax.synthetic.lidar import LidarConfig
from mamv2xcalib_jax.synthetic.writer import generate

# Stored images 96x160, network 48x80: network pixel (r, c) covers stored pixels 2r..2r+1, 2c..2c+1.
BENCHMARK = BenchmarkConfig(
    scenes=3, frames_per_scene=4, seed=0, width=160, height=96, save_depth=True,
    lidar=LidarConfig(beams=16, azimuth_steps=360),
)
CONFIG = DataConfig(height=48, width=80, max_points=2048, batch_size=2, workers=2, train_max_distance=None)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    out = tmp_path_factory.mktemp("benchmark")
    generate(out, BENCHMARK, progress=False)
    return out


def depth_agreement(points: np.ndarray, K: np.ndarray, rendered: np.ndarray) -> tuple[float, float]:
    """Share of projected points whose z lies within the renderer's depth range over the stored
    pixels their network pixel covers, and the median relative error to the closest of them."""
    u = K[0, 0] * points[:, 0] / points[:, 2] + K[0, 2]
    v = K[1, 1] * points[:, 1] / points[:, 2] + K[1, 2]
    ok = (points[:, 2] > 0) & (u >= 0) & (u < CONFIG.width) & (v >= 0) & (v < CONFIG.height)
    r, c, z = np.floor(v[ok]).astype(int), np.floor(u[ok]).astype(int), points[ok, 2]
    block = np.stack([rendered[2 * r + dr, 2 * c + dc] for dr in (0, 1) for dc in (0, 1)], axis=1)
    inside = (z >= 0.98 * block.min(1) - 0.05) & (z <= 1.02 * block.max(1) + 0.05)
    return float(inside.mean()), float(np.median(np.min(np.abs(block - z[:, None]), axis=1) / z))


def test_camera_frame_points_meet_the_rendered_surfaces(root):
    frames = load_frames(root, "val")
    with BatchLoader(frames, CONFIG, "val", seed=0, max_deg=10.0, perturbation_dir=root / "perturbations") as loader:
        batches = list(loader)
    assert perturbation_file_path(root / "perturbations", "val", 10.0, 0).is_file()
    assert loader.stats.skipped == {} and loader.stats.prepared == len(frames)
    seen = 0
    for batch in batches:
        for b in np.flatnonzero(batch["sample_mask"]):
            record = loader.sample_frames(int(batch["sample_id"][b]))[0]
            rendered = np.load(root / "synthetic" / "depth" / f"{record.frame_id}.npy")
            points = batch["points"][b][batch["point_mask"][b]]
            inside, median = depth_agreement(points, batch["intrinsics"][b], rendered)
            # Most points lie on the surface the camera sees (the rest: parallax occlusion, edges).
            assert inside > 0.75 and median < 0.02
            perturbed_inside, _ = depth_agreement(points @ batch["rotation"][b].T, batch["intrinsics"][b], rendered)
            assert perturbed_inside < inside - 0.1
            seen += 1
    assert seen == len(frames)


def test_training_batches_and_sequences_from_the_benchmark(root):
    frames = load_frames(root, "train")
    with BatchLoader(frames, CONFIG, "train", seed=0, max_deg=5.0) as loader:
        batch = next(iter(loader))
    assert batch["image"].shape == (2, 48, 80, 3) and np.all(batch["sample_mask"] == 1)
    depth = np.asarray(perturbed_depth(batch["points"], batch["point_mask"], batch["rotation"], batch["intrinsics"], 48, 80))
    assert depth.shape == (2, 48, 80, 1) and np.all(np.count_nonzero(depth, axis=(1, 2, 3)) > 100)
    sequences = BatchLoader(frames, dataclasses.replace(CONFIG, frames=3), "train", seed=0, max_deg=5.0)
    per_scene = BENCHMARK.frames_per_scene - 3 + 1
    assert sequences.num_samples == per_scene * len({f.sequence_id for f in frames})
    for sample_id in range(sequences.num_samples):
        records = sequences.sample_frames(sample_id)
        assert len({r.sequence_id for r in records}) == 1
        assert np.allclose(np.diff([r.timestamp for r in records]), 0.1, atol=1e-3)
    assert sequences.batch(0)["points"].shape == (2, 3, 2048, 3)
