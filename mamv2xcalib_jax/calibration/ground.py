"""The ground plane of a LiDAR cloud seen from a camera, and rotations about its normal.

A rotation of the camera about the ground's normal (through the camera centre) maps the ground
plane onto itself, so a depth map's ground looks the same before and after it: the one rotation a
network that reads the perturbation off the ground cannot see. For a level camera it is a pan
about the image's vertical; for a roadside camera pitched 20 deg down it is 20 deg away from that.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.geometry import axis_angle_to_matrix

CAMERA_UP = np.array([0.0, -1.0, 0.0])  # camera frame: x right, y down, z forward


class GroundPlane(NamedTuple):
    """normal: [3] unit, pointing from the ground towards the camera; height: the camera centre's
    distance above the plane (m); inliers: the points within the tolerance; candidates: the points
    the fit chose from."""

    normal: np.ndarray
    height: float
    inliers: int
    candidates: int


def fit_ground_plane(points: np.ndarray, up: np.ndarray = CAMERA_UP, max_tilt_deg: float = 45.0,
                     tolerance_m: float = 0.05, min_height_m: float = 0.3, max_range_m: float = 40.0,
                     hypotheses: int = 1000, max_points: int = 8000, min_inliers: int = 200,
                     seed: int = 0) -> GroundPlane | None:
    """The plane with the most points within ``tolerance_m`` among planes whose upward normal lies
    within ``max_tilt_deg`` of ``up`` and that pass at least ``min_height_m`` below the camera
    (RANSAC over ``hypotheses`` point triples, then least squares on the inliers).

    points: [N, 3] (or [N, >3], the first three used) in the camera frame, the camera at the origin;
    up: [3] the camera frame's guess of up (default: the image's up, -y). Only points in front of
    the camera (z > 0) within ``max_range_m`` are candidates, thinned by an even stride to fewer
    than twice ``max_points``. Deterministic for a seed. Returns None when fewer than ``min_inliers`` points lie on
    the best plane (no ground in view, or too few points).
    """
    xyz = np.asarray(points, np.float64)
    if xyz.ndim != 2 or xyz.shape[1] < 3:
        raise ValueError(f"points must be [N, 3] or [N, >3], got shape {xyz.shape}")
    xyz = xyz[:, :3]
    xyz = xyz[np.all(np.isfinite(xyz), axis=1)]
    up = np.asarray(up, np.float64) / np.linalg.norm(up)
    xyz = xyz[(xyz[:, 2] > 0) & (np.linalg.norm(xyz, axis=1) < max_range_m)]
    xyz = xyz[:: max(1, len(xyz) // max_points)]
    if len(xyz) < max(3, min_inliers):
        return None
    rng = np.random.default_rng(seed)
    triples = xyz[rng.integers(0, len(xyz), size=(hypotheses, 3))]
    normals = np.cross(triples[:, 1] - triples[:, 0], triples[:, 2] - triples[:, 0])
    lengths = np.linalg.norm(normals, axis=1)
    usable = lengths > 1e-9
    normals = normals[usable] / lengths[usable, None]
    normals[normals @ up < 0] *= -1.0
    heights = -np.einsum("hk,hk->h", normals, triples[usable, 0])  # n.p + h = 0 on the plane
    keep = (normals @ up >= np.cos(np.deg2rad(max_tilt_deg))) & (heights >= min_height_m)
    if not keep.any():
        return None
    normals, heights = normals[keep], heights[keep]
    counts = (np.abs(xyz @ normals.T + heights) < tolerance_m).sum(axis=0)
    best = int(np.argmax(counts))
    inliers = xyz[np.abs(xyz @ normals[best] + heights[best]) < tolerance_m]
    if len(inliers) < min_inliers:
        return None
    centre = inliers.mean(axis=0)
    normal = np.linalg.svd(inliers - centre, full_matrices=False)[2][-1]
    normal = normal if normal @ up > 0 else -normal
    return GroundPlane(normal, float(-normal @ centre), len(inliers), len(xyz))


def rotation_about(axis: np.ndarray, angle_deg: float) -> np.ndarray:
    """[3, 3] float64 rotation by ``angle_deg`` about the unit ``axis`` [3] (right-handed; for the
    camera's y axis, left-multiplied onto an extrinsic it turns the view left or right)."""
    axis = np.asarray(axis, np.float64)
    with jax.enable_x64(True):
        vector = jnp.asarray(axis / np.linalg.norm(axis) * np.deg2rad(angle_deg), jnp.float64)
        return np.asarray(axis_angle_to_matrix(vector), np.float64)
