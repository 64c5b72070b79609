"""Data parallelism over local devices with ``jax.sharding``: a 1-D mesh with a "data" axis,
batches sharded along their first dimension, parameters replicated.

The same code runs on one device or N; test N CPU devices with
``XLA_FLAGS=--xla_force_host_platform_device_count=4``. For several hosts call
``initialize_distributed()`` first (it reads JAX's standard coordinator environment variables).
"""

from __future__ import annotations

import os
from typing import Any

import jax
import numpy as np
from jax.experimental import multihost_utils
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def initialize_distributed() -> None:
    """``jax.distributed.initialize()`` when a multi-host run is configured by the environment
    (JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID, or a cluster JAX auto-detects)."""
    if os.environ.get("JAX_COORDINATOR_ADDRESS") or os.environ.get("SLURM_NTASKS", "1") != "1":
        jax.distributed.initialize()


def data_mesh(devices: list | None = None) -> Mesh:
    """A mesh with one axis, "data", over ``devices`` (default: all devices)."""
    return Mesh(np.asarray(jax.devices() if devices is None else devices), ("data",))


def replicate(tree: Any, mesh: Mesh) -> Any:
    """Put a pytree on every device of ``mesh`` (parameters, optimiser state)."""
    return jax.device_put(tree, NamedSharding(mesh, PartitionSpec()))


def shard_batch(batch: dict[str, np.ndarray], mesh: Mesh) -> dict[str, jax.Array]:
    """Split each array of a host batch along its first axis over the "data" axis.

    With several processes the host batch is this process's share of the rows and the result the
    global batch, the shares stacked in process order. The host batch size must be a multiple of
    this process's device count (the loaders pad to one).
    """
    devices = len(mesh.local_devices)
    sharding = NamedSharding(mesh, PartitionSpec("data"))
    out = {}
    for name, array in batch.items():
        if array.shape[0] % devices:
            raise ValueError(f"batch[{name!r}] has {array.shape[0]} samples, not a multiple of {devices} local devices")
        if jax.process_count() > 1:
            out[name] = jax.make_array_from_process_local_data(sharding, array)
        else:
            out[name] = jax.device_put(array, sharding)
    return out


def to_host(array: jax.Array | np.ndarray) -> np.ndarray:
    """The whole value of a (possibly multi-process, sharded) array as NumPy, on every process."""
    if jax.process_count() == 1 or isinstance(array, np.ndarray) or array.is_fully_addressable:
        return np.asarray(array)
    return np.asarray(multihost_utils.process_allgather(array, tiled=True))
