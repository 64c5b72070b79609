"""`mamv2xcalib import-release` end to end: release-style state dicts (.npz) -> run folders ->
`eval --models` in the release-exact mode on the tiny synthetic benchmark; a folder of
checkpoints -> a cascade; a torch file that does not fit is refused naming its keys."""

from __future__ import annotations

import json
from pathlib import Path

import jax
import numpy as np
import pytest

from conftest import TINY_MODEL
from mamv2xcalib_jax import cli
from mamv2xcalib_jax.checkpoints import restore_variables
from mamv2xcalib_jax.experiment import experiment_preset
from mamv2xcalib_jax.models.summary import abstract_variables
from mamv2xcalib_jax.release import ReleaseMappingError, load_release_checkpoint
from mamv2xcalib_jax.release.mapping import release_keys

# The release preset (its network switches and input preparation) at the tiny sizes; the 96x160
# frames are padded to a 108x192 canvas (the release's 1080x1920, scaled) before the resize.
RELEASE_TINY = [*TINY_MODEL, "data.max_points=8192", "data.release_canvas=108,192"]
NEVER_USED = {"fnet1.encoder.fc.weight": (5, 16), "conv_out.bias": (4,), "update_block.mask.2.weight": (9, 8, 1, 1)}
PTH_FILE = Path(__file__).resolve().parents[1].parent / "shared" / "parity" / "pth_format" / "release_style_checkpoint.tar"


def _write_state_dict(path: Path, stage: int) -> dict[str, np.ndarray]:
    """A state dict with the release's keys and layouts for the tiny network, saved as .npz."""
    model = experiment_preset("release", stage, RELEASE_TINY).model
    rng = np.random.default_rng(stage)
    shapes = {**release_keys(abstract_variables(model, stage)), **NEVER_USED}
    state_dict = {key: (0.3 * rng.standard_normal(shape)).astype(np.float32) for key, shape in shapes.items()}
    for key in state_dict:
        if key.endswith("running_var"):
            state_dict[key] = 1.0 + np.abs(state_dict[key])
    np.savez(path, **state_dict)
    return state_dict


def _import(source: Path, *args: str) -> int:
    return cli.main(["import-release", str(source), *args, "--set", *RELEASE_TINY])


def test_import_then_eval_in_release_mode(tiny_benchmark, tmp_path, capsys):
    # Stage 2 in a run of its own: beside a stage-1 model of its range, eval would add the fusion baselines.
    runs = {1: tmp_path / "run1", 2: tmp_path / "run2"}
    _write_state_dict(tmp_path / "stage1.npz", 1)
    _write_state_dict(tmp_path / "stage2.npz", 2)
    assert _import(tmp_path / "stage1.npz", "--stage", "1", "--max-deg", "20", "--out", str(runs[1] / "stage1_20deg")) == 0
    assert _import(tmp_path / "stage2.npz", "--max-deg", "20", "--out", str(runs[2] / "stage2_20deg")) == 0  # stage from the keys

    # The run folder restores to exactly the variables the loader maps.
    for stage in (1, 2):
        folder = runs[stage] / f"stage{stage}_20deg"
        restored, record, step = restore_variables(folder)
        config = json.loads((folder / "config.json").read_text())
        assert step == 0 and record["config"] == config and config["data"]["preparation"] == "release"
        assert json.loads((folder / "import.json").read_text())["stage"] == stage
        _, expected = load_release_checkpoint(tmp_path / f"stage{stage}.npz", stage,
                                              experiment_preset("release", stage, RELEASE_TINY).model)
        jax.tree.map(np.testing.assert_array_equal, jax.tree.map(np.asarray, restored),
                     jax.tree.map(np.asarray, expected))
    with pytest.raises(FileExistsError, match="exists"):
        _import(tmp_path / "stage1.npz", "--out", str(runs[1] / "stage1_20deg"), "--max-deg", "20")
    capsys.readouterr()

    for stage, samples in ((1, 6), (2, 5)):  # the 6 test frames; 5 sequences of 2 frames
        assert cli.main(["eval", "--models", f"stage{stage}_20deg", "--data", str(tiny_benchmark), "--run-dir",
                         str(runs[stage]), "--preset", "release", "--figures", "0", "--no-progress",
                         "--near-distance", "0", "--set", *RELEASE_TINY]) == 0
        assert "input preparation 'release'" in capsys.readouterr().out
        out = runs[stage] / "eval" / "test"
        report = json.loads((out / "results.json").read_text())["custom"]
        assert report["preparation"] == "release"
        total = report["summaries"][f"stage {stage} +-20deg (step 0)"]["total"]
        assert total["count"] == samples and np.isfinite(total["mean"]) and 0 <= total["mean"] <= 180
        assert "(data.preparation): custom: release" in (out / "results.md").read_text()


def test_a_folder_of_checkpoints_becomes_a_cascade(tmp_path):
    folder = tmp_path / "release_checkpoints"
    folder.mkdir()
    for deg in ("20.00", "10.00"):
        _write_state_dict(folder / f"checkpoint_r{deg}_t0.00_e80.npz", 1)
    assert _import(folder, "--out", str(tmp_path / "run")) == 0
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["stage1_10deg", "stage1_20deg"]
    assert json.loads((tmp_path / "run" / "stage1_10deg" / "import.json").read_text())["max_deg"] == 10.0


def test_a_torch_checkpoint_that_does_not_fit_is_refused_naming_its_keys(tmp_path):
    if not PTH_FILE.exists():
        pytest.skip(f"no {PTH_FILE}")
    # A real torch.save file (read by the torch-free reader) whose tensors are not the release's network.
    with pytest.raises(ReleaseMappingError, match=r"missing \d+: .*unexpected \d+: .*bn\.running_mean"):
        _import(PTH_FILE, "--stage", "1", "--out", str(tmp_path / "model"))
    assert not (tmp_path / "model").exists()
