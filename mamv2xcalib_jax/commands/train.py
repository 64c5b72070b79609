"""`mamv2xcalib train`: train stage 1 or stage 2 for one perturbation range."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from mamv2xcalib_jax.commands.common import (
    add_common_arguments,
    benchmark_from_args,
    config_from_args,
    configure_logging,
    peak_memory_gb,
)

HELP = "train the stage-1 (single frame) or stage-2 (temporal) network for one noise range"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_common_arguments(parser)
    parser.add_argument("--stage", type=int, default=1, choices=(1, 2))
    parser.add_argument("--max-deg", type=float, default=None, help="perturbation range (20, 10, 5, 2, 1)")
    parser.add_argument("--time-budget", type=float, default=None, metavar="MINUTES",
                        help="stop and checkpoint after this much training time (overrides the preset)")
    parser.add_argument("--max-steps", type=int, default=None, help="train this many steps (overrides the preset)")
    parser.add_argument("--init-from", type=Path, default=None,
                        help="stage 1: start from the weights of this stage-1 run folder (cascade warm start)")
    parser.add_argument("--no-validation", action="store_true",
                        help="train without a val split (otherwise a missing or unreadable one is an error)")


def run(args: argparse.Namespace) -> int:
    configure_logging()
    from mamv2xcalib_jax.devices import initialize_distributed
    from mamv2xcalib_jax.datasets import load_split_frames, resolve_data_root
    from mamv2xcalib_jax.training.loop import Trainer

    initialize_distributed()
    config = config_from_args(args, args.stage)
    root = resolve_data_root(args.data, args.cache_dir, progress=not args.no_progress, benchmark=benchmark_from_args(args))
    train_frames = load_split_frames(root, "train")
    val_frames = [] if args.no_validation else load_split_frames(root, "val")
    trainer = Trainer(config, args.run_dir, train_frames, val_frames, root, progress=not args.no_progress)
    print(f"training stage {config.train.stage} +-{config.train.max_deg:g} deg on {root}: "
          f"{len(train_frames)} train / {len(val_frames)} val frames, {trainer.steps_per_epoch} steps per epoch, "
          f"{trainer.total_steps} steps, {trainer.devices} device(s); run folder {trainer.run_dir}")
    result = trainer.run()
    summary = {
        "run_dir": str(result.run_dir), "step": result.step, "stopped_by": result.stopped_by,
        "skipped_steps": result.skipped_steps, "val_error_deg": result.last_val_error,
        "train_minutes": round(result.train_seconds / 60, 2), "peak_memory_gb": round(peak_memory_gb(), 2),
    }
    (result.run_dir / "train_summary.json").write_text(json.dumps(summary, indent=2))
    print(json.dumps(summary, indent=2))
    if result.stopped_by == "signal":
        # Not 0, so that a chain (make train-stage1 && make train-cascade) does not go on from an unfinished model.
        print("interrupted: the checkpoint is saved; run the same command again to resume")
        return 130
    return 0
