"""Procedural surface textures: the albedo the camera shades and the LiDAR's reflectivity reads.

Textures are functions of the hit point (world and primitive-local coordinates) and of the object,
so a surface looks the same in every frame and from every sensor.
"""

from __future__ import annotations

import numpy as np

from mamv2xcalib_jax.synthetic import scene as sc
from mamv2xcalib_jax.synthetic.raycast import Hit

WHITE_PAINT = np.array([0.85, 0.85, 0.82])
YELLOW_PAINT = np.array([0.8, 0.62, 0.1])
GLASS = np.array([0.07, 0.09, 0.12])


def hash_noise(*coords: np.ndarray, salt: int = 0) -> np.ndarray:
    """Deterministic white noise in [0, 1) of integer lattice coordinates (same shapes)."""
    h = np.full(np.shape(coords[0]), (salt * 0x9E3779B1 + 0x7F4A7C15) & 0xFFFFFFFF, np.uint64)
    for k, c in enumerate(coords):
        h ^= (np.asarray(c).astype(np.int64).astype(np.uint64) + np.uint64(k * 0x85EBCA6B)) * np.uint64(0x27D4EB2F165667C5)
        h ^= h >> np.uint64(29)
        h *= np.uint64(0xBF58476D1CE4E5B9)
        h ^= h >> np.uint64(32)
    return (h >> np.uint64(40)).astype(np.float64) / float(1 << 24)


def _fractal(x: np.ndarray, y: np.ndarray, cell: float, salt: int) -> np.ndarray:
    """Two octaves of blocky noise in [0, 1) on the plane."""
    fine = hash_noise(np.floor(x / cell), np.floor(y / cell), salt=salt)
    coarse = hash_noise(np.floor(x / (8 * cell)), np.floor(y / (8 * cell)), salt=salt + 1)
    return 0.6 * fine + 0.4 * coarse


def _road_markings(scene: sc.Scene, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(white, yellow) paint masks on the ground at map (x, y)."""
    hw_a, hw_b = scene.half_widths
    white = np.zeros(x.shape, bool)
    yellow = np.zeros(x.shape, bool)
    for along, across, half, cross_half, lanes in ((x, y, hw_a, hw_b, scene.lanes[0]), (y, x, hw_b, hw_a, scene.lanes[1])):
        on_road = (np.abs(across) < half) & (np.abs(along) > cross_half)
        lanes_edge = lanes * sc.LANE_WIDTH
        yellow |= on_road & (np.abs(np.abs(across) - 0.12) < 0.08) & (np.abs(along) > cross_half + 4)
        edge = np.abs(np.abs(across) - lanes_edge) < 0.08
        divider = np.zeros(x.shape, bool)
        for k in range(1, lanes):
            divider |= np.abs(np.abs(across) - k * sc.LANE_WIDTH) < 0.07
        dashed = divider & (np.mod(along, 9.0) < 3.0)
        distance = np.abs(along) - cross_half
        crossing = (distance > 1.0) & (distance < 4.0) & (np.mod(across, 1.2) < 0.6) & (np.abs(across) < half - 0.3)
        # Stop line across the lanes that drive towards the crossing (right-hand traffic).
        incoming = np.sign(across) == -np.sign(along)
        stop = (np.abs(distance - 4.8) < 0.2) & incoming & (np.abs(across) < lanes_edge) & (np.abs(across) > 0.25)
        white |= on_road & (((edge | dashed) & (distance > 5)) | crossing | stop)
    return white, yellow


def albedo_and_emission(scene: sc.Scene, hit: Hit, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Linear RGB albedo [N, 3] and night emission [N, 3] of hits (points [N, 3], map frame).

    Rays that hit nothing get albedo 0. Emission (lit windows, lamps, car lights) is non-zero only
    in night scenes.
    """
    n = len(hit.t)
    obj = np.maximum(hit.object, 0)
    material = np.where(hit.object >= 0, scene.material[obj], -1)
    albedo = scene.colour[obj].copy()
    emission = np.zeros((n, 3))
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    lx, ly, lz = hit.local[:, 0], hit.local[:, 1], hit.local[:, 2]

    rows = material == sc.GROUND
    if rows.any():
        grain = _fractal(x[rows], y[rows], 0.15, salt=1)
        base = (0.21 + 0.07 * grain)[:, None] * np.array([1.0, 1.0, 1.04])
        white, yellow = _road_markings(scene, x[rows], y[rows])
        base = np.where(white[:, None], WHITE_PAINT * (0.85 + 0.15 * grain[:, None]), base)
        albedo[rows] = np.where(yellow[:, None], YELLOW_PAINT, base) * scene.conditions.surface_tint

    rows = material == sc.BLOCK
    if rows.any():
        hw_a, hw_b = scene.half_widths
        kerb = np.minimum(np.abs(y[rows]) - hw_a, np.abs(x[rows]) - hw_b)
        top = hit.normal[rows, 2] > 0.5
        tiles = (np.mod(x[rows], 0.6) < 0.03) | (np.mod(y[rows], 0.6) < 0.03)
        paving = (0.5 + 0.1 * _fractal(x[rows], y[rows], 0.6, salt=2) - 0.15 * tiles)[:, None] * np.array([1.0, 0.98, 0.95])
        grass = (0.5 + 0.6 * _fractal(x[rows], y[rows], 0.25, salt=3))[:, None] * np.array([0.12, 0.3, 0.08])
        surface = np.where((kerb < sc.SIDEWALK)[:, None], paving * scene.conditions.surface_tint, grass)
        albedo[rows] = np.where(top[:, None], surface, np.array([0.62, 0.62, 0.6]))

    rows = material == sc.BUILDING
    if rows.any():
        half = scene.object_half[hit.object[rows]]
        height = lz[rows] + half[:, 2]
        along = np.where(np.abs(hit.normal[rows, 0]) > 0.5, ly[rows] + half[:, 1], lx[rows] + half[:, 0])
        roof = hit.normal[rows, 2] > 0.5
        storey = 3.0 + 0.6 * scene.variant[obj[rows]]
        bay = 2.2 + 1.0 * scene.variant[obj[rows]]
        floor, column = np.floor(height / storey), np.floor(along / bay)
        fv, fu = np.mod(height, storey) / storey, np.mod(along, bay) / bay
        window = (fv > 0.3) & (fv < 0.82) & (fu > 0.18) & (fu < 0.82) & (height > 1.0) & ~roof
        facade = scene.colour[obj[rows]] * (0.9 + 0.2 * hash_noise(floor, column, hit.object[rows], salt=4))[:, None]
        albedo[rows] = np.where(roof[:, None], np.array([0.22, 0.22, 0.23]), np.where(window[:, None], GLASS, facade))
        if scene.night:
            lit = window & (hash_noise(floor, column, hit.object[rows], salt=5) < 0.3)
            emission[rows] = lit[:, None] * np.array([1.0, 0.78, 0.45]) * 0.5

    rows = material == sc.FOLIAGE
    if rows.any():
        speckle = hash_noise(np.floor(x[rows] / 0.3), np.floor(y[rows] / 0.3), np.floor(z[rows] / 0.3), salt=6)
        albedo[rows] *= (0.55 + 0.7 * speckle)[:, None]

    rows = material == sc.CAR_BODY
    if rows.any() and scene.night:
        half = scene.object_half[hit.object[rows]]
        front = lx[rows] > half[:, 0] - 1e-6
        back = lx[rows] < -half[:, 0] + 1e-6
        lamp = (np.abs(ly[rows]) > 0.5 * half[:, 1]) & (lz[rows] > 0.0)
        emission[rows] = (front & lamp)[:, None] * np.array([3.0, 2.9, 2.5]) + (back & lamp)[:, None] * np.array([1.2, 0.05, 0.02])

    rows = material == sc.LAMP
    if rows.any() and scene.night:
        emission[rows] = (hit.normal[rows, 2] < -0.5)[:, None] * np.array([4.0, 3.4, 2.4])

    albedo[hit.object < 0] = 0.0
    return albedo, emission


def reflectivity(scene: sc.Scene, hit: Hit, points: np.ndarray) -> np.ndarray:
    """LiDAR reflectivity [N] in [0, ~3]: object gain times the albedo's luminance (daylight)."""
    albedo, _ = albedo_and_emission(scene, hit, points)
    luminance = albedo @ np.array([0.2126, 0.7152, 0.0722])
    return scene.gain[np.maximum(hit.object, 0)] * (0.15 + 0.85 * luminance)
