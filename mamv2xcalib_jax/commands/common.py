"""What the subcommands share: the preset / config / data / run-folder arguments, building the
experiment config from them, logging, and the peak-memory figure they report."""

from __future__ import annotations

import argparse
import logging
import resource
import sys
from pathlib import Path

from mamv2xcalib_jax.experiment import PRESET_NAMES
from mamv2xcalib_jax.synthetic.config import BENCHMARK_PRESETS


def _at_least_one(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {value}")
    return value


def add_network_passes_argument(parser: argparse.ArgumentParser, more_help: str = "") -> None:
    """``--network-passes N`` (default 2) of `eval` and `calibrate`: the cascade run N times in a row."""
    parser.add_argument("--network-passes", type=_at_least_one, default=2, metavar="N",
                        help="run the cascade N times in a row, each pass from the previous one's estimate "
                             f"(default: 2; RESULTS.md, Round 27){more_help}")


def add_common_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments shared by `train` and `eval`: preset, overrides, data and run folder."""
    parser.add_argument("--preset", default="cpu", choices=PRESET_NAMES, help="named config preset")
    parser.add_argument("--config", type=Path, default=None,
                        help="a full config JSON (e.g. experiments/*.json or a run's config.json) instead of --preset")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="config overrides, e.g. train.learning_rate=3e-4 model.iters_stage1=6 data.batch_size=8")
    parser.add_argument("--data", type=Path, default=None,
                        help="a V2X-Seq, TUMTraf-V2X or frame folder; default: the cached synthetic benchmark")
    parser.add_argument("--cache-dir", type=Path, default=Path("data_cache"),
                        help="where the default synthetic benchmark is generated and cached")
    parser.add_argument("--benchmark", default=None, choices=sorted(BENCHMARK_PRESETS),
                        help="without --data: the named synthetic benchmark (generated once into --cache-dir); "
                             "default: the open world at 320 drives (synthetic.config.DEFAULT_BENCHMARK)")
    parser.add_argument("--benchmark-set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="without --data: benchmark overrides, e.g. scenes=320 domain.fog_fraction=0.3")
    parser.add_argument("--run-dir", type=Path, default=Path("runs/cpu"), help="folder of the run's models")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def config_from_args(args: argparse.Namespace, stage: int):
    from mamv2xcalib_jax.experiment import experiment_from_file, experiment_preset

    overrides = list(args.set) + [f"train.stage={stage}"]
    if getattr(args, "max_deg", None) is not None:
        overrides.append(f"train.max_deg={args.max_deg}")
    if getattr(args, "time_budget", None) is not None:
        overrides.append(f"train.time_budget_minutes={args.time_budget}")
    if getattr(args, "max_steps", None) is not None:
        overrides.append(f"train.max_steps={args.max_steps}")
    if getattr(args, "init_from", None) is not None:
        overrides.append(f"train.init_from={args.init_from}")
    if args.config is not None:
        return experiment_from_file(args.config, overrides)
    return experiment_preset(args.preset, stage, overrides)


def benchmark_from_args(args: argparse.Namespace):
    """The synthetic benchmark that --benchmark and --benchmark-set name (used without --data);
    without --benchmark, ``DEFAULT_BENCHMARK``."""
    from mamv2xcalib_jax.config import override
    from mamv2xcalib_jax.synthetic.config import DEFAULT_BENCHMARK, benchmark_preset

    if args.data is not None and (args.benchmark is not None or args.benchmark_set):
        raise ValueError("--benchmark and --benchmark-set choose the synthetic benchmark; they do not apply with --data")
    base = DEFAULT_BENCHMARK if args.benchmark is None else benchmark_preset(args.benchmark)
    return override(base, args.benchmark_set)


def configure_logging() -> None:
    """Our INFO messages on stderr; other libraries (Orbax's absl logs) only from WARNING."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s", stream=sys.stderr)
    logging.getLogger("mamv2xcalib_jax").setLevel(logging.INFO)
    try:
        import absl.logging

        absl.logging.set_verbosity(absl.logging.WARNING)
    except ImportError:
        pass


def peak_memory_gb() -> float:
    """Peak resident memory of this process (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 2**20
