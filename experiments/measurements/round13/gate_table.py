import json, pathlib
runs = {"R12": "runs/cpu", "SEED1": "runs/seed1", "MIR": "runs/mir", "MIR_SEED1": "runs/mir_seed1"}
variants = [("one view", ""), ("mirror", "_mirror"), ("gate", "_gate"), ("mirror + gate", "_mirror_gate")]
print("| run | " + " | ".join(f"+-20 {v}" for v, _ in variants) + " | " + " | ".join(f"+-5 {v}" for v, _ in variants) + " |")
for name, d in runs.items():
    cells = []
    for deg in (20, 5):
        for _, suf in variants:
            p = pathlib.Path(d) / f"real_net{deg}{suf}" / "self_test.json"
            if not p.exists(): cells.append("-"); continue
            t = json.loads(p.read_text())
            cams = t["cameras"]
            per = " / ".join(f"{c['mean_deg']:.2f}" for c in cams.values())
            cells.append(f"{t['overall']['mean_deg']:.2f} ({per})")
    print(f"| {name} | " + " | ".join(cells) + " |")
