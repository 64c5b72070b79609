"""How a network's real-frame error depends on its start: a fixed point, or a partial correction?

Reads the ``self_test.json`` of ``calibrate --no-refine --self-test DEG`` (its per-trial start and
answer rotation vectors) and fits each camera's residual rotation vector r (the answer C S, camera
frame, deg) against its start's s by least squares, r = M s + b. M = 0 means the network lands on
one answer whatever the start (its bias b, a fixed point); M = I means it does not move (the start
kept); M = (1 - a) I a share a of the start corrected. Printed per camera: b, the diagonal and
singular values of M, and the residual's spread around the fit.

    .venv/bin/mamv2xcalib calibrate --data ../shared/data/real/pjlab_opencalib --run-dir runs/r18 --restarts 0 \\
        --overlays 0 --models stage1_20deg --no-refine --self-test 20 --trials 30 --out runs/r18/net20
    python experiments/measurements/round19/error_structure.py runs/r18/net20/self_test.json --out FILE
"""

import argparse
import json
from pathlib import Path

import numpy as np

parser = argparse.ArgumentParser()
parser.add_argument("self_test", type=Path, help="a self_test.json of calibrate (with answer_rotation_vector_deg)")
parser.add_argument("--out", type=Path)
args = parser.parse_args()

test = json.loads(args.self_test.read_text())
report = {}
for camera, summary in test["cameras"].items():
    trials = summary["per_trial"]
    s, r = np.array(trials["start_rotation_vector_deg"]), np.array(trials["answer_rotation_vector_deg"])
    design = np.concatenate([s, np.ones((len(s), 1))], axis=1)
    coefficients, *_ = np.linalg.lstsq(design, r, rcond=None)
    M, b = coefficients[:3].T, coefficients[3]
    spread = float(np.sqrt(np.mean(np.sum((r - design @ coefficients) ** 2, axis=1))))
    report[camera] = {"bias_deg": b.tolist(), "M": M.tolist(), "spread_deg": spread, "mean_error_deg": summary["mean_deg"]}
    print(f"{camera}: mean error {summary['mean_deg']:.2f}; fit b = {np.round(b, 2)}, diag M = {np.round(np.diag(M), 2)}, "
          f"singular values of M {np.round(np.linalg.svd(M, compute_uv=False), 2)}, rms around the fit {spread:.2f} deg "
          f"(rms of r {np.sqrt(np.mean(np.sum(r ** 2, axis=1))):.2f})")
if args.out:
    args.out.write_text(json.dumps({"self_test": str(args.self_test), "max_deg": test["max_deg"], "cameras": report}, indent=1))
