"""Where a run's data comes from: a folder the user names, or the embedded synthetic benchmark,
generated once into a cache folder and reused while its ``benchmark.json`` matches."""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

from mamv2xcalib_jax.readers import DataError, FrameRecord, load_frames
from mamv2xcalib_jax.synthetic.config import DEFAULT_BENCHMARK, BenchmarkConfig, benchmark_preset
from mamv2xcalib_jax.synthetic.writer import GENERATOR_VERSION, comparable_record, config_record, generate, is_complete

# DEFAULT_BENCHMARK (synthetic.config) is what `make train-stage1` trains on; `--benchmark NAME`
# picks a named one.
_NAMED_FIELDS = ("seed", "scenes", "frames_per_scene", "width", "height")


def _unnamed_settings(config: BenchmarkConfig) -> dict:
    record = comparable_record(config_record(config))["config"]
    return {k: v for k, v in record.items() if k not in _NAMED_FIELDS}


def default_benchmark_dir(cache_dir: Path, config: BenchmarkConfig = DEFAULT_BENCHMARK) -> Path:
    """The cache folder of a generated benchmark: named by version, seed, counts and size, plus a
    digest of every other setting where they differ from v1's (so v1's folder keeps its name);
    domain fields at their defaults do not enter the digest (``comparable_record``)."""
    name = f"synthetic_v{GENERATOR_VERSION}_seed{config.seed}_{config.scenes}x{config.frames_per_scene}_{config.width}x{config.height}"
    settings = _unnamed_settings(config)
    if settings != _unnamed_settings(benchmark_preset("v1")):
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


# Written beside each model by training; read by evaluation to tell whether it tests on drives
# the model trained on.
TRAINING_DATA_FILE = "training_data.json"


def _benchmark_record(root: Path) -> dict | None:
    path = Path(root) / "benchmark.json"
    return json.loads(path.read_text()) if path.exists() else None


def training_data_record(root: Path, train_frames: list[FrameRecord]) -> dict:
    """What a model trains on: the data folder (resolved), its synthetic ``benchmark.json`` (None
    for a real dataset) and the drives (sequence ids) of its training frames, sorted."""
    return {"data_root": str(Path(root).resolve()), "benchmark": _benchmark_record(root),
            "train_drives": sorted({frame.sequence_id for frame in train_frames})}


def drives_seen_in_training(record: dict, root: Path, frames: list[FrameRecord]) -> list[str] | None:
    """The drives (sequence ids, sorted) of ``frames``, read from ``root``, that the model whose
    ``training_data_record`` is ``record`` trained on; None where that cannot be told (two
    different real datasets).

    Synthetic benchmarks of one generator seed share their drives: drive i has the same roads,
    buildings, traffic and lane whatever the counts or the image size, and domain randomisation
    keeps them (it changes the sensors, the light and the materials), so a 320-drive benchmark
    holds the 80-drive one's test drives in its training split. Within one folder, drives are
    shared by id."""
    evaluated = {frame.sequence_id for frame in frames}
    trained = set(record["train_drives"])
    benchmark, trained_benchmark = _benchmark_record(root), record["benchmark"]
    if benchmark is not None and trained_benchmark is not None:
        same_world = (benchmark["generator"], benchmark["seed"]) == (trained_benchmark["generator"], trained_benchmark["seed"])
        return sorted(evaluated & trained) if same_world else []
    if str(Path(root).resolve()) == record["data_root"]:
        return sorted(evaluated & trained)
    return None
