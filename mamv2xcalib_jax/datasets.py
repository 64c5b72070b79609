"""Where a run's data comes from: a folder the user names, or the embedded synthetic benchmark,
generated once into a cache folder and reused while its ``benchmark.json`` matches."""

from __future__ import annotations

from pathlib import Path

from mamv2xcalib_jax.readers import DataError, FrameRecord, load_frames
from mamv2xcalib_jax.synthetic.writer import GENERATOR_VERSION, BenchmarkConfig, generate, is_complete

# The default benchmark of `make train-stage1`: many short drives through different intersections
# (scene diversity is what the models generalise from; 8 frames still make consecutive sequences),
# rendered at 480x272 (the cpu network sees 64x128 anyway), so that it generates in a few minutes.
DEFAULT_BENCHMARK = BenchmarkConfig(scenes=80, frames_per_scene=8, seed=0, width=480, height=272)


def default_benchmark_dir(cache_dir: Path, config: BenchmarkConfig = DEFAULT_BENCHMARK) -> Path:
    return Path(cache_dir) / (f"synthetic_v{GENERATOR_VERSION}_seed{config.seed}_{config.scenes}x"
                              f"{config.frames_per_scene}_{config.width}x{config.height}")


def resolve_data_root(data: Path | None, cache_dir: Path, progress: bool = True,
                      benchmark: BenchmarkConfig = DEFAULT_BENCHMARK) -> Path:
    """``data`` if given (it must exist), else the cached default benchmark, generated if missing."""
    if data is not None:
        if not Path(data).exists():
            raise FileNotFoundError(f"data folder {data} does not exist")
        return Path(data)
    root = default_benchmark_dir(cache_dir, benchmark)
    if not is_complete(root, benchmark):
        print(f"generating the synthetic V2X benchmark into {root} (once; it is cached)")
        summary = generate(root, benchmark, progress=progress)
        print(f"generated {summary.frames} frames in {summary.seconds:.0f} s "
              f"({summary.points_per_frame:.0f} points per frame, splits {summary.splits})")
    return root


def load_split_frames(root: Path, split: str) -> list[FrameRecord]:
    """The records of one split of ``root``; a missing, unreadable or empty split is an error
    naming the folder (train with ``--no-validation`` to go without a val split).

    The distance filter is the loader's, which counts what it removes."""
    try:
        frames = load_frames(root, split)
    except (DataError, OSError, ValueError, KeyError) as error:
        raise type(error)(f"cannot read the {split} split of {root}: {error}") from error
    if not frames:
        raise ValueError(f"the {split} split of {root} is empty")
    return frames
