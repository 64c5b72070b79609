"""Self-test of the train-free rotation refinement on the real frames in ../shared/data/real.

Protocol, per frame (each frame refined alone) and per range r in --ranges (degrees): N trials,
each perturbs the reference rotation by R_err = Rz Ry Rx with rx, ry, rz uniform in [-r, r]
(the architecture notes' convention, T_init = [R_err R | R_err t]), refines from T_init and
measures the angle between the refined and the reference rotation. Plus the drift: the angle of
the correction when started from the reference itself. Fixed seed; times are wall seconds per
calibration (feature extraction included, JIT compilation excluded by a warm-up run).

Run: ``.venv/bin/python experiments/refine_real.py [--trials 30] [--ranges 5 20] [--out FILE]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys

import cv2
import numpy as np

from mamv2xcalib_jax.readers.frame_folder import read_frame_folder
from mamv2xcalib_jax.geometry.rotations import euler_xyz_to_matrix
from mamv2xcalib_jax.refinement.optimize import RefineConfig, refine_rotation
from mamv2xcalib_jax.refinement.targets import frame_from_record

REAL = pathlib.Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real" / "pjlab_opencalib" / "lidar2camera"


def angle_deg(R: np.ndarray) -> float:
    """Rotation angle of a [3, 3] float64 rotation in degrees (Rodrigues: accurate near 0)."""
    return float(np.rad2deg(np.linalg.norm(cv2.Rodrigues(np.asarray(R, np.float64))[0])))


def config_for_range(max_deg: float, base: RefineConfig) -> RefineConfig:
    """The search box covers the correction of an Euler perturbation of +-max_deg per axis (whose
    rotation vector slightly exceeds max_deg per axis); the scales follow from it and the data."""
    return dataclasses.replace(base, search_deg=1.1 * max_deg + 0.5)


def summarise(errors: list[float], seconds: list[float]) -> dict:
    e = np.asarray(errors)
    return {"trials": len(e), "mean_deg": float(e.mean()), "median_deg": float(np.median(e)),
            "p95_deg": float(np.percentile(e, 95)), "max_deg": float(e.max()),
            "within_0.5": float(np.mean(e <= 0.5)), "within_1": float(np.mean(e <= 1.0)),
            "within_2": float(np.mean(e <= 2.0)), "seconds_per_calibration": float(np.mean(seconds))}


def perturbed(frame, angles):
    R_err = np.asarray(euler_xyz_to_matrix(np.asarray(angles, np.float32)), np.float64)
    T = np.array(frame.lidar_to_camera, np.float64)
    T[:3, :3] = R_err @ T[:3, :3]
    T[:3, 3] = R_err @ T[:3, 3]
    return frame._replace(lidar_to_camera=T)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=30)
    parser.add_argument("--ranges", type=float, nargs="+", default=[5.0, 20.0])
    parser.add_argument("--frames", nargs="*", default=None, help="substrings of frame ids to keep")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=pathlib.Path, default=None)
    args = parser.parse_args(argv)
    if not REAL.is_dir():
        print(f"real data not found at {REAL}", file=sys.stderr)
        return 1
    records = read_frame_folder(REAL)
    if args.frames:
        records = [r for r in records if any(f in r.frame_id for f in args.frames)]
    base = RefineConfig()
    report = {"protocol": __doc__.split("\n\n")[1], "config": dataclasses.asdict(base), "frames": {}, "overall": {}}
    rng = np.random.default_rng(args.seed)
    pooled = {r: ([], []) for r in args.ranges}
    for record in records:
        frame = frame_from_record(record)
        R_ref = np.asarray(record.lidar_to_camera, np.float64)[:3, :3]
        entry = {}
        drift = refine_rotation([frame], config_for_range(args.ranges[0], base))  # also the warm-up
        drift = refine_rotation([frame], config_for_range(args.ranges[0], base))
        entry["drift_deg"] = angle_deg(drift.correction)
        entry["drift_seconds"] = drift.seconds
        print(f"{record.frame_id}: drift from the reference {entry['drift_deg']:.3f} deg "
              f"(score {drift.score_before:.4f} -> {drift.score_after:.4f}, {drift.seconds:.1f} s)", flush=True)
        for max_deg in args.ranges:
            config = config_for_range(max_deg, base)
            errors, seconds = [], []
            for trial in range(args.trials):
                angles = np.deg2rad(rng.uniform(-max_deg, max_deg, size=3))
                result = refine_rotation([perturbed(frame, angles)], config)
                R = result.lidar_to_camera[0, :3, :3]
                errors.append(angle_deg(R @ R_ref.T))
                seconds.append(result.seconds)
                print(f"  +-{max_deg:g} trial {trial}: start {angle_deg(perturbed(frame, angles).lidar_to_camera[:3, :3] @ R_ref.T):.2f}"
                      f" -> {errors[-1]:.3f} deg, score {result.score_before:.4f} -> {result.score_after:.4f},"
                      f" {result.seconds:.1f} s", flush=True)
            entry[f"range_{max_deg:g}"] = {"config": dataclasses.asdict(config), **summarise(errors, seconds),
                                           "errors_deg": errors}
            pooled[max_deg][0].extend(errors)
            pooled[max_deg][1].extend(seconds)
            s = entry[f"range_{max_deg:g}"]
            print(f"  +-{max_deg:g}: mean {s['mean_deg']:.3f} median {s['median_deg']:.3f} p95 {s['p95_deg']:.3f}"
                  f" within 0.5/1/2: {s['within_0.5']:.2f}/{s['within_1']:.2f}/{s['within_2']:.2f}"
                  f" ({s['seconds_per_calibration']:.1f} s each)", flush=True)
        report["frames"][record.frame_id] = entry
    for max_deg, (errors, seconds) in pooled.items():
        report["overall"][f"range_{max_deg:g}"] = summarise(errors, seconds)
    report["overall"]["drift_deg"] = [e["drift_deg"] for e in report["frames"].values()]
    print(json.dumps(report["overall"], indent=1))
    if args.out:
        args.out.write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
