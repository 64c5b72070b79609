"""Test-time GRU iterations: a stage-1 model run with K iterations instead of those it trained with.

Restores the model's best checkpoint, replaces ``iters_stage1`` in its config (the weights are shared
by every iteration, so any K runs) and evaluates each K on a split with the eval's stored
perturbations (+-20 deg, the cpu preset's eval seed), one view. Prints mean / median / p95 of the
total error per K. Round 23: RESULTS.md.

Run (from the project root): ``.venv/bin/python experiments/measurements/round23/test_time_iterations.py
RUN/stage1_20deg data_cache/BENCHMARK test 4 6 8 12``.
"""

from __future__ import annotations

import dataclasses
import pathlib
import sys

from mamv2xcalib_jax.datasets import load_split_frames
from mamv2xcalib_jax.devices import data_mesh
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.inference import restore_stage, run_cascade
from mamv2xcalib_jax.metrics import summarize
from mamv2xcalib_jax.models.network import build_model
from mamv2xcalib_jax.pipeline.loader import BatchLoader


def main() -> None:
    run, root, split = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), sys.argv[3]
    base = experiment_preset("cpu", 1, [])
    stage = restore_stage(run, base)
    frames = load_split_frames(root, split)
    mesh = data_mesh()
    for iterations in (int(k) for k in sys.argv[4:]):
        model = dataclasses.replace(stage.config.model, iters_stage1=iterations)
        variant = dataclasses.replace(stage, label=f"{iterations} iterations", model=build_model(model, 1),
                                      config=dataclasses.replace(stage.config, model=model))
        loader = BatchLoader(frames, variant.config.data, split, base.train.seed, 20.0,
                             perturbation_dir=root / "perturbations", pad_to_multiple=mesh.devices.size, one_pass=True)
        try:
            result = run_cascade([variant], loader, mesh, total=len(loader))
        finally:
            loader.close()
        total = summarize(result.errors[variant.label])["total"]
        print(f"{iterations} iterations: mean {total['mean']:.3f} median {total['median']:.3f} p95 {total['p95']:.3f}",
              flush=True)


if __name__ == "__main__":
    main()
