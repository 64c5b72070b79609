"""`mamv2xcalib calibrate`: estimate each camera's rotation drift from its recordings, check the answer
without ground truth, and write corrected extrinsics in the format they were read from.

Methods: the train-free refinement (the default; alone without ``--models``), the trained cascade
then the refinement (``--models``), or the cascade alone (``--models ... --no-refine``, optionally
with ``--alignment-gate``). ``--self-test DEG`` also perturbs the nominal extrinsic by known
rotations and reports how well the calibration recovers it on this camera.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from mamv2xcalib_jax.commands.common import (add_common_arguments, add_network_passes_argument, config_from_args,
                                             configure_logging)

if TYPE_CHECKING:  # imported where used: the command's start stays fast
    from jax.sharding import Mesh

    from mamv2xcalib_jax.calibration.camera import CameraData, Method
    from mamv2xcalib_jax.calibration.report import WrittenCamera
    from mamv2xcalib_jax.calibration.self_test import SelfTest
    from mamv2xcalib_jax.experiment import ExperimentConfig

HELP = "estimate the rotation drift of the cameras in a data folder and write corrected extrinsics"
# The networks leave a start's pan nearly uncorrected on real frames and the refinement reaches about
# 9 deg, so the network's estimate turned by +-12 deg about the ground's normal is refined too
# (RESULTS.md, Round 19: +-20 deg trials within 1 deg 67 % -> 90 %, about 30 % more time).
DEFAULT_PAN_STARTS_DEG = (12.0,)
log = logging.getLogger("mamv2xcalib_jax.calibrate")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common_arguments(parser)
    parser.add_argument("--models", nargs="*", default=None, metavar="RUN_SUBDIR",
                        help="the cascade to apply, in order, e.g. stage1_20deg stage1_10deg stage1_5deg (under --run-dir); "
                             "--models alone: every stage-1 model of --run-dir, largest range first (as eval's)")
    parser.add_argument("--refine", action=argparse.BooleanOptionalAction, default=None,
                        help="refine the rotation by aligning image edges with LiDAR edges (train-free; after the "
                             "cascade, or alone from the nominal extrinsic when no --models are given). Default: on, "
                             "but off with --alignment-gate; --no-refine: the network's answer alone")
    parser.add_argument("--refine-start", default="both", choices=("both", "network"),
                        help="with --models and the refinement: refine from the network's estimate and from the given "
                             "extrinsic and keep the better alignment score (both), or only from the estimate")
    add_network_passes_argument(parser, "; with the refinement each pass's estimate is also a refinement start")
    parser.add_argument("--pan-starts", type=float, nargs="*", default=None, metavar="DEG",
                        help="with --models and the refinement: also refine from the network's last estimate turned "
                             "about the ground's normal (a pan; --pan-axis) by +-each angle; each costs one refinement "
                             "(default: "
                             f"{' '.join(f'{a:g}' for a in DEFAULT_PAN_STARTS_DEG)}; --pan-starts alone: none)")
    parser.add_argument("--pan-axis", default="ground", choices=("ground", "camera-y"),
                        help="what the pan starts turn about: the normal of the ground plane fitted to the LiDAR "
                             "points under the network's estimate (default; the camera's y axis where none is found), "
                             "the turn a depth map cannot see, or the camera's y axis (the same for a level camera, "
                             "20 deg apart on a pole camera pitched 20 deg down)")
    parser.add_argument("--mirror-average", action=argparse.BooleanOptionalAction, default=True,
                        help="run each network also on the left-right mirrored frame and average the two estimates "
                             "(default; --no-mirror-average: the network on the frame alone)")
    parser.add_argument("--alignment-gate", action="store_true",
                        help="with --models (turns the refinement off): keep the network's answer only if it aligns "
                             "image and LiDAR edges better than the start extrinsic (the refinement's alignment "
                             "score), else keep the start")
    parser.add_argument("--refine-set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="RefineConfig overrides, e.g. search_deg=3 steps=60")
    parser.add_argument("--split", default=None, help="only this split of the data (default: all frames)")
    parser.add_argument("--checkpoint", default="best", choices=("best", "last"))
    parser.add_argument("--manifest", type=Path, default=None,
                        help="calibrate several data folders in one run: a text file, one folder per line "
                             "(relative to the manifest; '#' starts a comment)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (default: <run-dir>/calibration)")
    parser.add_argument("--self-test", type=float, default=None, metavar="DEG",
                        help="also run the self-test: known random rotations, uniform +-DEG per axis")
    parser.add_argument("--trials", type=int, default=20, help="self-test trials per camera")
    parser.add_argument("--restarts", type=int, default=3,
                        help="calibrations from small known perturbations of the start, for the stability check")
    parser.add_argument("--restart-deg", type=float, default=2.0, help="size of those perturbations, per axis")
    parser.add_argument("--seed", type=int, default=0, help="seed of the self-test and restart rotations")
    parser.add_argument("--overlays", type=int, default=3, help="overlay pictures per camera (0: none)")
    parser.add_argument("--strict", action="store_true", help="a frame that cannot be read is an error, not a skip")


def _data_folders(args: argparse.Namespace) -> list[Path]:
    if args.manifest is None:
        if args.data is None:
            raise SystemExit("calibrate needs --data (the recordings of the camera) or --manifest")
        return [args.data]
    if not args.manifest.exists():
        raise SystemExit(f"manifest {args.manifest} does not exist")
    folders = []
    for number, line in enumerate(args.manifest.read_text().splitlines(), 1):
        line = line.split("#", 1)[0].strip()
        if not line:
            continue
        folder = Path(line) if Path(line).is_absolute() else args.manifest.parent / line
        if not folder.exists():
            raise SystemExit(f"{args.manifest}:{number}: data folder {folder} does not exist")
        folders.append(folder)
    if not folders:
        raise SystemExit(f"manifest {args.manifest} names no data folder")
    return folders


def refinement_wanted(args: argparse.Namespace) -> bool:
    """Whether the calibration refines: ``--refine`` / ``--no-refine`` if given, else yes unless the
    alignment gate (a check of the network's answer alone) is asked for. Raises ValueError for
    ``--refine-set`` without the refinement."""
    wanted = args.refine if args.refine is not None else not args.alignment_gate
    if args.refine_set and not wanted:
        raise ValueError("--refine-set sets the refinement, which this calibration does not run "
                         "(--no-refine or --alignment-gate)")
    return wanted


def pan_starts_wanted(args: argparse.Namespace) -> tuple[float, ...]:
    """The pan starts' angles: ``--pan-starts`` if given (none when given without angles), else
    ``DEFAULT_PAN_STARTS_DEG`` where the calibration runs the network then the refinement."""
    if args.pan_starts is not None:
        return tuple(args.pan_starts)
    return DEFAULT_PAN_STARTS_DEG if args.models is not None and refinement_wanted(args) else ()


def model_names(args: argparse.Namespace) -> tuple[str, ...]:
    """The cascade to apply, folders under ``--run-dir``: the names given with ``--models``, every
    stage-1 model of the run (largest range first, as eval's default) for ``--models`` without names,
    or none without ``--models``. Raises SystemExit where ``--models`` alone finds no model."""
    from mamv2xcalib_jax.inference import find_stage_runs

    if args.models is None:
        return ()
    if args.models:
        return tuple(args.models)
    found = find_stage_runs(args.run_dir, 1)
    if not found:
        raise SystemExit(f"--models without names applies the stage-1 models of {args.run_dir}, which holds none: "
                         "train them first (make train-stage1, then make train-cascade for the 10 and 5 deg models)")
    return tuple(path.name for path in found)


def run(args: argparse.Namespace) -> int:
    from mamv2xcalib_jax.calibration.camera import Method, load_camera
    from mamv2xcalib_jax.calibration.confidence import EXIT_CODES, worst_verdict
    from mamv2xcalib_jax.calibration.report import format_summary
    from mamv2xcalib_jax.calibration.writers import write_result_file
    from mamv2xcalib_jax.calibration.self_test import overall_summary
    from mamv2xcalib_jax.config import override
    from mamv2xcalib_jax.devices import data_mesh, initialize_distributed
    from mamv2xcalib_jax.inference import restore_stage
    from mamv2xcalib_jax.readers import DataError, load_frames
    from mamv2xcalib_jax.refinement import RefineConfig

    configure_logging()
    initialize_distributed()
    folders = _data_folders(args)
    config = config_from_args(args, stage=1)
    mesh = data_mesh()
    names = model_names(args)
    if names:
        print(f"cascade: {' -> '.join(names)} (under {args.run_dir})")
    stages = tuple(restore_stage(args.run_dir / name, config, args.checkpoint, mirror=args.mirror_average) for name in names)
    if stages:
        config = stages[0].config
    try:
        refine = override(RefineConfig(), args.refine_set) if refinement_wanted(args) else None
        method = Method(stages, refine, args.refine_start, args.network_passes, args.alignment_gate, pan_starts_wanted(args),
                        args.pan_axis)
    except ValueError as error:
        raise SystemExit(str(error)) from None
    out_dir = args.out or args.run_dir / "calibration"
    out_dir.mkdir(parents=True, exist_ok=True)
    reports, written, self_tests = {}, {}, {}
    for folder in folders:
        frames = load_frames(folder, args.split)
        for camera in sorted({record.camera_name for record in frames}):
            name = camera if len(folders) == 1 else f"{folder.name}/{camera}"
            records = [record for record in frames if record.camera_name == camera]
            data = None
            try:
                data = load_camera(name, records, config, method, mesh, strict=args.strict)
                reports[name], written[name], test = _calibrate_and_write(name, data, args, config, method, mesh,
                                                                          out_dir)
            except Exception as error:  # noqa: BLE001 - one camera's failure is reported, the others go on
                if args.strict:
                    raise
                reason = str(error) if isinstance(error, DataError) else f"{type(error).__name__}: {error}"
                reports[name] = {"verdict": "failed", "reasons": [reason], "frames": 0 if data is None else len(data.records)}
                if not isinstance(error, DataError):  # not a data problem the message explains: keep the traceback
                    log.error("camera %s: the calibration raised", name, exc_info=True)
                print(f"{name}: failed: {reason}", file=sys.stderr)
                continue
            if test is not None:
                self_tests[name] = test
    overall = worst_verdict([report["verdict"] for report in reports.values()])
    summary_path = write_result_file(out_dir / "calibration.json", written)
    failed = {name: report for name, report in reports.items() if name not in written}
    if failed:
        (out_dir / "failed_cameras.json").write_text(json.dumps(failed, indent=2))
    if self_tests:
        per_camera = {name: test.summary() for name, test in self_tests.items()}
        overall_test = overall_summary(list(self_tests.values()))
        (out_dir / "self_test.json").write_text(json.dumps(
            {"max_deg": args.self_test, "trials": args.trials, "seed": args.seed, "method": method.name,
             "network_passes": method.network_passes if method.stages else None,
             "pan_starts_deg": list(method.pan_starts_deg), "pan_axis": method.pan_axis, "cameras": per_camera, "overall": overall_test}, indent=2))
        print(format_summary(per_camera, overall_test, args.self_test, method.name))
        print(f"wrote {out_dir / 'self_test.json'}")
    print(f"wrote {summary_path}; verdict {overall}")
    return EXIT_CODES[overall]


def _calibrate_and_write(name: str, data: CameraData, args: argparse.Namespace, config: ExperimentConfig,
                         method: Method, mesh: Mesh, out_dir: Path) -> tuple[dict, WrittenCamera, SelfTest | None]:
    """One camera's calibration, its restarts and halves, the verdict, the self-test if asked for,
    and its files written under ``out_dir``. Returns (report, the result file's entry, the
    self-test or None)."""
    import numpy as np
    from tqdm import tqdm

    from mamv2xcalib_jax.calibration.camera import calibrate_camera, camera_halves
    from mamv2xcalib_jax.calibration.confidence import verdict
    from mamv2xcalib_jax.calibration.report import camera_confidence, write_camera
    from mamv2xcalib_jax.calibration.self_test import draw_start_rotations, rotation_angle_deg, run_self_test

    calibrations = 1 + args.restarts + (2 if len(data.records) > 1 else 0) + (args.trials if args.self_test else 0)
    with tqdm(total=calibrations, desc=name, unit="calibration", disable=args.no_progress, dynamic_ncols=True) as bar:
        result = calibrate_camera(data, method, mesh)
        bar.update()
        answer = result.correction
        restarts = []
        for start in draw_start_rotations(args.restart_deg, args.restarts, args.seed + 1) if args.restarts else []:
            restarts.append(calibrate_camera(data, method, mesh, start).correction @ start)
            bar.update()
        halves = None
        if len(data.records) > 1:
            halves = []
            for part in camera_halves(data, config, method, mesh, strict=args.strict):
                halves.append(calibrate_camera(part, method, mesh).correction)
                bar.update()
        checks = {
            "frames": len(data.records),
            "stability_deg": max((float(rotation_angle_deg(answer.T @ r)) for r in restarts), default=None),
            "halves_deg": float(rotation_angle_deg(halves[0].T @ halves[1])) if halves else None,
            # One frame's estimate is its own mean: a spread needs two.
            "network_spread_deg": (float(np.median(result.network.spread_deg))
                                   if result.network is not None and len(result.network.spread_deg) > 1 else None),
            "score_before": result.refinement.score_before if result.refinement is not None else None,
            "score_after": result.refinement.score_after if result.refinement is not None else None,
        }
        state, reasons = verdict(checks)
        test = None
        if args.self_test:
            test = run_self_test(
                lambda start: (lambda r: (r.correction, r.seconds))(calibrate_camera(data, method, mesh, start)),
                args.self_test, args.trials, args.seed, reference=(answer, result.seconds), on_trial=bar.update)
    report = camera_confidence(data, result, checks, state, reasons, method)
    entry = write_camera(out_dir, name, data, result, report, args.overlays)
    print(f"{name}: {state}: drift {float(rotation_angle_deg(result.correction)):.3f} deg "
          f"from {len(data.records)} frame(s), {len(data.skipped)} skipped"
          + ({"network": "; the alignment gate kept the network's answer",
              "start": "; the alignment gate kept the start (the network's answer aligned worse)"}
             .get(result.gate_kept, ""))
          + (f" ({'; '.join(reasons)})" if reasons else ""))
    return report, entry, test
