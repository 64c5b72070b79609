"""A tiny ray-cast street for the refinement tests: boxes (poles, cars, walls) on a ground plane
with painted lane lines, seen by a spinning LiDAR and a pinhole camera whose true extrinsic is
known exactly."""

from __future__ import annotations

import numpy as np

from mamv2xcalib_jax.refinement.targets import CameraFrame

GROUND_Z = -1.7  # LiDAR frame: x forward, y left, z up
SKY = np.array([0.80, 0.85, 0.92])
ASPHALT, PAINT = 0.30, 0.95
ASPHALT_REFLECTIVITY, PAINT_REFLECTIVITY = 12.0, 180.0
# LiDAR (x forward, y left, z up) -> camera (x right, y down, z forward), camera 20 cm ahead of it.
LIDAR_TO_CAMERA = np.array([[0.0, -1.0, 0.0, 0.05], [0.0, 0.0, -1.0, -0.10], [1.0, 0.0, 0.0, -0.20], [0, 0, 0, 1.0]])
K = np.array([[400.0, 0.0, 240.0], [0.0, 400.0, 160.0], [0.0, 0.0, 1.0]])
HEIGHT, WIDTH = 320, 480


def street(seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, float]]:
    """Boxes (lo [3], hi [3], RGB colour [3], reflectivity), jittered by the seed."""
    rng = np.random.default_rng(seed)
    boxes = []

    def add(x, y, size, colour, reflectivity):
        lo = np.array([x, y, GROUND_Z])
        boxes.append((lo, lo + np.asarray(size, float), np.asarray(colour, float), reflectivity))

    for x, y in ((12, -4.5), (19, 5.0), (27, -6.0), (9, 6.5)):  # poles
        add(x + rng.uniform(-1, 1), y + rng.uniform(-0.5, 0.5), (0.25, 0.25, 6.0), (0.25, 0.25, 0.28), 40.0)
    for x, y, colour in ((9, 1.2, (0.7, 0.1, 0.1)), (21, -3.0, (0.1, 0.2, 0.6)), (15, -7.5, (0.85, 0.85, 0.8))):  # cars
        add(x + rng.uniform(-1, 1), y + rng.uniform(-0.3, 0.3), (4.5, 1.8, 1.5), colour, 60.0)
    add(40 + rng.uniform(-2, 2), -16.0, (2.0, 12.0, 9.0), (0.55, 0.5, 0.45), 30.0)  # buildings
    add(36 + rng.uniform(-2, 2), 6.0, (2.0, 14.0, 7.0), (0.45, 0.5, 0.55), 30.0)
    return boxes


def raycast(origin: np.ndarray, directions: np.ndarray, boxes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Nearest hit along each ray: (distance [M] (inf: sky), object [M] (-1 ground, -2 sky),
    normal axis [M] (0, 1, 2; the ground's is 2))."""
    m = len(directions)
    best = np.full(m, np.inf)
    hit = np.full(m, -2)
    axis = np.full(m, 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        down = directions[:, 2] < 0
        t_ground = np.where(down, (GROUND_Z - origin[2]) / directions[:, 2], np.inf)
        best = np.where(t_ground > 0, t_ground, best)
        hit = np.where(np.isfinite(best), -1, hit)
        for index, (lo, hi, _, _) in enumerate(boxes):
            t1 = (lo - origin) / directions
            t2 = (hi - origin) / directions
            near = np.nanmax(np.minimum(t1, t2), axis=1)
            far = np.nanmin(np.maximum(t1, t2), axis=1)
            closer = (far >= near) & (near > 1e-6) & (near < best)
            best = np.where(closer, near, best)
            hit = np.where(closer, index, hit)
            axis = np.where(closer, np.nanargmax(np.minimum(t1, t2), axis=1), axis)
    return best, hit, axis


def _paint(points: np.ndarray) -> np.ndarray:
    """Lane lines on the ground at y = +-1.9 m (15 cm wide) and a stop line at x = 7 m. [M] bool."""
    lane = np.abs(np.abs(points[:, 1]) - 1.9) < 0.075
    stop = (np.abs(points[:, 0] - 7.0) < 0.2) & (np.abs(points[:, 1]) < 1.9)
    return (lane | stop) & (points[:, 0] > 3)


def lidar_scan(boxes, beams: int = 64, elevation_deg=(-16.0, 8.0), azimuth_step_deg: float = 0.2,
               azimuth_half_deg: float = 80.0, seed: int = 0) -> np.ndarray:
    """A spinning scan of the front sector: [N, 4] (x, y, z, intensity), LiDAR frame, 1 cm range noise."""
    rng = np.random.default_rng(seed)
    elevation = np.deg2rad(np.linspace(*elevation_deg, beams))
    azimuth = np.deg2rad(np.arange(-azimuth_half_deg, azimuth_half_deg, azimuth_step_deg))
    az, el = np.meshgrid(azimuth, elevation, indexing="ij")
    directions = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)
    distance, hit, _ = raycast(np.zeros(3), directions, boxes)
    returned = np.isfinite(distance) & (distance < 120.0)
    distance = distance[returned] + rng.normal(0.0, 0.01, returned.sum())
    points = directions[returned] * distance[:, None]
    hit = hit[returned]
    reflectivity = np.array([boxes[h][3] if h >= 0 else ASPHALT_REFLECTIVITY for h in hit])
    reflectivity = np.where((hit == -1) & _paint(points), PAINT_REFLECTIVITY, reflectivity)
    intensity = reflectivity + rng.normal(0.0, 1.0, len(points))
    return np.concatenate([points, np.maximum(intensity, 0.0)[:, None]], axis=1).astype(np.float32)


def render(boxes, lidar_to_camera: np.ndarray = LIDAR_TO_CAMERA, seed: int = 0) -> np.ndarray:
    """The camera image of the street: uint8 [HEIGHT, WIDTH, 3] RGB, shaded faces, mild noise."""
    R, t = lidar_to_camera[:3, :3], lidar_to_camera[:3, 3]
    centre = -R.T @ t
    u, v = np.meshgrid(np.arange(WIDTH) + 0.5, np.arange(HEIGHT) + 0.5)
    rays = np.stack([u, v, np.ones_like(u)], -1).reshape(-1, 3) @ np.linalg.inv(K).T
    directions = rays @ R  # camera -> LiDAR frame: R^T d, row-wise
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    distance, hit, axis = raycast(centre, directions, boxes)
    colour = np.tile(SKY, (len(hit), 1))
    ground = hit == -1
    ground_points = centre + directions[ground] * distance[ground, None]
    colour[ground] = np.where(_paint(ground_points)[:, None], PAINT, ASPHALT)
    shade = np.array([0.75, 0.55, 1.0])  # faces facing x, y, z
    for index, (_, _, box_colour, _) in enumerate(boxes):
        on = hit == index
        colour[on] = box_colour * shade[axis[on]][:, None]
    noise = np.random.default_rng(seed).normal(0.0, 0.01, colour.shape)
    return (np.clip(colour + noise, 0, 1) * 255).astype(np.uint8).reshape(HEIGHT, WIDTH, 3)


def street_frame(seed: int = 0) -> CameraFrame:
    """A CameraFrame of the street with its true extrinsic."""
    boxes = street(seed)
    return CameraFrame(image=render(boxes, seed=seed), points=lidar_scan(boxes, seed=seed), intrinsics=K.copy(),
                       lidar_to_camera=LIDAR_TO_CAMERA.copy(), distortion=None)


def rotated_start(frame: CameraFrame, R_error: np.ndarray) -> CameraFrame:
    """The frame with its extrinsic turned about the camera centre: [R_error R | R_error t]."""
    T = np.array(frame.lidar_to_camera, np.float64)
    T[:3, :3] = R_error @ T[:3, :3]
    T[:3, 3] = R_error @ T[:3, 3]
    return frame._replace(lidar_to_camera=T)
