"""Shared fixtures: one tiny generated V2X benchmark and a tiny experiment config."""

from __future__ import annotations

import os
import signal

# XLA:CPU spends much of a tiny network's compile in LLVM's optimisation passes (a tiny stage-2 train
# step: 37 s at the default level, 18 s at 0), and the suite compiles dozens of such programs while
# running each for a few steps. Set before JAX starts its backend; subprocesses inherit it.
os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} --xla_backend_optimization_level=0".strip()

import jax  # noqa: E402
import pytest  # noqa: E402

from mamv2xcalib_jax.synthetic.config import BenchmarkConfig  # noqa: E402
from mamv2xcalib_jax.synthetic.lidar import LidarConfig
from mamv2xcalib_jax.synthetic.writer import generate

# 3 scenes (train / val / test) x 6 frames, 96x160 images, a sparse 16-beam LiDAR.
TINY_BENCHMARK = BenchmarkConfig(scenes=3, frames_per_scene=6, seed=0, width=160, height=96,
                                 lidar=LidarConfig(beams=16, azimuth_steps=360))

# A network small enough to compile in seconds; 32x64 input, 4x8 features.
TINY_MODEL = [
    "model.height=32", "model.width=64", "model.iters_stage1=2", "model.iters_stage2=2", "model.frames=2",
    "model.encoder_widths=8,8,12,16", "model.feature_dim=8", "model.hidden_dim=8", "model.context_dim=8",
    "model.corr_levels=2", "model.corr_radius=2", "model.motion_dims=8,8,8,8,8", "model.flow_head_dim=8",
    "model.stage1_head_dims=8,8", "model.temporal_head_dims=16,8,8", "model.patch_size=4", "model.embed_dim=16",
    "model.mamba.depth=2", "model.mamba.d_state=4", "model.mamba.dt_rank=2", "model.gru_unroll=true",
    "data.max_points=1024", "data.batch_size=2", "data.workers=2", "data.train_max_distance=none",
]


@pytest.fixture(scope="session", autouse=True)
def compilation_cache(tmp_path_factory):
    """A persistent XLA cache for the session: the same train step built again (a resumed run,
    another Trainer) is compiled once."""
    jax.config.update("jax_compilation_cache_dir", str(tmp_path_factory.mktemp("xla_cache")))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    yield


@pytest.fixture(scope="session")
def tiny_benchmark(tmp_path_factory):
    """The root of a tiny benchmark in the V2X-Seq layout (generated once per test session)."""
    root = tmp_path_factory.mktemp("tiny_benchmark")
    generate(root, TINY_BENCHMARK, progress=False)
    return root


def terminate_after_steps(monkeypatch, steps: int) -> None:
    """Make the next Trainer send this process SIGTERM right after ``steps`` train steps (a kill in
    the middle of a run; the Trainer checkpoints and stops)."""
    from mamv2xcalib_jax.training import loop

    original = loop.make_train_step

    def make_with_kill(*args, **kwargs):
        step_fn = original(*args, **kwargs)
        calls = {"n": 0}

        def step(state, batch, learning_rate):
            result = step_fn(state, batch, learning_rate)
            calls["n"] += 1
            if calls["n"] == steps:
                monkeypatch.setattr(loop, "make_train_step", original)
                os.kill(os.getpid(), signal.SIGTERM)
            return result

        return step

    monkeypatch.setattr(loop, "make_train_step", make_with_kill)
