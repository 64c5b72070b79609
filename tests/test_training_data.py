"""The record of what a model trained on, and the evaluation's check for drives it has seen."""

import json
import types

import numpy as np

from mamv2xcalib_jax.datasets import drives_seen_in_training, training_data_record
from mamv2xcalib_jax.synthetic.config import BenchmarkConfig, benchmark_preset
from mamv2xcalib_jax.synthetic.writer import benchmark_scene, config_record, split_scenes

SMALL = BenchmarkConfig(scenes=8, frames_per_scene=2, seed=0, width=64, height=48)


def _frames(drives):
    return [types.SimpleNamespace(sequence_id=drive) for drive in drives for _ in range(2)]


def _benchmark_folder(path, config):
    path.mkdir()
    (path / "benchmark.json").write_text(json.dumps(config_record(config)))
    return path


def _split_frames(config, split):
    return _frames(f"{scene:04d}" for scene in split_scenes(config)[split])


def test_drive_i_is_the_same_drive_whatever_the_scene_count_or_domain():
    larger = BenchmarkConfig(scenes=40, frames_per_scene=2, seed=0, width=64, height=48)
    for index in (0, 5):
        small, large = benchmark_scene(SMALL, index), benchmark_scene(larger, index)
        assert small.drive == large.drive
        np.testing.assert_array_equal(small.lamps, large.lamps)
        # the randomised world keeps the intersection, its objects and the drive's lane and speed
        randomised = benchmark_scene(benchmark_preset("randomised"), index)
        np.testing.assert_array_equal(small.lamps, randomised.lamps)
        np.testing.assert_array_equal(small.object_half, randomised.object_half)
        assert (small.drive.lane_y, small.drive.speed) == (randomised.drive.lane_y, randomised.drive.speed)
    other_seed = BenchmarkConfig(scenes=8, frames_per_scene=2, seed=1, width=64, height=48)
    assert not np.array_equal(benchmark_scene(other_seed, 0).lamps, benchmark_scene(SMALL, 0).lamps)


def test_a_larger_benchmark_of_the_same_seed_trained_on_the_test_drives_of_a_smaller_one(tmp_path):
    larger = BenchmarkConfig(scenes=40, frames_per_scene=2, seed=0, width=64, height=48)
    record = training_data_record(_benchmark_folder(tmp_path / "large", larger), _split_frames(larger, "train"))
    assert record["train_drives"] == [f"{scene:04d}" for scene in split_scenes(larger)["train"]]
    test_scenes = split_scenes(SMALL)["test"]
    brute_force = [f"{scene:04d}" for scene in test_scenes if scene in split_scenes(larger)["train"]]
    assert brute_force  # 28 of 40 drives train the larger model: the small test split is among them
    small_root = _benchmark_folder(tmp_path / "small", SMALL)
    assert drives_seen_in_training(record, small_root, _split_frames(SMALL, "test")) == brute_force
    # another domain on the same seed shares the drives; another seed shares none
    randomised = _benchmark_folder(tmp_path / "randomised", benchmark_preset("randomised"))
    assert drives_seen_in_training(record, randomised, _frames(brute_force)) == brute_force
    fresh = BenchmarkConfig(scenes=8, frames_per_scene=2, seed=1, width=64, height=48)
    assert drives_seen_in_training(record, _benchmark_folder(tmp_path / "fresh", fresh), _split_frames(fresh, "test")) == []


def test_a_benchmark_own_splits_share_no_drive_and_real_folders_compare_by_path(tmp_path):
    root = _benchmark_folder(tmp_path / "bench", SMALL)
    record = training_data_record(root, _split_frames(SMALL, "train"))
    for split in ("val", "test"):
        assert drives_seen_in_training(record, root, _split_frames(SMALL, split)) == []
    real, other = tmp_path / "real", tmp_path / "other"
    real.mkdir(), other.mkdir()
    record = training_data_record(real, _frames(["a", "b"]))
    assert record["benchmark"] is None
    assert drives_seen_in_training(record, real, _frames(["b", "c"])) == ["b"]
    assert drives_seen_in_training(record, other, _frames(["b"])) is None
