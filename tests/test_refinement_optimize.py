"""The refinement end to end: a known perturbation of a ray-cast street is undone (two frames
sharing one correction), the true extrinsic stays put, bad input fails clearly, and on a real
frame (if ../shared/data/real is present) a start 5 deg off comes back within 1 deg."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from mamv2xcalib_jax.geometry.rotations import euler_xyz_to_matrix
from mamv2xcalib_jax.refinement.optimize import (RefineConfig, _distinct_best, alignment_score, refine_rotation,
                                                 search_grid)
from tests.fixtures_data import OPENCALIB, requires_real_data
from tests.fixtures_refinement import rotated_start, street_frame

CONFIG = RefineConfig(search_deg=4.0, max_points=2048, search_points=768)


def angle_deg(R: np.ndarray) -> float:
    return float(np.rad2deg(np.linalg.norm(cv2.Rodrigues(np.asarray(R, np.float64))[0])))


def error_matrix(degrees) -> np.ndarray:
    return np.asarray(euler_xyz_to_matrix(np.deg2rad(np.asarray(degrees, np.float32))), np.float64)


@pytest.fixture(scope="module")
def streets():
    return [street_frame(0), street_frame(1)]


def test_search_grid_is_symmetric_and_holds_zero():
    grid = search_grid(0.1, 0.05, 0.08)
    assert grid.shape == (5 * 5 * 3, 3)
    assert np.any(np.all(grid == 0, axis=1))
    np.testing.assert_allclose(np.unique(grid[:, 2]), [-0.08, 0.0, 0.08], atol=1e-7)


def test_the_start_is_always_refined_and_the_other_starts_are_distinct():
    grid = search_grid(0.1, 0.05, 0.05)  # 125 points, step 0.05
    zero = int(np.flatnonzero(~grid.any(axis=1))[0])
    scores = -np.linalg.norm(grid - [0.1, 0.1, 0.0], axis=1)  # best at a corner, the start scores low
    chosen = _distinct_best(grid, scores, 4, np.full(3, 0.075), first=zero)
    assert chosen[0] == zero and len(chosen) == 4
    np.testing.assert_allclose(grid[chosen[1]], [0.1, 0.1, 0.0], atol=1e-7)
    # Every pair of kept points differs by more than the separation on some axis.
    kept = grid[chosen]
    gaps = np.abs(kept[:, None] - kept[None]).max(-1)
    assert np.all(gaps[~np.eye(4, dtype=bool)] > 0.075)
    # Without a first, the best four distinct points, the start not among them.
    assert zero not in _distinct_best(grid, scores, 4, np.full(3, 0.075))


def test_frames_of_one_camera_share_one_correction_that_undoes_a_known_perturbation(streets):
    R_error = error_matrix([-1.5, 3.0, -2.0])
    starts = [rotated_start(frame, R_error) for frame in streets]
    result = refine_rotation(starts, CONFIG)
    assert result.lidar_to_camera.shape == (2, 4, 4) and result.frame_scores_after.shape == (2,)
    assert angle_deg(result.correction @ R_error) < 0.2
    for refined, start, truth in zip(result.lidar_to_camera, starts, streets):
        assert angle_deg(refined[:3, :3] @ truth.lidar_to_camera[:3, :3].T) < 0.2
        # The translation turns with the rotation (a rotation about the camera centre).
        np.testing.assert_allclose(refined[:3, 3], result.correction @ start.lidar_to_camera[:3, 3])
    assert np.all(result.frame_scores_after > result.frame_scores_before)
    assert result.score_after > result.runner_up_score or np.isnan(result.runner_up_score)
    assert result.candidates > 100 and result.iterations > 0


def test_the_true_extrinsic_stays_put(streets):
    result = refine_rotation(streets, CONFIG)  # the same shapes as above: compiled once
    assert angle_deg(result.correction) < 0.15
    # The start competes with the refined candidates: the answer never scores below it.
    assert result.score_after >= result.score_before


def test_the_alignment_score_is_a_function_of_the_extrinsic_that_peaks_at_the_truth(streets):
    """Refinements from two starts that find the truth report the score of their answer, whatever
    their start; a wrong extrinsic scores lower the further it is off."""
    results = [refine_rotation([rotated_start(frame, error_matrix(degrees)) for frame in streets], CONFIG)
               for degrees in ([-1.5, 3.0, -2.0], [2.5, -1.0, 1.5])]
    for result in results:
        at_answer = [frame._replace(lidar_to_camera=T) for frame, T in zip(streets, result.lidar_to_camera)]
        score, per_frame = alignment_score(at_answer, CONFIG)
        assert result.score_after == pytest.approx(score)
        np.testing.assert_allclose(result.frame_scores_after, per_frame, rtol=1e-6)
    assert results[0].score_after == pytest.approx(results[1].score_after, rel=0.02)
    scores = [alignment_score([rotated_start(frame, error_matrix([d, -d, d])) for frame in streets], CONFIG)[0]
              for d in (0.0, 0.5, 2.0)]
    assert scores[0] > scores[1] > scores[2]


def test_bad_input_fails_naming_the_field(streets):
    broken = streets[0]._replace(intrinsics=np.full((3, 3), np.nan))
    with pytest.raises(ValueError, match="frame 0: intrinsics holds NaN"):
        refine_rotation([broken], CONFIG)
    with pytest.raises(ValueError, match="no frames"):
        refine_rotation([], CONFIG)
    with pytest.raises(ValueError, match="RefineConfig"):
        refine_rotation([streets[0]], RefineConfig(keep=0))


@requires_real_data
def test_a_real_frame_comes_back_from_a_5_degree_start():
    # (2.5, -3.5, 3.0) deg per axis: 5.4 deg in all.
    from mamv2xcalib_jax.readers.frame_folder import read_frame_folder
    from mamv2xcalib_jax.refinement.targets import frame_from_record

    record = next(r for r in read_frame_folder(OPENCALIB) if r.frame_id.startswith("manual_calib"))
    truth = frame_from_record(record)
    start = rotated_start(truth, error_matrix([2.5, -3.5, 3.0]))
    result = refine_rotation([start], RefineConfig(search_deg=4.0, max_points=1024, search_points=512))
    assert angle_deg(result.lidar_to_camera[0, :3, :3] @ record.lidar_to_camera[:3, :3].T) < 1.0
