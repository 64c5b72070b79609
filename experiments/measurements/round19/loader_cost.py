"""What the training loader costs per batch of the cpu preset (issue 14: is the input pipeline a limit?).

Prepares every training frame of the default benchmark once (the cpu preset caches them), then times
200 batches (decode-free: assembly, perturbation, mirror) and profiles 100 more.
Usage: .venv/bin/python experiments/measurements/round19/loader_cost.py
"""

import cProfile
import pstats
import time

from mamv2xcalib_jax.datasets import DEFAULT_BENCHMARK, default_benchmark_dir
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.pipeline.loader import BatchLoader
from mamv2xcalib_jax.readers import load_frames

config = experiment_preset("cpu", 1, [])
root = default_benchmark_dir("data_cache", DEFAULT_BENCHMARK)
print(f"batch {config.data.batch_size}, workers {config.data.workers}, cache_frames {config.data.cache_frames}, "
      f"mirror {config.data.augment_mirror}")
loader = BatchLoader(load_frames(root, "train"), config.data, "train", seed=0, max_deg=20.0)
start = time.perf_counter()
for index in range(len(loader.frames)):
    loader._frame(index)
print(f"prepare {len(loader.frames)} frames: {time.perf_counter() - start:.1f} s")
cpu, wall = time.process_time(), time.perf_counter()
for step in range(200):
    loader.batch(step)
print(f"assemble: {(time.perf_counter() - wall) / 200 * 1e3:.1f} ms wall, "
      f"{(time.process_time() - cpu) / 200 * 1e3:.1f} ms cpu per batch (first 200, eager JAX ops warming up)")
profile = cProfile.Profile()
profile.enable()
wall = time.perf_counter()
for step in range(200, 300):
    loader.batch(step)
profile.disable()
print(f"warm: {(time.perf_counter() - wall) / 100 * 1e3:.1f} ms wall per batch (profiled)")
pstats.Stats(profile).sort_stats("cumtime").print_stats(8)
