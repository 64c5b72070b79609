"""`mamv2xcalib generate`: writes the synthetic V2X benchmark (V2X-Seq layout)."""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys

from mamv2xcalib_jax.config import override
from mamv2xcalib_jax.synthetic.config import BENCHMARK_PRESETS, BenchmarkConfig, benchmark_preset
from mamv2xcalib_jax.synthetic.writer import generate, is_complete

HELP = "generate the synthetic V2X benchmark (roadside camera + vehicle LiDAR) in the V2X-Seq layout"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the generate options."""
    default = BenchmarkConfig()
    parser.add_argument("--out", required=True, type=pathlib.Path, help="output folder (the dataset root)")
    parser.add_argument("--benchmark", default=None, choices=sorted(BENCHMARK_PRESETS),
                        help="start from this named benchmark (default: the fields' defaults below)")
    parser.add_argument("--scenes", type=int, default=None, help=f"intersections, one drive each (default {default.scenes})")
    parser.add_argument("--frames-per-scene", type=int, default=None,
                        help=f"10 Hz frames per drive (default {default.frames_per_scene})")
    parser.add_argument("--seed", type=int, default=None, help=f"default {default.seed}")
    parser.add_argument("--width", type=int, default=None,
                        help=f"image width (K scaled from 1920; default {default.width}); with domain.cameras the pixel budget")
    parser.add_argument("--height", type=int, default=None, help=f"image height (K scaled from 1080; default {default.height})")
    parser.add_argument("--night-fraction", type=float, default=None, help=f"share of night scenes (default {default.night_fraction})")
    parser.add_argument("--save-depth", action="store_true", help="also write the renderer's depth buffers (synthetic/depth/<id>.npy)")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="config overrides, e.g. lidar.beams=32 domain.fog_fraction=0.5")
    parser.add_argument("--workers", type=int, default=1, help="processes writing scenes in parallel (same files)")
    parser.add_argument("--force", action="store_true", help="regenerate even if --out already holds this benchmark")


def config_from_args(args: argparse.Namespace) -> BenchmarkConfig:
    """The BenchmarkConfig the arguments ask for: the named benchmark (or the defaults), then the
    flags that are given, then --set."""
    config = BenchmarkConfig() if args.benchmark is None else benchmark_preset(args.benchmark)
    flags = {"scenes": args.scenes, "frames_per_scene": args.frames_per_scene, "seed": args.seed, "width": args.width,
             "height": args.height, "night_fraction": args.night_fraction, "save_depth": args.save_depth or None}
    config = override(dataclasses.replace(config, **{k: v for k, v in flags.items() if v is not None}), args.set)
    if config.scenes < 1 or config.frames_per_scene < 1 or config.width < 8 or config.height < 8:
        raise ValueError(f"need scenes >= 1, frames per scene >= 1 and an image of at least 8x8, got {config}")
    if not 0.0 <= config.night_fraction <= 1.0:
        raise ValueError(f"--night-fraction must be in [0, 1], got {config.night_fraction}")
    return config


def run(args: argparse.Namespace) -> int:
    """Generates the benchmark unless --out already holds the same one; prints the measurements."""
    try:
        config = config_from_args(args)
    except (KeyError, ValueError) as error:
        print(f"generate: {error}", file=sys.stderr)
        return 2
    out: pathlib.Path = args.out
    if is_complete(out, config) and not args.force:
        print(f"{out} already holds this benchmark (benchmark.json matches); use --force to regenerate")
        return 0
    if out.is_dir() and any(out.iterdir()) and not (out / "benchmark.json").exists() and not args.force:
        print(f"generate: {out} is not empty and holds no benchmark.json; choose an empty folder or pass --force", file=sys.stderr)
        return 2
    summary = generate(out, config, workers=args.workers)
    print(
        f"wrote {summary.frames} frames to {out} in {summary.seconds:.1f} s "
        f"({summary.seconds / max(summary.frames, 1):.2f} s/frame at {config.width}x{config.height}, {args.workers} worker(s)); "
        f"{summary.points_per_frame:.0f} LiDAR points/frame; image coverage by LiDAR {100 * summary.coverage:.2f}% of pixels; "
        f"{100 * summary.within_50m:.0f}% of frames within 50 m; scenes per split {summary.splits}"
    )
    return 0
