"""Test-time views of a frame: crop windows the network also runs on, whose estimates are averaged.

A crop changes only the intrinsics (the principal point moves, the focal length scales with the
resize), not the camera frame, so every view's estimate is an estimate of the same correction and
the calibration averages them with the frames' (``network_estimate.average_rotation``). A window is
(top, left, bottom, right) in fractions of the image (``pipeline.DataConfig.view_crop``); None is
the whole image.
"""

from __future__ import annotations

Window = tuple[float, float, float, float]

VIEW_SETS: dict[str, tuple[Window | None, ...]] = {
    "whole": (None,),
    # The whole image and its four corners at 80 % of each side.
    "corners": (None, (0.0, 0.0, 0.8, 0.8), (0.0, 0.2, 0.8, 1.0), (0.2, 0.0, 1.0, 0.8), (0.2, 0.2, 1.0, 1.0)),
    # The whole image and two centred zooms.
    "centre": (None, (0.05, 0.05, 0.95, 0.95), (0.1, 0.1, 0.9, 0.9)),
    # The whole image and its left, right, upper and lower 70 %.
    "strips": (None, (0.0, 0.0, 1.0, 0.7), (0.0, 0.3, 1.0, 1.0), (0.0, 0.0, 0.7, 1.0), (0.3, 0.0, 1.0, 1.0)),
}
