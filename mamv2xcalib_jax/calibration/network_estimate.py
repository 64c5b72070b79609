"""Calibration of a real camera: estimate the rotation drift of its nominal extrinsic.

No ground truth is needed: every frame (or sequence) is projected with the extrinsic the data
says, the trained cascade predicts the correction, and the per-sample corrections are averaged
(the principal eigenvector of sum q q^T, which is sign-invariant) into one rotation. The corrected
extrinsic is T_corrected = [C 0; 0 1] . T_nominal (a rotation about the camera centre).
"""

from __future__ import annotations

import dataclasses
from typing import Iterable, Sequence

import numpy as np
from jax.sharding import Mesh

from mamv2xcalib_jax.calibration.self_test import rotation_angle_deg
from mamv2xcalib_jax.geometry import (matrix_to_quaternion, matrix_to_roll_pitch_yaw, mean_quaternion,
                                     quaternion_to_matrix)
from mamv2xcalib_jax.inference import CascadeStage, run_cascade
from mamv2xcalib_jax.readers.calibration import corrected_extrinsic


def average_rotation(rotations: np.ndarray) -> np.ndarray:
    """The mean of per-sample corrections. [N, 3, 3] -> [3, 3] (``geometry.mean_quaternion``)."""
    q = matrix_to_quaternion(np.asarray(rotations, np.float32))
    return np.asarray(quaternion_to_matrix(mean_quaternion(q, axis=0)), np.float64)


def _with_rotation(batches: Iterable[dict], rotation: np.ndarray) -> Iterable[dict]:
    """The batches with every sample's points rotated by ``rotation`` [3, 3] (the start of the
    calibration: the identity for the nominal extrinsic) and the target its inverse."""
    R = np.asarray(rotation, np.float32)
    target = np.asarray(matrix_to_quaternion(R.T), np.float32)
    for batch in batches:
        batch = dict(batch)
        size = batch["rotation"].shape[0]
        batch["rotation"] = np.tile(R, (size, 1, 1))
        batch["target"] = np.tile(target, (size, 1))
        yield batch


@dataclasses.dataclass
class Calibration:
    """correction: [3, 3] mean estimated correction; per_sample: [N, 3, 3]; sample_ids: [N];
    spread_deg: angle of each sample's correction from the mean, [N]."""

    correction: np.ndarray
    per_sample: np.ndarray
    sample_ids: np.ndarray
    spread_deg: np.ndarray

    def correct(self, lidar_to_camera: np.ndarray) -> np.ndarray:
        """The corrected 4x4 extrinsic for a nominal one."""
        return corrected_extrinsic(self.correction, lidar_to_camera)

    def summary(self) -> dict:
        roll, pitch, yaw = np.rad2deg(np.asarray(matrix_to_roll_pitch_yaw(self.correction.astype(np.float32))))
        angle = rotation_angle_deg(self.correction)
        return {"correction_deg": float(angle), "roll_deg": float(roll), "pitch_deg": float(pitch),
                "yaw_deg": float(yaw), "samples": int(len(self.sample_ids)),
                "spread_deg_median": float(np.median(self.spread_deg)),
                "spread_deg_p95": float(np.percentile(self.spread_deg, 95)),
                "correction_matrix": self.correction.tolist()}


def calibrate(stages: Sequence[CascadeStage], batches: Iterable[dict], mesh: Mesh, total: int | None = None,
              progress: bool = False, rotation: np.ndarray | None = None) -> Calibration:
    """Run the cascade on the batches, their points rotated by ``rotation`` [3, 3] (default: the
    identity, the nominal extrinsic), and average the corrections."""
    start = np.eye(3) if rotation is None else rotation
    result = run_cascade(stages, _with_rotation(batches, start), mesh, total=total, progress=progress)
    mean = average_rotation(result.corrections)
    relative = np.einsum("nji,jk->nik", result.corrections.astype(np.float64), mean)
    spread = rotation_angle_deg(relative)
    return Calibration(mean, result.corrections, result.sample_ids, spread)
