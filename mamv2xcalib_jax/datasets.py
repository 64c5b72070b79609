"""Where a run's data comes from: a folder the user names, or the embedded synthetic benchmark,
generated once into a cache folder and reused while its ``benchmark.json`` matches."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from mamv2xcalib_jax.readers import DataError, FrameRecord, load_frames
from mamv2xcalib_jax.synthetic.config import BenchmarkConfig, benchmark_preset
from mamv2xcalib_jax.synthetic.writer import GENERATOR_VERSION, config_record, generate, is_complete

# The default benchmark of `make train-stage1` (see synthetic.config); `--benchmark NAME` picks
# another named one.
DEFAULT_BENCHMARK = benchmark_preset("v1")
_NAMED_FIELDS = ("seed", "scenes", "frames_per_scene", "width", "height")


def _unnamed_settings(config: BenchmarkConfig) -> dict:
    record = config_record(config)["config"]
    return {k: v for k, v in record.items() if k not in _NAMED_FIELDS}


def default_benchmark_dir(cache_dir: Path, config: BenchmarkConfig = DEFAULT_BENCHMARK) -> Path:
    """The cache folder of a generated benchmark: named by version, seed, counts and size, plus a
    digest of every other setting where they differ from v1's (so v1's folder keeps its name)."""
    name = f"synthetic_v{GENERATOR_VERSION}_seed{config.seed}_{config.scenes}x{config.frames_per_scene}_{config.width}x{config.height}"
    settings = _unnamed_settings(config)
    if settings != _unnamed_settings(DEFAULT_BENCHMARK):
        name += "_" + hashlib.sha256(json.dumps(settings, sort_keys=True).encode()).hexdigest()[:10]
    return Path(cache_dir) / name


def resolve_data_root(data: Path | None, cache_dir: Path, progress: bool = True,
                      benchmark: BenchmarkConfig = DEFAULT_BENCHMARK, workers: int | None = None) -> Path:
    """``data`` if given (it must exist), else the cached synthetic ``benchmark``, generated if
    missing (in ``workers`` processes; default: one per CPU core)."""
    if data is not None:
        if not Path(data).exists():
            raise FileNotFoundError(f"data folder {data} does not exist")
        return Path(data)
    root = default_benchmark_dir(cache_dir, benchmark)
    if not is_complete(root, benchmark):
        print(f"generating the synthetic V2X benchmark into {root} (once; it is cached)")
        summary = generate(root, benchmark, progress=progress, workers=workers or os.cpu_count() or 1)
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
