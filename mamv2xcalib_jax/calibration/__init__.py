"""Calibration of a real camera from its recordings: the network's drift estimate (and, built on it,
the refinement, the self-test and the result writers)."""
