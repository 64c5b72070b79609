"""The user's path in small: `mamv2xcalib train` then `mamv2xcalib eval` on a tiny benchmark."""

import csv
import json

import numpy as np

from conftest import TINY_MODEL
from mamv2xcalib_jax import cli
from mamv2xcalib_jax.data import load_frames


def test_train_then_eval_writes_the_table_json_and_one_csv_row_per_sample(tiny_benchmark, tmp_path, capsys):
    common = ["--data", str(tiny_benchmark), "--run-dir", str(tmp_path), "--no-progress", "--set", *TINY_MODEL]
    assert cli.main(["train", "--stage", "1", "--max-steps", "3", *common, "train.eval_every=0"]) == 0
    assert (tmp_path / "stage1_20deg" / "train_summary.json").exists()
    capsys.readouterr()

    assert cli.main(["eval", "--figures", "1", *common]) == 0
    printed = capsys.readouterr().out
    assert "Total mean" in printed and "stage 1 +-20deg (step 3)" in printed

    out = tmp_path / "eval" / "test"
    report = json.loads((out / "results.json").read_text())
    summaries = report["stage 1"]["summaries"]
    assert list(summaries) == ["initial", "stage 1 +-20deg (step 3)"]
    assert len(report["stage 1"]["figures"]) == 1
    with open(report["stage 1"]["samples_csv"], newline="") as handle:
        rows = list(csv.DictReader(handle))
    frames = load_frames(tiny_benchmark, "test")
    assert sorted(int(row["sample_id"]) for row in rows) == list(range(len(frames)))
    assert {row["frame_ids"] for row in rows} == {frame.frame_id for frame in frames}
    for label, summary in summaries.items():
        for axis in ("total", "roll", "pitch", "yaw"):
            values = np.array([float(row[f"{label} {axis}"]) for row in rows])
            assert summary[axis]["count"] == len(frames)
            np.testing.assert_allclose(values.mean(), summary[axis]["mean"], atol=1e-3)
    # The perturbation file fixes the test errors: an initial error the size of +-20 deg rotations.
    assert 3.0 < summaries["initial"]["total"]["mean"] < 35.0
