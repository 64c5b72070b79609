"""The user's path in small: `mamv2xcalib train` then `mamv2xcalib eval` on a tiny benchmark."""

import csv
import json

import numpy as np

from conftest import TINY_MODEL, terminate_after_steps
from mamv2xcalib_jax import cli
from mamv2xcalib_jax.readers import load_frames


def test_train_then_eval_writes_the_table_json_and_one_csv_row_per_sample(tiny_benchmark, tmp_path, capsys,
                                                                         monkeypatch):
    common = ["--data", str(tiny_benchmark), "--run-dir", str(tmp_path), "--no-progress", "--set", *TINY_MODEL]
    train = ["train", "--stage", "1", "--max-steps", "3", *common, "train.eval_every=0"]
    terminate_after_steps(monkeypatch, 1)
    assert cli.main(train) == 130  # killed: not 0, so that a chain (make train-stage1 && make train-cascade) stops
    assert "run the same command again to resume" in capsys.readouterr().out
    assert cli.main(train) == 0  # resumed
    assert json.loads((tmp_path / "stage1_20deg" / "train_summary.json").read_text())["step"] == 3
    capsys.readouterr()

    frames = load_frames(tiny_benchmark, "test")
    near = float(np.median([frame.lidar_to_camera_distance for frame in frames]))
    assert cli.main(["eval", "--figures", "1", "--near-distance", str(near), *common]) == 0
    printed = capsys.readouterr().out
    assert "Total mean" in printed and "stage 1 +-20deg (step 3)" in printed

    out = tmp_path / "eval" / "test"
    report = json.loads((out / "results.json").read_text())
    # the model's record of its training drives, and the check that the test drives are unseen
    trained = json.loads((tmp_path / "stage1_20deg" / "training_data.json").read_text())
    assert trained["train_drives"] == sorted({frame.sequence_id for frame in load_frames(tiny_benchmark, "train")})
    assert report["stage 1"]["drives_seen_in_training"] == {str(tmp_path / "stage1_20deg"): 0}
    capsys.readouterr()
    assert cli.main(["eval", "--split", "train", "--figures", "0", *common]) == 0  # one pass, and a warning
    assert f"warning: {len(trained['train_drives'])} of the {len(trained['train_drives'])} drives" in capsys.readouterr().out
    train_report = json.loads((tmp_path / "eval" / "train" / "results.json").read_text())
    assert train_report["stage 1"]["summaries"]["initial"]["total"]["count"] == len(load_frames(tiny_benchmark, "train"))
    summaries = report["stage 1"]["summaries"]
    labels = ["initial", "stage 1 +-20deg (step 3)", "stage 1 +-20deg (step 3), pass 2"]  # eval's 2 passes
    assert list(summaries) == labels + [f"{label}, <= {near:g} m" for label in labels]
    assert len(report["stage 1"]["figures"]) == 1
    with open(report["stage 1"]["samples_csv"], newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert sorted(int(row["sample_id"]) for row in rows) == list(range(len(frames)))
    assert {row["frame_ids"] for row in rows} == {frame.frame_id for frame in frames}
    distance = {frame.frame_id: frame.lidar_to_camera_distance for frame in frames}
    for row in rows:
        assert abs(float(row["distance_m"]) - distance[row["frame_ids"]]) < 0.01
    within = np.array([distance[row["frame_ids"]] <= near for row in rows])
    assert 0 < within.sum() < len(rows)
    for label in labels:
        for axis in ("total", "roll", "pitch", "yaw"):
            values = np.array([float(row[f"{label} {axis}"]) for row in rows])
            assert summaries[label][axis]["count"] == len(frames)
            np.testing.assert_allclose(values.mean(), summaries[label][axis]["mean"], atol=1e-3)
            subset = summaries[f"{label}, <= {near:g} m"][axis]
            assert subset["count"] == within.sum()
            np.testing.assert_allclose(values[within].mean(), subset["mean"], atol=1e-3)
    # The perturbation file fixes the test errors: an initial error the size of +-20 deg rotations.
    assert 3.0 < summaries["initial"]["total"]["mean"] < 35.0
    # They are the evaluation's (its train.seed), whatever seed the model trained with.
    assert cli.main(["eval", "--figures", "0", *common, "train.seed=5"]) == 0
    reseeded = json.loads((out / "results.json").read_text())["stage 1"]["summaries"]["initial"]["total"]["mean"]
    assert (tiny_benchmark / "perturbations" / "test_20deg_seed5.json").exists()
    assert reseeded != summaries["initial"]["total"]["mean"]

    # calibrate with the trained model: the self-test, the checks, the verdict's exit code and the
    # corrected calibration written back in the V2X-Seq layout it was read from.
    calibration = tmp_path / "calibration"
    code = cli.main(["calibrate", "--models", "stage1_20deg", "--split", "test", "--self-test", "5", "--trials", "2",
                     "--restarts", "1", "--overlays", "1", "--alignment-gate", "--out", str(calibration), *common])
    result = json.loads((calibration / "calibration.json").read_text())
    assert set(result["conventions"]) >= {"extrinsic", "correction", "quaternion", "roll_pitch_yaw"}
    (camera, entry), = result["cameras"].items()
    assert code == {"ok": 0, "uncertain": 3, "failed": 4}[entry["confidence"]["verdict"]]
    assert entry["confidence"]["frames"] == len(frames) and entry["confidence"]["checks"]["stability_deg"] >= 0
    network = entry["confidence"]["network"]
    assert len(network["drift_by_pass_deg"]) == 2
    assert abs(network["drift_by_pass_deg"][-1] - network["correction"]["angle_deg"]) < 1e-2
    gate = entry["confidence"]["alignment_gate"]
    assert set(gate["score_by_answer"]) == {"network", "start"}
    kept = max(gate["score_by_answer"], key=gate["score_by_answer"].get)
    assert gate["kept"] == kept
    kept_angle = network["correction"]["angle_deg"] if kept == "network" else 0.0
    assert abs(entry["correction"]["angle_deg"] - kept_angle) < 1e-2
    assert any(path.endswith(".json") for path in entry["written_files"])
    assert any(path.endswith(".jpg") for path in entry["written_files"])
    self_test = json.loads((calibration / "self_test.json").read_text())
    # 2 network passes by default; the network mirror-averaged unless --no-mirror-average
    assert self_test["method"] == "network+alignment gate (mirror-averaged)" and self_test["network_passes"] == 2
    for table in (self_test["overall"], self_test["cameras"][camera]):
        assert table["trials"] == 2 and 0.0 <= table["within_1deg"] <= 1.0
        assert {"mean_deg", "median_deg", "p95_deg", "repeatability"} <= set(table)
        assert 0.0 < table["initial"]["mean_deg"] <= np.sqrt(3) * 5.0
