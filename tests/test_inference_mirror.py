"""Mirror averaging: the mirrored view is the same scene with x negated, and its estimate maps back."""

import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax import geometry as g
from mamv2xcalib_jax.geometry import mirrored_intrinsics
from mamv2xcalib_jax.inference import mirror_averaged

S = np.diag([-1.0, 1.0, 1.0]).astype(np.float32)  # x -> -x
K = np.array([[40.0, 0.0, 70.3], [0.0, 38.0, 30.1], [0.0, 0.0, 1.0]], np.float32)
HEIGHT, WIDTH = 64, 128


def _cloud(rng, n=4000):
    return np.stack([rng.uniform(-30, 30, n), rng.uniform(-10, 10, n), rng.uniform(2, 60, n)], 1).astype(np.float32)


def test_the_mirrored_depth_map_is_the_scene_with_x_negated_through_the_mirrored_intrinsics():
    rng = np.random.default_rng(0)
    points = g.rotate_points(g.euler_xyz_to_matrix(jnp.deg2rad(jnp.array([3.0, -7.0, 11.0]))), _cloud(rng))
    depth = g.depth_map(points, K, HEIGHT, WIDTH)
    mirrored = jax.jit(g.depth_map, static_argnums=(2, 3))(points * jnp.array([-1.0, 1.0, 1.0]),
                                                          mirrored_intrinsics(jnp.asarray(K), WIDTH), HEIGHT, WIDTH)
    assert float(jnp.mean(depth > 0)) > 0.05
    np.testing.assert_array_equal(np.asarray(mirrored), np.asarray(depth)[:, ::-1])


def test_a_rotation_seen_in_the_mirror_has_the_quaternion_w_x_minus_y_minus_z():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(6, 4)).astype(np.float32)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    R = np.asarray(g.quaternion_to_matrix(q))
    mirrored_q = q * np.array([1.0, 1.0, -1.0, -1.0], np.float32)
    np.testing.assert_allclose(np.asarray(g.quaternion_to_matrix(mirrored_q)), S @ R @ S, atol=1e-5)


def test_mirror_averaging_maps_the_mirrored_estimate_back_and_averages():
    """A stand-in estimator that returns R for the direct view and S R' S (R' a slightly different
    rotation) for the mirrored one: the average is the mean of R and R'."""
    rng = np.random.default_rng(2)
    image = jnp.asarray(rng.uniform(size=(3, HEIGHT, WIDTH, 3)).astype(np.float32))
    depth = jnp.asarray(rng.uniform(size=(3, HEIGHT, WIDTH, 1)).astype(np.float32))
    intrinsics = jnp.broadcast_to(jnp.asarray(K), (3, 3, 3))
    direct = g.euler_xyz_to_matrix(jnp.deg2rad(jnp.array([[5.0, -2.0, 9.0], [0.0, 0.0, 0.0], [-12.0, 7.0, 1.0]])))
    other = g.euler_xyz_to_matrix(jnp.deg2rad(jnp.array([[5.0, -2.0, 11.0], [1.0, 0.0, 0.0], [-12.0, 6.0, 1.0]])))

    def estimate(image_, depth_, intrinsics_):
        seen_mirrored = jnp.allclose(intrinsics_[:, 0, 2], WIDTH - K[0, 2])
        # The inputs really are the mirror images of the direct ones.
        assert bool(jnp.array_equal(image_, image[:, :, ::-1] if seen_mirrored else image))
        assert bool(jnp.array_equal(depth_, depth[:, :, ::-1] if seen_mirrored else depth))
        R = jnp.asarray(S) @ other @ jnp.asarray(S) if seen_mirrored else direct
        return g.matrix_to_quaternion(R)

    averaged = mirror_averaged(estimate, image, depth, intrinsics)
    expected = g.mean_quaternion(jnp.stack([g.matrix_to_quaternion(direct), g.matrix_to_quaternion(other)]), axis=0)
    np.testing.assert_allclose(np.asarray(g.quaternion_to_matrix(averaged)), np.asarray(g.quaternion_to_matrix(expected)),
                               atol=1e-5)
    # Halfway: 1 deg from each of two estimates 2 deg apart.
    np.testing.assert_allclose(np.asarray(g.rotation_angle(g.quaternion_to_matrix(averaged)[0].T @ direct[0])),
                               np.deg2rad(1.0), atol=1e-4)


def test_a_mirror_averaged_cascade_stage_keeps_what_the_mirror_agrees_with(tiny_benchmark):
    """A stand-in network that answers one fixed rotation whatever it sees: its mirrored answer maps
    back to the mirror image of that rotation, so the average keeps a rotation about x (the mirror
    axis leaves it unchanged) and cancels one about z."""
    from conftest import TINY_MODEL
    from test_evaluation import FixedCorrection

    from mamv2xcalib_jax.devices import data_mesh
    from mamv2xcalib_jax.experiment import experiment_preset
    from mamv2xcalib_jax.inference import CascadeStage, run_cascade
    from mamv2xcalib_jax.pipeline.loader import BatchLoader
    from mamv2xcalib_jax.readers import load_frames

    config = experiment_preset("cpu", 1, TINY_MODEL)
    frames = load_frames(tiny_benchmark, "test")
    for angles, expected in (([4.0, 0.0, 0.0], [4.0, 0.0, 0.0]), ([0.0, 0.0, 6.0], [0.0, 0.0, 0.0])):
        C = g.euler_xyz_to_matrix(jnp.deg2rad(jnp.array(angles)))
        q = tuple(float(v) for v in g.matrix_to_quaternion(C))
        stage = CascadeStage("fixed", FixedCorrection(q), {}, config, mirror=True)
        with BatchLoader(frames, config.data, "test", 0, 20.0) as loader:
            result = run_cascade([stage], loader, data_mesh(jax.devices()[:1]))
        want = np.asarray(g.euler_xyz_to_matrix(jnp.deg2rad(jnp.array(expected))))
        np.testing.assert_allclose(result.corrections, np.broadcast_to(want, result.corrections.shape), atol=1e-5)
    with np.testing.assert_raises(ValueError):
        CascadeStage("fixed", FixedCorrection(q), {}, config, fusion="mean", mirror=True)


def test_calibrate_mirror_averages_by_default_and_eval_only_when_asked():
    from mamv2xcalib_jax import cli

    def parse(*argv):
        return cli.build_parser(list(argv)).parse_args(list(argv))

    assert parse("calibrate").mirror_average is True
    assert parse("calibrate", "--no-mirror-average").mirror_average is False
    assert parse("eval").mirror_average is False
    assert parse("eval", "--mirror-average").mirror_average is True
