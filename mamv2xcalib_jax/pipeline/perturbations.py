"""Rotation perturbations: seeded draws for training and versioned files for val/test.

Convention (architecture.md, Inputs): angles (rx, ry, rz) in degrees, each uniform in
[-max_deg, max_deg]; R_error = euler_xyz_to_matrix(angles) = Rz Ry Rx is applied to camera-frame
points, p_perturbed = R_error p; the network's target is the correction R_error^T as a quaternion
(w, x, y, z), w >= 0.
"""

from __future__ import annotations

import functools
import itertools
import json
import os
import pathlib
import zlib
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.pipeline.config import check_range_fractions
from mamv2xcalib_jax.pipeline.samples import on_host
from mamv2xcalib_jax.readers.records import data_error
from mamv2xcalib_jax.geometry import (
    euler_xyz_to_matrix,
    matrix_to_quaternion,
    rotation_angle,
    sample_rotation_perturbation,
)

PERTURBATION_FORMAT_VERSION = 1
_TRAIN_STREAM, _EVAL_STREAM, _RANGE_STREAM = 0, 1, 2


def _draw_degrees(seed: int, stream: int, substream: int, count: int, max_deg: float) -> np.ndarray:
    with on_host():
        key = jax.random.fold_in(jax.random.fold_in(jax.random.PRNGKey(seed), stream), substream)
        radians = np.asarray(sample_rotation_perturbation(key, max_deg, (count,)), np.float64)
    return np.clip(np.rad2deg(radians), -max_deg, max_deg)  # float32 rounding may step past the bound


@functools.lru_cache(maxsize=4)
def training_angles(seed: int, epoch: int, count: int, max_deg: float,
                    range_fractions: tuple[float, ...] = (1.0,)) -> np.ndarray:
    """Perturbations of one training epoch: row i is sample i's, a function of (seed, epoch, i).

    Each row's bound is ``max_deg`` times one of ``range_fractions``, chosen uniformly per row (one
    fraction, the default: every row uniform in +-max_deg; (1.0, 0.5, 0.25): a third of the rows in each
    of +-20, +-10 and +-5 deg for max_deg 20).

    Returns: [count, 3] float64 Euler angles (rx, ry, rz) in degrees (read-only, cached).
    """
    check_range_fractions(range_fractions)
    angles = _draw_degrees(seed, _TRAIN_STREAM, epoch, count, max_deg)
    choice = np.random.default_rng([seed, _RANGE_STREAM, epoch]).integers(len(range_fractions), size=count)
    angles = angles * np.asarray(range_fractions, np.float64)[choice, None]
    angles.setflags(write=False)
    return angles


@functools.lru_cache(maxsize=16)
def largest_rotation_deg(max_deg: float) -> float:
    """Largest rotation angle (degrees) of a perturbation with every Euler angle within +-max_deg.

    Taken over the 8 corners of the angle cube (e.g. 36.4 deg for 20 deg): the widest view margin
    a perturbation needs.
    """
    corners = np.array(list(itertools.product((-1.0, 1.0), repeat=3)), np.float32) * max_deg
    with on_host():
        return float(np.degrees(np.max(rotation_angle(euler_xyz_to_matrix(np.deg2rad(corners))))))


def perturbation_file_path(directory: str | pathlib.Path, split: str, max_deg: float, seed: int,
                           sample_kind: str = "") -> pathlib.Path:
    """DIR/<split>[_<sample_kind>]_<max_deg>deg_seed<seed>.json, e.g. perturbations/val_20deg_seed0.json
    for single frames and perturbations/val_T5_consecutive_20deg_seed0.json for sequences."""
    kind = f"_{sample_kind}" if sample_kind else ""
    return pathlib.Path(directory) / f"{split}{kind}_{max_deg:g}deg_seed{seed}.json"


def write_perturbation_file(
    path: str | pathlib.Path, split: str, max_deg: float, seed: int, sample_ids: Sequence[str], angles_deg: np.ndarray
) -> None:
    """Writes a perturbation file (atomically: a temporary file renamed into place).

    Format: {"format_version", "split", "max_deg", "seed", "convention", "samples": [{"id", "angles_deg"}]}.
    Args: angles_deg: [N, 3] (rx, ry, rz) in degrees, one row per sample id.
    """
    angles_deg = np.asarray(angles_deg, np.float64)
    if angles_deg.shape != (len(sample_ids), 3):
        raise ValueError(f"angles_deg must be [{len(sample_ids)}, 3], got {angles_deg.shape}")
    content = {
        "format_version": PERTURBATION_FORMAT_VERSION,
        "split": split,
        "max_deg": float(max_deg),
        "seed": int(seed),
        "convention": "Euler XYZ in degrees, R = Rz Ry Rx, applied to camera-frame points; target = R^T",
        "samples": [{"id": i, "angles_deg": [float(a) for a in row]} for i, row in zip(sample_ids, angles_deg)],
    }
    path = pathlib.Path(path)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        temporary.write_text(json.dumps(content, indent=1))
        os.replace(temporary, path)
    except OSError as exc:
        raise data_error(f"cannot write perturbation file ({exc}); pass a writable perturbation_dir", path) from exc


def read_perturbation_file(
    path: str | pathlib.Path, split: str, max_deg: float, seed: int, sample_ids: Sequence[str]
) -> np.ndarray:
    """Reads a perturbation file and checks it belongs to this split, range, seed and sample set.

    Returns: [len(sample_ids), 3] float64 degrees, in the order of sample_ids.
    Raises: DataError naming the file if it is unreadable, of another format version, split,
      max_deg or seed, or if its sample ids differ from sample_ids (listing some of the difference).
    """
    path = pathlib.Path(path)
    try:
        content = json.loads(path.read_text())
        stored = {entry["id"]: entry["angles_deg"] for entry in content["samples"]}
        header = {name: content[name] for name in ("format_version", "split", "max_deg", "seed")}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise data_error(f"cannot read perturbation file: {type(exc).__name__}: {exc}", path) from exc
    expected = {"format_version": PERTURBATION_FORMAT_VERSION, "split": split, "max_deg": float(max_deg), "seed": int(seed)}
    for name, value in expected.items():
        if header[name] != value:
            raise data_error(f"perturbation file has {name}={header[name]!r}, expected {value!r}", path)
    missing = [i for i in sample_ids if i not in stored]
    extra = sorted(set(stored) - set(sample_ids))
    if missing or extra:
        raise data_error(
            f"perturbation file does not match the {split} split: {len(missing)} of its {len(sample_ids)} samples "
            f"missing (e.g. {missing[:3]}), {len(extra)} unknown ids (e.g. {extra[:3]}); the split changed, "
            "so delete the file to draw new perturbations (results are then not comparable with older runs)",
            path,
        )
    angles = np.array([stored[i] for i in sample_ids], np.float64).reshape(len(sample_ids), 3)
    if not np.all(np.isfinite(angles)) or np.any(np.abs(angles) > max_deg):
        raise data_error(f"perturbation file has angles that are not finite or exceed {max_deg} deg", path)
    return angles


def eval_angles(
    sample_ids: Sequence[str], split: str, max_deg: float, seed: int, directory: str | pathlib.Path | None = None,
    sample_kind: str = "",
) -> np.ndarray:
    """The fixed perturbations of a val/test split.

    Drawn from (seed, split); with a directory they are written to
    perturbation_file_path(directory, ...) on first use and read back (and validated) afterwards,
    so that every run evaluates the same perturbations. Without one they are drawn and not stored.
    ``sample_kind`` names the kind of sample (e.g. "T5_consecutive" for sequences), so single
    frames and sequences of one split keep separate files.

    Returns: [len(sample_ids), 3] float64 degrees.
    """
    path = None if directory is None else perturbation_file_path(directory, split, max_deg, seed, sample_kind)
    if path is not None and path.exists():
        return read_perturbation_file(path, split, max_deg, seed, sample_ids)
    angles = _draw_degrees(seed, _EVAL_STREAM, zlib.crc32(split.encode()) & 0x7FFFFFFF, len(sample_ids), max_deg)
    if path is not None:
        write_perturbation_file(path, split, max_deg, seed, sample_ids, angles)
        angles = read_perturbation_file(path, split, max_deg, seed, sample_ids)
    return angles


@jax.jit
def rotation_and_target(angles_deg: jax.Array) -> tuple[jax.Array, jax.Array]:
    """R_error and the correction target of Euler angles.

    Args: angles_deg: [..., 3] (rx, ry, rz) degrees.
    Returns: (R_error [..., 3, 3], target [..., 4] = quaternion of R_error^T, (w, x, y, z), w >= 0).
    """
    R = euler_xyz_to_matrix(jnp.deg2rad(angles_deg))
    return R, matrix_to_quaternion(jnp.swapaxes(R, -1, -2))
