"""Self-test on the user's own frames: perturb the nominal extrinsic by known random rotations (the
paper's protocol, each Euler angle uniform in +-DEG), run the whole calibration from each, and
measure how far the answer lands from the nominal (reference) extrinsic.

Reference calibrations are themselves off by up to about a degree, so the self-test also reports
the repeatability: the angle between each trial's answer and the answer from the unperturbed
start, which does not depend on the reference's own error.
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.geometry import euler_xyz_to_matrix, matrix_to_axis_angle, rotation_angle

THRESHOLDS_DEG = (0.5, 1.0, 2.0)


def rotation_angle_deg(R: np.ndarray) -> np.ndarray:
    """Geodesic angle in degrees of rotation matrices: ``geometry.rotation_angle`` (accurate near 0
    and 180 deg) in float64, for NumPy callers. R: [..., 3, 3] -> [...] float64."""
    with jax.enable_x64(True):
        return np.rad2deg(np.asarray(rotation_angle(jnp.asarray(R, jnp.float64)), np.float64))


def draw_start_rotations(max_deg: float, trials: int, seed: int = 0) -> np.ndarray:
    """Known perturbations of the self-test: Euler angles (rx, ry, rz) each uniform in
    [-max_deg, max_deg] (R = Rz Ry Rx, the training convention). Returns [trials, 3, 3] float64."""
    if max_deg <= 0 or trials < 1:
        raise ValueError(f"the self-test needs max_deg > 0 and trials >= 1, got {max_deg} and {trials}")
    angles = np.random.default_rng([seed, 0x5E1F]).uniform(-max_deg, max_deg, (trials, 3))
    with jax.enable_x64(True):
        return np.asarray(euler_xyz_to_matrix(jnp.asarray(np.deg2rad(angles), jnp.float64)), np.float64)


def error_summary(errors_deg: np.ndarray) -> dict:
    """The paper's table for one set of errors: mean, std (ddof=1), median, p95, max and the share
    within 0.5 / 1 / 2 degrees (0 to 1). errors_deg: [N]."""
    errors = np.asarray(errors_deg, np.float64)
    if errors.size == 0:
        raise ValueError("no errors to summarise")
    summary = {"trials": int(errors.size), "mean_deg": float(errors.mean()),
               "std_deg": float(errors.std(ddof=1)) if errors.size > 1 else 0.0,
               "median_deg": float(np.median(errors)), "p95_deg": float(np.percentile(errors, 95)),
               "max_deg": float(errors.max())}
    summary.update({f"within_{t:g}deg": float(np.mean(errors <= t)) for t in THRESHOLDS_DEG})
    return summary


@dataclasses.dataclass
class SelfTest:
    """Per-trial results of one camera: ``starts`` [N, 3, 3] the perturbations, ``answers`` [N, 3, 3]
    each trial's total rotation C S (the identity is a perfect answer), ``reference_answer``
    [3, 3] the answer from the unperturbed start, ``seconds`` [N] per calibration."""

    starts: np.ndarray
    answers: np.ndarray
    reference_answer: np.ndarray
    seconds: np.ndarray

    @property
    def initial_errors_deg(self) -> np.ndarray:
        return rotation_angle_deg(self.starts)

    @property
    def errors_deg(self) -> np.ndarray:
        """Angle between each trial's calibrated extrinsic and the reference. [N]."""
        return rotation_angle_deg(self.answers)

    @property
    def repeatability_deg(self) -> np.ndarray:
        """Angle between each trial's answer and the answer from the unperturbed start. [N]."""
        return rotation_angle_deg(np.swapaxes(self.reference_answer, -1, -2) @ self.answers)

    def summary(self) -> dict:
        """The errors' table at the top level (``mean_deg``, ``within_1deg``, ...), under
        "initial" / "calibrated" / "repeatability" the three tables, and under "per_trial" each
        trial's start rotation vector and its answer's (the residual rotation C S; degrees, camera
        frame), initial and calibrated error, repeatability and seconds, in trial order."""
        def vectors(R):
            return np.rad2deg(np.asarray(matrix_to_axis_angle(jnp.asarray(R, jnp.float32)), np.float64)).tolist()

        per_trial = {"start_rotation_vector_deg": vectors(self.starts), "answer_rotation_vector_deg": vectors(self.answers),
                     "initial_deg": self.initial_errors_deg.tolist(), "calibrated_deg": self.errors_deg.tolist(),
                     "repeatability_deg": self.repeatability_deg.tolist(), "seconds": self.seconds.tolist()}
        return {**overall_summary([self]),
                "reference_start_drift_deg": float(rotation_angle_deg(self.reference_answer)), "per_trial": per_trial}


def overall_summary(tests: list[SelfTest]) -> dict:
    """One table over the trials of several cameras (see ``SelfTest.summary``)."""
    join = lambda name: np.concatenate([getattr(test, name) for test in tests])  # noqa: E731
    calibrated = error_summary(join("errors_deg"))
    return {**calibrated, "initial": error_summary(join("initial_errors_deg")), "calibrated": calibrated,
            "repeatability": error_summary(join("repeatability_deg")),
            "seconds_per_calibration": float(np.mean(join("seconds")))}


def run_self_test(calibrate_from: Callable[[np.ndarray], tuple[np.ndarray, float]], max_deg: float, trials: int,
                  seed: int = 0, reference: tuple[np.ndarray, float] | None = None,
                  on_trial: Callable[[], None] | None = None) -> SelfTest:
    """Run ``trials`` calibrations from known starts.

    ``calibrate_from(start [3, 3]) -> (correction C [3, 3], seconds)`` is one whole calibration of
    the camera from the extrinsic [S] T_nominal; ``reference`` is its result from the identity if
    already computed. ``on_trial`` is called after each trial (a progress bar).
    """
    starts = draw_start_rotations(max_deg, trials, seed)
    reference_correction, _ = reference if reference is not None else calibrate_from(np.eye(3))
    answers, seconds = [], []
    for start in starts:
        correction, elapsed = calibrate_from(start)
        answers.append(np.asarray(correction, np.float64) @ start)
        seconds.append(elapsed)
        if on_trial is not None:
            on_trial()
    return SelfTest(starts, np.stack(answers), np.asarray(reference_correction, np.float64), np.asarray(seconds))
