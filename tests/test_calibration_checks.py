"""The self-test's protocol and tables, and the verdict rules, against closed forms."""

import numpy as np
import pytest

from mamv2xcalib_jax.calibration.confidence import EXIT_CODES, Thresholds, verdict, worst_verdict
from mamv2xcalib_jax.calibration.self_test import (draw_start_rotations, error_summary, rotation_angle_deg,
                                                   run_self_test)
from mamv2xcalib_jax.geometry import euler_xyz_to_matrix


def rotation_about_z(deg: float) -> np.ndarray:
    c, s = np.cos(np.deg2rad(deg)), np.sin(np.deg2rad(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def test_start_rotations_are_uniform_per_axis_within_the_range_and_seeded():
    starts = draw_start_rotations(5.0, 400, seed=3)
    assert starts.shape == (400, 3, 3)
    np.testing.assert_allclose(starts @ np.swapaxes(starts, 1, 2), np.broadcast_to(np.eye(3), starts.shape), atol=1e-6)
    np.testing.assert_array_equal(starts, draw_start_rotations(5.0, 400, seed=3))
    assert not np.allclose(starts, draw_start_rotations(5.0, 400, seed=4))
    # Every angle within +-5 deg per axis: the largest rotation is at most sqrt(3) * 5 deg.
    angles = rotation_angle_deg(starts)
    assert angles.max() <= np.sqrt(3) * 5.0 + 1e-3 and angles.mean() > 3.0
    with pytest.raises(ValueError):
        draw_start_rotations(0.0, 3)


def test_error_summary_matches_numpy_and_counts_shares():
    errors = np.array([0.1, 0.4, 0.9, 1.5, 3.0])
    summary = error_summary(errors)
    assert summary["mean_deg"] == pytest.approx(errors.mean())
    assert summary["std_deg"] == pytest.approx(errors.std(ddof=1))
    assert summary["median_deg"] == pytest.approx(0.9)
    assert (summary["within_0.5deg"], summary["within_1deg"], summary["within_2deg"]) == (0.4, 0.6, 0.8)


def test_a_perfect_method_scores_zero_and_a_biased_one_its_bias():
    perfect = run_self_test(lambda start: (start.T, 0.0), 10.0, 12, seed=0)
    assert perfect.errors_deg.max() < 1e-4 and perfect.repeatability_deg.max() < 1e-4
    # A method that always answers "the start, then 2 deg about z" lands 2 deg off, from any start;
    # its answer from the unperturbed start is off by the same 2 deg, so it repeats perfectly.
    bias = rotation_about_z(2.0)
    biased = run_self_test(lambda start: (bias @ start.T, 0.0), 10.0, 12, seed=0)
    np.testing.assert_allclose(biased.errors_deg, 2.0, atol=1e-4)
    np.testing.assert_allclose(biased.repeatability_deg, 0.0, atol=1e-4)
    # A method that does nothing keeps the initial error.
    idle = run_self_test(lambda start: (np.eye(3), 0.0), 10.0, 12, seed=0)
    np.testing.assert_allclose(idle.errors_deg, idle.initial_errors_deg, atol=1e-6)
    summary = idle.summary()
    assert summary["mean_deg"] == pytest.approx(idle.initial_errors_deg.mean())
    assert set(summary) >= {"mean_deg", "median_deg", "p95_deg", "within_1deg", "repeatability", "initial"}
    trials = summary["per_trial"]
    np.testing.assert_allclose(trials["calibrated_deg"], idle.errors_deg)
    np.testing.assert_allclose(trials["initial_deg"], idle.initial_errors_deg)
    # Each start's rotation vector has the start's angle as its length.
    np.testing.assert_allclose(np.linalg.norm(trials["start_rotation_vector_deg"], axis=1), idle.initial_errors_deg,
                               atol=1e-3)
    # A method that does nothing answers with the start itself.
    np.testing.assert_allclose(trials["answer_rotation_vector_deg"], trials["start_rotation_vector_deg"], atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(biased.summary()["per_trial"]["answer_rotation_vector_deg"], axis=1), 2.0,
                               atol=1e-3)
    assert len(trials["seconds"]) == len(trials["repeatability_deg"]) == 12


@pytest.mark.parametrize("deg", [1e-4, 0.01, 0.7, 20.0, 179.9])
def test_rotation_angle_is_exact_from_tiny_to_half_turn_angles(deg):
    assert rotation_angle_deg(rotation_about_z(deg)) == pytest.approx(deg, rel=1e-7)
    tilted = np.asarray(euler_xyz_to_matrix(np.deg2rad(np.array([30.0, -40.0, 10.0], np.float32))), np.float64)
    assert rotation_angle_deg(tilted @ rotation_about_z(deg) @ tilted.T) == pytest.approx(deg, rel=1e-5, abs=1e-5)


@pytest.mark.parametrize("checks, expected", [
    ({"frames": 3, "stability_deg": 0.1, "halves_deg": 0.2}, "ok"),
    ({"frames": 1, "stability_deg": 0.1}, "ok"),
    ({"frames": 1, "stability_deg": 0.9}, "uncertain"),
    ({"frames": 1, "stability_deg": 14.0}, "uncertain"),
    ({"frames": 3, "stability_deg": 0.1, "halves_deg": 4.0}, "failed"),
    ({"frames": 2, "network_spread_deg": 0.2}, "ok"),
    ({"frames": 2, "network_spread_deg": 2.0, "stability_deg": 0.1}, "uncertain"),
    ({"frames": 1, "stability_deg": 0.1, "score_before": 0.5, "score_after": 0.4}, "failed"),
    ({"frames": 1}, "uncertain"),
    ({"frames": 0, "stability_deg": 0.0}, "failed"),
])
def test_verdicts_follow_the_documented_thresholds(checks, expected):
    state, reasons = verdict(checks, Thresholds())
    assert state == expected
    assert bool(reasons) == (expected != "ok")


def test_the_worst_camera_decides_the_exit_code():
    assert worst_verdict(["ok", "uncertain", "ok"]) == "uncertain"
    assert worst_verdict(["ok", "failed", "uncertain"]) == "failed"
    assert (EXIT_CODES["ok"], EXIT_CODES["uncertain"], EXIT_CODES["failed"]) == (0, 3, 4)
