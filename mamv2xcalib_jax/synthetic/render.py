"""The camera: one ray per pixel centre, sun or street-light shading, shadows, haze, noise.

The static scene seen by a fixed camera is the same in every frame, so ``prepare_view`` ray-casts
and shades it once per scene; ``render`` then adds the moving cars (and their shadows) at the
frame time, which is exact, not an approximation: the result equals a full render. A camera on
the ego vehicle moves, so its view is prepared per frame (``prepare_view(scene, camera_pose)``).
The scene's ``Conditions`` set the light, the air and the sensor; a lens with distortion
casts each pixel's ray through its undistorted position, so the reader's ``cv2.undistort``
returns the pinhole image of K.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from mamv2xcalib_jax.synthetic import scene as sc
from mamv2xcalib_jax.synthetic.raycast import Hit, intersect
from mamv2xcalib_jax.synthetic.texture import albedo_and_emission

TILE = 64  # rays are cast in TILE x TILE pixel blocks, so each block meets few primitives
LAMP = np.array([1.0, 0.8, 0.5]) * 7.0
LAMP_REACH = 40.0  # metres; farther lamps are ignored  # street-light intensity (radiance x m^2)
SHADOW_OFFSET = 1e-3  # metres along the normal, so a shadow ray does not hit its own surface


class View(NamedTuple):
    """The static part of every frame of a camera, in ray order (TILE blocks).

    directions [N, 3] (map frame, camera z = 1, so t is the depth), pixels [N] (flat pixel index
    of each ray), hit: the static scene's first hits, albedo / ambient / direct / emission [N, 3]
    (direct: sunlight after static shadows), sky [N, 3] (colour of the background along each ray),
    vignette [N] (lens fall-off of each ray's pixel), glare [N, 3] (veiling glare of the sun, added
    to the exposed image) or None.
    """

    origin: np.ndarray
    directions: np.ndarray
    pixels: np.ndarray
    hit: Hit
    albedo: np.ndarray
    ambient: np.ndarray
    direct: np.ndarray
    emission: np.ndarray
    sky: np.ndarray
    vignette: np.ndarray
    glare: np.ndarray | None


def camera_rays(K: np.ndarray, camera_to_map: np.ndarray, height: int, width: int,
                distortion: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays through the pixel centres, grouped in TILE x TILE blocks.

    With ``distortion`` ([5] OpenCV coefficients), each pixel centre is first undistorted
    (cv2.undistortPoints, iterated to convergence), so the ray is the one a lens with that
    distortion images there.

    Returns (origin [3], directions [H*W, 3] in the map frame with camera-frame z = 1, pixels [H*W]:
    the flat index row * width + col of each ray's pixel).
    """
    rows, cols = np.mgrid[0:height, 0:width]
    tile = (rows // TILE) * ((width + TILE - 1) // TILE) + cols // TILE
    order = np.argsort(tile.ravel(), kind="stable")
    pixels = (rows * width + cols).ravel()[order]
    u = cols.ravel()[order] + 0.5
    v = rows.ravel()[order] + 0.5
    if distortion is None:
        cam = np.stack([u, v, np.ones_like(u)], 1) @ np.linalg.inv(K).T  # z = 1: K's last row is (0, 0, 1)
    else:
        criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-10)
        undistorted = cv2.undistortPoints(np.stack([u, v], 1)[:, None, :], K, np.asarray(distortion, np.float64),
                                          criteria=criteria)[:, 0].astype(np.float64)
        cam = np.concatenate([undistorted, np.ones((len(u), 1))], 1)
    return camera_to_map[:3, 3].copy(), cam @ camera_to_map[:3, :3].T, pixels


def _sky(scene: sc.Scene, directions: np.ndarray) -> np.ndarray:
    elevation = directions[:, 2] / np.linalg.norm(directions, axis=1)
    t = np.clip(elevation, 0.0, 1.0)[:, None] ** 0.5
    return (1 - t) * scene.conditions.sky_horizon + t * scene.conditions.sky_zenith


def _glare(scene: sc.Scene, origin: np.ndarray, directions: np.ndarray) -> np.ndarray | None:
    """Veiling glare [N, 3] of a sun above the horizon that the static scene does not hide: a
    sharp core and a wide halo around its direction (also when it is just outside the view)."""
    strength = scene.conditions.glare
    if scene.night or strength <= 0 or scene.sun[2] <= 0:
        return None
    if np.isfinite(intersect(scene.static, origin[None], scene.sun, ground=False).t[0]):
        strength *= 0.15  # the sun is behind a building or a tree: only the halo's scatter is left
    cosine = np.clip((directions @ scene.sun) / np.linalg.norm(directions, axis=1), -1.0, 1.0)
    angle = np.arccos(cosine)
    profile = 4.0 * np.exp(-angle / 0.03) + 0.35 * np.exp(-angle / 0.35)
    return strength * profile[:, None] * scene.conditions.sun / np.max(scene.conditions.sun)


def _lighting(scene: sc.Scene, hit: Hit, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ambient [N, 3], unshadowed direct light [N, 3]) at hits with points [N, 3]."""
    n = hit.normal
    if not scene.night:
        ambient = scene.conditions.ambient * (0.75 + 0.25 * n[:, 2:3])
        return ambient, scene.conditions.sun * np.maximum(n @ scene.sun, 0.0)[:, None]
    ambient = np.broadcast_to(scene.conditions.ambient, n.shape).copy()
    for start in range(0, len(points), 16384):
        p, nn = points[start : start + 16384], n[start : start + 16384]
        gap = np.maximum(np.maximum(p.min(axis=0) - scene.lamps, scene.lamps - p.max(axis=0)), 0.0)
        lamps = scene.lamps[np.linalg.norm(gap, axis=1) < LAMP_REACH]
        to_lamp = lamps[None, :, :] - p[:, None, :]  # [n, L, 3]
        dist2 = np.einsum("nlk,nlk->nl", to_lamp, to_lamp)
        cosine = np.maximum(np.einsum("nlk,nk->nl", to_lamp, nn), 0.0) / np.sqrt(dist2)
        ambient[start : start + 16384] += (cosine / (dist2 + 1.0)).sum(axis=1, keepdims=True) * LAMP
    return ambient, np.zeros_like(n)


def _shadowed(geometry, hit: Hit, points: np.ndarray, sun: np.ndarray, ground: bool) -> np.ndarray:
    """Whether each hit point [N, 3] is shadowed from the sun by geometry."""
    origins = points + SHADOW_OFFSET * hit.normal
    return np.isfinite(intersect(geometry, origins, sun, ground=ground, chunk=TILE * TILE).t)


def _shade_static(scene: sc.Scene, hit: Hit, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """albedo, ambient, direct (after shadows by the static scene), emission, each [N, 3]."""
    albedo, emission = albedo_and_emission(scene, hit, points)
    ambient, direct = _lighting(scene, hit, points)
    lit = np.isfinite(hit.t) & (direct.max(axis=1) > 0)
    if lit.any():
        shadow = np.zeros(len(hit.t), bool)
        sub = Hit(*(a[lit] for a in hit))
        shadow[lit] = _shadowed(scene.static, sub, points[lit], scene.sun, ground=False)
        direct[shadow] = 0.0
    return albedo, ambient, direct, emission


def _points(origin: np.ndarray, directions: np.ndarray, t: np.ndarray) -> np.ndarray:
    return origin + np.where(np.isfinite(t), t, 0.0)[:, None] * directions


def prepare_view(scene: sc.Scene, camera_to_map: np.ndarray | None = None) -> View:
    """Ray-casts and shades the static scene for the scene's camera at pose ``camera_to_map``
    ([4, 4]; default: the roadside camera's fixed ``scene.camera_to_map``)."""
    height, width = scene.image_size
    pose = scene.camera_to_map if camera_to_map is None else camera_to_map
    origin, directions, pixels = camera_rays(scene.intrinsics, pose, height, width, scene.distortion)
    hit = intersect(scene.static, origin, directions, chunk=TILE * TILE)
    albedo, ambient, direct, emission = _shade_static(scene, hit, _points(origin, directions, hit.t))
    off_axis = directions @ pose[:3, :2]  # camera-frame x / z and y / z (z = 1)
    vignette = 1.0 / (1.0 + np.sum(off_axis**2, axis=1)) ** 2
    return View(origin, directions, pixels, hit, albedo, ambient, direct, emission, _sky(scene, directions), vignette,
                _glare(scene, origin, directions))


def render(scene: sc.Scene, view: View, time: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """Renders the camera image at scene ``time`` (static scene + moving cars + the ego car).

    Returns (image uint8 [H, W, 3] RGB, depth float32 [H, W]: camera z of the surface seen through
    each pixel centre, inf where the ray meets no surface).
    """
    dynamic = sc.dynamic_geometry(scene, time, ego=True)
    moving = intersect(dynamic, view.origin, view.directions, ground=False, chunk=TILE * TILE)
    front = moving.t < view.hit.t
    hit = Hit(*(np.where(front if m.ndim == 1 else front[:, None], m, s) for m, s in zip(moving, view.hit)))
    points = _points(view.origin, view.directions, hit.t)
    albedo, ambient, direct, emission = (a.copy() for a in (view.albedo, view.ambient, view.direct, view.emission))
    if front.any():
        sub = Hit(*(a[front] for a in hit))
        albedo[front], ambient[front], direct[front], emission[front] = _shade_static(scene, sub, points[front])
    lit = np.isfinite(hit.t) & (direct.max(axis=1) > 0)
    if lit.any():
        sub = Hit(*(a[lit] for a in hit))
        by_cars = np.zeros(len(hit.t), bool)
        by_cars[lit] = _shadowed(dynamic, sub, points[lit], scene.sun, ground=False)
        direct[by_cars] = 0.0
    radiance = albedo * (ambient + direct) + emission
    distance = np.where(np.isfinite(hit.t), hit.t * np.linalg.norm(view.directions, axis=1), np.inf)
    conditions = scene.conditions
    haze = np.exp(-distance / conditions.haze_distance)[:, None]
    radiance = haze * radiance + (1 - haze) * view.sky
    if view.glare is not None:
        radiance = radiance + view.glare

    height, width = scene.image_size
    linear = np.empty((height * width, 3), np.float32)
    linear[view.pixels] = radiance * (conditions.exposure * view.vignette)[:, None]
    depth = np.empty(height * width, np.float32)
    depth[view.pixels] = hit.t
    linear = linear.reshape(height, width, 3)
    if conditions.rain > 0:
        linear = _rain_streaks(linear, conditions.rain, rng)
    image = _sensor(linear, scene.night, conditions.noise_scale, rng)
    return image, depth.reshape(height, width)


def _rain_streaks(linear: np.ndarray, rain: float, rng: np.random.Generator) -> np.ndarray:
    """Falling drops seen as short bright slanted streaks, blurred and blended over the image.

    linear float32 [H, W, 3] -> [H, W, 3]; rain in (0, 1] sets the drop count and their opacity."""
    height, width = linear.shape[:2]
    scale = np.hypot(height, width) / 100.0  # streak lengths in units of the image diagonal
    count = int(rain * 0.006 * height * width)
    slant = rng.uniform(-0.35, 0.35)
    start = rng.uniform((0, 0), (width, height), (count, 2))
    length = rng.uniform(1.5, 5.0, count) * scale
    end = start + length[:, None] * np.stack([np.full(count, np.sin(slant)), np.full(count, np.cos(slant))], 1)
    mask = np.zeros((height, width), np.float32)
    thickness = max(1, int(round(0.15 * scale)))
    for a, b, strength in zip(start, end, rng.uniform(0.3, 1.0, count)):
        cv2.line(mask, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), float(strength), thickness, cv2.LINE_AA)
    mask = cv2.GaussianBlur(mask, (0, 0), 0.5 * thickness)[..., None] * np.float32(0.3 + 0.4 * rain)
    drop = np.maximum(linear.mean(axis=2, keepdims=True), np.float32(0.15)) * np.float32(2.0)  # drops scatter the ambient light
    return (1 - mask) * linear + mask * drop


def _sensor(linear: np.ndarray, night: bool, noise_scale: float, rng: np.random.Generator) -> np.ndarray:
    """Gamma, shot and read noise (times noise_scale), 8-bit quantisation. linear float32 [H, W, 3] -> uint8."""
    value = np.float32(255.0) * np.clip(linear, 0.0, 1.0) ** np.float32(1 / 2.2)
    read, shot = (3.0, 0.35) if night else (1.2, 0.12)
    noise = rng.standard_normal(value.shape, dtype=np.float32) * np.sqrt((noise_scale * read) ** 2 + (noise_scale * shot) ** 2 * value)
    return np.clip(np.rint(value + noise), 0, 255).astype(np.uint8)
