"""`mamv2xcalib eval`: the paper's table for the trained models of a run folder.

By default every stage-1 model of the run is evaluated as a cascade (largest range first), and,
if stage-2 models exist, the stage-2 cascade too, over the test split with its fixed
perturbation file. Results go to ``<run-dir>/eval/<split>/``: results.json, results.md, the
per-sample errors (``stage_1_samples.csv``, ``stage_2_samples.csv``: one row per frame or sequence,
with its drive, frame ids and distance) and reprojection pictures. Samples within
``--near-distance`` of the camera are also summarised on their own.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import time
from pathlib import Path

import numpy as np

HELP = "evaluate one model or a cascade on the test split and print the paper's error table"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mamv2xcalib_jax.commands.common import add_common_arguments, add_network_passes_argument

    add_common_arguments(parser)
    parser.add_argument("--split", default="test", choices=("train", "val", "test"))
    parser.add_argument("--stage", type=int, default=None, choices=(1, 2),
                        help="evaluate only this stage's models (default: both, where trained)")
    parser.add_argument("--models", nargs="*", default=None, metavar="RUN_SUBDIR",
                        help="explicit cascade, in order, e.g. stage1_20deg stage1_10deg (default: all of a stage)")
    parser.add_argument("--max-deg", type=float, default=None,
                        help="perturbation range of the test set (default: the first model's range)")
    add_network_passes_argument(parser, "; every pass's rows are reported, the first pass's the paper's protocol")
    parser.add_argument("--checkpoint", default="best", choices=("best", "last"))
    parser.add_argument("--mirror-average", action="store_true",
                        help="run each model also on the left-right mirrored samples and average the two estimates")
    parser.add_argument("--figures", type=int, default=4, help="reprojection pictures to draw")
    parser.add_argument("--max-batches", type=int, default=None, help="evaluate only this many batches")
    parser.add_argument("--near-distance", type=float, default=10.0, metavar="METRES",
                        help="also summarise the samples whose vehicle LiDAR is within this distance of the "
                             "camera (the paper's V2X-Seq test filter: 10 m); 0 turns it off")


def check_unseen_drives(models: list[Path], root: Path, frames: list, split: str) -> dict[str, int | None]:
    """Per model folder, how many drives of the evaluated ``frames`` it trained on (None: not
    known, e.g. no training record); prints a warning for each model that saw some."""
    from mamv2xcalib_jax.datasets import TRAINING_DATA_FILE, drives_seen_in_training

    drives = len({frame.sequence_id for frame in frames})
    seen = {}
    for model in models:
        record_path = Path(model) / TRAINING_DATA_FILE
        if not record_path.exists():
            print(f"{model}: no {TRAINING_DATA_FILE} (trained before it was written): "
                  "cannot check that the evaluated drives are unseen")
            seen[str(model)] = None
            continue
        shared = drives_seen_in_training(json.loads(record_path.read_text()), root, frames)
        seen[str(model)] = None if shared is None else len(shared)
        if shared:
            print(f"warning: {len(shared)} of the {drives} drives of the {split} split of {root} are training drives "
                  f"of {model} (synthetic benchmarks of one seed share drive i; --benchmark-set seed=1 gives drives "
                  "no default model trained on)")
    return seen


def run(args: argparse.Namespace) -> int:
    from mamv2xcalib_jax.pipeline.loader import BatchLoader
    from mamv2xcalib_jax.devices import data_mesh, initialize_distributed
    from mamv2xcalib_jax.inference import find_stage_runs, fused_stage, repeat_cascade, restore_stage, run_cascade
    from mamv2xcalib_jax.evaluation.pictures import draw_reprojections
    from mamv2xcalib_jax.evaluation.sample_table import sample_distances, write_sample_errors
    from mamv2xcalib_jax.metrics import format_table, summarize
    from mamv2xcalib_jax.commands.common import benchmark_from_args, config_from_args, configure_logging, peak_memory_gb
    from mamv2xcalib_jax.datasets import load_split_frames, resolve_data_root

    configure_logging()
    initialize_distributed()
    if args.models:
        cascades = {"custom": [args.run_dir / name for name in args.models]}
    else:
        stages = [args.stage] if args.stage else [1, 2]
        cascades = {f"stage {s}": find_stage_runs(args.run_dir, s) for s in stages}
        cascades = {name: paths for name, paths in cascades.items() if paths}
    if not cascades:
        print(f"no trained models under {args.run_dir}: run `make train-stage1` first", file=sys.stderr)
        return 2
    root = resolve_data_root(args.data, args.cache_dir, progress=not args.no_progress, benchmark=benchmark_from_args(args))
    mesh = data_mesh()
    out_dir = args.run_dir / "eval" / args.split
    out_dir.mkdir(parents=True, exist_ok=True)
    report, rows = {}, []
    started = time.perf_counter()
    frames = load_split_frames(root, args.split)

    # The perturbations are the evaluation's (its config's train.seed), not each model's
    # training seed, so that models trained with different seeds meet the same samples.
    def evaluate(stages, config, max_deg, seed):
        loader = BatchLoader(frames, config.data, args.split, seed, max_deg,
                             perturbation_dir=root / "perturbations", pad_to_multiple=mesh.devices.size, one_pass=True)
        with contextlib.closing(loader):
            result = run_cascade(stages, loader, mesh, total=len(loader), progress=not args.no_progress,
                                 max_batches=args.max_batches)
        return loader, result

    for name, paths in cascades.items():
        eval_config = config_from_args(args, stage=int(name[-1]) if name != "custom" else 1)
        stages = [restore_stage(path, eval_config, args.checkpoint, mirror=args.mirror_average) for path in paths]
        stages = repeat_cascade(stages, args.network_passes)
        config = stages[0].config
        if len({s.config.data.frames for s in stages}) != 1:
            raise ValueError(f"cascade {name} mixes single-frame and sequence models: {[str(p) for p in paths]}")
        if len({(s.config.data.preparation, s.config.data.release_canvas) for s in stages}) != 1:
            raise ValueError(f"cascade {name} mixes models of different input preparations: "
                             f"{[(str(p), s.config.data.preparation) for p, s in zip(paths, stages)]}")
        max_deg = args.max_deg if args.max_deg is not None else config.train.max_deg
        report[name] = {"drives_seen_in_training": check_unseen_drives(paths, root, frames, args.split)}
        loader, result = evaluate(stages, config, max_deg, eval_config.train.seed)
        summaries = {label: summarize(errors) for label, errors in result.errors.items()}
        # On sequences, the stage-1 model of the same range on the same samples: its last frame's
        # estimate and the mean of its T estimates (the paper's fusion baselines), and with a solver
        # head one solve on the T frames' summed attitude profiles.
        stage1 = args.run_dir / f"stage1_{config.train.max_deg:g}deg"
        if config.data.frames > 1 and (stage1 / "checkpoints").exists():
            single_frame = restore_stage(stage1, config, args.checkpoint)
            fusions = ("last", "mean") + (("profile",) if single_frame.config.model.rotation_head != "regress" else ())
            for baseline in (fused_stage(single_frame, fusion) for fusion in fusions):
                _, baseline_result = evaluate([baseline], config, max_deg, eval_config.train.seed)
                if not np.array_equal(baseline_result.sample_ids, result.sample_ids):
                    raise RuntimeError("the fusion baseline saw other samples than the cascade")
                result.errors[baseline.label] = baseline_result.errors[baseline.label]
                summaries[baseline.label] = summarize(baseline_result.errors[baseline.label])
        samples_csv = write_sample_errors(out_dir / f"{name.replace(' ', '_')}_samples.csv", result, loader)
        report[name].update({"models": [str(p) for p in paths], "max_deg": max_deg, "split": args.split,
                             "preparation": config.data.preparation, "summaries": summaries,
                             "samples_csv": str(samples_csv)})
        print(f"{name}: input preparation {config.data.preparation!r}")
        if args.near_distance > 0:
            near = sample_distances(result, loader) <= args.near_distance
            print(f"{name}: {int(near.sum())} of {near.size} samples within {args.near_distance:g} m of the camera")
            report[name]["near"] = {"max_distance_m": args.near_distance, "samples": int(near.sum())}
            if near.any():
                summaries.update({f"{label}, <= {args.near_distance:g} m": summarize({k: v[near] for k, v in e.items()})
                                  for label, e in result.errors.items()})
        rows += [(f"{name}: {label}", summary) for label, summary in summaries.items()]
        if args.figures:
            report[name]["figures"] = [str(p) for p in draw_reprojections(
                loader, result, stages, out_dir / "figures" / name.replace(" ", "_"), args.figures)]
    table = format_table(rows)
    print(table)
    report["seconds"] = round(time.perf_counter() - started, 1)
    report["peak_memory_gb"] = round(peak_memory_gb(), 2)
    report["devices"] = int(mesh.devices.size)
    (out_dir / "results.json").write_text(json.dumps(report, indent=2))
    preparations = ", ".join(f"{name}: {report[name]['preparation']}" for name in cascades)
    seen = {model: count for name in cascades for model, count in report[name]["drives_seen_in_training"].items()}
    (out_dir / "results.md").write_text(
        f"# Evaluation on {root} ({args.split})\n\nErrors in degrees; std is the sample std (ddof=1); "
        "roll/pitch/yaw of the residual rotation in the R = Rx.Ry.Rz convention. Input preparation "
        f"(data.preparation): {preparations}. Drives of this split each model trained on (None: not "
        f"known): {seen}.\n\n" + table + "\n")
    print(f"wrote {out_dir / 'results.json'} and {out_dir / 'results.md'}; "
          f"{report['seconds']} s, peak memory {report['peak_memory_gb']} GB")
    return 0
