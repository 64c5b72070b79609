"""Pure, jit/vmap/grad-safe geometry: rotations, rigid transforms, projection, depth maps."""

from mamv2xcalib_jax.geometry.projection import (
    depth_map,
    in_view,
    perturbed_depth,
    project_points,
    rotation_homography,
    scale_intrinsics,
)
from mamv2xcalib_jax.geometry.rotations import (
    euler_xyz_to_matrix,
    matrix_to_euler_xyz,
    matrix_to_quaternion,
    matrix_to_roll_pitch_yaw,
    mean_quaternion,
    normalize_quaternion,
    quaternion_conjugate,
    quaternion_multiply,
    quaternion_to_matrix,
    rotation_angle,
    safe_norm,
    sample_rotation_perturbation,
)
from mamv2xcalib_jax.geometry.transforms import (
    compose_transforms,
    invert_transform,
    make_transform,
    rotate_points,
    transform_points,
)

__all__ = [
    "compose_transforms",
    "depth_map",
    "euler_xyz_to_matrix",
    "in_view",
    "invert_transform",
    "make_transform",
    "matrix_to_euler_xyz",
    "matrix_to_quaternion",
    "matrix_to_roll_pitch_yaw",
    "mean_quaternion",
    "normalize_quaternion",
    "perturbed_depth",
    "project_points",
    "quaternion_conjugate",
    "quaternion_multiply",
    "quaternion_to_matrix",
    "rotate_points",
    "rotation_angle",
    "rotation_homography",
    "safe_norm",
    "sample_rotation_perturbation",
    "scale_intrinsics",
    "transform_points",
]
