"""What a calibration reports per camera (checks, verdict, the methods' own numbers), the self-test
table, and the files it writes through ``calibration.writers`` (the corrected extrinsic in its own
format, overlay pictures)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from mamv2xcalib_jax.calibration.camera import CameraData, CameraResult, Method
from mamv2xcalib_jax.calibration.self_test import rotation_angle_deg
from mamv2xcalib_jax.calibration.writers import (CameraResult as WrittenCamera, correction_parameters, draw_overlays,
                                                 write_camera_calibrations)
from mamv2xcalib_jax.readers.calibration import corrected_extrinsic


def camera_confidence(data: CameraData, result: CameraResult, checks: dict, state: str, reasons: list[str],
                      method: Method) -> dict:
    """The fields the result file stores beside a camera's correction."""
    confidence = {"verdict": state, "reasons": reasons, "method": method.name, "frames": len(data.records),
                  "skipped": [{"frame": frame, "reason": reason} for frame, reason in data.skipped],
                  "checks": checks, "seconds": result.seconds}
    nominal = np.asarray(data.records[0].lidar_to_camera, np.float64)
    if result.network is not None:
        confidence["network"] = {
            "correction": correction_parameters(nominal, corrected_extrinsic(result.network.correction, nominal)),
            "spread_deg_median": float(np.median(result.network.spread_deg)),
            "spread_deg_p95": float(np.percentile(result.network.spread_deg, 95)),
            # Each pass's estimate, relative to the start: passes that walk apart are a network
            # that does not agree with itself on these images.
            "drift_by_pass_deg": [float(rotation_angle_deg(estimate.correction)) for estimate in result.passes]}
    if result.gate_scores:
        confidence["alignment_gate"] = {"kept": result.gate_kept, "score_by_answer": dict(result.gate_scores)}
    if result.refinement is not None:
        refinement = result.refinement
        confidence["refinement"] = {"score_before": refinement.score_before, "score_after": refinement.score_after,
                                    "iterations": refinement.iterations, "candidates": refinement.candidates,
                                    "seconds": refinement.seconds, "start": result.refinement_start,
                                    "score_after_by_start": dict(result.refinement_scores)}
        if result.pan_axis is not None:
            axis, source = result.pan_axis
            confidence["refinement"]["pan_axis"] = {"axis_camera_frame": [float(v) for v in axis], "from": source}
    return confidence


def write_camera(out_dir: Path, name: str, data: CameraData, result: CameraResult, confidence: dict,
                 overlays: int) -> WrittenCamera:
    """Write the camera's corrected calibration files and up to ``overlays`` pictures under
    ``out_dir/<name>/``; returns the entry of the result file."""
    folder = Path(out_dir) / name.replace("/", "__")
    written = []
    if all(record.calibration_source is not None for record in data.records):
        written = write_camera_calibrations(data.records, result.correction, folder)
    for record in data.records[:overlays]:
        picture = folder / f"overlay_{record.frame_id.replace('/', '_')}.jpg"
        written.append(draw_overlays(record, record.lidar_to_camera,
                                     corrected_extrinsic(result.correction, record.lidar_to_camera), picture))
    nominal = data.records[0].lidar_to_camera
    return WrittenCamera(nominal, corrected_extrinsic(result.correction, nominal), confidence, written)


def format_summary(per_camera: dict, overall: dict, max_deg: float, method: str) -> str:
    """The self-test table (Markdown): one row per camera and the overall row."""
    header = (f"self-test +-{max_deg:g} deg, {method}\n\n| camera | trials | initial mean | mean | std | median | p95 | "
              "<=0.5 | <=1 | <=2 | repeatability median | s/calibration |\n|---|" + "---:|" * 11)
    rows = []
    for name, s in list(per_camera.items()) + [("overall", overall)]:
        rows.append(f"| {name} | {s['trials']} | {s['initial']['mean_deg']:.2f} | {s['mean_deg']:.3f} | "
                    f"{s['std_deg']:.3f} | {s['median_deg']:.3f} | {s['p95_deg']:.3f} | {s['within_0.5deg']:.0%} | "
                    f"{s['within_1deg']:.0%} | {s['within_2deg']:.0%} | {s['repeatability']['median_deg']:.3f} | "
                    f"{s['seconds_per_calibration']:.1f} |")
    return "\n".join([header] + rows)
