"""Round 21 probe: which rows of the image move a network's pitch answer?

For each frame, the network's answer from the true extrinsic (one view, one pass; its rotation about the camera's
x axis, deg) with the image as it is, with one band of rows blanked (zeros after normalisation, the ImageNet mean
colour), and with only that band left; bands of ``--band`` rows of the network's input, top to bottom. Frames: the
real cameras of ``--real`` (each camera's first frame) and the level vehicle-camera frames of a synthetic test split
(``--prior``: rows of prior_probe.py's output, below 3 m and within 1.5 deg of level).

    python experiments/measurements/round21/band_occlusion_probe.py --run-dir runs/r18 \
        --benchmark data_cache/synthetic_v1_seed0_320x8_400x225_b50ef409ed --prior experiments/measurements/round21/prior_r18.json \
        --real ../shared/data/real/pjlab_opencalib --out experiments/measurements/round21/band_occlusion_r18.json
"""
from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np
from prior_probe import correction_deg, first_frame_per_camera  # this folder's probe, on sys.path as the script's own

from mamv2xcalib_jax.calibration.camera import Method, load_camera
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.inference import restore_stage
from mamv2xcalib_jax.readers import load_frames


def pitch_answer_deg(stage, mesh, batch: dict, image: np.ndarray) -> float:
    """The x component (deg) of the network's correction rotation vector with ``image`` [B, H, W, 3]."""
    return correction_deg(stage, mesh, [{**batch, "image": image}])[0]


def band_answers(stage, mesh, record, band: int) -> dict:
    batch = load_camera(record.camera_name, [record], stage.config, Method((stage,), None), mesh).batches[0]
    image = np.asarray(batch["image"])
    blanked, only = [], []
    for top in range(0, image.shape[1], band):
        without = image.copy()
        without[:, top:top + band] = 0.0
        alone = np.zeros_like(image)
        alone[:, top:top + band] = image[:, top:top + band]
        blanked.append(pitch_answer_deg(stage, mesh, batch, without))
        only.append(pitch_answer_deg(stage, mesh, batch, alone))
    return {"frame": record.frame_id, "as_is": pitch_answer_deg(stage, mesh, batch, image),
            "blank": pitch_answer_deg(stage, mesh, batch, np.zeros_like(image)), "band_blanked": blanked, "only_band": only}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=pathlib.Path, required=True)
    parser.add_argument("--model", default="stage1_20deg")
    parser.add_argument("--benchmark", type=pathlib.Path, required=True)
    parser.add_argument("--prior", type=pathlib.Path, required=True, help="prior_probe.py's output (the mounts of the test frames)")
    parser.add_argument("--real", type=pathlib.Path, required=True)
    parser.add_argument("--synthetic-frames", type=int, default=4)
    parser.add_argument("--band", type=int, default=8, help="rows per band of the network's input")
    parser.add_argument("--out", type=pathlib.Path)
    args = parser.parse_args()
    mesh = data_mesh()
    stage = restore_stage(args.run_dir / args.model, experiment_preset("cpu", 1, []))
    real = first_frame_per_camera(args.real)
    rows = json.loads(args.prior.read_text())["rows"]
    level = [r["frame"] for r in rows if r["source"] == "synthetic" and r["height_m"] < 3.0 and abs(r["pitch_down_deg"]) < 1.5]
    test = {r.frame_id: r for r in load_frames(args.benchmark, "test")}
    result = {"run_dir": str(args.run_dir), "band_rows": args.band, "real": [], "synthetic_level_vehicle": []}
    for key, records in (("real", real), ("synthetic_level_vehicle", [test[f] for f in level[: args.synthetic_frames]])):
        for record in records:
            row = band_answers(stage, mesh, record, args.band)
            result[key].append(row)
            print(key, record.frame_id, f"as is {row['as_is']:.1f} blank {row['blank']:.1f}",
                  "band blanked", np.round(row["band_blanked"], 1).tolist(), "only band", np.round(row["only_band"], 1).tolist(), flush=True)
    if args.out is not None:
        args.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
