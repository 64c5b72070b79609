"""Ray-primitive intersection against closed forms and against itself without culling."""

import numpy as np

from mamv2xcalib_jax.synthetic.raycast import GROUND_OBJECT, Geometry, intersect


def _geometry(rng):
    B, C, E = 12, 6, 4
    return Geometry(
        rng.uniform(-20, 20, (B, 3)) + [0, 0, 3], rng.uniform(0.3, 3, (B, 3)), rng.uniform(-3, 3, B), np.arange(1, B + 1, dtype=np.int32),
        np.c_[rng.uniform(-20, 20, (C, 2)), np.zeros(C)], rng.uniform(2, 8, C), rng.uniform(0.1, 0.6, C), np.arange(B + 1, B + C + 1, dtype=np.int32),
        rng.uniform(-20, 20, (E, 3)) + [0, 0, 4], rng.uniform(0.5, 2.5, (E, 3)), np.arange(B + C + 1, B + C + E + 1, dtype=np.int32),
    )


def _on_surface(g: Geometry, obj: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Residual of each hit point's implicit surface equation (0 on the surface), brute force per point."""
    out = np.zeros(len(p))
    for i, (o, q) in enumerate(zip(obj, p)):
        if o == GROUND_OBJECT:
            out[i] = abs(q[2])
        elif o in g.box_object:
            k = list(g.box_object).index(o)
            c, s = np.cos(g.box_yaw[k]), np.sin(g.box_yaw[k])
            rel = q - g.box_centre[k]
            local = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1], rel[2]])
            out[i] = abs(np.max(np.abs(local) / g.box_half[k]) - 1) * g.box_half[k].min()
        elif o in g.cyl_object:
            k = list(g.cyl_object).index(o)
            rel = q - g.cyl_base[k]
            side = abs(np.hypot(rel[0], rel[1]) - g.cyl_radius[k])
            cap = abs(rel[2] - g.cyl_height[k])
            out[i] = min(side, cap)
        else:
            k = list(g.ell_object).index(o)
            out[i] = abs(np.sum(((q - g.ell_centre[k]) / g.ell_radii[k]) ** 2) - 1)
    return out


def test_closed_forms():
    g = Geometry(
        np.array([[10.0, 0, 1]]), np.array([[1.0, 2, 1]]), np.array([np.pi / 2]), np.array([1], np.int32),
        np.array([[0.0, 10, 0]]), np.array([5.0]), np.array([0.5]), np.array([2], np.int32),
        np.array([[-10.0, 0, 3]]), np.array([[1.0, 2, 3]]), np.array([3], np.int32),
    )
    origin = np.array([0.0, 0, 1])
    d = np.array([[1.0, 0, 0], [0, 1, 0], [-1, 0, 0], [0, 0, -1], [0.0, 0.6, 0.8]])
    hit = intersect(g, origin, d)
    # The box is rotated by 90 deg: its 2 m half extent lies along x. At z = 1 the ellipsoid's
    # x extent is sqrt(1 - (2/3)^2) = sqrt(5)/3; its normal is the gradient (x, 0, (z - 3) / 9).
    x = np.sqrt(5) / 3
    np.testing.assert_allclose(hit.t[:4], [8.0, 9.5, 10 - x, 1.0], atol=1e-12)
    np.testing.assert_array_equal(hit.object, [1, 2, 3, GROUND_OBJECT, -1])
    ellipsoid_normal = np.array([x, 0, -2 / 9]) / np.hypot(x, 2 / 9)
    np.testing.assert_allclose(hit.normal[:4], [[-1, 0, 0], [0, -1, 0], ellipsoid_normal, [0, 0, 1]], atol=1e-12)
    assert np.isinf(hit.t[4])


def test_culled_equals_brute_force_and_points_on_surfaces():
    rng = np.random.default_rng(0)
    g = _geometry(rng)
    origin = np.array([0.5, -0.3, 2.0])
    d = rng.normal(size=(3000, 3))
    d = d[np.argsort(np.arctan2(d[:, 1], d[:, 0]))]  # coherent chunks, so culling really removes primitives
    culled = intersect(g, origin, d, chunk=256)
    brute = intersect(g, np.broadcast_to(origin, d.shape).copy(), d, chunk=256)  # per-ray origins: no culling
    np.testing.assert_array_equal(culled.object, brute.object)
    np.testing.assert_allclose(culled.t, brute.t, rtol=1e-12)
    hits = np.isfinite(culled.t)
    assert 0.3 < hits.mean() < 1.0 and len(set(culled.object[hits])) > 15
    p = origin + culled.t[hits, None] * d[hits]
    assert np.max(_on_surface(g, culled.object[hits], p)) < 1e-9
    # Parallel rays (shadow rays) with beam culling agree with the unculled test as well.
    sun = np.array([0.3, -0.2, 0.9])
    beam = intersect(g, p, sun, chunk=128)
    beam_brute = intersect(g, p, np.broadcast_to(sun, p.shape).copy(), chunk=128)
    np.testing.assert_array_equal(beam.object, beam_brute.object)
