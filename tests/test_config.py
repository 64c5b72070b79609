"""Config overrides and JSON round trips of the frozen config dataclasses."""

import dataclasses
import json

import pytest

from mamv2xcalib_jax.config import from_dict, override, to_dict
from mamv2xcalib_jax.experiment import ExperimentConfig, experiment_preset


def test_overrides_parse_by_field_type_and_reject_unknown_fields():
    config = experiment_preset("cpu", 1, ["train.learning_rate=3e-4", "model.encoder_widths=8,16,24,32",
                                          "data.cache_frames=false", "train.max_steps=none", "model.gru_unroll=true"])
    assert config.train.learning_rate == 3e-4
    assert config.model.encoder_widths == (8, 16, 24, 32)
    assert config.data.cache_frames is False
    assert config.train.max_steps is None
    assert config.model.gru_unroll is True
    with pytest.raises(KeyError, match="learning_rat"):
        override(config, ["train.learning_rat=1"])
    with pytest.raises(ValueError, match="train.max_steps"):
        override(config, ["train.max_steps=many"])
    with pytest.raises(ValueError, match="field=value"):
        override(config, ["train.max_steps"])


def test_data_pipeline_follows_the_model_input_size():
    config = experiment_preset("cpu", 2, ["model.height=48", "model.width=96"])
    assert (config.data.height, config.data.width) == (48, 96)
    assert config.data.frames == config.model.frames
    assert experiment_preset("cpu", 1).data.frames == 1
    paper = experiment_preset("paper", 1)
    assert (paper.data.height, paper.data.width, paper.data.batch_size) == (256, 512, 40)


@pytest.mark.parametrize("preset", ["cpu", "paper"])
@pytest.mark.parametrize("stage", [1, 2])
def test_configs_round_trip_through_json(preset, stage):
    config = experiment_preset(preset, stage)
    back = from_dict(ExperimentConfig, json.loads(json.dumps(to_dict(config))))
    assert back == config
    assert dataclasses.replace(back) is not config


def test_a_config_file_round_trips_with_overrides(tmp_path):
    from mamv2xcalib_jax.experiment import experiment_from_file

    path = tmp_path / "run.json"
    path.write_text(json.dumps(to_dict(experiment_preset("cpu", 2))))
    loaded = experiment_from_file(path, ["train.max_steps=7"])
    assert loaded.train.max_steps == 7 and loaded.train.stage == 2
    assert loaded.model == experiment_preset("cpu", 2).model
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(ValueError, match="bad.json"):
        experiment_from_file(tmp_path / "bad.json")


def test_the_experiment_files_are_the_code_presets():
    """experiments/*.json are generated from ``NAMED_RUNS`` (one source); regenerate them with
    ``python -m mamv2xcalib_jax.experiment experiments`` after changing a preset."""
    from pathlib import Path

    from mamv2xcalib_jax.experiment import NAMED_RUNS, named_run

    directory = Path(__file__).resolve().parents[1] / "experiments"
    assert sorted(p.stem for p in directory.glob("*.json")) == sorted(NAMED_RUNS)
    for name in NAMED_RUNS:
        stored = from_dict(ExperimentConfig, json.loads((directory / f"{name}.json").read_text()))
        assert stored == named_run(name), name


def test_old_config_dicts_with_flat_mamba_sizes_still_load():
    values = to_dict(experiment_preset("cpu", 2))
    mamba = values["model"].pop("mamba")
    values["model"].update(mamba)  # the layout before MambaConfig
    assert from_dict(ExperimentConfig, values) == experiment_preset("cpu", 2)


def test_make_train_cascade_trains_the_named_cascade_runs():
    """make train-cascade for the cpu preset (CASCADE, CASCADE_STEPS, CASCADE_MINUTES) trains what
    ``NAMED_RUNS`` records as cpu_stage1_<deg>deg, each warm-started from the range before."""
    import os
    import shutil
    import subprocess
    from pathlib import Path

    from mamv2xcalib_jax.experiment import named_run

    make = shutil.which("make")
    if make is None:
        pytest.skip("no make on this machine")
    root = Path(__file__).resolve().parents[1]
    environment = {k: v for k, v in os.environ.items() if not k.startswith("CASCADE") and k not in ("PRESET", "MAKEFLAGS")}
    printed = subprocess.run(
        [make, "-s", "--no-print-directory", "-C", str(root), "--eval",
         "show-cascade: ; @echo '$(CASCADE);$(CASCADE_STEPS);$(CASCADE_MINUTES)'", "show-cascade"],
        env=environment, check=True, capture_output=True, text=True).stdout.strip()
    ranges, steps, minutes = (part.split() for part in printed.split(";"))
    assert ranges and len(steps) == len(ranges) and len(minutes) == 1
    previous = 20
    for deg, step_count in zip(ranges, steps):
        train = named_run(f"cpu_stage1_{deg}deg").train
        assert (train.max_deg, train.max_steps, train.time_budget_minutes) == (float(deg), int(step_count), float(minutes[0]))
        assert train.init_from == f"runs/cpu/stage1_{previous}deg"
        previous = deg
