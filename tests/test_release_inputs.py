"""The release-exact input preparation against the release's own tensors (../shared/parity fixture)
and against brute-force loops."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.geometry import quaternion_to_matrix
from mamv2xcalib_jax.inference import network_inputs
from mamv2xcalib_jax.release.inputs import release_depth_map, release_image, resize_bilinear

FIXTURE = Path(__file__).resolve().parents[1].parent / "shared" / "parity" / "release_a05fd5d" / "stage2"


@pytest.fixture(scope="module")
def frames():
    if not (FIXTURE / "inputs.npz").exists():
        pytest.skip(f"the parity fixture is not at {FIXTURE}")
    with np.load(FIXTURE / "inputs.npz") as data:
        return {key: data[key] for key in data.files}


def _release_perturbed_points(frames, index: int) -> tuple[np.ndarray, np.ndarray]:
    """The release's cloud' = [R | t] cloud (float32), and R."""
    q = frames["rot_error"][index]
    R = np.asarray(quaternion_to_matrix(jnp.asarray(q / np.linalg.norm(q))), np.float32)
    RT = np.eye(4, dtype=np.float32)
    RT[:3, :3], RT[:3, 3] = R, frames["tr_error"][index]
    return (RT @ frames["points"][index])[:3].T, R


def test_image_matches_the_releases_prepared_image(frames):
    for index in range(len(frames["raw_bgr"])):
        ours = release_image(frames["raw_bgr"][index][..., ::-1], 256, 512)  # the reader gives RGB
        theirs = np.moveaxis(frames["image1"][index], 0, -1)
        assert np.max(np.abs(ours - theirs)) < 2e-6, index


def test_depth_matches_the_releases_depth_map(frames):
    height, width = frames["depth_raw"].shape[-2:]
    for index in range(len(frames["points"])):
        points, _ = _release_perturbed_points(frames, index)
        ours = np.asarray(release_depth_map(jnp.asarray(points), jnp.asarray(frames["K"][index], jnp.float32),
                                            jnp.array([height, width]), (1080, 1920)))[..., 0]
        theirs = frames["depth_raw"][index, 0]
        assert not ours[height:].any() and not ours[:, width:].any()  # the padding stays empty
        differ = np.abs(ours[:height, :width] - theirs) > 1e-6
        # All ~13,000 filled pixels agree (the 40-odd repeated pixels per frame included) but for
        # at most one point a frame that float32 puts across a pixel border (the release projects in
        # float64): it leaves one pixel and fills its neighbour.
        assert differ.sum() <= 2, (index, differ.sum())
        assert (theirs > 0).sum() == (ours > 0).sum()


def test_network_inputs_in_release_mode_give_the_releases_depth_input(frames):
    """The whole device path (rotation of the points, raster at the canvas, resize) on the release's frames.

    Our perturbation is a rotation: the release's [R | t] is fed as points p + R^T t rotated by R.
    """
    config = experiment_preset("release", 2)
    config = dataclasses.replace(config, data=dataclasses.replace(config.data, frames=5))
    height, width = frames["depth_raw"].shape[-2:]
    points, rotations = [], []
    for index in range(len(frames["points"])):
        _, R = _release_perturbed_points(frames, index)
        cloud = frames["points"][index][:3].T
        points.append(cloud + R.T @ frames["tr_error"][index])
        rotations.append(R)
    batch = {
        "image": jnp.zeros((1, 5, 256, 512, 3)),
        "points": jnp.asarray(np.stack(points)[None]),
        "point_mask": jnp.ones((1, 5, len(points[0])), bool),
        "intrinsics": jnp.asarray(frames["K"][None], jnp.float32),
        "image_size": jnp.broadcast_to(jnp.array([height, width], jnp.int32), (1, 5, 2)),
    }
    _, depth = jax.jit(lambda b, r: network_inputs(b, r, config))(batch, jnp.asarray(rotations[0][None]))
    theirs = np.moveaxis(frames["image2"], 1, -1)
    assert np.max(np.abs(np.asarray(depth[0]) - theirs)) < 1e-5


def test_depth_map_last_point_wins_like_a_python_loop():
    rng = np.random.default_rng(0)
    # 400 points into a 6x9 image: most pixels get several points, in a known order.
    points = np.stack([rng.uniform(-1, 1, 400), rng.uniform(-1, 1, 400), rng.uniform(0.5, 3, 400)], -1)
    points[::7, 2] = -1.0  # behind the camera
    K = np.array([[4.0, 0, 4.5], [0, 3.0, 3.0], [0, 0, 1]])
    valid = rng.uniform(size=400) > 0.1
    expected = np.zeros((8, 10))
    for p, keep in zip(points, valid):
        u, v, z = K[0] @ p / p[2], K[1] @ p / p[2], p[2]
        if keep and z > 0 and 0 < u < 9 and 0 < v < 6:
            expected[int(v), int(u)] = z / 80.0
    ours = release_depth_map(jnp.asarray(points, jnp.float32), jnp.asarray(K, jnp.float32), jnp.array([6, 9]),
                             (8, 10), 80.0, jnp.asarray(valid))
    np.testing.assert_allclose(np.asarray(ours)[..., 0], expected, rtol=1e-6)


def test_resize_is_torchs_bilinear_without_antialias():
    rng = np.random.default_rng(1)
    image = rng.standard_normal((2, 9, 14, 3)).astype(np.float32)

    def source(i: int, size_in: int, size_out: int) -> tuple[int, int, float]:
        s = max((i + 0.5) * size_in / size_out - 0.5, 0.0)
        lo = int(s)
        return lo, min(lo + 1, size_in - 1), s - lo

    for height, width in ((4, 5), (9, 14), (20, 31)):
        expected = np.zeros((2, height, width, 3), np.float32)
        for i in range(height):
            r0, r1, a = source(i, 9, height)
            for j in range(width):
                c0, c1, b = source(j, 14, width)
                expected[:, i, j] = ((1 - a) * (1 - b) * image[:, r0, c0] + (1 - a) * b * image[:, r0, c1]
                                     + a * (1 - b) * image[:, r1, c0] + a * b * image[:, r1, c1])
        np.testing.assert_allclose(resize_bilinear(image, height, width), expected, atol=1e-5)
        np.testing.assert_allclose(np.asarray(resize_bilinear(jnp.asarray(image), height, width)), expected, atol=1e-5)
    assert np.array_equal(resize_bilinear(image, 9, 14), image)


def test_an_image_larger_than_the_canvas_is_refused():
    with pytest.raises(ValueError, match="does not fit the release's 1080x1920 canvas"):
        release_image(np.zeros((1200, 1920, 3), np.uint8), 256, 512)
