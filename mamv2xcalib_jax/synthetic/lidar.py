"""The ray-cast multi-beam LiDAR (a 40-beam, Pandar40-like sensor on the ego vehicle by default;
on a roadside rig it also sees the ego vehicle). Fog and rain of the scene's conditions lose
returns, and rain adds clutter near the sensor."""

from __future__ import annotations

import dataclasses

import numpy as np

from mamv2xcalib_jax.synthetic import scene as sc
from mamv2xcalib_jax.synthetic.raycast import concatenate, intersect, select
from mamv2xcalib_jax.synthetic.texture import reflectivity


@dataclasses.dataclass(frozen=True)
class LidarConfig:
    """A spinning LiDAR: beams evenly spaced in elevation, one full revolution per frame."""

    beams: int = 40
    elevation_min_deg: float = -25.0
    elevation_max_deg: float = 15.0
    azimuth_steps: int = 1800  # 0.2 deg at 10 Hz
    min_range: float = 1.0
    max_range: float = 120.0
    range_noise: float = 0.02  # metres, standard deviation along the beam
    dropout: float = 0.05  # base probability that a return is lost
    intensity_noise: float = 2.0  # on the 0..255 scale


def beam_directions(config: LidarConfig) -> np.ndarray:
    """Unit directions [azimuth_steps * beams, 3] in the LiDAR frame (x forward, y left, z up),
    azimuth-major so that consecutive rays form narrow sectors."""
    elevation = np.deg2rad(np.linspace(config.elevation_min_deg, config.elevation_max_deg, config.beams))
    azimuth = np.arange(config.azimuth_steps) * (2 * np.pi / config.azimuth_steps)
    az, el = np.meshgrid(azimuth, elevation, indexing="ij")
    return np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], -1).reshape(-1, 3)


def scan(scene: sc.Scene, config: LidarConfig, time: float, rng: np.random.Generator) -> np.ndarray:
    """One LiDAR frame at scene ``time``: every return of the static scene and the moving cars (a
    LiDAR on the ego vehicle does not see it), with dropout, range noise and material intensity;
    in fog, returns are lost with a probability growing with range over the visibility; in rain,
    some are lost and drops near the sensor return weak points.

    Returns float32 [N, 4]: x, y, z in the LiDAR frame and integer intensity in [0, 255].
    """
    pose = sc.lidar_to_map(scene, time)
    origin = pose[:3, 3]
    ego_visible = scene.lidar_rig_to_map is not None
    geometry = select(concatenate(scene.static, sc.dynamic_geometry(scene, time, ego=ego_visible)), origin, config.max_range)
    local = beam_directions(config)
    directions = local @ pose[:3, :3].T
    hit = intersect(geometry, origin, directions, chunk=2048)
    keep = (hit.t >= config.min_range) & (hit.t <= config.max_range)
    hit = type(hit)(*(a[keep] for a in hit))
    local, directions = local[keep], directions[keep]
    points = origin + hit.t[:, None] * directions
    cosine = np.abs(np.einsum("nk,nk->n", hit.normal, directions))
    glass = scene.material[hit.object] == sc.CAR_GLASS
    lost = config.dropout + 0.5 * glass + 0.4 * (1 - cosine) ** 6 + 0.15 * (hit.t / config.max_range) ** 2
    weather = scene.conditions
    if np.isfinite(weather.fog_visibility) or weather.rain > 0:
        lost = lost + 1.0 - np.exp(-((hit.t / weather.fog_visibility) ** 2) - 0.3 * weather.rain * hit.t / config.max_range)
    survive = rng.uniform(size=len(hit.t)) >= lost
    strength = reflectivity(scene, hit, points) * (0.35 + 0.65 * cosine) * np.exp(-hit.t / 150.0)
    # Integer intensities, as the sensors report; they also let LZF (binary_compressed PCD) compress.
    intensity = np.rint(np.clip(255.0 * strength + config.intensity_noise * rng.standard_normal(len(hit.t)), 0, 255))
    ranges = hit.t + config.range_noise * rng.standard_normal(len(hit.t))
    xyz = local * ranges[:, None]
    points = np.concatenate([xyz, intensity[:, None]], axis=1)[survive]
    if weather.rain > 0:
        points = np.concatenate([points, _rain_clutter(config, weather.rain, rng)])
    return points.astype(np.float32)


def _rain_clutter(config: LidarConfig, rain: float, rng: np.random.Generator) -> np.ndarray:
    """Weak returns [M, 4] of rain drops within a few metres of the sensor (LiDAR frame)."""
    directions = beam_directions(config)
    count = int(rain * 2e-3 * len(directions))
    chosen = directions[rng.choice(len(directions), count, replace=False)]
    ranges = config.min_range + rng.exponential(2.0, count)
    intensity = np.rint(rng.uniform(0, 12, count))
    return np.concatenate([chosen * ranges[:, None], intensity[:, None]], axis=1)
