"""Network, then the train-free refinement, on the synthetic test split: the eval's own samples.

Each test frame is calibrated alone (``calibration.camera.calibrate_camera``, the code of
``mamv2xcalib calibrate``) from the eval's stored perturbation of that frame (the benchmark's
``perturbations/test_<deg>deg_seed<seed>.json``: R = Rz Ry Rx applied to the camera-frame points,
the start S of calibrate): the network (``--network-passes`` passes, 2 by default as calibrate
with the refinement), then the refinement from each pass's estimate and from the start. Prints the
eval's table (``metrics.format_table``: total, roll, pitch, yaw; median, p95, max) and the share
within 1 deg for the initial error, each network pass and network + refinement, and writes the
per-frame errors, and per frame the alignment score at the truth beside each refinement start's
final score and the start kept. ``--pan-starts DEG --pan-axes none camera-y ground`` makes one network + refinement
row per pan axis (calibrate's ``--pan-starts`` / ``--pan-axis``; "none": no pan starts), the same
frames and network passes; ``--mount pole|vehicle`` keeps the test frames whose camera sits more
(pole) or less (vehicle) than 3 m above the ground plane of its cloud under the true extrinsic.

Run: ``.venv/bin/python experiments/refine_synthetic.py --run-dir runs/v1s --benchmark DIR
[--frames N] [--out FILE] [--refine-set FIELD=VALUE ...] [--mount pole] [--per-drive]
[--pan-starts 12 --pan-axes none ground]`` (``--frames``: the first N frames, or drives with ``--per-drive``)
(the benchmark folder under data_cache/).
"""

from __future__ import annotations

import argparse
import json
import pathlib

import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from mamv2xcalib_jax.calibration.camera import Method, calibrate_camera, load_camera
from mamv2xcalib_jax.calibration.ground import fit_ground_plane
from mamv2xcalib_jax.config import override
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.geometry import euler_xyz_to_matrix, matrix_to_quaternion
from mamv2xcalib_jax.inference import restore_stage
from mamv2xcalib_jax.metrics import format_table, rotation_errors, summarize
from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.readers.pointcloud import read_point_cloud
from mamv2xcalib_jax.refinement import RefineConfig, alignment_score
from mamv2xcalib_jax.visualize import lidar_to_camera_points


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run-dir", type=pathlib.Path, required=True)
    parser.add_argument("--model", default="stage1_20deg")
    parser.add_argument("--benchmark", type=pathlib.Path, required=True)
    parser.add_argument("--max-deg", type=float, default=20.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=None, help="only the first N test frames (drives with --per-drive)")
    parser.add_argument("--out", type=pathlib.Path, default=None)
    parser.add_argument("--network-passes", type=int, default=2,
                        help="as calibrate's (its default with --refine); a row for every pass")
    parser.add_argument("--refine-set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="RefineConfig overrides, as calibrate's, e.g. search_deg=12")
    parser.add_argument("--mount", choices=("any", "pole", "vehicle"), default="any",
                        help="only cameras more (pole) or less (vehicle) than 3 m above their ground plane")
    parser.add_argument("--per-drive", action="store_true",
                        help="calibrate each drive's test frames together, as calibrate does a camera's frames, "
                             "from the perturbation of its first frame (a pole camera stands still over its drive)")
    parser.add_argument("--pan-starts", type=float, nargs="*", default=[], metavar="DEG")
    parser.add_argument("--pan-axes", nargs="*", default=["ground"], choices=("none", "camera-y", "ground"),
                        help="with --pan-starts: one network+refine row per axis")
    args = parser.parse_args()

    path = args.benchmark / "perturbations" / f"test_{args.max_deg:g}deg_seed{args.seed}.json"
    angles = {entry["id"]: entry["angles_deg"] for entry in json.loads(path.read_text())["samples"]}
    records = [record for record in load_frames(args.benchmark, "test") if record.frame_id in angles]
    if not records:
        raise SystemExit(f"no test frame of {args.benchmark} has a perturbation in {path}")
    if args.mount != "any":
        records = [record for record in records if (camera_height(record) > 3.0) == (args.mount == "pole")]
    frames_per_drive = json.loads((args.benchmark / "benchmark.json").read_text())["config"]["frames_per_scene"]
    groups = {}
    for record in records:
        key = int(record.frame_id) // frames_per_drive if args.per_drive else record.frame_id
        groups.setdefault(key, []).append(record)
    groups = list(groups.values())[: args.frames]
    mesh = data_mesh()
    stage = restore_stage(args.run_dir / args.model, experiment_preset("cpu", 1, []))
    refine = override(RefineConfig(), args.refine_set)
    if args.pan_starts:
        methods = {f"network+refine, pan {axis}": Method((stage,), refine, network_passes=args.network_passes,
                                                          pan_starts_deg=() if axis == "none" else tuple(args.pan_starts),
                                                          pan_axis="ground" if axis == "none" else axis)
                   for axis in args.pan_axes}
    else:
        methods = {"network+refine": Method((stage,), refine, network_passes=args.network_passes)}
    passes = ["network"] + [f"network pass {k}" for k in range(2, args.network_passes + 1)]
    corrections = {name: [] for name in ["initial", *passes, *methods]}  # C per frame; the truth is S^T
    truths, scores = [], []
    for group in tqdm(groups, desc="drives" if args.per_drive else "test frames"):
        first = group[0].frame_id
        start = np.asarray(euler_xyz_to_matrix(np.deg2rad(np.asarray(angles[first], np.float32))), np.float64)
        data = load_camera(first, group, stage.config, next(iter(methods.values())), mesh)
        truths.append(start.T)
        corrections["initial"].append(np.eye(3))
        scored = {}
        for label, method in methods.items():
            result = calibrate_camera(data, method, mesh, start)  # .passes: the estimates before refinement
            corrections[label].append(result.correction)
            scored[label] = {"kept": result.refinement_start, "scores": result.refinement_scores}
        # The alignment score at the truth (the frames' own extrinsics), on the scene calibrate_camera
        # prepared: a wrong answer that scores higher is the objective's failure, a lower one the search's.
        scored["truth"] = alignment_score(data.frames, refine, data.scenes[refine])[0]
        scores.append(scored)
        for name, estimate in zip(passes, result.passes):
            corrections[name].append(estimate.correction)
    # The eval's own errors (metrics.rotation_errors), read from R(C) R(S^T)^T = C S.
    quaternion = lambda matrices: matrix_to_quaternion(jnp.asarray(np.stack(matrices), jnp.float32))  # noqa: E731
    errors = {name: {key: np.asarray(value, np.float64) for key, value in
                     rotation_errors(quaternion(matrices), quaternion(truths)).items()}
              for name, matrices in corrections.items()}
    print(f"{len(groups)} {'drives' if args.per_drive else 'test frames'}, +-{args.max_deg:g} deg")
    print(format_table([(name, summarize(values)) for name, values in errors.items()]))
    for name, values in errors.items():
        print(f"{name}: {np.mean(values['total'] <= 1.0):.0%} within 1 deg")
    if args.out is not None:
        args.out.write_text(json.dumps({"frames": [[r.frame_id for r in group] for group in groups],
                                        "errors_deg": {name: values["total"].tolist() for name, values in errors.items()},
                                        "alignment_scores": scores},
                                       indent=1))


def camera_height(record) -> float:
    """The camera's height (m) above the ground plane of its cloud under the record's extrinsic."""
    plane = fit_ground_plane(lidar_to_camera_points(read_point_cloud(record.pointcloud_path), record.lidar_to_camera))
    return float("nan") if plane is None else plane.height


if __name__ == "__main__":
    main()
