"""The table of thinned_ab.sh's runs: per copy, before / after, mean and per camera, within 1 deg.
Copies without an AFTER run are left out. Run: python thinned_ab_table.py DIR BEFORE_LABEL AFTER_LABEL (DIR holds LABEL_<copy>.json, as thinned/ here)."""
import json
import sys
from pathlib import Path

root, before, after = Path(sys.argv[1]), sys.argv[2], sys.argv[3]
copies = sorted({p.stem.split("_", 1)[1] for p in root.iterdir() if p.name.startswith(before + "_")}, reverse=True)
print("| copy | before: mean, within 1 deg, per camera | after |\n|---|---|---|")
totals = {before: [], after: []}
for copy in copies:
    if not (root / f"{after}_{copy}.json").exists():
        continue
    cells = []
    for label in (before, after):
        test = json.loads((root / f"{label}_{copy}.json").read_text())
        errors = [e for c in test["cameras"].values() for e in c["per_trial"]["calibrated_deg"]]
        totals[label] += errors
        per_camera = " / ".join(f"{c['mean_deg']:.2f}" for c in test["cameras"].values())
        cells.append(f"{sum(errors) / len(errors):.2f}, {sum(e < 1 for e in errors)} of {len(errors)}; {per_camera}")
    print(f"| {copy} | {cells[0]} | {cells[1]} |")
for label, errors in totals.items():
    print(f"{label}: {len(errors)} trials, mean {sum(errors) / len(errors):.2f}, within 1 deg {sum(e < 1 for e in errors)}")
