"""What stands above and beside real arterial roads and the v1 street canyon lacks: signal mast arms
and overhead sign gantries across the road, rows of trees and hedges behind the sidewalk, and a
distant skyline on the horizon (``DomainConfig.gantry_fraction``, ``tree_row_fraction``,
``skyline_fraction``).

These fill the image's upper half, where a network reads the camera's pitch (Round 21 of
experiments/RESULTS.md): real roads show horizontal arms and beams a few metres above the lanes,
tree lines and far buildings at the horizon, none of which the v1 world draws. The structures are
added to a built scene from a random stream of their own, so the rest of the scene keeps its draws;
nothing is placed where it blocks the camera's view (``scene.blocks_view``) or on the lanes below
5 m.
"""

from __future__ import annotations

import numpy as np

from mamv2xcalib_jax.synthetic import scene as sc

REACH = 140.0  # metres from the crossing: how far along each road the rows of trees and hedges run


def _camera_ground_pose(scene: sc.Scene) -> tuple[np.ndarray, np.ndarray]:
    """(position [2], heading [2], unit) of the camera at scene time 0, on the map's ground plane."""
    pose = sc.camera_pose(scene, 0.0)
    heading = pose[:2, 2]
    norm = np.linalg.norm(heading)
    return pose[:2, 3], heading / norm if norm > 1e-6 else np.array([1.0, 0.0])


def _to_map(along: float, across: float, along_x: bool) -> tuple[float, float]:
    return (along, across) if along_x else (across, along)


def _box(builder: sc.Builder, centre_along: float, centre_across: float, z0: float, half_along: float, half_across: float,
         height: float, along_x: bool, material: int, colour, gain: float = 1.0, variant: float = 0.0) -> None:
    """A box given in road coordinates (along the road, across it) of a road along x or along y."""
    c = _to_map(centre_along, centre_across, along_x)
    h = _to_map(half_along, half_across, along_x)
    builder.box((c[0] - h[0], c[1] - h[1], z0), (c[0] + h[0], c[1] + h[1], z0 + height), 0.0, material, colour, gain, variant)


def _mast_arm(builder: sc.Builder, rng: np.random.Generator, along: float, kerb: float, reach: float, along_x: bool) -> None:
    """A signal pole at the kerb ``kerb`` (signed: which side) of a road, ``along`` from the crossing,
    its arm reaching ``reach`` m across the lanes with two to four signal heads hanging from it."""
    height = rng.uniform(6.0, 7.5)
    x, y = _to_map(along, kerb, along_x)
    grey = rng.uniform(0.3, 0.6)
    builder.cylinder(x, y, sc.KERB_HEIGHT, height, rng.uniform(0.14, 0.2), sc.POLE, (grey, grey, grey * 1.03))
    inward = -np.sign(kerb)
    thickness = rng.uniform(0.08, 0.14)
    _box(builder, along, kerb + inward * reach / 2, sc.KERB_HEIGHT + height - 0.6, thickness, reach / 2, 2 * thickness, along_x,
         sc.POLE, (grey, grey, grey * 1.03))
    for k in range(int(rng.integers(2, 5))):
        offset = reach * (0.35 + 0.6 * k / 3) * rng.uniform(0.9, 1.0)
        _box(builder, along, kerb + inward * offset, sc.KERB_HEIGHT + height - 0.6 - 1.1, 0.2, 0.2, 1.1, along_x,
             sc.POLE, (0.06, 0.06, 0.07), 1.0)


def _sign_gantry(builder: sc.Builder, rng: np.random.Generator, along: float, half_width: float, along_x: bool) -> None:
    """Two posts beside the road ``along`` from the crossing, a beam across it 6-7.5 m up and a
    large sign panel on the beam."""
    height = rng.uniform(6.0, 7.5)
    grey = rng.uniform(0.45, 0.7)
    span = half_width + 1.0
    for side in (-1.0, 1.0):
        x, y = _to_map(along, side * span, along_x)
        builder.cylinder(x, y, sc.KERB_HEIGHT, height + 0.3, 0.2, sc.POLE, (grey, grey, grey))
    _box(builder, along, 0.0, sc.KERB_HEIGHT + height, 0.15, span, 0.4, along_x, sc.POLE, (grey, grey, grey))
    width = rng.uniform(3.0, min(10.0, 1.6 * span))
    centre = rng.uniform(-span + width / 2, span - width / 2)
    plate = [(0.05, 0.35, 0.15), (0.05, 0.2, 0.6), (0.9, 0.9, 0.9)][rng.integers(3)]
    _box(builder, along, centre, sc.KERB_HEIGHT + height - rng.uniform(1.5, 2.5), 0.05, width / 2, rng.uniform(1.8, 3.0),
         along_x, sc.SIGN, plate, 3.0)


def _tree_row(builder: sc.Builder, rng: np.random.Generator, start: float, back: float, along_x: bool, sign_along: float,
              position: np.ndarray, heading: np.ndarray) -> None:
    """Trees every 5-10 m from ``start`` to ``REACH`` along a road, ``back`` (signed) from its centre line."""
    s = start + rng.uniform(0.0, 4.0)
    trunk_scale, crown_scale = rng.uniform(0.8, 1.6), rng.uniform(0.8, 1.6)
    while s < REACH:
        x, y = _to_map(sign_along * s, back + rng.uniform(-0.3, 0.3), along_x)
        trunk, radius = rng.uniform(2.0, 3.5) * trunk_scale, rng.uniform(1.4, 2.6) * crown_scale
        if not sc.blocks_view((x, y), position, heading):
            sc.tree(builder, rng, x, y, trunk, radius)
        s += rng.uniform(5.0, 10.0)


def _hedge(builder: sc.Builder, rng: np.random.Generator, start: float, back: float, along_x: bool, sign_along: float) -> None:
    """A hedge 0.6-1.4 m tall from ``start`` to ``REACH`` along a road, ``back`` (signed) from its centre line."""
    height, depth = rng.uniform(0.6, 1.4), rng.uniform(0.6, 1.5)
    green = np.array([rng.uniform(0.08, 0.2), rng.uniform(0.25, 0.45), rng.uniform(0.06, 0.15)])
    _box(builder, sign_along * (start + REACH) / 2, back, sc.KERB_HEIGHT, (REACH - start) / 2, depth / 2, height, along_x,
         sc.FOLIAGE, green, 0.8, rng.uniform())


def _skyline(builder: sc.Builder, rng: np.random.Generator) -> None:
    """30-80 buildings 260-900 m from the crossing in every direction, 8-120 m tall (log-uniform)."""
    for _ in range(int(rng.integers(30, 81))):
        azimuth, distance = rng.uniform(0, 2 * np.pi), rng.uniform(260.0, 900.0)
        width, depth = rng.uniform(15, 70), rng.uniform(15, 50)
        height = float(np.exp(rng.uniform(np.log(8.0), np.log(120.0))))
        centre = distance * np.array([np.cos(azimuth), np.sin(azimuth)])
        grey = rng.uniform(0.4, 0.85)
        tint = np.array([rng.uniform(0.9, 1.0), rng.uniform(0.9, 1.0), 1.0]) * grey
        builder.box((centre[0] - width / 2, centre[1] - depth / 2, 0.0), (centre[0] + width / 2, centre[1] + depth / 2, height),
                    rng.uniform(-np.pi, np.pi), sc.BUILDING, tint, 1.0, rng.uniform())


def add_structures(scene: sc.Scene, gantry_fraction: float, tree_row_fraction: float, skyline_fraction: float,
                   seed: np.random.SeedSequence) -> sc.Scene:
    """``scene`` with mast arms and sign gantries (for a share ``gantry_fraction`` of the scenes),
    tree rows and hedges (``tree_row_fraction``) and a distant skyline (``skyline_fraction``).

    Each kind draws from a child stream of ``seed`` of its own, so turning one on changes no draw
    of another. With all three fractions at 0 the scene is returned as it is.
    """
    share_rng, gantry_rng, row_rng, skyline_rng = (np.random.default_rng(child) for child in seed.spawn(4))
    gantries, rows, skyline = share_rng.uniform(size=3)
    builder = sc.Builder(first_object=len(scene.material))
    position, heading = _camera_ground_pose(scene)
    half_a, half_b = scene.half_widths
    if gantries < gantry_fraction:
        for sx in (-1.0, 1.0):
            for sy in (-1.0, 1.0):
                if gantry_rng.uniform() < 0.7:  # a signal pole at this corner, its arm across road A or road B
                    across_a = gantry_rng.uniform() < 0.5
                    half, other = (half_a, half_b) if across_a else (half_b, half_a)
                    along = (sx if across_a else sy) * (other + 1.0)
                    kerb = (sy if across_a else sx) * (half + 1.0)
                    probe = _to_map(along, kerb, across_a)
                    if not sc.blocks_view(probe, position, heading):
                        _mast_arm(builder, gantry_rng, along, kerb, gantry_rng.uniform(0.5, 0.95) * 2 * half, across_a)
        for along_x, half, other in ((True, half_a, half_b), (False, half_b, half_a)):
            if gantry_rng.uniform() < 0.4:
                along = gantry_rng.choice([-1.0, 1.0]) * gantry_rng.uniform(other + 20.0, 110.0)
                posts = [_to_map(along, side * (half + 1.0), along_x) for side in (-1.0, 1.0)]
                if not any(sc.blocks_view(p, position, heading) for p in posts):
                    _sign_gantry(builder, gantry_rng, along, half, along_x)
    if rows < tree_row_fraction:
        for along_x, half, other in ((True, half_a, half_b), (False, half_b, half_a)):
            for side in (-1.0, 1.0):
                for sign_along in (-1.0, 1.0):
                    back = side * (half + sc.SIDEWALK + row_rng.uniform(0.8, 2.5))
                    start = other + sc.SIDEWALK + row_rng.uniform(2.0, 8.0)
                    if row_rng.uniform() < 0.6:
                        _tree_row(builder, row_rng, start, back, along_x, sign_along, position, heading)
                    if row_rng.uniform() < 0.35:
                        _hedge(builder, row_rng, start, side * (half + sc.SIDEWALK + 0.5), along_x, sign_along)
    if skyline < skyline_fraction:
        _skyline(builder, skyline_rng)
    return sc.with_additions(scene, builder)
