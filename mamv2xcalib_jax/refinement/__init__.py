"""Train-free refinement of a camera's rotation: image edges against LiDAR depth and intensity
edges, a pure JAX alignment objective, optimised over so(3) (a coarse search, then Adam).

Re-exports only.
"""

from mamv2xcalib_jax.refinement.objective import EdgePoints, camera_loss, camera_score, frame_score
from mamv2xcalib_jax.refinement.optimize import RefineConfig, RefinementResult, refine_rotation
from mamv2xcalib_jax.refinement.targets import CameraFrame, build_targets, frame_from_record

__all__ = ["CameraFrame", "EdgePoints", "RefineConfig", "RefinementResult", "build_targets", "camera_loss",
           "camera_score", "frame_from_record", "frame_score", "refine_rotation"]
