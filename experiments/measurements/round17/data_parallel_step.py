"""Issue 14: the cpu preset train step (batch 8, 64x128) with its batch sharded over all local devices, as
training shards it. Run with and without XLA_FLAGS=--xla_force_host_platform_device_count=2 on the 2 cores:
.venv/bin/python experiments/measurements/round17/data_parallel_step.py [steps] (v1 benchmark in data_cache)."""
import statistics, sys, time
from pathlib import Path
import jax
from mamv2xcalib_jax.datasets import load_split_frames
from mamv2xcalib_jax.devices import data_mesh, replicate, shard_batch
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.models.network import build_model, init_variables
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.training.optimizer import make_optimizer
from mamv2xcalib_jax.training.state import create_train_state
from mamv2xcalib_jax.training.step import make_train_step
config = experiment_preset("cpu", 1, [])
frames = load_split_frames(Path("data_cache/synthetic_v1_seed0_80x8_480x272"), "train")
loader = BatchLoader(frames, config.data, "train", config.train.seed, config.train.max_deg)
steps = int(sys.argv[1]) if len(sys.argv) > 1 else 30
host = [loader.batch(s) for s in range(steps + 3)]
loader.close()
mesh = data_mesh()
batches = [shard_batch(b, mesh) for b in host]
model = build_model(config.model, 1)
optimizer = make_optimizer(config.train)
state = replicate(create_train_state(init_variables(config.model, 1, jax.random.key(0)), optimizer, jax.random.key(1)), mesh)
step_fn = make_train_step(model, config, optimizer)
t = time.perf_counter(); state, m = step_fn(state, batches[0], config.train.learning_rate); jax.block_until_ready(state); print("first step %.1f s" % (time.perf_counter() - t))
for b in batches[1:3]:
    state, m = step_fn(state, b, config.train.learning_rate)
jax.block_until_ready(state)
times = []
for b in batches[3:]:
    t = time.perf_counter(); state, m = step_fn(state, b, config.train.learning_rate); jax.block_until_ready(state); times.append(time.perf_counter() - t)
print(f"{jax.device_count()} device(s): median {statistics.median(times)*1e3:.1f} ms, mean {statistics.mean(times)*1e3:.1f} ms, loss {float(m['loss']):.4f}")
