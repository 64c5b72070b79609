"""Issue 11's two tables from finished runs: the synthetic test splits and the real frames.

Each row is a run folder laid out as this round's evaluation scripts leave it:

- ``stage1_20deg/train_summary.json``: the steps trained;
- ``eval_v1/``, ``eval_randomised/``: ``mamv2xcalib eval --stage 1`` on that benchmark's test split;
  ``eval_v1fresh/``, ``eval_randfresh/``: the same on drives no model trained on (``--benchmark-set
  seed=1 --split train``: scenes are a pure function of (seed, index), so a 320-drive benchmark holds the 80-drive
  one's test drives in its training split). Each holds ``results.json`` (mean / median / p95) and
  ``stage_1_samples.csv`` (the share within 1 deg), under the split's name;
- ``real_net20/self_test.json`` and ``real_net5/self_test.json``: ``mamv2xcalib calibrate
  --self-test 20|5`` on the real frames (network alone).

A folder that is missing leaves its cells empty (written as a dash), so the tables can be built
while runs are still going. Folder names can be changed per row:
``LABEL=RUN_DIR:real20=real_net20_t30:real5=real_net5_t30:v1=eval``.

Run: ``.venv/bin/python experiments/transfer_table.py "B=runs/v1s:real20=real_net20_t30" "MD=runs/md" ...``
(prints two Markdown tables).
"""

from __future__ import annotations

import argparse
import csv
import json
import pathlib

# key: (column title, the evaluated split inside its folder)
SYNTHETIC_COLUMNS = {
    "v1": ("v1 test", "test"),
    "v1fresh": ("v1 fresh drives", "train"),
    "randomised": ("randomised test", "test"),
    "randfresh": ("randomised fresh drives", "train"),
}
DEFAULT_FOLDERS = {
    "v1": "eval_v1",
    "v1fresh": "eval_v1fresh",
    "randomised": "eval_randomised",
    "randfresh": "eval_randfresh",
    "real20": "real_net20",
    "real5": "real_net5",
}
DASH = "-"


def parse_row(text: str) -> tuple[str, pathlib.Path, dict[str, str]]:
    """``LABEL=RUN_DIR[:key=folder...]`` -> (label, run folder, folder names by key)."""
    if "=" not in text:
        raise SystemExit(f"row {text!r}: expected LABEL=RUN_DIR[:key=folder...]")
    label, rest = text.split("=", 1)
    run_dir, *overrides = rest.split(":")
    folders = dict(DEFAULT_FOLDERS)
    for override in overrides:
        key, _, name = override.partition("=")
        if key not in DEFAULT_FOLDERS or not name:
            raise SystemExit(f"row {label!r}: unknown folder override {override!r} (keys: {sorted(DEFAULT_FOLDERS)})")
        folders[key] = name
    return label, pathlib.Path(run_dir), folders


def stage1_summaries(split_dir: pathlib.Path) -> dict | None:
    """The stage-1 error summaries of one evaluated split's folder, or None."""
    path = split_dir / "results.json"
    results = json.loads(path.read_text()) if path.exists() else {}
    return results["stage 1"]["summaries"] if "stage 1" in results else None


def synthetic_cells(split_dir: pathlib.Path) -> str:
    """``mean / median / p95 / within 1 deg`` of the stage-1 estimate on one evaluated split."""
    summaries = stage1_summaries(split_dir)
    if summaries is None:
        return DASH
    (estimate_name,) = [name for name in summaries if name.startswith("stage 1") and "<=" not in name]
    total = summaries[estimate_name]["total"]
    with open(split_dir / "stage_1_samples.csv", newline="") as handle:
        errors = [float(row[f"{estimate_name} total"]) for row in csv.DictReader(handle)]
    within_1 = sum(error <= 1.0 for error in errors) / len(errors)
    return f"{total['mean']:.2f} / {total['median']:.2f} / {total['p95']:.2f} / {100 * within_1:.0f} %"


def real_cells(self_test_dir: pathlib.Path, cameras: int, initial: bool = False) -> list[str]:
    """Per camera ``mean / median``, then overall ``mean / median / within 1 deg``: of the network's
    answers, or with ``initial`` of the perturbed starts."""
    path = self_test_dir / "self_test.json"
    if not path.exists():
        return [DASH] * (cameras + 1)
    report = json.loads(path.read_text())
    pick = (lambda summary: summary["initial"]) if initial else (lambda summary: summary)
    cells = [f"{pick(camera)['mean_deg']:.2f} / {pick(camera)['median_deg']:.2f}" for camera in report["cameras"].values()]
    overall = pick(report["overall"])
    cells.append(f"**{overall['mean_deg']:.2f}** / {overall['median_deg']:.2f} / {100 * overall['within_1deg']:.0f} %")
    return cells


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("rows", nargs="+", help="LABEL=RUN_DIR[:key=folder...]")
    parser.add_argument("--cameras", type=int, default=3, help="cameras in the real self-tests")
    args = parser.parse_args()
    rows = [parse_row(text) for text in args.rows]

    print("| model | steps | " + " | ".join(f"{title}: mean / median / p95 / within 1 deg"
                                         for title, _ in SYNTHETIC_COLUMNS.values()) + " |")
    print("|---|---:|" + "---|" * len(SYNTHETIC_COLUMNS))
    initial_cells = []
    for key, (_, split) in SYNTHETIC_COLUMNS.items():
        found = [stage1_summaries(run_dir / folders[key] / split) for _, run_dir, folders in rows]
        found = [item for item in found if item is not None]
        initial_cells.append(f"{found[0]['initial']['total']['mean']:.2f}" if found else DASH)
    print("| initial (mean) | | " + " | ".join(initial_cells) + " |")
    for label, run_dir, folders in rows:
        summary_path = run_dir / "stage1_20deg" / "train_summary.json"
        steps = f"{json.loads(summary_path.read_text())['step']:,}" if summary_path.exists() else DASH
        cells = [synthetic_cells(run_dir / folders[key] / split) for key, (_, split) in SYNTHETIC_COLUMNS.items()]
        print(f"| {label} | {steps} | " + " | ".join(cells) + " |")

    print()
    camera_heads = " | ".join(f"camera {index + 1}" for index in range(args.cameras))
    print(f"| model | +-20: {camera_heads} | overall mean / median / within 1 deg | +-5: {camera_heads} | overall |")
    print("|---|" + "---|" * (2 * args.cameras + 2))
    _, first_dir, first_folders = rows[0]
    initial = real_cells(first_dir / first_folders["real20"], args.cameras, initial=True)
    initial += real_cells(first_dir / first_folders["real5"], args.cameras, initial=True)
    print("| initial (the first row's trials) | " + " | ".join(initial) + " |")
    for label, run_dir, folders in rows:
        cells = real_cells(run_dir / folders["real20"], args.cameras) + real_cells(run_dir / folders["real5"], args.cameras)
        print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
