"""From a camera's frames (image, cloud, K, distortion, initial extrinsic) to the arrays the
objective reads: LiDAR edge points in the initial camera frame and multi-scale attraction maps.

NumPy / OpenCV preprocessing; the results are float32 JAX arrays. What does not depend on the
extrinsics (LiDAR edges, image attraction maps: ``prepare_scene``) is done once per camera, the
rest (``build_targets``) once per calibration.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from mamv2xcalib_jax.readers.images import undistort_image
from mamv2xcalib_jax.refinement.image_features import attraction_map, image_edges, orientation_channels
from mamv2xcalib_jax.refinement.lidar_features import LidarEdges, lidar_edges
from mamv2xcalib_jax.refinement.objective import EdgePoints


# Angles between the LiDAR's and the camera's lines of sight: up to the first, an occluding contour
# is the same line for both (a pole's silhouette moves on it by its radius times the angle); beyond
# the second, depth edges are not used.
_PARALLAX_ONSET, _PARALLAX_LIMIT = np.deg2rad(5.0), np.deg2rad(15.0)


class CameraFrame(NamedTuple):
    """One image and one LiDAR cloud of a camera, with its initial extrinsic.

    Attributes:
      image: [H, W, 3] uint8 RGB (or [H, W] grey) as stored (distorted).
      points: [N, 3] or [N, 4] (x, y, z, intensity), LiDAR frame.
      intrinsics: [3, 3] K.
      lidar_to_camera: [4, 4] initial extrinsic (p_cam = R p + t).
      distortion: OpenCV coefficients [k] or None.
      rings: [N] ints, the laser of each point (a PCD's ring field), or None: read only where the
        beams are no sharp elevation cones (``lidar_features.scan_frame``).
    """

    image: np.ndarray
    points: np.ndarray
    intrinsics: np.ndarray
    lidar_to_camera: np.ndarray
    distortion: np.ndarray | None = None
    rings: np.ndarray | None = None


class CameraTargets(NamedTuple):
    """Everything the objective needs for one camera (F frames, S scales).

    Attributes:
      edges: EdgePoints, [F, N, ...] in the initial camera frames.
      maps: S arrays [F, C, h_s, w_s], attraction by orientation channel, coarse to fine.
      map_scales: S floats, map pixels per image pixel.
      sigmas: S floats, decay lengths in radians of view.
      image_size: (H, W).
    """

    edges: EdgePoints
    maps: tuple
    map_scales: tuple
    sigmas: tuple
    image_size: tuple


def frame_from_record(record) -> CameraFrame:
    """A CameraFrame from a reader's FrameRecord (its image and cloud read from disk)."""
    from mamv2xcalib_jax.readers.images import read_image
    from mamv2xcalib_jax.readers.pointcloud import read_point_cloud_with_rings

    points, rings, _ = read_point_cloud_with_rings(record.pointcloud_path, record.frame_id)
    return CameraFrame(image=read_image(record.image_path, record.frame_id), points=points,
                       intrinsics=record.intrinsics, lidar_to_camera=record.lidar_to_camera,
                       distortion=record.distortion, rings=rings)


def check_frame(frame: CameraFrame, index: int = 0) -> None:
    """Raises ValueError naming the frame and the field when a shape is wrong or a value non-finite."""
    where = f"frame {index}"
    image = np.asarray(frame.image)
    if image.ndim not in (2, 3) or min(image.shape[:2]) < 8:
        raise ValueError(f"{where}: image must be [H, W] or [H, W, 3] with H, W >= 8, got {image.shape}")
    if np.issubdtype(image.dtype, np.floating) and not np.all(np.isfinite(image)):
        raise ValueError(f"{where}: image holds NaN or inf")
    points = np.asarray(frame.points)
    if points.ndim != 2 or points.shape[1] not in (3, 4):
        raise ValueError(f"{where}: points must be [N, 3] or [N, 4], got {points.shape}")
    if frame.rings is not None and np.shape(frame.rings) != (len(points),):
        raise ValueError(f"{where}: rings must be [{len(points)}] (one per point), got {np.shape(frame.rings)}")
    for name, value, shape in (("intrinsics", frame.intrinsics, (3, 3)), ("lidar_to_camera", frame.lidar_to_camera, (4, 4))):
        value = np.asarray(value, np.float64)
        if value.shape != shape:
            raise ValueError(f"{where}: {name} must be {shape}, got {value.shape}")
        if not np.all(np.isfinite(value)):
            raise ValueError(f"{where}: {name} holds NaN or inf")
    if frame.distortion is not None and not np.all(np.isfinite(np.asarray(frame.distortion, np.float64))):
        raise ValueError(f"{where}: distortion holds NaN or inf")
    if not np.any(np.all(np.isfinite(points), axis=1)):
        raise ValueError(f"{where}: points hold no finite point")


def _in_search_cone(points_cam: np.ndarray, K: np.ndarray, height: int, width: int, margin: float) -> np.ndarray:
    """Points that some correction of up to ``margin`` radians can bring into the image. [N] bool."""
    z = points_cam[:, 2]
    horizontal = np.arctan2(points_cam[:, 0], z)
    vertical = np.arctan2(points_cam[:, 1], z)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    left, right = np.arctan2(-cx, fx), np.arctan2(width - cx, fx)
    top, bottom = np.arctan2(-cy, fy), np.arctan2(height - cy, fy)
    # Rays near or behind the camera plane never enter a forward-looking view for small margins.
    front = np.arctan2(np.linalg.norm(points_cam[:, :2], axis=1), z) < np.pi / 2 - 0.05
    return (front & (horizontal > left - margin) & (horizontal < right + margin)
            & (vertical > top - margin) & (vertical < bottom + margin))


def frame_edge_points(frame: CameraFrame, edges: LidarEdges, margin: float, resolution: float, max_points: int,
                      rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A frame's LiDAR edges in its initial camera frame: those of weight > 0 that a correction
    within ``margin`` radians can bring into view, at most ``max_points`` (drawn with probability by
    weight), in random order.

    The weights are the edge strengths, scaled by kind (see the comment in the code) and by two
    factors that follow the camera's viewpoint relative to the LiDAR (the camera centre is fixed by
    the extrinsic whatever its rotation error):
    - a contour known only to lie somewhere on a span the camera sees wider than ``resolution``
      radians tells less about the rotation: its weight is scaled by resolution / (seen span). From
      the LiDAR's own viewpoint a span is one scan step, but a camera elsewhere (a roadside camera
      above a vehicle's LiDAR) may see the gap between two beams on the ground metres long;
    - an occluding contour is a property of the viewpoint: seen from directions far apart, the
      silhouette of an object runs along other lines on it. A depth edge's weight fades linearly
      from 1 to 0 as the angle between the LiDAR's and the camera's rays to it grows from
      ``_PARALLAX_ONSET`` to ``_PARALLAX_LIMIT`` (intensity edges are painted on the surface and
      keep theirs).
    Returns: (points [M, 3], normals [M, 3], spans [M, 3], weights [M]).
    """
    T = np.asarray(frame.lidar_to_camera, np.float64)
    points = edges.points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    normals = edges.normals.astype(np.float64) @ T[:3, :3].T
    spans = edges.spans.astype(np.float64) @ T[:3, :3].T
    a, b = points - 0.5 * spans, points + 0.5 * spans
    cosine = np.sum(a * b, axis=1) / np.maximum(np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1), 1e-12)
    seen = np.arccos(np.clip(cosine, -1.0, 1.0))
    weights = edges.weights.astype(np.float64) * np.minimum(1.0, resolution / np.maximum(seen, 1e-12))
    # The LiDAR's origin is at t in the camera frame.
    from_lidar = points - T[:3, 3]
    cosine = np.sum(from_lidar * points, axis=1) / np.maximum(
        np.linalg.norm(from_lidar, axis=1) * np.linalg.norm(points, axis=1), 1e-12)
    parallax = np.arccos(np.clip(cosine, -1.0, 1.0))
    fade = np.clip((_PARALLAX_LIMIT - parallax) / (_PARALLAX_LIMIT - _PARALLAX_ONSET), 0.0, 1.0)
    weights = np.where(edges.is_depth, weights * fade, weights)
    height, width = np.asarray(frame.image).shape[:2]
    K = np.asarray(frame.intrinsics, np.float64)
    # The two kinds enter a frame's score with weights in proportion to the square root of their
    # total weight in view, not to the total itself: a road full of paint gives many intensity
    # edges, which then neither drown the fewer depth edges nor (repeated dashes) their uniqueness.
    in_view = _in_search_cone(points, K, height, width, 0.0)
    for kind in (True, False):
        total = weights[in_view & (edges.is_depth == kind)].sum()
        if total > 0:
            weights = np.where(edges.is_depth == kind, weights / np.sqrt(total), weights)
    # A point of weight 0 (a depth edge the camera sees from too far off the LiDAR's ray) cannot
    # count; left in, it would take a place of the padding or, with more points than max_points,
    # leave fewer weighted points than places to draw.
    keep = np.flatnonzero(_in_search_cone(points, K, height, width, margin) & (weights > 0))
    if len(keep) > max_points:
        p = weights[keep]
        keep = rng.choice(keep, size=max_points, replace=False, p=p / p.sum())
    else:
        keep = rng.permutation(keep)
    # In random order, so that any leading slice is a fair subsample.
    return points[keep], normals[keep], spans[keep], weights[keep]


def default_sigmas(search: float, angular_step: float, focal: float) -> tuple[float, ...]:
    """Attraction decay lengths, coarse to fine, radians, from the data alone.

    The finest is half the LiDAR's angular step (an edge point lies within half a step of its
    contour) but at least 2 pixels; the coarsest is a sixth of the search half-width (the search
    grid, one step per coarsest sigma, is then 13 steps wide) and at least twice the finest; the
    scales in between halve.
    Args: search: radians; angular_step: radians (nan: unknown, 2 pixels used); focal: pixels.
    """
    finest = 2.0 / focal
    if np.isfinite(angular_step):
        finest = max(finest, 0.5 * angular_step)
    sigmas = [max(search / 6.0, 2.0 * finest)]
    while sigmas[-1] / 2.0 >= finest * 0.999:
        sigmas.append(sigmas[-1] / 2.0)
    return tuple(float(s) for s in sigmas)


class CameraScene(NamedTuple):
    """What ``build_targets`` needs from a camera's frames that does not depend on their extrinsics:
    the LiDAR edges of each cloud and the image attraction maps. Built once per camera
    (``prepare_scene``), it serves every calibration of the camera from another start extrinsic.

    Attributes:
      lidar: F LidarEdges, in each frame's LiDAR frame.
      step: the LiDAR's median angular step, radians (nan: unknown).
      focal: pixels, sqrt(fx fy) of the first frame.
      maps, map_scales, sigmas, image_size: as CameraTargets.
      settings: (search, sigmas asked for or None, orientation_bins, use_intensity) it was built with.
    """

    lidar: tuple
    step: float
    focal: float
    maps: tuple
    map_scales: tuple
    sigmas: tuple
    image_size: tuple
    settings: tuple


def _check_frames(frames: Sequence[CameraFrame]) -> tuple[int, int]:
    """Validates the frames (``check_frame``); returns their one image size (H, W)."""
    if not frames:
        raise ValueError("no frames given")
    for index, frame in enumerate(frames):
        check_frame(frame, index)
    sizes = {np.asarray(frame.image).shape[:2] for frame in frames}
    if len(sizes) != 1:
        raise ValueError(f"all frames of a camera must share one image size, got {sorted(sizes)}")
    (height, width), = sizes
    return int(height), int(width)


def prepare_scene(frames: Sequence[CameraFrame], search: float, sigmas: Sequence[float] | None = None,
                  orientation_bins: int = 4, use_intensity: bool = True) -> CameraScene:
    """The extrinsic-independent part of ``build_targets`` (same arguments; frames' lidar_to_camera
    is not read). Raises: ValueError naming the frame and field for bad shapes or NaN / inf input."""
    height, width = _check_frames(frames)
    settings = (float(search), None if sigmas is None else tuple(float(s) for s in sigmas), int(orientation_bins),
                bool(use_intensity))
    # One camera: the first frame's focal length turns angles into pixels for all (one map size).
    K0 = np.asarray(frames[0].intrinsics, np.float64)
    focal = float(np.sqrt(K0[0, 0] * K0[1, 1]))
    edges = [lidar_edges(frame.points, use_intensity=use_intensity, rings=frame.rings) for frame in frames]
    steps = [e.angular_step for e in edges if np.isfinite(e.angular_step)]
    step = float(np.median(steps)) if steps else float("nan")
    sigmas = default_sigmas(search, step, focal) if sigmas is None else tuple(float(s) for s in sigmas)
    maps = [[] for _ in sigmas]
    scales = [None] * len(sigmas)
    # Blur away image detail finer than the scan can resolve (half its angular step).
    smoothing = max(1.0, 0.5 * step * focal) if np.isfinite(step) else 1.0
    for frame in frames:
        K = np.asarray(frame.intrinsics, np.float64)
        image = image_edges(undistort_image(np.asarray(frame.image), K, frame.distortion), smoothing)
        channels = orientation_channels(image, orientation_bins)
        for s, sigma in enumerate(sigmas):
            attraction = attraction_map(channels, sigma * focal)
            maps[s].append(attraction.values)
            scales[s] = attraction.scale
    return CameraScene(lidar=tuple(edges), step=step, focal=focal, maps=tuple(jnp.asarray(np.stack(m)) for m in maps),
                       map_scales=tuple(float(s) for s in scales), sigmas=tuple(float(s) for s in sigmas),
                       image_size=(height, width), settings=settings)


def build_targets(frames: Sequence[CameraFrame], search: float, sigmas: Sequence[float] | None = None,
                  max_points: int = 4096, orientation_bins: int = 4, use_intensity: bool = True,
                  seed: int = 0, scene: CameraScene | None = None) -> CameraTargets:
    """Edge points and attraction maps of a camera's frames (one image size for all frames).

    Args:
      frames: F CameraFrames.
      search: radians, the largest correction per axis to be tried: it selects the edge points
        that such a correction may bring into view.
      sigmas: S attraction decay lengths, radians of view, coarse to fine (pixels = sigma * focal);
        None: ``default_sigmas``.
      max_points: per frame; the edge arrays are padded to it (one shape, one compilation).
      orientation_bins: orientation channels of the maps (1: orientation ignored).
      use_intensity: also use LiDAR intensity edges.
      seed: for the subsampling of edge points.
      scene: ``prepare_scene`` of these frames with the same search, sigmas, orientation_bins and
        use_intensity (their extrinsics may differ), so that only the extrinsic-dependent part is
        computed here; None: prepared here.
    Returns: CameraTargets.
    Raises: ValueError naming the frame and field for bad shapes or NaN / inf input, or for a
      scene of other frames or settings.
    """
    if scene is None:
        scene = prepare_scene(frames, search, sigmas, orientation_bins, use_intensity)
    else:
        size = _check_frames(frames)
        asked = (float(search), None if sigmas is None else tuple(float(s) for s in sigmas), int(orientation_bins),
                 bool(use_intensity))
        if len(scene.lidar) != len(frames) or scene.image_size != size or scene.settings != asked:
            raise ValueError(f"the scene was prepared for {len(scene.lidar)} frames of {scene.image_size} with "
                             f"{scene.settings}, not {len(frames)} frames of {size} with {asked}")
    sigmas = scene.sigmas
    # A point may enter the view when turned by up to the search box's diagonal, and its attraction
    # reaches a few coarse decay lengths further.
    margin = float(np.sqrt(3.0) * search + 2.0 * sigmas[0])
    rng = np.random.default_rng(seed)
    # Contours placed to within two of the finest decay lengths count in full.
    per_frame = [frame_edge_points(frame, e, margin, 2.0 * sigmas[-1], max_points, rng)
                 for frame, e in zip(frames, scene.lidar)]
    count = max_points
    points = np.zeros((len(frames), count, 3), np.float32)
    normals = np.zeros((len(frames), count, 3), np.float32)
    spans = np.zeros((len(frames), count, 3), np.float32)
    weights = np.zeros((len(frames), count), np.float32)
    for f, (p, n, g, w) in enumerate(per_frame):
        points[f, :len(p)], normals[f, :len(p)], spans[f, :len(p)], weights[f, :len(p)] = p, n, g, w
        # Padding sits on the optical axis with weight 0, well in front of the camera.
        points[f, len(p):] = (0.0, 0.0, 10.0)
    intrinsics = np.stack([np.asarray(frame.intrinsics, np.float32) for frame in frames])
    edge_points = EdgePoints(points=jnp.asarray(points), normals=jnp.asarray(normals), spans=jnp.asarray(spans),
                             weights=jnp.asarray(weights), intrinsics=jnp.asarray(intrinsics))
    return CameraTargets(edges=edge_points, maps=scene.maps, map_scales=scene.map_scales, sigmas=scene.sigmas,
                         image_size=scene.image_size)
