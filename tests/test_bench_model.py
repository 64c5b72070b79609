"""experiments/bench_model.py (`make bench`): every case it times compiles, runs and gives finite values, with the
cpu preset's rotation head (the solver heads need the camera matrix, which the script once did not pass)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from conftest import TINY_MODEL
from experiments.bench_model import cases, measure
from mamv2xcalib_jax.experiment import experiment_preset


@pytest.mark.parametrize("stage, expected", [
    (1, ["stage-1 forward", "stage-1 train step"]),
    (2, ["stage-2 forward", "stage-2 train step (frozen phase)", "stage-2 train step (all parameters)"]),
])
def test_every_bench_case_runs_with_the_cpu_preset_head(stage, expected):
    config = experiment_preset("cpu", stage, [field for field in TINY_MODEL if field.startswith("model.")]).model
    assert config.rotation_head == "regress+solver"
    names = []
    for name, fn, args in cases(config, stage):
        timing = measure(fn, args, repeats=1)
        assert timing["median_s"] > 0 and timing["gflops"] > 0
        values = [np.asarray(leaf) for leaf in jax.tree.leaves(timing["output"])]
        values = [value for value in values if np.issubdtype(value.dtype, np.floating)]
        assert values and all(np.isfinite(value).all() for value in values), name
        names.append(name)
    assert names == expected
