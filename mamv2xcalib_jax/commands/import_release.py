"""`mamv2xcalib import-release`: the release's PyTorch checkpoints as run folders of this package.

A checkpoint (the release's ``checkpoint_r20.00_t0.00_e*.tar``, any ``torch.save`` state dict, or
an ``.npz`` of one) is read without torch and without running code from it, mapped onto the
network of ``--preset`` (default ``release``: the release's network and input preparation), and
written as a model folder that ``eval``, ``calibrate``, ``train --init-from`` and stage 2's
``train.stage1_checkpoint`` load like a trained one: ``config.json``, ``checkpoints/last/0`` and
``import.json`` (where it came from). The perturbation range is ``--max-deg``, else the
checkpoint's ``config["max_r"]``, else the ``_r<deg>`` in its file name. A folder of checkpoints
(the release's cascade: 20, 10, 5, 2, 1 deg) becomes one model folder per range under ``--out``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import re
from pathlib import Path

HELP = "import the PyTorch release's checkpoints (.tar/.pth/.npz, or a folder of them) as run folders"

CHECKPOINT_SUFFIXES = (".tar", ".pth", ".pt", ".npz")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from mamv2xcalib_jax.experiment import PRESET_NAMES

    parser.add_argument("checkpoint", type=Path, help="a release checkpoint file, or a folder of them (a cascade)")
    parser.add_argument("--stage", type=int, default=None, choices=(1, 2),
                        help="1 (the release's RAFT) or 2 (its mamraft); default: told by the keys")
    parser.add_argument("--max-deg", type=float, default=None,
                        help="the perturbation range the checkpoint was trained for (default: its config or file name)")
    parser.add_argument("--out", type=Path, required=True,
                        help="the model folder to write (e.g. runs/release/stage1_20deg); for a folder of "
                             "checkpoints, the run folder that gets one stage<S>_<deg>deg folder per checkpoint")
    parser.add_argument("--preset", default="release", choices=PRESET_NAMES,
                        help="the config the imported model runs with (default: release, the release-exact mode)")
    parser.add_argument("--set", nargs="*", default=[], metavar="FIELD=VALUE",
                        help="config overrides, e.g. data.batch_size=8 (the model sizes must fit the checkpoint)")


def _read(path: Path) -> tuple[dict, dict]:
    """(state dict, the checkpoint's other entries) of one file."""
    from mamv2xcalib_jax.release import read_checkpoint, read_state_dict

    if path.suffix == ".npz":
        return read_state_dict(path), {}
    checkpoint = read_checkpoint(path)
    return checkpoint.state_dict, checkpoint.extras


def _range_of(path: Path, extras: dict, max_deg: float | None) -> float:
    if max_deg is not None:
        return max_deg
    release_config = extras.get("config")
    if isinstance(release_config, dict) and isinstance(release_config.get("max_r"), (int, float)):
        return float(release_config["max_r"])
    match = re.search(r"_r(\d+(?:\.\d+)?)", path.name)
    if match:
        return float(match[1])
    raise ValueError(f"cannot tell the perturbation range of {path} (no config['max_r'], no _r<deg> in its name): "
                     f"give --max-deg")


def _json_ready(value):
    """The checkpoint's non-tensor entries for import.json (arrays by shape only)."""
    if isinstance(value, dict):
        return {str(k): _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if hasattr(value, "shape") and getattr(value, "ndim", 0) > 0:
        return f"array {tuple(value.shape)}"
    if hasattr(value, "item"):
        return value.item()
    return value if isinstance(value, (str, int, float, bool, type(None))) else repr(value)


def _stage_of(state_dict: dict, stage: int | None) -> int:
    return stage or (2 if any(key.endswith("vmamba.cls_token") for key in state_dict) else 1)


def import_checkpoint(path: Path, out: Path | None, stage: int | None, max_deg: float | None, preset: str,
                      overrides: list[str], run_dir: Path | None = None) -> Path:
    """Import one checkpoint file into the model folder ``out`` (or ``run_dir/stage<S>_<deg>deg``).

    Returns the folder written. Raises ``FileExistsError`` if it already holds checkpoints, and
    the reader's and the mapping's errors for a file that is unsafe or does not fit the network.
    """
    import jax

    from mamv2xcalib_jax.checkpoints import RunCheckpoints
    from mamv2xcalib_jax.config import to_dict
    from mamv2xcalib_jax.experiment import experiment_preset
    from mamv2xcalib_jax.release import load_release_checkpoint

    state_dict, extras = _read(path)
    stage = _stage_of(state_dict, stage)
    deg = _range_of(path, extras, max_deg)
    out = out if out is not None else run_dir / f"stage{stage}_{deg:g}deg"
    if (out / "checkpoints").exists():
        raise FileExistsError(f"{out / 'checkpoints'} exists: import into a new folder")
    config = experiment_preset(preset, stage, list(overrides) + [f"train.max_deg={deg}"])
    _, variables = load_release_checkpoint(state_dict, stage, config.model)
    out.mkdir(parents=True, exist_ok=True)
    (out / "config.json").write_text(json.dumps(to_dict(config), indent=2))
    state = {"step": 0, "trainable": variables["params"], "frozen": {}, "batch_stats": variables["batch_stats"]}
    record = {"phase": "imported", "train_seconds": 0.0, "last_val_error": None, "data_step": 0,
              "config": to_dict(config)}
    checkpoints = RunCheckpoints(out / "checkpoints")
    try:
        checkpoints.save(0, jax.device_get(state), record)
    finally:
        checkpoints.close()
    provenance = {"source": str(path.resolve()), "sha256": hashlib.sha256(path.read_bytes()).hexdigest(),
                  "stage": stage, "max_deg": deg, "preset": preset, "overrides": list(overrides),
                  "preparation": config.data.preparation, "tensors": len(state_dict),
                  "release_entries": _json_ready({k: v for k, v in extras.items() if k != "optimizer"})}
    (out / "import.json").write_text(json.dumps(provenance, indent=2))
    return out


def run(args: argparse.Namespace) -> int:
    from mamv2xcalib_jax.commands.common import configure_logging

    configure_logging()
    source: Path = args.checkpoint
    if source.is_dir():
        files = sorted(p for p in source.iterdir() if p.suffix in CHECKPOINT_SUFFIXES and p.is_file())
        if not files:
            raise SystemExit(f"no checkpoint ({', '.join(CHECKPOINT_SUFFIXES)}) in {source}")
        if args.max_deg is not None and len(files) > 1:
            raise SystemExit("--max-deg names one range: with a folder of checkpoints each file's own range is used")
        # Two checkpoints of one range meet at the same folder: the second is refused (FileExistsError).
        jobs = [dict(path=path, out=None, run_dir=args.out) for path in files]
    else:
        jobs = [dict(path=source, out=args.out)]
    for job in jobs:
        written = import_checkpoint(stage=args.stage, max_deg=args.max_deg, preset=args.preset, overrides=args.set,
                                    **job)
        provenance = json.loads((written / "import.json").read_text())
        print(f"imported {job['path']} as stage {provenance['stage']} +-{provenance['max_deg']:g} deg "
              f"({provenance['preparation']} input preparation) into {written}")
    return 0
