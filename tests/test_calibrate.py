"""Calibration without ground truth: averaging rotations, and a cascade's correction applied."""

import dataclasses

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from conftest import TINY_MODEL
from fixtures_data import OPENCALIB, requires_real_data
from mamv2xcalib_jax.calibration.network_estimate import average_rotation, calibrate
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.geometry import euler_xyz_to_matrix, matrix_to_quaternion, rotation_angle
from mamv2xcalib_jax.inference import CascadeStage
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import load_frames
from test_evaluation import FixedCorrection, _Output


def test_average_rotation_recovers_the_centre_of_noisy_rotations():
    rng = np.random.default_rng(0)
    centre = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.array([3.0, -2.0, 5.0]))))
    noise = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.asarray(rng.normal(0, 0.5, (200, 3)), jnp.float32))))
    mean = average_rotation(noise @ centre)
    assert np.rad2deg(float(rotation_angle(jnp.asarray(mean.T @ centre, jnp.float32)))) < 0.1


def test_calibrate_reports_the_cascade_correction_for_every_frame(tiny_benchmark):
    config = experiment_preset("cpu", 1, TINY_MODEL)
    C = np.asarray(euler_xyz_to_matrix(jnp.deg2rad(jnp.array([1.0, 2.0, -1.5]))), np.float64)
    q = tuple(float(v) for v in matrix_to_quaternion(jnp.asarray(C, jnp.float32)))
    frames = load_frames(tiny_benchmark, "test")
    loader = BatchLoader(frames, config.data, "test", 0, 20.0)
    with loader:
        result = calibrate([CascadeStage("fixed", FixedCorrection(q), {}, config)], loader,
                           data_mesh(jax.devices()[:1]))
    assert sorted(result.sample_ids.tolist()) == list(range(len(frames)))
    np.testing.assert_allclose(result.correction, C, atol=1e-5)
    assert result.spread_deg.max() < 0.01
    summary = result.summary()
    np.testing.assert_allclose(summary["correction_deg"], np.rad2deg(float(rotation_angle(jnp.asarray(C)))), atol=1e-3)
    corrected = result.correct(frames[0].lidar_to_camera)
    np.testing.assert_allclose(corrected[:3, :3], C @ frames[0].lidar_to_camera[:3, :3], atol=1e-5)
    np.testing.assert_allclose(corrected[:3, 3], C @ frames[0].lidar_to_camera[:3, 3], atol=1e-4)


def test_eval_and_calibrate_run_the_network_twice_by_default_and_refuse_fewer_than_one_pass():
    import pytest

    from mamv2xcalib_jax import cli

    def passes(*argv):
        return cli.build_parser(list(argv)).parse_args(list(argv)).network_passes

    for command in ("eval", "calibrate"):
        assert passes(command) == 2 and passes(command, "--network-passes", "3") == 3
        with pytest.raises(SystemExit):
            passes(command, "--network-passes", "0")


def test_calibrate_refines_by_default_and_not_with_the_alignment_gate():
    import pytest

    from mamv2xcalib_jax import cli
    from mamv2xcalib_jax.commands.calibrate import refinement_wanted

    def wanted(*argv):
        argv = ("calibrate", *argv)
        return refinement_wanted(cli.build_parser(list(argv)).parse_args(list(argv)))

    assert wanted() is True
    assert wanted("--models", "stage1_20deg") is True
    assert wanted("--models", "stage1_20deg", "--no-refine") is False
    assert wanted("--models", "stage1_20deg", "--alignment-gate") is False
    assert wanted("--models", "stage1_20deg", "--alignment-gate", "--refine") is True  # then Method refuses the pair
    assert wanted("--refine-set", "steps=10") is True
    with pytest.raises(ValueError, match="--refine-set"):
        wanted("--no-refine", "--refine-set", "steps=10")


def test_calibrate_adds_pan_starts_by_default_after_the_network_and_before_the_refinement():
    from mamv2xcalib_jax import cli
    from mamv2xcalib_jax.commands.calibrate import DEFAULT_PAN_STARTS_DEG, pan_starts_wanted

    def wanted(*argv):
        argv = ("calibrate", *argv)
        return pan_starts_wanted(cli.build_parser(list(argv)).parse_args(list(argv)))

    assert DEFAULT_PAN_STARTS_DEG and wanted("--models", "stage1_20deg") == DEFAULT_PAN_STARTS_DEG
    assert wanted() == () and wanted("--models", "stage1_20deg", "--no-refine") == ()
    assert wanted("--models", "stage1_20deg", "--alignment-gate") == ()
    assert wanted("--models", "stage1_20deg", "--pan-starts") == ()
    assert wanted("--models", "stage1_20deg", "--pan-starts", "8", "16") == (8.0, 16.0)
    assert wanted("--models") == DEFAULT_PAN_STARTS_DEG  # the run's own cascade is a network too


def test_models_without_names_are_the_runs_stage1_cascade_largest_range_first(tmp_path):
    import pytest

    from mamv2xcalib_jax import cli
    from mamv2xcalib_jax.commands.calibrate import model_names

    def names(*argv):
        argv = ("calibrate", "--run-dir", str(tmp_path), *argv)
        return model_names(cli.build_parser(list(argv)).parse_args(list(argv)))

    with pytest.raises(SystemExit, match="holds none"):
        names("--models")
    for folder in ("stage1_5deg", "stage1_20deg", "stage1_10deg", "stage2_20deg"):
        (tmp_path / folder / "checkpoints").mkdir(parents=True)
    (tmp_path / "stage1_2deg").mkdir()  # no checkpoints: not a trained model
    assert names("--models") == ("stage1_20deg", "stage1_10deg", "stage1_5deg")
    assert names("--models", "stage1_5deg") == ("stage1_5deg",)
    assert names() == ()


class PrincipalPointProbe(nn.Module):
    """Turns about the camera's y axis by an angle read off the principal point it is given, so each
    view of a frame (another crop, another K) gets its own answer."""

    def __call__(self, image, depth, train=False, intrinsics=None):
        half_angle = 0.002 * (intrinsics[:, 0, 2] - image.shape[2] / 2)
        q = jnp.stack([jnp.cos(half_angle), 0 * half_angle, jnp.sin(half_angle), 0 * half_angle], axis=-1)
        return _Output(quaternions=q[None])


def test_the_network_sees_the_configured_crop_window_with_its_intrinsics(tiny_benchmark):
    from mamv2xcalib_jax.calibration.camera import Method, calibrate_camera, load_camera
    from mamv2xcalib_jax.pipeline.samples import network_intrinsics

    base = experiment_preset("cpu", 1, TINY_MODEL)
    records = load_frames(tiny_benchmark, "test")[:3]
    mesh = data_mesh(jax.devices()[:1])
    answers = {}
    for crop in (None, (0.0, 0.3, 1.0, 1.0)):
        config = dataclasses.replace(base, data=dataclasses.replace(base.data, view_crop=crop))
        method = Method((CascadeStage("probe", PrincipalPointProbe(), {}, config),), None)
        result = calibrate_camera(load_camera("cam", records, config, method, mesh), method, mesh)
        # The mean of one y-rotation per frame, each at the principal point of the crop's K.
        angles = jnp.asarray([2 * 0.002 * (network_intrinsics(r.intrinsics, r.image_size, config.data)[0, 2]
                                           - config.data.width / 2) for r in records], jnp.float32)
        zero = jnp.zeros_like(angles)
        expected = average_rotation(np.asarray(euler_xyz_to_matrix(jnp.stack([zero, angles, zero], -1))))
        np.testing.assert_allclose(result.correction, expected, atol=1e-5)
        answers[crop] = result.correction
    assert float(rotation_angle(jnp.asarray(answers[None].T @ answers[(0.0, 0.3, 1.0, 1.0)], jnp.float32))) > np.deg2rad(1.0)


@requires_real_data
def test_a_camera_whose_calibration_raises_is_reported_failed_and_the_others_are_written(tmp_path, monkeypatch):
    import json

    from mamv2xcalib_jax import cli
    from mamv2xcalib_jax.calibration import camera

    names = sorted({record.camera_name for record in load_frames(OPENCALIB)})
    broken = names[1]

    def stand_in(data, method, mesh, start=None, progress=False):
        if data.name == broken:
            raise RuntimeError("a bug in one camera's calibration")
        return camera.CameraResult(np.eye(3), [], None, 0.0)

    monkeypatch.setattr(camera, "calibrate_camera", stand_in)
    code = cli.main(["calibrate", "--data", str(OPENCALIB), "--restarts", "0", "--overlays", "0", "--no-progress",
                     "--out", str(tmp_path)])
    assert code == 4  # the worst verdict: failed
    written = json.loads((tmp_path / "calibration.json").read_text())["cameras"]
    assert sorted(written) == [name for name in names if name != broken]
    failed = json.loads((tmp_path / "failed_cameras.json").read_text())
    assert failed == {broken: {"verdict": "failed", "reasons": ["RuntimeError: a bug in one camera's calibration"],
                               "frames": 1}}
