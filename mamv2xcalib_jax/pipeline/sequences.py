"""Windows of consecutive frames of one drive, for the temporal (stage-2) model."""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

import numpy as np

from mamv2xcalib_jax.readers.records import FrameRecord

GAP_FACTOR = 1.5


def consecutive_sequences(
    frames: Sequence[FrameRecord], length: int, max_gap: float | None = None
) -> list[list[int]]:
    """Index lists of `length` consecutive frames sharing a sequence_id, never spanning a gap.

    Frames of each sequence_id are ordered by (timestamp, frame_id). A gap (a missing frame) is a
    time step larger than max_gap seconds when given, else larger than GAP_FACTOR (1.5) times the
    sequence's median step. Every window start within a gap-free run is returned (stride 1).

    Args:
      frames: the records, e.g. from load_frames.
      length: frames per window, >= 1.
      max_gap: the largest allowed step in seconds; None uses the median rule.

    Returns:
      lists of indices into `frames`, each in time order; sequences sorted by sequence_id.
    """
    if length < 1:
        raise ValueError(f"length must be >= 1, got {length}")
    by_sequence: dict[str, list[int]] = defaultdict(list)
    for index, frame in enumerate(frames):
        by_sequence[frame.sequence_id].append(index)
    windows = []
    for sequence_id in sorted(by_sequence):
        order = sorted(by_sequence[sequence_id], key=lambda i: (frames[i].timestamp, frames[i].frame_id))
        steps = np.diff([frames[i].timestamp for i in order])
        if len(steps) == 0:
            limit = np.inf
        else:
            limit = max_gap if max_gap is not None else GAP_FACTOR * float(np.median(steps))
        run_start = 0
        for position in range(len(order) + 1):
            if position == len(order) or (position > run_start and steps[position - 1] > limit):
                run = order[run_start:position]
                windows.extend(run[s : s + length] for s in range(len(run) - length + 1))
                run_start = position
    return windows
