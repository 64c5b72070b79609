"""Sample pipeline: frame preparation, perturbations, batches, loader, on tiny files the tests write."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import threading

import cv2
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax.geometry import perturbed_depth
from mamv2xcalib_jax.pipeline.config import DataConfig, data_preset
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.pipeline.perturbations import (
    eval_angles,
    largest_rotation_deg,
    perturbation_file_path,
    read_perturbation_file,
    training_angles,
)
from mamv2xcalib_jax.readers.pointcloud import write_pcd
from mamv2xcalib_jax.readers.records import DataError, make_record
from mamv2xcalib_jax.pipeline.samples import (
    IMAGENET_MEAN,
    IMAGENET_STD,
    NO_POINT_IN_VIEW,
    FrameSkipped,
    view_sine,
    prepare_frame,
)
from mamv2xcalib_jax.geometry import depth_map, euler_xyz_to_matrix, matrix_to_euler_xyz, quaternion_to_matrix

STORED = (30, 40)  # (height, width) of the images on disk
K_STORED = np.array([[30.0, 0.0, 20.0], [0.0, 28.0, 15.0], [0.0, 0.0, 1.0]])
# LiDAR x forward, y left, z up -> camera x right, y down, z forward; plus an offset.
LIDAR_TO_CAMERA = np.array(
    [[0.0, -1.0, 0.0, 0.1], [0.0, 0.0, -1.0, -0.2], [1.0, 0.0, 0.0, 0.3], [0.0, 0.0, 0.0, 1.0]]
)
CONFIG = DataConfig(height=16, width=24, max_points=256, batch_size=3, prefetch=2, workers=2, train_max_distance=None)


def frustum_mask(points, K, height, width, margin_deg):
    return view_sine(points, K, height, width) >= -np.sin(np.deg2rad(margin_deg))


def lidar_points(n: int, seed: int) -> np.ndarray:
    """[n, 4] LiDAR-frame points mostly in front of the camera (x forward), some to the sides."""
    rng = np.random.default_rng(seed)
    xyz = np.stack([rng.uniform(2, 40, n), rng.uniform(-40, 40, n), rng.uniform(-10, 10, n)], axis=1)
    return np.concatenate([xyz, rng.uniform(0, 1, (n, 1))], axis=1).astype(np.float32)


def write_frame(
    folder: pathlib.Path,
    frame_id: str,
    points: np.ndarray,
    timestamp: float = 0.0,
    sequence_id: str = "drive",
    distortion=None,
    translation=None,
):
    """Writes <frame_id>.png and <frame_id>.pcd and returns their FrameRecord."""
    rng = np.random.default_rng(abs(hash(frame_id)) % 2**32)
    image_path = folder / f"{frame_id}.png"
    cv2.imwrite(str(image_path), rng.integers(0, 256, (*STORED, 3), dtype=np.uint8))
    pcd_path = folder / f"{frame_id}.pcd"
    write_pcd(pcd_path, points)
    T = LIDAR_TO_CAMERA.copy()
    if translation is not None:
        T[:3, 3] = translation
    return make_record(
        frame_id=frame_id,
        sequence_id=sequence_id,
        timestamp=timestamp,
        image_path=image_path,
        pointcloud_path=pcd_path,
        intrinsics=K_STORED,
        lidar_to_camera=T,
        image_size=STORED,
        distortion=distortion,
    )


def write_frames(folder: pathlib.Path, count: int, points: int = 300) -> list:
    return [write_frame(folder, f"f{i:03d}", lidar_points(points, i), timestamp=0.1 * i) for i in range(count)]


def camera_points(record, lidar):
    """Hand transform, point by point."""
    R, t = record.lidar_to_camera[:3, :3], record.lidar_to_camera[:3, 3]
    return np.array([R @ p + t for p in np.asarray(lidar, np.float64)[:, :3]])


# Frame preparation.


@pytest.mark.parametrize("n", [20, 400, 5000])
def test_prepare_frame_fixed_shapes_for_any_cloud_size(tmp_path, n):
    record = write_frame(tmp_path, "a", lidar_points(n, 1))
    frame = prepare_frame(record, CONFIG)
    assert frame.image.shape == (16, 24, 3) and frame.image.dtype == np.float32
    assert frame.points.shape == (256, 3) and frame.point_mask.shape == (256,)
    assert frame.intrinsics.shape == (3, 3)
    kept = np.count_nonzero(frustum_mask(camera_points(record, lidar_points(n, 1)), K_STORED, *STORED, CONFIG.view_margin_deg))
    assert frame.num_points == min(kept, 256) == np.count_nonzero(frame.point_mask)
    assert frame.truncated_points == max(0, kept - 256)
    assert np.all(frame.points[~frame.point_mask] == 0)


def test_points_are_the_hand_transformed_points_in_the_widened_view(tmp_path):
    lidar = lidar_points(120, 2)
    record = write_frame(tmp_path, "a", lidar)
    frame = prepare_frame(record, dataclasses.replace(CONFIG, view_margin_deg=89.0))
    expected = camera_points(record, lidar)
    expected = expected[expected[:, 2] > 0]  # a 89 deg margin keeps everything in front
    np.testing.assert_allclose(frame.points[frame.point_mask], expected, rtol=1e-5, atol=1e-4)


def test_widened_view_keeps_every_point_a_small_rotation_carries_into_the_image():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(20000, 3)) * [1.0, 1.0, 0.6] + [0, 0, 0.5]
    margin = 20.0
    kept = frustum_mask(points, K_STORED, *STORED, margin)
    in_image = frustum_mask(points, K_STORED, *STORED, 0.0)
    assert not np.all(kept) and np.count_nonzero(kept) > np.count_nonzero(in_image)
    for seed in range(30):
        angles = np.deg2rad(np.random.default_rng(seed).uniform(-1, 1, 3) * margin / 1.8)  # angle <= margin
        R = np.asarray(euler_xyz_to_matrix(jnp.asarray(angles)), np.float64)
        assert np.degrees(np.arccos((np.trace(R) - 1) / 2)) <= margin
        rotated = points @ R.T
        u = rotated[:, 0] / rotated[:, 2] * K_STORED[0, 0] + K_STORED[0, 2]
        v = rotated[:, 1] / rotated[:, 2] * K_STORED[1, 1] + K_STORED[1, 2]
        lands = (rotated[:, 2] > 0) & (u >= 0) & (u < STORED[1]) & (v >= 0) & (v < STORED[0])
        assert np.all(kept[lands])


def test_image_resized_once_and_normalised(tmp_path):
    record = write_frame(tmp_path, "a", lidar_points(50, 3))
    frame = prepare_frame(record, CONFIG)
    rgb = cv2.cvtColor(cv2.imread(str(record.image_path)), cv2.COLOR_BGR2RGB)
    expected = cv2.resize(rgb, (24, 16), interpolation=cv2.INTER_AREA) / 255.0
    np.testing.assert_allclose(frame.image * IMAGENET_STD + IMAGENET_MEAN, expected, atol=1e-5)
    K = K_STORED * np.array([[24 / 40], [16 / 30], [1.0]])
    np.testing.assert_allclose(frame.intrinsics, K, rtol=1e-6)


def test_view_crop_is_the_window_resized_with_its_own_intrinsics(tmp_path):
    lidar = lidar_points(300, 4)
    record = write_frame(tmp_path, "a", lidar)
    config = dataclasses.replace(CONFIG, view_crop=(0.2, 0.25, 0.9, 1.0), view_margin_deg=0.0)
    frame = prepare_frame(record, config)
    top, left, bottom, right = 6, 10, 27, 40  # the fractions of the 30x40 image, in pixels
    rgb = cv2.cvtColor(cv2.imread(str(record.image_path)), cv2.COLOR_BGR2RGB)
    expected = cv2.resize(rgb[top:bottom, left:right], (24, 16), interpolation=cv2.INTER_AREA) / 255.0
    np.testing.assert_allclose(frame.image * IMAGENET_STD + IMAGENET_MEAN, expected, atol=1e-5)
    # A point lands in the network image where it lands in the raw image, moved to the window's
    # corner and scaled to the network size; the points kept are those inside the window.
    points = camera_points(record, lidar)
    points = points[points[:, 2] > 0]
    raw = points[:, :2] / points[:, 2:] * np.diag(K_STORED)[:2] + K_STORED[:2, 2]
    expected_pixels = (raw - [left, top]) * [24 / (right - left), 16 / (bottom - top)]
    network = points[:, :2] / points[:, 2:] * np.diag(frame.intrinsics)[:2] + frame.intrinsics[:2, 2]
    np.testing.assert_allclose(network, expected_pixels, rtol=1e-5, atol=1e-4)
    inside = (raw[:, 0] >= left) & (raw[:, 0] < right) & (raw[:, 1] >= top) & (raw[:, 1] < bottom)
    assert 0 < frame.num_points == np.count_nonzero(inside) < len(points)


def test_view_crop_of_the_whole_image_changes_nothing(tmp_path):
    record = write_frame(tmp_path, "a", lidar_points(200, 5))
    whole, cropped = prepare_frame(record, CONFIG), prepare_frame(record, dataclasses.replace(CONFIG, view_crop=(0, 0, 1, 1)))
    for name in ("image", "points", "point_mask", "intrinsics"):
        np.testing.assert_array_equal(getattr(whole, name), getattr(cropped, name))


@pytest.mark.parametrize("crop", [(0.5, 0.0, 0.5, 1.0), (0.0, 0.6, 1.0, 0.4), (-0.1, 0.0, 1.0, 1.0), (0.0, 0.0, 1.0, 1.2)])
def test_view_crop_outside_the_image_is_refused(crop):
    with pytest.raises(ValueError, match="view_crop"):
        dataclasses.replace(CONFIG, view_crop=crop)


def test_view_crop_needs_our_preparation():
    with pytest.raises(ValueError, match="preparation='ours'"):
        dataclasses.replace(CONFIG, view_crop=(0.0, 0.0, 0.5, 0.5), preparation="release")


def test_distorted_image_is_undistorted_before_resizing(tmp_path):
    distortion = np.array([0.2, -0.05, 0.001, 0.002, 0.0])
    record = write_frame(tmp_path, "a", lidar_points(50, 3), distortion=distortion)
    frame = prepare_frame(record, CONFIG)
    rgb = cv2.cvtColor(cv2.imread(str(record.image_path)), cv2.COLOR_BGR2RGB)
    undistorted = cv2.undistort(rgb, K_STORED, distortion)
    assert not np.array_equal(undistorted, rgb)
    expected = cv2.resize(undistorted, (24, 16), interpolation=cv2.INTER_AREA) / 255.0
    np.testing.assert_allclose(frame.image * IMAGENET_STD + IMAGENET_MEAN, expected, atol=1e-5)


def test_range_filter_and_nan_rows(tmp_path):
    lidar = lidar_points(300, 4)
    lidar[:7, 0] = np.nan
    record = write_frame(tmp_path, "a", lidar)
    config = dataclasses.replace(CONFIG, range_min=5.0, range_max=20.0, view_margin_deg=89.0)
    frame = prepare_frame(record, config)
    assert frame.dropped_nan_rows == 7
    finite = lidar[7:]
    distance = np.linalg.norm(finite[:, :3].astype(np.float64), axis=1)
    inside = finite[(distance > 5) & (distance < 20)]
    expected = camera_points(record, inside)
    np.testing.assert_allclose(frame.points[frame.point_mask], expected[expected[:, 2] > 0], rtol=1e-5, atol=1e-4)


def test_subsampling_is_seeded_by_frame(tmp_path):
    record = write_frame(tmp_path, "a", lidar_points(5000, 5))
    first, second = prepare_frame(record, CONFIG), prepare_frame(record, CONFIG)
    assert first.truncated_points > 0
    np.testing.assert_array_equal(first.points, second.points)


def test_cloud_with_no_point_in_view_is_a_skip_naming_the_frame(tmp_path):
    behind = lidar_points(50, 6)
    behind[:, 0] = -behind[:, 0]  # all behind the camera
    record = write_frame(tmp_path, "behind", behind)
    with pytest.raises(FrameSkipped, match="behind") as info:
        prepare_frame(record, CONFIG)
    assert info.value.reason == NO_POINT_IN_VIEW and info.value.frame_id == "behind"


def test_image_size_mismatch_names_file_and_frame(tmp_path):
    record = write_frame(tmp_path, "a", lidar_points(50, 3))
    record = dataclasses.replace(record, image_size=(60, 80))
    with pytest.raises(DataError, match=r"a\.png.*frame a"):
        prepare_frame(record, CONFIG)


# Perturbations.


def test_perturbation_file_round_trip_and_reuse(tmp_path):
    ids = [f"s{i}" for i in range(7)]
    angles = eval_angles(ids, "val", 20.0, 3, tmp_path)
    path = perturbation_file_path(tmp_path, "val", 20.0, 3)
    assert path.name == "val_20deg_seed3.json"
    content = json.loads(path.read_text())
    assert content["format_version"] == 1 and [s["id"] for s in content["samples"]] == ids
    assert angles.shape == (7, 3) and np.all(np.abs(angles) <= 20.0)
    # The file is what counts: edit it and the loader reads the edit back.
    content["samples"][0]["angles_deg"] = [1.0, -2.0, 3.0]
    path.write_text(json.dumps(content))
    again = eval_angles(list(reversed(ids)), "val", 20.0, 3, tmp_path)
    np.testing.assert_array_equal(again[-1], [1.0, -2.0, 3.0])
    np.testing.assert_array_equal(again[:-1], angles[1:][::-1])
    # Same draw without a file; another split or seed draws others.
    np.testing.assert_array_equal(eval_angles(ids, "val", 20.0, 3)[1:], angles[1:])
    assert not np.allclose(eval_angles(ids, "test", 20.0, 3), angles)
    assert not np.allclose(eval_angles(ids, "val", 20.0, 4), angles)


def test_perturbation_file_mismatch_is_a_clear_error(tmp_path):
    ids = [f"s{i}" for i in range(5)]
    eval_angles(ids, "val", 10.0, 0, tmp_path)
    path = perturbation_file_path(tmp_path, "val", 10.0, 0)
    with pytest.raises(DataError, match=r"does not match the val split.*s9.*val_10deg_seed0\.json"):
        eval_angles(ids[:4] + ["s9"], "val", 10.0, 0, tmp_path)
    with pytest.raises(DataError, match="seed=0, expected 1"):
        read_perturbation_file(path, "val", 10.0, 1, ids)
    content = json.loads(path.read_text())
    content["format_version"] = 99
    path.write_text(json.dumps(content))
    with pytest.raises(DataError, match="format_version=99"):
        eval_angles(ids, "val", 10.0, 0, tmp_path)


def test_training_angles_depend_on_seed_epoch_and_index():
    a = training_angles(0, 0, 10, 5.0)
    assert a.shape == (10, 3) and np.all(np.abs(a) <= 5.0)
    np.testing.assert_array_equal(a, training_angles(0, 0, 10, 5.0))
    assert not np.allclose(a, training_angles(0, 1, 10, 5.0))
    assert not np.allclose(a, training_angles(1, 0, 10, 5.0))
    assert len(np.unique(a[:, 0])) == 10


def test_training_angles_with_range_fractions_scale_each_row_by_one_of_them():
    full = training_angles(3, 2, 600, 20.0)
    mixed = training_angles(3, 2, 600, 20.0, (1.0, 0.5, 0.25))
    np.testing.assert_array_equal(full, training_angles(3, 2, 600, 20.0, (1.0,)))  # the default is one fraction
    # Row by row the mixed draw is the full-range draw times a single fraction, so uniform in +-20 * it.
    ratio = mixed / full
    np.testing.assert_allclose(ratio, np.broadcast_to(ratio[:, :1], ratio.shape), rtol=1e-12)
    chosen = ratio[:, 0]
    assert set(np.round(chosen, 12)) == {1.0, 0.5, 0.25}
    assert all(abs(np.mean(np.isclose(chosen, f)) - 1 / 3) < 0.06 for f in (1.0, 0.5, 0.25))
    assert np.all(np.abs(mixed) <= 20.0 * chosen[:, None])
    np.testing.assert_array_equal(training_angles(3, 2, 600, 20.0, (0.5,)), full * 0.5)
    for bad in ((), (0.0, 1.0), (1.5,), (-0.5,)):
        with pytest.raises(ValueError, match="range fractions"):
            training_angles(3, 2, 600, 20.0, bad)


def test_training_loader_draws_from_its_range_fractions_and_evaluation_stays_at_max_deg(tmp_path):
    frames = write_frames(tmp_path, 7)
    config = dataclasses.replace(CONFIG, batch_size=7)
    with BatchLoader(frames, config, "train", seed=0, max_deg=20.0, range_fractions=(0.1,)) as loader:
        angles = np.degrees(np.asarray(matrix_to_euler_xyz(jnp.asarray(loader.batch(0)["rotation"]))))
    assert np.all(np.abs(angles) <= 2.0 + 1e-3) and np.abs(angles).max() > 0.5
    with BatchLoader(frames, config, "val", seed=0, max_deg=20.0, range_fractions=(0.1,)) as evaluation:
        angles = np.degrees(np.asarray(matrix_to_euler_xyz(jnp.asarray(evaluation.batch(0)["rotation"]))))
    assert np.abs(angles).max() > 2.0
    with pytest.raises(ValueError, match="range fractions"):
        BatchLoader(frames, config, "train", seed=0, max_deg=20.0, range_fractions=())


@pytest.mark.parametrize("frames", [1, 3])
def test_perturbed_depth_matches_depth_map_per_sample(frames):
    rng = np.random.default_rng(0)
    B, P, H, W = 2, 64, 16, 24
    lead = (B, frames) if frames > 1 else (B,)
    points = rng.uniform([-5, -4, 1], [5, 4, 30], lead + (P, 3)).astype(np.float32)
    mask = rng.uniform(size=lead + (P,)) < 0.8
    K = np.broadcast_to(np.array([[12.0, 0, 12], [0, 12, 8], [0, 0, 1]], np.float32), lead + (3, 3))
    R = np.asarray(euler_xyz_to_matrix(jnp.asarray(rng.uniform(-0.2, 0.2, (B, 3)))), np.float32)
    depth = jax.jit(perturbed_depth, static_argnames=("height", "width"))(points, mask, R, K, height=H, width=W)
    assert depth.shape == lead + (H, W, 1)
    for index in np.ndindex(*lead):
        rotated = points[index] @ R[index[0]].T
        expected = depth_map(rotated, K[index], H, W, 80.0, mask[index])
        np.testing.assert_allclose(depth[index], expected, atol=1e-6)
    assert np.count_nonzero(depth) > 0


# Loader.


def test_batch_shapes_target_and_no_retrace(tmp_path):
    frames = [write_frame(tmp_path, f"f{i}", lidar_points(n, i)) for i, n in enumerate([30, 500, 3000, 80, 1200, 10])]
    loader = BatchLoader(frames, CONFIG, "train", seed=0, max_deg=10.0)
    traces = []

    @jax.jit
    def depth_sum(batch):
        traces.append(1)
        return perturbed_depth(batch["points"], batch["point_mask"], batch["rotation"], batch["intrinsics"], 16, 24).sum()

    shapes = {"image": (3, 16, 24, 3), "points": (3, 256, 3), "point_mask": (3, 256), "intrinsics": (3, 3, 3),
              "image_size": (3, 2), "rotation": (3, 3, 3), "target": (3, 4), "sample_mask": (3,), "sample_id": (3,)}
    dtypes = {"point_mask": np.bool_, "sample_id": np.int32, "image_size": np.int32}
    for step in range(4):
        batch = loader.batch(step)
        assert {k: v.shape for k, v in batch.items()} == shapes
        assert all(v.dtype == dtypes.get(k, np.float32) for k, v in batch.items())
        assert float(depth_sum(batch)) > 0
        # The target undoes the rotation; the rotation is within the drawn bound.
        undo = np.asarray(quaternion_to_matrix(jnp.asarray(batch["target"])))
        np.testing.assert_allclose(undo @ batch["rotation"], np.broadcast_to(np.eye(3), (3, 3, 3)), atol=1e-5)
        assert np.all(batch["target"][:, 0] >= 0)
        assert np.all(np.abs(np.degrees(matrix_to_euler_xyz(jnp.asarray(batch["rotation"])))) <= 10.0 + 1e-3)
    assert len(traces) == 1
    assert loader.steps_per_epoch == 2


def test_training_determinism_and_resume(tmp_path):
    frames = write_frames(tmp_path, 7)
    config = dataclasses.replace(CONFIG, batch_size=2, cache_frames=True)
    with BatchLoader(frames, config, "train", seed=5, max_deg=20.0) as loader:
        assert loader.steps_per_epoch == 3
        stream = iter(loader)
        run = [next(stream) for _ in range(8)]
        stream.close()
    with BatchLoader(frames, config, "train", seed=5, max_deg=20.0, start_step=5) as resumed:
        stream = iter(resumed)
        tail = [next(stream) for _ in range(3)]
        stream.close()
    for a, b in zip(run[5:], tail):
        for key in a:
            np.testing.assert_array_equal(a[key], b[key])
    # Each epoch draws a permutation (drop_last: 6 of 7 samples) and fresh perturbations.
    epochs = [np.concatenate([b["sample_id"] for b in run[e * 3 : e * 3 + 3]]) for e in range(2)]
    assert all(len(set(ids)) == 6 for ids in epochs)
    assert not np.array_equal(epochs[0], epochs[1])
    by_id = {}
    for b in run[:6]:
        for i, R in zip(b["sample_id"], b["rotation"]):
            by_id.setdefault(int(i), []).append(R)
    assert any(len(rs) == 2 and not np.allclose(*rs) for rs in by_id.values())
    other_seed = BatchLoader(frames, config, "train", seed=6, max_deg=20.0).batch(0)
    assert not np.allclose(other_seed["rotation"], run[0]["rotation"])


@pytest.mark.parametrize("split", ["val", "test", "train"])
def test_eval_pass_pads_the_last_batch_and_sees_every_sample_once(tmp_path, split):
    frames = write_frames(tmp_path, 7)
    config = dataclasses.replace(CONFIG, batch_size=3)
    with BatchLoader(frames, config, split, seed=0, max_deg=5.0, perturbation_dir=tmp_path / "perturbations",
                     one_pass=True) as loader:  # one_pass: a train split evaluated like the others
        assert len(loader) == 3
        batches = list(loader)
        again = list(loader)
    assert len(batches) == 3
    ids = np.concatenate([b["sample_id"] for b in batches])
    masks = np.concatenate([b["sample_mask"] for b in batches])
    np.testing.assert_array_equal(ids, [0, 1, 2, 3, 4, 5, 6, -1, -1])
    np.testing.assert_array_equal(masks, [1] * 7 + [0] * 2)
    np.testing.assert_array_equal(batches[-1]["rotation"][1:], np.broadcast_to(np.eye(3), (2, 3, 3)))
    assert not np.any(batches[-1]["point_mask"][1:])
    for a, b in zip(batches, again):
        np.testing.assert_array_equal(a["rotation"], b["rotation"])
    file = perturbation_file_path(tmp_path / "perturbations", split, 5.0, 0)
    stored = read_perturbation_file(file, split, 5.0, 0, [f.frame_id for f in frames])
    R = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.asarray(stored, jnp.float32))))
    np.testing.assert_allclose(np.concatenate([b["rotation"] for b in batches])[:7], R, atol=1e-6)


def test_pad_to_multiple_rounds_the_batch_up(tmp_path):
    frames = write_frames(tmp_path, 5)
    loader = BatchLoader(frames, CONFIG, "val", seed=0, max_deg=5.0, pad_to_multiple=4)
    assert loader.batch_size == 4 and len(loader) == 2
    batches = [loader.batch(i) for i in range(len(loader))]
    assert all(b["image"].shape[0] == 4 for b in batches)
    np.testing.assert_array_equal(np.concatenate([b["sample_id"] for b in batches]), [0, 1, 2, 3, 4, -1, -1, -1])


def test_distance_filter_is_counted(tmp_path):
    near = write_frame(tmp_path, "near", lidar_points(100, 1), translation=[1.0, 0.0, 2.0])
    far = write_frame(tmp_path, "far", lidar_points(100, 2), translation=[30.0, 0.0, 40.0])
    config = dataclasses.replace(CONFIG, batch_size=1, train_max_distance=20.0, eval_max_distance=60.0)
    train = BatchLoader([near, far], config, "train", seed=0, max_deg=5.0)
    assert [f.frame_id for f in train.frames] == ["near"] and train.stats.filtered_distance == 1
    assert "filtered by distance > 20 m: 1" in train.stats.summary()
    assert len(BatchLoader([near, far], config, "val", seed=0, max_deg=5.0).frames) == 2
    with pytest.raises(DataError, match="no train frame left"):
        BatchLoader([far], config, "train", seed=0, max_deg=5.0)


def test_skipped_frame_is_masked_counted_and_reported(tmp_path, capsys):
    frames = write_frames(tmp_path, 3)
    behind = lidar_points(50, 9)
    behind[:, 0] *= -1
    frames.insert(1, write_frame(tmp_path, "behind", behind, timestamp=0.05))
    loader = BatchLoader(frames, dataclasses.replace(CONFIG, batch_size=2), "val", seed=0, max_deg=5.0)
    batches = list(loader)
    ids = np.concatenate([b["sample_id"] for b in batches])
    masks = np.concatenate([b["sample_mask"] for b in batches])
    np.testing.assert_array_equal(ids, [0, 1, 2, 3])
    np.testing.assert_array_equal(masks, [1, 0, 1, 1])
    assert loader.stats.skip_counts() == {NO_POINT_IN_VIEW: 1}
    assert loader.stats.skipped["behind"].startswith(NO_POINT_IN_VIEW)
    assert loader.stats.masked_samples == 1 and loader.stats.prepared == 3
    assert "skipped 1 (no point in view: 1)" in capsys.readouterr().err


def test_worker_exception_reaches_the_consumer_naming_the_frame(tmp_path):
    frames = write_frames(tmp_path, 4)
    frames[2].image_path.unlink()
    with BatchLoader(frames, dataclasses.replace(CONFIG, batch_size=2), "val", seed=0, max_deg=5.0) as loader:
        with pytest.raises(DataError, match=r"image file not found.*f002\.png.*frame f002"):
            list(loader)
    config = dataclasses.replace(CONFIG, batch_size=2, skip_bad_files=True)
    with BatchLoader(frames, config, "val", seed=0, max_deg=5.0) as loader:
        masks = np.concatenate([b["sample_mask"] for b in loader])
    np.testing.assert_array_equal(masks, [1, 1, 0, 1])
    assert loader.stats.skip_counts() == {"bad file": 1}


def test_early_stop_shuts_the_threads_down(tmp_path):
    frames = write_frames(tmp_path, 6)
    before = {t.ident for t in threading.enumerate()}
    loader = BatchLoader(frames, CONFIG, "train", seed=0, max_deg=5.0)
    for step, batch in enumerate(loader):
        if step == 2:
            break
    loader.close()
    started = [t for t in threading.enumerate() if t.ident not in before]
    assert not [t for t in started if t.is_alive()]


def test_consecutive_sequences_share_one_perturbation_and_never_cross_a_gap(tmp_path):
    # Frames 0..3 and 5..7 of drive A (frame 4 missing), 0..1 of drive B (too short for T = 3).
    frames = [write_frame(tmp_path, f"a{i}", lidar_points(100, i), 0.1 * i, "A") for i in [0, 1, 2, 3, 5, 6, 7]]
    frames += [write_frame(tmp_path, f"b{i}", lidar_points(100, 10 + i), 0.1 * i, "B") for i in range(2)]
    config = dataclasses.replace(CONFIG, frames=3, batch_size=2)
    loader = BatchLoader(frames, config, "val", seed=0, max_deg=5.0)
    assert loader.sample_keys() == ["a0|a1|a2", "a1|a2|a3", "a5|a6|a7"]
    assert loader.stats.unused_frames == 2
    batch = loader.batch(0)
    assert batch["image"].shape == (2, 3, 16, 24, 3) and batch["points"].shape == (2, 3, 256, 3)
    assert batch["point_mask"].shape == (2, 3, 256) and batch["intrinsics"].shape == (2, 3, 3, 3)
    assert batch["rotation"].shape == (2, 3, 3) and batch["target"].shape == (2, 4)
    for t, record in enumerate(loader.sample_frames(1)):
        np.testing.assert_array_equal(batch["points"][1, t], prepare_frame(record, config).points)
    depth = perturbed_depth(batch["points"], batch["point_mask"], batch["rotation"], batch["intrinsics"], 16, 24)
    assert depth.shape == (2, 3, 16, 24, 1)


def test_random_sequences_use_each_frame_once_per_epoch(tmp_path):
    frames = write_frames(tmp_path, 7, points=60)
    config = dataclasses.replace(CONFIG, frames=2, sequence_mode="random", batch_size=1)
    loader = BatchLoader(frames, config, "train", seed=1, max_deg=5.0)
    assert loader.num_samples == 3 and loader.stats.unused_frames == 1
    for epoch in range(2):
        used = [i for sample in loader.epoch_samples(epoch) for i in sample]
        assert len(used) == len(set(used)) == 6
    assert loader.epoch_samples(0) != loader.epoch_samples(1)
    evaluation = BatchLoader(frames, config, "val", seed=1, max_deg=5.0)
    assert evaluation.sample_keys() == BatchLoader(frames, config, "val", seed=1, max_deg=5.0).sample_keys()


def test_presets():
    assert (data_preset("paper").height, data_preset("paper").width, data_preset("paper").batch_size) == (256, 512, 40)
    assert (data_preset("cpu").height, data_preset("cpu").width) == (64, 128)
    with pytest.raises(KeyError, match="unknown data preset"):
        data_preset("gpu")
    with pytest.raises(ValueError, match="sequence_mode"):
        DataConfig(sequence_mode="shuffled")


def test_cpu_preset_matches_the_model_cpu_preset():
    from mamv2xcalib_jax.models.config import model_preset

    for name in ("paper", "cpu"):
        data, model = data_preset(name), model_preset(name)
        assert (data.height, data.width) == (model.height, model.width)


def test_largest_rotation_matches_a_grid_search():
    def axis(angle, i):
        c, s = np.cos(angle), np.sin(angle)
        j, k = [(1, 2), (2, 0), (0, 1)][i]
        R = np.eye(3)
        R[j, j], R[j, k], R[k, j], R[k, k] = c, -s, s, c
        return R

    grid = np.deg2rad(np.linspace(-20, 20, 9))
    best = max(
        np.degrees(np.arccos(np.clip((np.trace(axis(z, 2) @ axis(y, 1) @ axis(x, 0)) - 1) / 2, -1, 1)))
        for x in grid for y in grid for z in grid
    )
    assert largest_rotation_deg(20.0) == pytest.approx(best, abs=1e-3)
    assert DataConfig().view_margin_deg >= largest_rotation_deg(20.0)


def test_progress_bar_and_end_of_pass_summary(tmp_path, capsys):
    frames = write_frames(tmp_path, 4)
    with BatchLoader(frames, CONFIG, "test", seed=0, max_deg=5.0, progress=True) as loader:
        assert len(list(loader)) == 2
    err = capsys.readouterr().err
    assert "2/2" in err and "test pass: frames 4" in err and "prepared 4" in err
