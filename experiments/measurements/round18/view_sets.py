"""The crop windows of Round 18's view-averaging measurements: (top, left, bottom, right) fractions of
the image (``pipeline.DataConfig.view_crop``); None is the whole image."""

VIEW_SETS = {
    "whole": (None,),
    # The whole image and its four corners at 80 % of each side.
    "corners": (None, (0.0, 0.0, 0.8, 0.8), (0.0, 0.2, 0.8, 1.0), (0.2, 0.0, 1.0, 0.8), (0.2, 0.2, 1.0, 1.0)),
    # The whole image and two centred zooms.
    "centre": (None, (0.05, 0.05, 0.95, 0.95), (0.1, 0.1, 0.9, 0.9)),
    # The whole image and its left, right, upper and lower 70 %.
    "strips": (None, (0.0, 0.0, 1.0, 0.7), (0.0, 0.3, 1.0, 1.0), (0.0, 0.0, 0.7, 1.0), (0.3, 0.0, 1.0, 1.0)),
}
