"""What the generator writes (``BenchmarkConfig``) and the named benchmarks; no I/O library.

``benchmark_preset("v1")`` is the default benchmark of Rounds 1-10 (80 drives, one kind of camera);
``benchmark_preset("randomised")`` keeps its counts and draws the domain (synthetic.domain) at a
smaller render size (the cpu network sees 64x128; see experiments/domain_randomisation.md);
``benchmark_preset("mixed")`` draws half of its scenes from each world; ``benchmark_preset("open")``
is the randomised world with wider roads and the buildings set back up to 50 m, open sky above the
road as on real arterial roads. ``DEFAULT_BENCHMARK``, what ``make train-stage1`` trains on, is the
open world at 320 drives (the randomised world at 320 drives until Round 21).
"""

from __future__ import annotations

import dataclasses

from mamv2xcalib_jax.synthetic.domain import CAMERA_MODELS, LIDAR_MODELS, DomainConfig
from mamv2xcalib_jax.synthetic.lidar import LidarConfig


@dataclasses.dataclass(frozen=True)
class BenchmarkConfig:
    """What ``generate`` writes. The default generates in a few minutes on a laptop CPU."""

    scenes: int = 16
    frames_per_scene: int = 30
    seed: int = 0
    width: int = 960
    height: int = 540
    night_fraction: float = 0.25
    jpeg_quality: int = 90
    save_depth: bool = False  # also write the renderer's depth buffer per frame (synthetic/depth/<id>.npy)
    lidar: LidarConfig = LidarConfig()  # every scene's LiDAR unless domain.lidars
    domain: DomainConfig = DomainConfig()  # randomisation; off: the v1 world


def _v1() -> BenchmarkConfig:
    """The default benchmark of Rounds 1-10: 80 short drives through different intersections (scene
    diversity is what the models generalise from; 8 frames still make consecutive sequences) at
    480x272 (the cpu network sees 64x128)."""
    return BenchmarkConfig(scenes=80, frames_per_scene=8, seed=0, width=480, height=272)


# The randomised world: roadside and vehicle cameras of real sizes and focal lengths, pole and
# roof mounts, 16- to 128-beam LiDARs on the vehicle or the pole, dusk / overcast / night, glare,
# fog, rain, material and sensor variation, mild distortion and JPEG quality 40-90.
RANDOMISED_DOMAIN = DomainConfig(
    cameras=CAMERA_MODELS, principal_offset=0.03, pixel_aspect_jitter=0.02, distortion_fraction=0.3,
    vehicle_camera_fraction=0.4, pole_height=(4.5, 9.0), pole_pitch_deg=(6.0, 28.0),
    lidars=LIDAR_MODELS, roadside_lidar_fraction=0.25, vehicle_lidar_height=(1.4, 1.9),
    sun_elevation_deg=(12.0, 75.0), dusk_fraction=0.15, overcast_fraction=0.2, sun_glare=1.0,
    exposure=(0.6, 1.6), albedo_jitter=0.25, surface_tint=(0.7, 1.3), fog_fraction=0.12, rain_fraction=0.12,
    noise_scale=(0.5, 3.0), jpeg_quality_min=40,
)


def _randomised() -> BenchmarkConfig:
    """v1's counts, the domain randomised; each camera rendered at its own aspect with about
    400 x 225 pixels, fewer than v1's, since a camera on the vehicle is rendered anew every frame."""
    return dataclasses.replace(_v1(), width=400, height=225, domain=RANDOMISED_DOMAIN)


def _randomised_mounts() -> BenchmarkConfig:
    """The randomised world with every camera's mount turned by up to 20 deg per axis (as wide as
    the 20 deg perturbations), so that the depth map alone cannot tell the perturbation."""
    return dataclasses.replace(_randomised(), domain=dataclasses.replace(RANDOMISED_DOMAIN, mount_rotation_deg=20.0))


def _mixed() -> BenchmarkConfig:
    """Half of the scenes (drawn per scene) from the randomised world, half from the v1 world, all
    at the randomised benchmark's pixel budget: v1's cameras at 400 x 225."""
    return dataclasses.replace(_randomised(), domain=dataclasses.replace(RANDOMISED_DOMAIN, randomised_fraction=0.5))


def _open() -> BenchmarkConfig:
    """The randomised world on wider roads (1-4 lanes each way) with the buildings 2-50 m behind the
    sidewalk: more open sky and distant, low skylines above the horizon, where the street canyon of
    the randomised world puts a wall (the real frames' bias came from the image above the horizon;
    RESULTS.md, Round 21)."""
    return dataclasses.replace(_randomised(), domain=dataclasses.replace(
        RANDOMISED_DOMAIN, lanes_per_direction=(1, 4), building_setback_m=(2.0, 50.0)))


def _arterial() -> BenchmarkConfig:
    """The open world with what stands along real arterial roads (synthetic.structures): signal mast
    arms and sign gantries over the lanes in 60 % of the scenes, rows of trees and hedges behind the
    sidewalks in 50 %, a distant skyline on the horizon in 60 %."""
    open_world = _open()
    return dataclasses.replace(open_world, domain=dataclasses.replace(
        open_world.domain, gantry_fraction=0.6, tree_row_fraction=0.5, skyline_fraction=0.6))


BENCHMARK_PRESETS = {"v1": _v1, "randomised": _randomised, "randomised_mounts": _randomised_mounts, "mixed": _mixed,
                     "open": _open, "arterial": _arterial}


def benchmark_preset(name: str) -> BenchmarkConfig:
    """The named benchmark (``BENCHMARK_PRESETS``): "v1" (the default of Rounds 1-10), "randomised"
    (Rounds 11-20), "randomised_mounts", "mixed", "open" (the default's world since Round 21) or "arterial"."""
    if name not in BENCHMARK_PRESETS:
        raise KeyError(f"unknown benchmark {name!r}; choose from {', '.join(BENCHMARK_PRESETS)}")
    return BENCHMARK_PRESETS[name]()


# What `make train-stage1` trains on and `make eval` tests on without --data or --benchmark: the
# open world at 320 drives, the world whose network moved the real frames most (RESULTS.md,
# Round 21); generated once into the cache (its time on a 2-core CPU: RESULTS.md, Round 21).
DEFAULT_BENCHMARK = dataclasses.replace(_open(), scenes=320)
