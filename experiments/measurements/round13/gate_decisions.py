"""How often calibrate's alignment gate chose the better of the start and the network's answer.

For each run and range, the gated self-test (real_net<deg><variant>_gate) and the same trials
without the gate (real_net<deg><variant>) give, per trial, the start's error (initial), the
network's error and the gated error. Prints, per camera and overall: the mean errors, the share of
trials where the gate kept the better answer, and the oracle (the better of the two, per trial).
Run: .venv/bin/python experiments/measurements/round13/gate_decisions.py [--suffix _coarse1] runs/cpu runs/seed1 runs/mir
(--suffix: the gated folders are real_net<deg><variant>_gate<suffix>).
"""

import json
import pathlib
import sys

import numpy as np


def trials(path: pathlib.Path) -> dict[str, dict]:
    return json.loads(path.read_text())["cameras"]


args = sys.argv[1:]
suffix = ""
if args[:1] == ["--suffix"]:
    suffix, args = args[1], args[2:]
for run in args:
    for variant in ("", "_mirror"):
        for deg in (20, 5):
            plain_path = pathlib.Path(run) / f"real_net{deg}{variant}" / "self_test.json"
            gated_path = pathlib.Path(run) / f"real_net{deg}{variant}_gate{suffix}" / "self_test.json"
            if not (plain_path.exists() and gated_path.exists()):
                continue
            plain, gated = trials(plain_path), trials(gated_path)
            rows = []
            for camera in plain:
                start = np.asarray(plain[camera]["per_trial"]["initial_deg"])
                network = np.asarray(plain[camera]["per_trial"]["calibrated_deg"])
                gate = np.asarray(gated[camera]["per_trial"]["calibrated_deg"])
                np.testing.assert_allclose(start, gated[camera]["per_trial"]["initial_deg"])  # the same trials
                kept_network = np.abs(gate - network) < np.abs(gate - start)
                right = np.where(kept_network, network <= start, start <= network)
                rows.append((camera, start, network, gate, right))
            start, network, gate, right = (np.concatenate([r[i] for r in rows]) for i in range(1, 5))
            oracle = np.minimum(start, network)
            print(f"{run} +-{deg}{variant or ' one view'}: start {start.mean():.2f}, network {network.mean():.2f}, "
                  f"gate {gate.mean():.2f}, oracle {oracle.mean():.2f}; the gate chose the better in "
                  f"{right.mean():.0%} of {len(right)} trials (per camera: "
                  + ", ".join(f"{r[4].mean():.0%}" for r in rows) + ")")
