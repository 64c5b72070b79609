"""Vectorised ray-primitive intersection, shared by the camera renderer and the LiDAR.

Both sensors intersect their rays with the same ``Geometry``, so the image and the point cloud
see one scene and the true extrinsic is exact. Primitives: the ground plane z = 0, boxes rotated
about z (yaw), vertical capped cylinders and axis-aligned ellipsoids. All rays of a chunk are
tested against all primitives at once ([rays, primitives] arrays, float64).

Directions need not be unit vectors: ``t`` is the ray parameter, so a camera ray with a
camera-frame direction of z = 1 gets its depth as ``t`` and a unit LiDAR ray its range.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

GROUND_OBJECT = 0  # object id of the ground plane


class Geometry(NamedTuple):
    """Primitives of a scene; every primitive carries the id of the object it belongs to.

    box_centre [B, 3], box_half [B, 3] (half extents in the box frame), box_yaw [B] (radians,
    about +z), box_object [B]; cyl_base [C, 3] (centre of the bottom disc), cyl_height [C],
    cyl_radius [C], cyl_object [C]; ell_centre [E, 3], ell_radii [E, 3], ell_object [E].
    """

    box_centre: np.ndarray
    box_half: np.ndarray
    box_yaw: np.ndarray
    box_object: np.ndarray
    cyl_base: np.ndarray
    cyl_height: np.ndarray
    cyl_radius: np.ndarray
    cyl_object: np.ndarray
    ell_centre: np.ndarray
    ell_radii: np.ndarray
    ell_object: np.ndarray


class Hit(NamedTuple):
    """First hits of N rays. t [N] (inf: no hit), object [N] int32 (-1: no hit), normal [N, 3]
    (unit, world frame, facing the ray), local [N, 3] (hit point in the primitive's frame: box frame
    relative to its centre; cylinder and ellipsoid: relative to base / centre; ground: world)."""

    t: np.ndarray
    object: np.ndarray
    normal: np.ndarray
    local: np.ndarray


def empty_geometry() -> Geometry:
    """A Geometry with no primitive (the ground plane is handled by ``intersect``'s flag)."""
    return Geometry(
        np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, np.int32),
        np.zeros((0, 3)), np.zeros(0), np.zeros(0), np.zeros(0, np.int32),
        np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0, np.int32),
    )


def concatenate(*parts: Geometry) -> Geometry:
    """One Geometry holding the primitives of all parts."""
    return Geometry(*(np.concatenate([getattr(p, f) for p in parts]) for f in Geometry._fields))


def _bounding_spheres(geometry: Geometry) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per primitive kind: (centres [P, 3], radii [P]) of spheres enclosing each primitive."""
    cyl_mid = geometry.cyl_base.copy()
    cyl_mid[:, 2] += geometry.cyl_height / 2
    return {
        "box": (geometry.box_centre, np.linalg.norm(geometry.box_half, axis=1)),
        "cyl": (cyl_mid, np.hypot(geometry.cyl_radius, geometry.cyl_height / 2)),
        "ell": (geometry.ell_centre, geometry.ell_radii.max(axis=1, initial=0)),
    }


def _subset(geometry: Geometry, keep: dict[str, np.ndarray]) -> Geometry:
    return Geometry(*(getattr(geometry, f)[keep[f.split("_")[0]]] for f in Geometry._fields))


def select(geometry: Geometry, centre: np.ndarray, radius: float) -> Geometry:
    """The primitives that may intersect the ball (centre [3], radius): a conservative cull."""
    spheres = _bounding_spheres(geometry)
    return _subset(geometry, {k: np.linalg.norm(c - centre, axis=1) <= radius + r for k, (c, r) in spheres.items()})


def _in_cone(spheres: dict[str, tuple[np.ndarray, np.ndarray]], origin: np.ndarray, directions: np.ndarray) -> dict[str, np.ndarray]:
    """Which bounding spheres meet the cone from origin [3] that holds all directions [N, 3]."""
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    axis = unit.sum(axis=0)
    axis /= np.linalg.norm(axis)
    half = np.arccos(np.clip(np.min(unit @ axis), -1.0, 1.0))
    keep = {}
    for kind, (centre, radius) in spheres.items():
        v = centre - origin
        dist = np.linalg.norm(v, axis=1)
        inside = dist <= radius
        angle = np.arccos(np.clip((v @ axis) / np.where(inside, 1.0, dist), -1.0, 1.0))
        keep[kind] = inside | (angle - np.arcsin(np.clip(radius / np.where(inside, 1.0, dist), 0.0, 1.0)) <= half + 1e-9)
    return keep


def _in_beam(spheres: dict[str, tuple[np.ndarray, np.ndarray]], origins: np.ndarray, direction: np.ndarray) -> dict[str, np.ndarray]:
    """Which bounding spheres meet the parallel rays origins [N, 3] + t * direction [3], t > 0."""
    unit = direction / np.linalg.norm(direction)
    along = origins @ unit
    flat = origins - along[:, None] * unit
    centre = flat.mean(axis=0)
    spread = np.sqrt(np.max(np.sum((flat - centre) ** 2, axis=1)))
    keep = {}
    for kind, (c, radius) in spheres.items():
        c_along = c @ unit
        c_flat = c - c_along[:, None] * unit
        keep[kind] = (np.linalg.norm(c_flat - centre, axis=1) <= spread + radius) & (c_along + radius > along.min())
    return keep


def _boxes(g: Geometry, o: np.ndarray, d: np.ndarray, t_min: float) -> np.ndarray:
    """Slab test in each box's frame, entered from outside. o, d [N, 3] -> t [N, B] (inf: missed)."""
    c, s = np.cos(g.box_yaw), np.sin(g.box_yaw)
    ox = o[:, :1] - g.box_centre[:, 0]
    oy = o[:, 1:2] - g.box_centre[:, 1]
    local_o = (c * ox + s * oy, -s * ox + c * oy, o[:, 2:3] - g.box_centre[:, 2])
    local_d = (c * d[:, :1] + s * d[:, 1:2], -s * d[:, :1] + c * d[:, 1:2], np.broadcast_to(d[:, 2:3], ox.shape))
    near = np.full(ox.shape, -np.inf)
    far = np.full(ox.shape, np.inf)
    for axis in range(3):
        inv = 1.0 / local_d[axis]
        t1 = (-g.box_half[:, axis] - local_o[axis]) * inv
        t2 = (g.box_half[:, axis] - local_o[axis]) * inv
        np.fmax(near, np.fmin(t1, t2), out=near)
        np.fmin(far, np.fmax(t1, t2), out=far)
    return np.where((near <= far) & (near > t_min), near, np.inf)


def _cylinders(g: Geometry, o: np.ndarray, d: np.ndarray, t_min: float) -> np.ndarray:
    """Vertical capped cylinders (side and top disc). o, d [N, 3] -> t [N, C]."""
    ox = o[:, :1] - g.cyl_base[:, 0]
    oy = o[:, 1:2] - g.cyl_base[:, 1]
    oz = o[:, 2:3] - g.cyl_base[:, 2]
    dx, dy, dz = d[:, :1], d[:, 1:2], d[:, 2:3]
    a = dx * dx + dy * dy
    b = ox * dx + oy * dy
    disc = b * b - a * (ox * ox + oy * oy - g.cyl_radius**2)
    t_side = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    z_side = oz + t_side * dz
    side_ok = (disc >= 0) & (t_side > t_min) & (z_side >= 0) & (z_side <= g.cyl_height)
    t_cap = (g.cyl_height - oz) / dz
    cap_ok = (t_cap > t_min) & ((ox + t_cap * dx) ** 2 + (oy + t_cap * dy) ** 2 <= g.cyl_radius**2) & (oz > g.cyl_height)
    return np.fmin(np.where(side_ok, t_side, np.inf), np.where(cap_ok, t_cap, np.inf))


def _ellipsoids(g: Geometry, o: np.ndarray, d: np.ndarray, t_min: float) -> np.ndarray:
    """Axis-aligned ellipsoids, entered from outside. o, d [N, 3] -> t [N, E]."""
    oo = (o[:, None, :] - g.ell_centre) / g.ell_radii
    dd = d[:, None, :] / g.ell_radii
    a = np.einsum("npk,npk->np", dd, dd)
    b = np.einsum("npk,npk->np", oo, dd)
    disc = b * b - a * (np.einsum("npk,npk->np", oo, oo) - 1.0)
    t = (-b - np.sqrt(np.maximum(disc, 0.0))) / a
    return np.where((disc >= 0) & (t > t_min), t, np.inf)


def _box_surface(g: Geometry, index: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Normals and local points of hits p [M, 3] on boxes index [M]."""
    c, s = np.cos(g.box_yaw[index]), np.sin(g.box_yaw[index])
    rel = p - g.box_centre[index]
    local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1], rel[:, 2]], 1)
    axis = np.argmax(np.abs(local) / g.box_half[index], axis=1)
    n_local = np.zeros_like(local)
    rows = np.arange(len(p))
    n_local[rows, axis] = np.sign(local[rows, axis])
    normal = np.stack([c * n_local[:, 0] - s * n_local[:, 1], s * n_local[:, 0] + c * n_local[:, 1], n_local[:, 2]], 1)
    return normal, local


def _cylinder_surface(g: Geometry, index: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    local = p - g.cyl_base[index]
    on_cap = local[:, 2] >= g.cyl_height[index] - 1e-9
    radial = np.concatenate([local[:, :2] / g.cyl_radius[index, None], np.zeros((len(p), 1))], 1)
    normal = np.where(on_cap[:, None], np.array([0.0, 0.0, 1.0]), radial)
    return normal, local


def _ellipsoid_surface(g: Geometry, index: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    local = p - g.ell_centre[index]
    normal = local / g.ell_radii[index] ** 2
    return normal, local


def intersect(
    geometry: Geometry,
    origins: np.ndarray,
    directions: np.ndarray,
    ground: bool = True,
    t_min: float = 1e-6,
    chunk: int = 8192,
) -> Hit:
    """First hit of each ray with the ground plane (if ``ground``) and the geometry's primitives.

    Args:
      geometry: the primitives.
      origins: [N, 3] or [3] (one origin for all rays), float64.
      directions: [N, 3] or [3] (parallel rays), any non-zero length.
      ground: whether the plane z = 0 (object id GROUND_OBJECT) is part of the scene.
      t_min: hits at t <= t_min are ignored (ray origins on a surface).
      chunk: rays per block; memory is about 8 * chunk * primitives * 20 bytes. With a shared
        origin, each block is tested only against the primitives in the cone of its directions,
        and with a shared direction only against those in the beam of its origins, so callers
        should order rays coherently (image tiles, LiDAR azimuth sectors).

    Returns:
      Hit with arrays of length N.
    """
    shared_origin = np.ndim(origins) == 1
    shared_direction = np.ndim(directions) == 1
    shape = np.broadcast_shapes(np.shape(origins), np.shape(directions))
    origins = np.broadcast_to(np.asarray(origins, np.float64), shape)
    directions = np.broadcast_to(np.asarray(directions, np.float64), shape)
    spheres = _bounding_spheres(geometry)
    n = len(directions)
    t = np.full(n, np.inf)
    obj = np.full(n, -1, np.int32)
    normal = np.zeros((n, 3))
    local = np.zeros((n, 3))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        for start in range(0, n, chunk):
            stop = min(start + chunk, n)
            o, d = origins[start:stop], directions[start:stop]
            # A chunk of coherent rays (one origin and similar directions, or parallel rays from
            # nearby origins) only needs the primitives in its cone or beam.
            if shared_origin:
                g = _subset(geometry, _in_cone(spheres, origins[0], d))
            elif shared_direction:
                g = _subset(geometry, _in_beam(spheres, o, directions[0]))
            else:
                g = geometry
            best_t = np.full(stop - start, np.inf)
            best_kind = np.full(stop - start, -1)
            best_index = np.zeros(stop - start, np.int64)
            if ground:
                tg = -o[:, 2] / d[:, 2]
                tg = np.where((tg > t_min) & np.isfinite(tg), tg, np.inf)
                better = tg < best_t
                best_t[better], best_kind[better] = tg[better], 3
            kinds = (
                (_boxes, g.box_object, _box_surface),
                (_cylinders, g.cyl_object, _cylinder_surface),
                (_ellipsoids, g.ell_object, _ellipsoid_surface),
            )
            for kind, (test, objects, _) in enumerate(kinds):
                if len(objects) == 0:
                    continue
                tk = test(g, o, d, t_min)
                index = np.argmin(tk, axis=1)
                tk = tk[np.arange(len(tk)), index]
                better = tk < best_t
                best_t[better], best_kind[better], best_index[better] = tk[better], kind, index[better]
            p = o + best_t[:, None] * d
            block_obj = np.full(stop - start, -1, np.int32)
            block_normal = np.zeros((stop - start, 3))
            block_local = np.zeros((stop - start, 3))
            on_ground = best_kind == 3
            block_obj[on_ground] = GROUND_OBJECT
            block_normal[on_ground] = (0.0, 0.0, 1.0)
            block_local[on_ground] = p[on_ground]
            for kind, (_, objects, surface) in enumerate(kinds):
                rows = best_kind == kind
                if rows.any():
                    block_obj[rows] = objects[best_index[rows]]
                    block_normal[rows], block_local[rows] = surface(g, best_index[rows], p[rows])
            length = np.linalg.norm(block_normal, axis=1, keepdims=True)
            block_normal = np.where(length > 0, block_normal / np.where(length > 0, length, 1), 0)
            # Face the ray (a camera inside no primitive sees outer faces; this guards grazing cases).
            flip = np.einsum("nk,nk->n", block_normal, d) > 0
            block_normal[flip] *= -1
            t[start:stop], obj[start:stop] = best_t, block_obj
            normal[start:stop], local[start:stop] = block_normal, block_local
    return Hit(t, obj, normal, local)
