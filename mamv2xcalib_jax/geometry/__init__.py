"""Pure, jit/vmap/grad-safe geometry: rotations, rigid transforms, projection, depth maps, the flow
of a rotation and the weighted Wahba solver that inverts it."""

from mamv2xcalib_jax.geometry.flow import (
    cell_centres,
    flow_attitude_profile,
    pixel_bearings,
    rotation_flow,
    rotation_from_flow,
)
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
    sample_rotation_perturbation,
)
from mamv2xcalib_jax.geometry.transforms import (
    compose_transforms,
    invert_transform,
    make_transform,
    rotate_points,
    transform_points,
)
from mamv2xcalib_jax.geometry.wahba import (
    WahbaSolution,
    attitude_profile,
    davenport_matrix,
    fuse_attitude_profiles,
    solve_attitude_profile,
    top_eigenvector,
    wahba,
)

__all__ = [
    "attitude_profile",
    "cell_centres",
    "compose_transforms",
    "davenport_matrix",
    "depth_map",
    "euler_xyz_to_matrix",
    "flow_attitude_profile",
    "fuse_attitude_profiles",
    "in_view",
    "invert_transform",
    "make_transform",
    "matrix_to_euler_xyz",
    "matrix_to_quaternion",
    "matrix_to_roll_pitch_yaw",
    "mean_quaternion",
    "normalize_quaternion",
    "perturbed_depth",
    "pixel_bearings",
    "project_points",
    "quaternion_conjugate",
    "quaternion_multiply",
    "quaternion_to_matrix",
    "rotate_points",
    "rotation_angle",
    "rotation_flow",
    "rotation_from_flow",
    "rotation_homography",
    "sample_rotation_perturbation",
    "scale_intrinsics",
    "solve_attitude_profile",
    "top_eigenvector",
    "transform_points",
    "wahba",
    "WahbaSolution",
]
