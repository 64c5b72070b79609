"""The real-frame self-tests of Round 13's gate runs as one Markdown table: overall mean of the 90
trials (with --cameras also each camera's) per run and variant folder.

Run from the project root:
  .venv/bin/python experiments/measurements/round13/gate_table.py --cameras        # the gate table
  .venv/bin/python experiments/measurements/round13/gate_table.py --scales         # the gate at three scales
"""

import json
import pathlib
import sys

RUNS = {"R12": "runs/cpu", "SEED1": "runs/seed1", "MIR": "runs/mir", "MIR_SEED1": "runs/mir_seed1"}
GATE = [("one view", ""), ("mirror", "_mirror"), ("gate", "_gate"), ("mirror + gate", "_mirror_gate")]
SCALES = [("no gate", "_mirror"), ("gate, finest", "_mirror_gate"), ("coarsest, 1 deg", "_mirror_gate_coarse1"),
          ("coarsest, 4 deg", "_mirror_gate_coarse4")]

variants = SCALES if "--scales" in sys.argv else GATE
cameras = "--cameras" in sys.argv
print("| run | " + " | ".join(f"+-{deg} {label}" for deg in (20, 5) for label, _ in variants) + " |")
print("|---|" + "---:|" * (2 * len(variants)))
for name, run in RUNS.items():
    cells = []
    for deg in (20, 5):
        for _, suffix in variants:
            path = pathlib.Path(run) / f"real_net{deg}{suffix}" / "self_test.json"
            if not path.exists():
                cells.append("-")
                continue
            test = json.loads(path.read_text())
            cell = f"{test['overall']['mean_deg']:.2f}"
            if cameras:
                cell += " (" + " / ".join(f"{c['mean_deg']:.2f}" for c in test["cameras"].values()) + ")"
            cells.append(cell)
    print(f"| {name} | " + " | ".join(cells) + " |")
