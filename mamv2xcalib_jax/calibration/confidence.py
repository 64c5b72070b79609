"""Confidence without ground truth, and the verdict a calibration ends with.

Three checks, each a number per camera:
  stability_deg: the largest angle between the answer and the answers of the same calibration
    started from a few small known perturbations of the start (``restarts``, +-``restart_deg``
    per axis). A method that lands in one basin gives the same rotation from every start; a
    network that outputs a fixed bias, or a refinement caught in a local optimum, does not.
  halves_deg: the angle between the answers from two independent halves of the frames (even and
    odd frames; cameras with at least 2 frames).
  network_spread_deg: the median angle of the cascade's per-frame estimates from their mean.
  The refinement's alignment score before and after is reported, and a refinement that lowers it
  has failed.

Verdict (thresholds in ``Thresholds``, documented in the README):
  ok: every available check within its ``ok`` bound and the refinement (if run) did not lower the
    score;
  failed: no usable frame, the refinement lowered the score, or the halves or the network's spread
    beyond their ``failed`` bounds (independent evidence disagreeing);
  uncertain: anything else, an unstable answer included (it may still be right, but small changes
    of the start move it). Exit codes: ok 0, uncertain 3, failed 4.
"""

from __future__ import annotations

import dataclasses

import numpy as np

EXIT_CODES = {"ok": 0, "uncertain": 3, "failed": 4}


@dataclasses.dataclass(frozen=True)
class Thresholds:
    """Degrees. A check at or below ``*_ok`` passes; above ``*_failed`` fails the camera (stability
    has no failed bound)."""

    stability_ok: float = 0.5
    halves_ok: float = 0.5
    halves_failed: float = 3.0
    network_spread_ok: float = 1.0
    network_spread_failed: float = 5.0


def verdict(checks: dict, thresholds: Thresholds = Thresholds()) -> tuple[str, list[str]]:
    """(``"ok" | "uncertain" | "failed"``, reasons) from a camera's checks.

    checks: any of ``stability_deg``, ``halves_deg``, ``network_spread_deg`` (None or absent: not
    measured), ``score_before``, ``score_after`` (the refinement's), ``frames`` (usable frames).
    """
    reasons: list[str] = []
    if not checks.get("frames"):
        return "failed", ["no usable frame"]
    state = "ok"
    before, after = checks.get("score_before"), checks.get("score_after")
    if before is not None and after is not None and after < before:
        state = "failed"
        reasons.append(f"the refinement lowered the alignment score ({before:.4g} -> {after:.4g})")
    measured = 0
    for name in ("stability", "halves", "network_spread"):
        value = checks.get(f"{name}_deg")
        if value is None:
            continue
        measured += 1
        ok, failed = getattr(thresholds, f"{name}_ok"), getattr(thresholds, f"{name}_failed", float("inf"))
        if value > failed:
            state = "failed"
            reasons.append(f"{name} {value:.2f} deg > {failed:g} deg")
        elif value > ok:
            state = "uncertain" if state == "ok" else state
            reasons.append(f"{name} {value:.2f} deg > {ok:g} deg")
    if measured == 0 and state == "ok":
        state = "uncertain"
        reasons.append("no consistency check could be run")
    return state, reasons


def worst_verdict(verdicts: list[str]) -> str:
    """The worst of several cameras' verdicts (failed > uncertain > ok)."""
    order = ("ok", "uncertain", "failed")
    return max(verdicts, key=order.index) if verdicts else "failed"
