"""Where the real cameras sit over the road: the ground plane of each recorded cloud in the camera
frame (reference extrinsic; RANSAC over the points below the camera), giving the camera's height
above it and its pitch and roll against it, beside the randomised world's vehicle-camera ranges.

    .venv/bin/python experiments/measurements/round18/real_mounts.py
"""

import numpy as np

from mamv2xcalib_jax.readers import load_frames
from mamv2xcalib_jax.readers.pointcloud import read_point_cloud
from mamv2xcalib_jax.synthetic.config import RANDOMISED_DOMAIN


def ground_plane(points: np.ndarray, rng: np.random.Generator, iterations: int = 2000, tolerance: float = 0.05):
    """(unit normal n pointing up, offset d) of the plane n.p = d with the most points within tolerance."""
    best, best_count = None, -1
    for _ in range(iterations):
        a, b, c = points[rng.choice(len(points), 3, replace=False)]
        n = np.cross(b - a, c - a)
        if np.linalg.norm(n) < 1e-9:
            continue
        n /= np.linalg.norm(n)
        count = np.count_nonzero(np.abs((points - a) @ n) < tolerance)
        if count > best_count:
            best, best_count = (n, float(n @ a)), count
    n, d = best
    inliers = points[np.abs(points @ n - d) < tolerance]
    centre = inliers.mean(axis=0)
    n = np.linalg.svd(inliers - centre)[2][-1]  # least squares on the inliers
    return (n, float(n @ centre)), len(inliers)


for record in load_frames("../shared/data/real/pjlab_opencalib"):
    xyz = read_point_cloud(record.pointcloud_path)[:, :3].astype(np.float64)
    T = record.lidar_to_camera
    cam = xyz @ T[:3, :3].T + T[:3, 3]
    # Camera frame: x right, y down, z forward. Ground candidates: ahead, 0.5-3.5 m below the camera.
    near = cam[(cam[:, 2] > 3) & (cam[:, 2] < 40) & (cam[:, 1] > 0.5) & (cam[:, 1] < 3.5) & (np.abs(cam[:, 0]) < 10)]
    (n, d), inliers = ground_plane(near, np.random.default_rng(0))
    if n[1] > 0:  # make n point up (towards -y, the camera's up)
        n, d = -n, -d
    height = -d  # the camera (origin) lies on the up side of the plane n.p = d
    # Tilted down by p, the camera sees the up direction at (0, -cos p, -sin p).
    pitch = -np.degrees(np.arcsin(n[2]))
    roll = np.degrees(np.arctan2(n[0], -n[1]))
    lidar = T[:3, 3]  # the LiDAR's origin in the camera frame
    print(f"{record.camera_name}: {inliers} ground points of {len(near)}: camera {height:.2f} m above the road, "
          f"pitch {pitch:+.2f} deg (down +), roll {roll:+.2f} deg; LiDAR {float(lidar @ n - d):.2f} m above the road, "
          f"{np.linalg.norm(lidar):.2f} m from the camera")
domain = RANDOMISED_DOMAIN
lidar_low, lidar_high = (0.35 + h for h in domain.vehicle_lidar_height)
print(f"randomised world, vehicle cameras: {domain.vehicle_camera_height[0]}-{domain.vehicle_camera_height[1]} m, "
      f"pitch {domain.vehicle_camera_pitch_deg[0]:+.0f} to {domain.vehicle_camera_pitch_deg[1]:+.0f} deg down, roll within +-1 deg; "
      f"vehicle LiDAR {lidar_low:.2f}-{lidar_high:.2f} m above the road")
