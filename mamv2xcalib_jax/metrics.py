"""Calibration error metrics in degrees, and their summary in the paper's table layout.

Errors are read from the residual rotation R_err = R(q_pred) R(q_gt)^T between the predicted
and the true correction (identity for a perfect estimate). Total is its geodesic angle;
roll / pitch / yaw are the absolute angles of R_err in the R = Rx.Ry.Rz convention, as the
release reports them. Std is the unbiased (ddof=1) sample standard deviation for all four.
"""

from __future__ import annotations

import json
from typing import Mapping, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.geometry.rotations import matrix_to_roll_pitch_yaw, quaternion_to_matrix
from mamv2xcalib_jax.losses import quaternion_angle

ERROR_NAMES = ("total", "roll", "pitch", "yaw")
PERCENTILES = (50, 90, 95, 99)


def rotation_errors(prediction: jax.Array, target: jax.Array) -> dict[str, jax.Array]:
    """Per-sample errors in degrees, read from R(prediction) R(target)^T.

    Args: prediction, target: [..., 4] corrections (w, x, y, z), in the losses' order.
    Returns: {"total", "roll", "pitch", "yaw"} each [...].
    """
    residual = quaternion_to_matrix(prediction) @ jnp.swapaxes(quaternion_to_matrix(target), -1, -2)
    roll, pitch, yaw = jnp.moveaxis(jnp.abs(jnp.rad2deg(matrix_to_roll_pitch_yaw(residual))), -1, 0)
    total = jnp.rad2deg(quaternion_angle(prediction, target))
    return {"total": total, "roll": roll, "pitch": pitch, "yaw": yaw}


def summarize(errors: Mapping[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Mean, std (ddof=1), median, percentiles and max of each error, plus the count.

    Args: errors: {name: [num_samples]} degrees. Returns: {name: {statistic: value}}.
    """
    summary: dict[str, dict[str, float]] = {}
    for name, values in errors.items():
        values = np.asarray(values, dtype=np.float64).reshape(-1)
        if values.size == 0:
            raise ValueError(f"no samples to summarise for {name!r}")
        if not np.all(np.isfinite(values)):
            raise ValueError(f"{np.sum(~np.isfinite(values))} non-finite {name} errors")
        stats = {
            "mean": float(values.mean()),
            "std": float(values.std(ddof=1)) if values.size > 1 else 0.0,
            "median": float(np.median(values)),
            "max": float(values.max()),
            "count": int(values.size),
        }
        stats.update({f"p{p}": float(np.percentile(values, p)) for p in PERCENTILES})
        summary[name] = stats
    return summary


def summary_to_json(summary: Mapping[str, Mapping[str, float]]) -> str:
    """JSON text of a summary (stable key order)."""
    return json.dumps(summary, indent=2, sort_keys=True)


def format_table(rows: Sequence[tuple[str, Mapping[str, Mapping[str, float]]]], markdown: bool = True) -> str:
    """The paper's table: one row per (label, summary): Mean / Std of Total, Roll, Pitch, Yaw,
    then median, p95 and max of Total.
    """
    header = ["", "Total mean", "Total std", "Roll mean", "Roll std", "Pitch mean", "Pitch std",
              "Yaw mean", "Yaw std", "Total median", "Total p95", "Total max", "N"]
    body = []
    for label, summary in rows:
        cells = [label]
        for name in ERROR_NAMES:
            cells += [f"{summary[name]['mean']:.4f}", f"{summary[name]['std']:.4f}"]
        total = summary["total"]
        cells += [f"{total['median']:.4f}", f"{total['p95']:.4f}", f"{total['max']:.4f}", str(total["count"])]
        body.append(cells)
    if markdown:
        lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
        lines += ["| " + " | ".join(cells) + " |" for cells in body]
        return "\n".join(lines)
    widths = [max(len(row[i]) for row in [header, *body]) for i in range(len(header))]
    return "\n".join("  ".join(cell.rjust(w) for cell, w in zip(row, widths)) for row in [header, *body])
