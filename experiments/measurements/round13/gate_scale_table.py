"""The alignment gate at three scales (finest; coarsest of a 6 deg search; of a 24 deg search),
mirror-averaged network, real frames, overall mean of the 90 trials. Run from the project root."""

import json
import pathlib

RUNS = {"R12": "runs/cpu", "SEED1": "runs/seed1", "MIR": "runs/mir", "MIR_SEED1": "runs/mir_seed1"}
VARIANTS = [("no gate", "_mirror"), ("gate, finest", "_mirror_gate"), ("coarsest, 1 deg", "_mirror_gate_coarse1"),
            ("coarsest, 4 deg", "_mirror_gate_coarse4")]
print("| run | " + " | ".join(f"+-20 {v}" for v, _ in VARIANTS) + " | " + " | ".join(f"+-5 {v}" for v, _ in VARIANTS) + " |")
print("|---|" + "---:|" * (2 * len(VARIANTS)))
for name, run in RUNS.items():
    cells = []
    for deg in (20, 5):
        for _, suffix in VARIANTS:
            path = pathlib.Path(run) / f"real_net{deg}{suffix}" / "self_test.json"
            cells.append(f"{json.loads(path.read_text())['overall']['mean_deg']:.2f}" if path.exists() else "-")
    print(f"| {name} | " + " | ".join(cells) + " |")
