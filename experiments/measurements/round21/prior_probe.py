"""Round 21 probe: how much of a network's pitch and roll answer is its world's mount prior?

For each frame, the network's answer from the true extrinsic (no perturbation, one view, one pass) as a
rotation vector in the camera frame (deg), beside the camera's pitch and roll against the ground plane
fitted to its cloud under that extrinsic (pitch: down positive; roll: about the optical axis). A network
that reads the perturbation from the image answers about 0 whatever the mount; one that reads the ground
against its prior answers a linear function of the mount: the fit's slope says how much, its value at the
real cameras' mount what it would answer there. Synthetic frames from a benchmark's test split; real
frames from a folder (readers.load_frames), each camera's first frame.

    python experiments/measurements/round21/prior_probe.py --run-dir runs/r18 \
        --benchmark data_cache/synthetic_v1_seed0_320x8_400x225_b50ef409ed --frames 192 \
        --real ../shared/data/real/pjlab_opencalib --out experiments/measurements/round21/prior_r18.json
"""
from __future__ import annotations

import argparse
import json
import pathlib

import cv2
import numpy as np
from tqdm import tqdm

from mamv2xcalib_jax.calibration.camera import Method, load_camera
from mamv2xcalib_jax.calibration.ground import fit_ground_plane
from mamv2xcalib_jax.calibration.network_estimate import calibrate
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.inference import restore_stage
from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.readers.pointcloud import read_point_cloud
from mamv2xcalib_jax.visualize import lidar_to_camera_points


def mount_angles(record) -> tuple[float, float, float] | None:
    """(height m, pitch down deg, roll deg) of the camera against the ground plane of its cloud, or None."""
    plane = fit_ground_plane(lidar_to_camera_points(read_point_cloud(record.pointcloud_path), record.lidar_to_camera))
    if plane is None:
        return None
    up = plane.normal
    return plane.height, float(np.degrees(-np.arcsin(up[2]))), float(np.degrees(np.arctan2(up[0], -up[1])))


def first_frame_per_camera(folder: pathlib.Path) -> list:
    """Each camera's first frame record of a frame folder (readers.load_frames)."""
    return list({r.camera_name: r for r in reversed(load_frames(folder, None))}.values())


def correction_deg(stage, mesh, batches: list[dict]) -> list[float]:
    """The network's correction for a camera's batches (one view, one pass), a rotation vector [3] in degrees."""
    correction = calibrate((stage,), batches, mesh).correction
    vector, _ = cv2.Rodrigues(np.asarray(correction, np.float64))
    return np.degrees(vector.ravel()).tolist()


def answer_deg(stage, mesh, record, blank: bool) -> list[float]:
    """The network's correction from the record's extrinsic, a rotation vector [3] in degrees; ``blank``:
    with the image zeroed after normalisation (the ImageNet mean colour)."""
    data = load_camera(record.camera_name, [record], stage.config, Method((stage,), None), mesh)
    return correction_deg(stage, mesh, [{**b, "image": np.zeros_like(b["image"])} if blank else b for b in data.batches])


def fit(rows: list[dict]) -> dict:
    """Least squares answer_x ~ a * pitch + c and answer_z ~ a * roll + c over rows."""
    out = {"frames": len(rows)}
    for axis, angle in ((0, "pitch_down_deg"), (2, "roll_deg")):
        x = np.array([r[angle] for r in rows])
        y = np.array([r["answer_deg"][axis] for r in rows])
        slope, intercept = np.polyfit(x, y, 1)
        out[f"answer_{'xz'[axis // 2]}"] = {"slope": float(slope), "intercept": float(intercept),
                                            "mean": float(y.mean()), "rms_about_fit": float(np.std(y - (slope * x + intercept))),
                                            f"{angle}_range": [float(x.min()), float(x.max())]}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=pathlib.Path, required=True)
    parser.add_argument("--model", default="stage1_20deg")
    parser.add_argument("--benchmark", type=pathlib.Path, required=True)
    parser.add_argument("--frames", type=int, default=192, help="every n-th test frame, this many in all")
    parser.add_argument("--real", type=pathlib.Path)
    parser.add_argument("--blank", action="store_true", help="the image blanked (the depth map alone)")
    parser.add_argument("--out", type=pathlib.Path)
    args = parser.parse_args()
    mesh = data_mesh()
    stage = restore_stage(args.run_dir / args.model, experiment_preset("cpu", 1, []))
    test = load_frames(args.benchmark, "test")
    chosen = test[:: max(1, len(test) // args.frames)][: args.frames]
    real = [] if args.real is None else first_frame_per_camera(args.real)
    rows = []
    for source, records in (("synthetic", chosen), ("real", real)):
        for record in tqdm(records, desc=source, unit="frame"):
            angles = mount_angles(record)
            if angles is None:
                continue
            rows.append({"source": source, "frame": record.frame_id, "height_m": angles[0], "pitch_down_deg": angles[1],
                         "roll_deg": angles[2], "answer_deg": answer_deg(stage, mesh, record, args.blank)})
    groups = {"vehicle (synthetic, below 3 m)": [r for r in rows if r["source"] == "synthetic" and r["height_m"] < 3.0],
              "pole (synthetic, 3 m and above)": [r for r in rows if r["source"] == "synthetic" and r["height_m"] >= 3.0]}
    result = {"run_dir": str(args.run_dir), "blank": args.blank, "fits": {name: fit(group) for name, group in groups.items() if len(group) > 2},
              "rows": rows}
    for name, summary in result["fits"].items():
        print(name, json.dumps(summary))
    for row in rows:
        if row["source"] == "real":
            print(row["frame"], f"h {row['height_m']:.2f} pitch {row['pitch_down_deg']:.2f} roll {row['roll_deg']:.2f}",
                  "answer", np.round(row["answer_deg"], 2).tolist())
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
