"""`mamv2xcalib generate`: writes the synthetic V2X benchmark (V2X-Seq layout)."""

from __future__ import annotations

import argparse
import pathlib
import sys

from mamv2xcalib_jax.config import override
from mamv2xcalib_jax.synthetic.writer import BenchmarkConfig, generate, is_complete

HELP = "generate the synthetic V2X benchmark (roadside camera + vehicle LiDAR) in the V2X-Seq layout"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Adds the generate options."""
    default = BenchmarkConfig()
    parser.add_argument("--out", required=True, type=pathlib.Path, help="output folder (the dataset root)")
    parser.add_argument("--scenes", type=int, default=default.scenes, help="intersections, one drive each")
    parser.add_argument("--frames-per-scene", type=int, default=default.frames_per_scene, help="10 Hz frames per drive")
    parser.add_argument("--seed", type=int, default=default.seed)
    parser.add_argument("--width", type=int, default=default.width, help="image width (K scaled from 1920)")
    parser.add_argument("--height", type=int, default=default.height, help="image height (K scaled from 1080)")
    parser.add_argument("--night-fraction", type=float, default=default.night_fraction, help="share of night scenes")
    parser.add_argument("--save-depth", action="store_true", help="also write the renderer's depth buffers (synthetic/depth/<id>.npy)")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE", help="config overrides, e.g. lidar.beams=32")
    parser.add_argument("--force", action="store_true", help="regenerate even if --out already holds this benchmark")


def config_from_args(args: argparse.Namespace) -> BenchmarkConfig:
    """The BenchmarkConfig the arguments ask for."""
    config = BenchmarkConfig(
        scenes=args.scenes, frames_per_scene=args.frames_per_scene, seed=args.seed, width=args.width,
        height=args.height, night_fraction=args.night_fraction, save_depth=args.save_depth,
    )
    config = override(config, args.set)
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
    summary = generate(out, config)
    print(
        f"wrote {summary.frames} frames to {out} in {summary.seconds:.1f} s "
        f"({summary.seconds / max(summary.frames, 1):.2f} s/frame at {config.width}x{config.height}); "
        f"{summary.points_per_frame:.0f} LiDAR points/frame; image coverage by LiDAR {100 * summary.coverage:.2f}% of pixels; "
        f"{100 * summary.within_50m:.0f}% of frames within 50 m; scenes per split {summary.splits}"
    )
    return 0
