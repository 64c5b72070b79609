"""Evaluation on several hosts, for real: two processes on this machine joined by
``jax.distributed`` (CPU collectives over gloo, a localhost coordinator), one CPU device each,
give the metrics of a one-process evaluation, each sample counted once."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import TINY_MODEL
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import load_frames

WORKER = """
import json, sys
from typing import NamedTuple
import jax
root, tests_dir, process_id, processes, port = sys.argv[1], sys.argv[2], *map(int, sys.argv[3:6])
if processes > 1:
    jax.config.update("jax_cpu_collectives_implementation", "gloo")
    jax.distributed.initialize(f"localhost:{port}", num_processes=processes, process_id=process_id)
import flax.linen as nn
import jax.numpy as jnp
sys.path.insert(0, tests_dir)
from conftest import TINY_MODEL
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.inference import CascadeStage, run_cascade
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import load_frames


class Output(NamedTuple):
    quaternion: jax.Array


class StandIn(nn.Module):
    # A network that compiles in a second: a rotation from the image and depth statistics, so
    # that every sample gets its own estimate and each cascade stage depends on the one before.
    @nn.compact
    def __call__(self, image, depth, train=False, intrinsics=None):
        stats = jnp.concatenate([image.mean((1, 2)), depth.mean((1, 2)), depth.max((1, 2))], -1)
        dense = nn.Dense(4, kernel_init=nn.initializers.normal(2.0),
                         bias_init=lambda *_: jnp.array([4.0, 0.0, 0.0, 0.0]))
        return Output(dense(20.0 * stats))


assert jax.process_count() == processes and len(jax.local_devices()) == 1, (jax.process_count(), jax.devices())
config = experiment_preset("cpu", 1, TINY_MODEL + ["data.batch_size=4"])
frames = load_frames(root, "test")
model = StandIn()
variables = model.init(jax.random.key(0), *(jnp.zeros((1, 32, 64, c)) for c in (3, 1)))
stages = [CascadeStage(label, model, variables, config) for label in ("first", "second")]
mesh = data_mesh()
with BatchLoader(frames, config.data, "test", 0, 20.0, pad_to_multiple=mesh.devices.size) as loader:
    result = run_cascade(stages, loader, mesh)
    batches, local_rows = len(loader), loader.local_batch_size
print("RESULT" + json.dumps({
    "ids": result.sample_ids.tolist(), "frames": len(frames), "batches": batches, "local_rows": local_rows,
    "corrections": result.corrections.tolist(),
    "errors": {k: {m: v.tolist() for m, v in e.items()} for k, e in result.errors.items()}}))
"""


@pytest.mark.parametrize("split", ["train", "test"])
def test_the_processes_shares_stack_to_the_global_batch(tiny_benchmark, split):
    config = experiment_preset("cpu", 1, TINY_MODEL + ["data.batch_size=4"]).data
    frames = load_frames(tiny_benchmark, split)
    loaders = [BatchLoader(frames, config, split, 0, 5.0, process_index=i, process_count=count)
               for count in (1, 2) for i in range(count)]
    whole, first, second = loaders
    assert (whole.local_batch_size, first.local_batch_size, second.local_batch_size) == (4, 2, 2)
    steps = range(2) if split == "train" else range(len(whole))
    assert split == "train" or len(first) == len(second) == len(whole) >= 2
    for step in steps:
        expected = whole.batch(step)
        for name, array in expected.items():
            np.testing.assert_array_equal(np.concatenate([first.batch(step)[name], second.batch(step)[name]]), array)
    with pytest.raises(ValueError, match="divides among the processes"):
        BatchLoader(frames, config, split, 0, 5.0, process_index=0, process_count=3)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


def test_two_process_eval_equals_one_process_eval_and_counts_each_sample_once(tiny_benchmark, tmp_path):
    env = dict(os.environ, XLA_FLAGS=" ".join(  # one CPU device per process
        flag for flag in os.environ.get("XLA_FLAGS", "").split() if "device_count" not in flag))
    env["JAX_PLATFORMS"] = "cpu"
    port = _free_port()
    tests_dir = str(Path(__file__).parent)
    runs = [(0, 2), (1, 2), (0, 1)]  # (rank, processes): the pair, and the one-process reference
    logs = [(tmp_path / f"{i}.out", tmp_path / f"{i}.err") for i in range(len(runs))]
    workers = []
    try:
        for (rank, processes), (out, err) in zip(runs, logs):
            with open(out, "w") as stdout, open(err, "w") as stderr:  # files: a full pipe cannot stall a collective
                workers.append(subprocess.Popen(
                    [sys.executable, "-c", WORKER, str(tiny_benchmark), tests_dir, str(rank), str(processes), str(port)],
                    env=env, stdout=stdout, stderr=stderr))
        for worker, (_, err) in zip(workers, logs):
            worker.wait(timeout=300)
            assert worker.returncode == 0, err.read_text()[-3000:]
    finally:
        for worker in workers:
            if worker.poll() is None:
                worker.kill()
                worker.wait()
    outputs = [json.loads(out.read_text().split("RESULT", 1)[1]) for out, _ in logs]
    first, second, single = outputs
    # The stand-in's estimates differ from sample to sample, and each stage changes them.
    assert len(set(np.round(single["errors"]["first"]["total"], 4))) == single["frames"]
    assert not np.allclose(single["errors"]["first"]["total"], single["errors"]["second"]["total"])
    assert first["local_rows"] == second["local_rows"] == 2 and single["local_rows"] == 4
    # Two batches of 4, the last padded: its 2 real samples on process 0, its padding on process 1.
    assert first["batches"] == single["batches"] == 2 and single["frames"] == 6
    # Both processes hold the results of all samples, in the one-process order, each sample once.
    assert sorted(single["ids"]) == list(range(single["frames"]))
    for run in (first, second):
        assert run["ids"] == single["ids"]
        np.testing.assert_allclose(run["corrections"], single["corrections"], rtol=1e-5, atol=1e-5)
        for label, errors in single["errors"].items():
            for name, values in errors.items():
                np.testing.assert_allclose(run["errors"][label][name], values, rtol=1e-5, atol=1e-4)
