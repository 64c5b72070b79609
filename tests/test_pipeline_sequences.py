"""consecutive_sequences: ordering, several sequences, gaps by the median rule and by max_gap."""

import numpy as np
import pytest

from mamv2xcalib_jax.pipeline.sequences import consecutive_sequences
from mamv2xcalib_jax.readers import make_record


def _frames(spec):
    """spec: list of (sequence_id, timestamp); frame ids encode both."""
    return [
        make_record(frame_id=f"{s}-{t:.2f}", sequence_id=s, timestamp=t, image_path="i.jpg", pointcloud_path="c.pcd",
                    intrinsics=np.eye(3), lidar_to_camera=np.eye(4), image_size=(2, 2))
        for s, t in spec
    ]


def _brute_force(frames, length, limit_of):
    """All windows found by checking every candidate start in every sequence directly."""
    out = []
    for sequence in sorted({f.sequence_id for f in frames}):
        order = sorted((i for i, f in enumerate(frames) if f.sequence_id == sequence), key=lambda i: frames[i].timestamp)
        times = [frames[i].timestamp for i in order]
        limit = limit_of(np.diff(times))
        for start in range(len(order) - length + 1):
            if all(times[k + 1] - times[k] <= limit for k in range(start, start + length - 1)):
                out.append(order[start : start + length])
    return out


def test_ordering_gaps_and_sequences():
    rng = np.random.default_rng(0)
    spec = [("a", 0.1 * k) for k in range(10) if k != 6] + [("b", 5.0 + 0.2 * k) for k in (0, 1, 2, 3, 5, 6, 7)]
    order = rng.permutation(len(spec))
    frames = _frames([spec[i] for i in order])
    windows = consecutive_sequences(frames, 3)
    assert windows == _brute_force(frames, 3, lambda steps: 1.5 * np.median(steps))
    as_times = [[(frames[i].sequence_id, round(frames[i].timestamp, 2)) for i in w] for w in windows]
    assert as_times[0] == [("a", 0.0), ("a", 0.1), ("a", 0.2)]
    assert [("a", 0.5), ("a", 0.7), ("a", 0.8)] not in as_times  # spans the missing 0.6
    assert sum(w[0][0] == "a" for w in as_times) == 4 + 1  # runs of 6 and 3 frames
    assert sum(w[0][0] == "b" for w in as_times) == 2 + 1  # runs of 4 and 3 frames


def test_max_gap_overrides_median_rule():
    frames = _frames([("s", t) for t in (0.0, 0.1, 0.2, 0.36, 0.46, 0.56)])
    assert len(consecutive_sequences(frames, 3)) == 2  # 0.16 > 1.5 * 0.1
    assert len(consecutive_sequences(frames, 3, max_gap=0.2)) == 4
    assert consecutive_sequences(frames, 3, max_gap=0.2) == _brute_force(frames, 3, lambda steps: 0.2)


def test_edge_cases():
    frames = _frames([("x", 1.0)])
    assert consecutive_sequences(frames, 1) == [[0]]
    assert consecutive_sequences(frames, 2) == []
    assert consecutive_sequences([], 3) == []
    with pytest.raises(ValueError, match="length"):
        consecutive_sequences(frames, 0)
