"""The roadside camera: one ray per pixel centre, sun or street-light shading, shadows, haze, noise.

The static scene seen by a fixed camera is the same in every frame, so ``prepare_view`` ray-casts
and shades it once per scene; ``render`` then adds the moving cars (and their shadows) at the
frame time, which is exact, not an approximation: the result equals a full render.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mamv2xcalib_jax.synthetic import scene as sc
from mamv2xcalib_jax.synthetic.raycast import Hit, intersect
from mamv2xcalib_jax.synthetic.texture import albedo_and_emission

TILE = 64  # rays are cast in TILE x TILE pixel blocks, so each block meets few primitives
SUN = np.array([1.0, 0.95, 0.85]) * 2.2
SKY_AMBIENT = np.array([0.42, 0.5, 0.62])
NIGHT_AMBIENT = np.array([0.012, 0.014, 0.022])
LAMP = np.array([1.0, 0.8, 0.5]) * 7.0
LAMP_REACH = 40.0  # metres; farther lamps are ignored  # street-light intensity (radiance x m^2)
SHADOW_OFFSET = 1e-3  # metres along the normal, so a shadow ray does not hit its own surface


class View(NamedTuple):
    """The static part of every frame of a camera, in ray order (TILE blocks).

    directions [N, 3] (map frame, camera z = 1, so t is the depth), pixels [N] (flat pixel index
    of each ray), hit: the static scene's first hits, albedo / ambient / direct / emission [N, 3]
    (direct: sunlight after static shadows), sky [N, 3] (colour of the background along each ray),
    vignette [N] (lens fall-off of each ray's pixel).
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


def camera_rays(K: np.ndarray, camera_to_map: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Rays through the pixel centres, grouped in TILE x TILE blocks.

    Returns (origin [3], directions [H*W, 3] in the map frame with camera-frame z = 1, pixels [H*W]:
    the flat index row * width + col of each ray's pixel).
    """
    rows, cols = np.mgrid[0:height, 0:width]
    tile = (rows // TILE) * ((width + TILE - 1) // TILE) + cols // TILE
    order = np.argsort(tile.ravel(), kind="stable")
    pixels = (rows * width + cols).ravel()[order]
    u = cols.ravel()[order] + 0.5
    v = rows.ravel()[order] + 0.5
    cam = np.stack([u, v, np.ones_like(u)], 1) @ np.linalg.inv(K).T  # z = 1: K's last row is (0, 0, 1)
    return camera_to_map[:3, 3].copy(), cam @ camera_to_map[:3, :3].T, pixels


def _sky(scene: sc.Scene, directions: np.ndarray) -> np.ndarray:
    elevation = directions[:, 2] / np.linalg.norm(directions, axis=1)
    t = np.clip(elevation, 0.0, 1.0)[:, None] ** 0.5
    if scene.night:
        return (1 - t) * np.array([0.05, 0.04, 0.035]) + t * np.array([0.004, 0.005, 0.012])
    return (1 - t) * np.array([0.8, 0.85, 0.92]) + t * np.array([0.25, 0.45, 0.85])


def _lighting(scene: sc.Scene, hit: Hit, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ambient [N, 3], unshadowed direct light [N, 3]) at hits with points [N, 3]."""
    n = hit.normal
    if not scene.night:
        ambient = SKY_AMBIENT * (0.75 + 0.25 * n[:, 2:3])
        return ambient, SUN * np.maximum(n @ scene.sun, 0.0)[:, None]
    ambient = np.broadcast_to(NIGHT_AMBIENT, n.shape).copy()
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


def prepare_view(scene: sc.Scene) -> View:
    """Ray-casts and shades the static scene for the scene's roadside camera."""
    height, width = scene.image_size
    origin, directions, pixels = camera_rays(scene.intrinsics, scene.camera_to_map, height, width)
    hit = intersect(scene.static, origin, directions, chunk=TILE * TILE)
    albedo, ambient, direct, emission = _shade_static(scene, hit, _points(origin, directions, hit.t))
    off_axis = directions @ scene.camera_to_map[:3, :2]  # camera-frame x / z and y / z (z = 1)
    vignette = 1.0 / (1.0 + np.sum(off_axis**2, axis=1)) ** 2
    return View(origin, directions, pixels, hit, albedo, ambient, direct, emission, _sky(scene, directions), vignette)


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
    haze = np.exp(-distance / (350.0 if scene.night else 700.0))[:, None]
    radiance = haze * radiance + (1 - haze) * view.sky

    height, width = scene.image_size
    exposure = 1.4 if scene.night else 1.0
    linear = np.empty((height * width, 3), np.float32)
    linear[view.pixels] = radiance * (exposure * view.vignette)[:, None]
    depth = np.empty(height * width, np.float32)
    depth[view.pixels] = hit.t
    image = _sensor(linear.reshape(height, width, 3), scene.night, rng)
    return image, depth.reshape(height, width)


def _sensor(linear: np.ndarray, night: bool, rng: np.random.Generator) -> np.ndarray:
    """Gamma, shot and read noise, 8-bit quantisation. linear float32 [H, W, 3] -> uint8."""
    value = np.float32(255.0) * np.clip(linear, 0.0, 1.0) ** np.float32(1 / 2.2)
    read, shot = (3.0, 0.35) if night else (1.2, 0.12)
    noise = rng.standard_normal(value.shape, dtype=np.float32) * np.sqrt(read**2 + shot**2 * value)
    return np.clip(np.rint(value + noise), 0, 255).astype(np.uint8)
