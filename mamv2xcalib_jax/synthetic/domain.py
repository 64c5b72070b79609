"""Domain randomisation of the synthetic benchmark: cameras, mounts, LiDARs, light, weather,
materials, lens and compression, each a field of ``DomainConfig`` (``BenchmarkConfig.domain``,
recorded in benchmark.json).

``DomainConfig()`` is off: every field at its default leaves the v1 benchmark exactly as it was.
The draws come from random streams of their own, one per aspect (camera, mount, LiDAR rig, light,
weather, materials, sensor), so the v1 layout of every scene (roads, buildings, traffic, drive) is
kept and turning one knob on changes no draw of another. Geometry stays exact: a randomised camera
or LiDAR is written to the calibration files as it was rendered / scanned.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from mamv2xcalib_jax.synthetic import scene as sc
from mamv2xcalib_jax.synthetic.lidar import LidarConfig
from mamv2xcalib_jax.synthetic.structures import add_structures


@dataclasses.dataclass(frozen=True)
class CameraModel:
    """A real camera: its sensor size (pixels) and the range of its focal length on that sensor."""

    name: str
    width: int
    height: int
    fx_min: float
    fx_max: float


# Real roadside and vehicle cameras: DAIR-V2X / TUMTraf roadside 1920x1080, a 1920x1200 vehicle
# camera like ../shared/data/real (fx ~2150), KITTI's 1242x375 (fx ~720), nuScenes' 1600x900.
CAMERA_MODELS = (
    CameraModel("roadside_1920x1080", 1920, 1080, 1000.0, 2800.0),
    CameraModel("vehicle_1920x1200", 1920, 1200, 1000.0, 2800.0),
    CameraModel("kitti_1242x375", 1242, 375, 700.0, 740.0),
    CameraModel("nuscenes_1600x900", 1600, 900, 1200.0, 1300.0),
)

# Spinning LiDARs from 16 to 128 beams (evenly spaced approximations of their vertical fields).
# The denser ones turn fewer azimuth steps, as a 10 Hz sensor of that class reports, which also
# bounds the ray count (generation time) per frame.
LIDAR_MODELS = (
    LidarConfig(beams=16, elevation_min_deg=-15.0, elevation_max_deg=15.0, azimuth_steps=1800),  # VLP-16
    LidarConfig(beams=32, elevation_min_deg=-30.67, elevation_max_deg=10.67, azimuth_steps=1800),  # HDL-32E
    LidarConfig(beams=40, elevation_min_deg=-25.0, elevation_max_deg=15.0, azimuth_steps=1800),  # Pandar40 (v1)
    LidarConfig(beams=64, elevation_min_deg=-16.6, elevation_max_deg=16.6, azimuth_steps=1024),  # OS1-64
    LidarConfig(beams=64, elevation_min_deg=-24.9, elevation_max_deg=2.0, azimuth_steps=1024),  # HDL-64E
    LidarConfig(beams=128, elevation_min_deg=-25.0, elevation_max_deg=15.0, azimuth_steps=512),  # Pandar128-like
)


@dataclasses.dataclass(frozen=True)
class DomainConfig:
    """What the generator randomises per scene (and per frame: JPEG quality). Defaults: off (v1).

    Ranges are (low, high) pairs drawn uniformly unless said otherwise; "log" ranges are drawn
    uniformly in log space. A fraction is the share of scenes that get a condition.

    World: randomised_fraction: the share of scenes drawn from this domain; the others keep the
      v1 world (``DomainConfig()``: its camera, mount, LiDAR, light and sensor) at the
      benchmark's size, the same scene as in a v1 benchmark of that seed and size.
      lanes_per_direction: (fewest, most) lanes each way on either road (v1: 1-2);
      building_setback_m: how far the buildings stand back from the sidewalk (v1: 2-8 m, a street
      canyon; tens of metres: an arterial road through open ground, more of the sky in view).
    Structures (synthetic.structures; v1: none): gantry_fraction: share of scenes with signal mast
      arms at the crossing's corners and overhead sign gantries across the roads;
      tree_row_fraction: share with rows of trees and hedges behind the sidewalks;
      skyline_fraction: share with a distant skyline (buildings 260-900 m off, up to 120 m tall).

    Cameras: cameras: the camera models to draw from (() keeps v1's DAIR-like K at the
      benchmark's size). With models, each scene's image is rendered at that model's aspect with
      about ``BenchmarkConfig.width * height`` pixels, K scaled to it; fx uniform in the model's
      range; principal_offset: cx, cy off the centre by up to this fraction of the size;
      pixel_aspect_jitter: fy = fx * (1 + u), |u| <= this.
    Lens: distortion_fraction: share of scenes whose lens distorts (k1, k2 uniform in their
      ranges, p1, p2 within +-distortion_tangential, k3 = 0), written as cam_D; the readers
      undistort the image.
    Mounts: vehicle_camera_fraction: share of scenes whose camera is on the ego vehicle's roof
      (vehicle_camera_height above the ground, vehicle_camera_pitch_deg below the horizon, yaw
      within +-vehicle_camera_yaw_deg) instead of on the roadside pole (pole_height above the
      pavement, pole_pitch_deg below the horizon; v1: 5-8 m, 10-25 deg). mount_rotation_deg: either
      mount turned about the camera's own centre by a rotation uniform within +-this per camera
      axis (x, y, z; v1: 0). The world's cameras all look at the road from a narrow range of
      pitch and roll, so without it the ground and the LiDAR's scan rings in the camera frame
      tell a network the perturbation with no look at the image (a prior that is wrong for any
      camera mounted otherwise, and a confident wrong answer on it).
    LiDARs: lidars: LiDAR models to draw from (() keeps ``BenchmarkConfig.lidar``);
      roadside_lidar_fraction: share of scenes whose LiDAR is on the roadside pole
      (roadside_lidar_height above the pavement, tilted down by roadside_lidar_tilt_deg) instead
      of on the ego vehicle (vehicle_lidar_height above the vehicle's reference, which is 0.35 m
      above the ground; v1: 1.55 m; vehicle_lidar_forward: ahead of the reference, None keeping
      the scene's 1.0-1.2 m, about 1.2 m behind a roof camera).
    Light: sun_elevation_deg: the day sun (v1 25-65 deg); dusk_fraction: low warm sun (2-10 deg),
      dim sky; overcast_fraction: weak sun, bright grey sky, soft shadows; sun_glare: strength of
      the veiling glare around a visible sun (0: none); exposure (log): gain of the camera.
    Materials: albedo_jitter: each object's colour times 1 + u per channel, |u| <= this (and its
      LiDAR reflectivity by half as much); surface_tint: brightness of road and pavements.
    Weather: fog_fraction: fog of visibility fog_visibility_m (log; haze, grey sky, weaker sun,
      LiDAR returns lost beyond the visibility); rain_fraction: rain streaks, a wet darker road,
      haze, LiDAR clutter and loss.
    Sensor: noise_scale (log): multiplies read and shot noise; jpeg_quality_min: when > 0, each
      frame's JPEG quality is uniform in [jpeg_quality_min, BenchmarkConfig.jpeg_quality].
    """

    lanes_per_direction: tuple[int, int] = (1, 2)
    building_setback_m: tuple[float, float] = (2.0, 8.0)
    gantry_fraction: float = 0.0
    tree_row_fraction: float = 0.0
    skyline_fraction: float = 0.0
    cameras: tuple[CameraModel, ...] = ()
    principal_offset: float = 0.0
    pixel_aspect_jitter: float = 0.0
    distortion_fraction: float = 0.0
    distortion_k1: tuple[float, float] = (-0.15, 0.05)
    distortion_k2: tuple[float, float] = (0.0, 0.15)
    distortion_tangential: float = 0.001
    vehicle_camera_fraction: float = 0.0
    pole_height: tuple[float, float] = (5.0, 8.0)
    pole_pitch_deg: tuple[float, float] = (10.0, 25.0)
    vehicle_camera_height: tuple[float, float] = (1.6, 2.0)
    vehicle_camera_pitch_deg: tuple[float, float] = (-2.0, 6.0)
    vehicle_camera_yaw_deg: float = 4.0
    mount_rotation_deg: float = 0.0
    lidars: tuple[LidarConfig, ...] = ()
    roadside_lidar_fraction: float = 0.0
    roadside_lidar_height: tuple[float, float] = (4.0, 7.0)
    roadside_lidar_tilt_deg: tuple[float, float] = (0.0, 12.0)
    vehicle_lidar_height: tuple[float, float] = (1.55, 1.55)
    vehicle_lidar_forward: tuple[float, float] | None = None
    sun_elevation_deg: tuple[float, float] = (25.0, 65.0)
    dusk_fraction: float = 0.0
    overcast_fraction: float = 0.0
    sun_glare: float = 0.0
    exposure: tuple[float, float] = (1.0, 1.0)
    albedo_jitter: float = 0.0
    surface_tint: tuple[float, float] = (1.0, 1.0)
    fog_fraction: float = 0.0
    fog_visibility_m: tuple[float, float] = (60.0, 400.0)
    rain_fraction: float = 0.0
    noise_scale: tuple[float, float] = (1.0, 1.0)
    jpeg_quality_min: int = 0
    randomised_fraction: float = 1.0

    def __post_init__(self):
        fractions = ("randomised_fraction", "gantry_fraction", "tree_row_fraction", "skyline_fraction", "distortion_fraction",
                     "vehicle_camera_fraction", "roadside_lidar_fraction", "dusk_fraction", "overcast_fraction", "fog_fraction",
                     "rain_fraction")
        for name in fractions:
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"DomainConfig.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.dusk_fraction + self.overcast_fraction > 1.0:
            raise ValueError("DomainConfig.dusk_fraction + overcast_fraction must be <= 1")
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if isinstance(value, tuple) and len(value) == 2 and all(isinstance(v, float) for v in value) and value[0] > value[1]:
                raise ValueError(f"DomainConfig.{field.name} must be a (low, high) range, got {value}")
        fewest, most = self.lanes_per_direction
        if not 1 <= fewest <= most <= 6:
            raise ValueError(f"DomainConfig.lanes_per_direction must be (fewest, most) with 1 <= fewest <= most <= 6, "
                             f"got {self.lanes_per_direction}")
        if self.building_setback_m[0] < 0:
            raise ValueError(f"DomainConfig.building_setback_m must be >= 0, got {self.building_setback_m}")
        if not 0.0 <= self.mount_rotation_deg <= 90.0:
            raise ValueError(f"DomainConfig.mount_rotation_deg must be in [0, 90], got {self.mount_rotation_deg}")
        if min(self.exposure + self.noise_scale + self.fog_visibility_m) <= 0:
            raise ValueError("DomainConfig.exposure, noise_scale and fog_visibility_m must be positive")
        if not 0 <= self.jpeg_quality_min <= 100:
            raise ValueError(f"DomainConfig.jpeg_quality_min must be in [0, 100], got {self.jpeg_quality_min}")


def _log_uniform(rng: np.random.Generator, bounds: tuple[float, float]) -> float:
    return float(np.exp(rng.uniform(np.log(bounds[0]), np.log(bounds[1]))))


def render_size(model: CameraModel, pixels: int) -> tuple[int, int]:
    """(height, width) of an image of ``model``'s aspect with about ``pixels`` pixels (>= 8 each)."""
    scale = np.sqrt(pixels / (model.width * model.height))
    return max(8, round(model.height * scale)), max(8, round(model.width * scale))


def draw_camera(domain: DomainConfig, pixels: int, rng: np.random.Generator) -> tuple[np.ndarray, tuple[int, int]]:
    """A camera of ``domain.cameras``: (K [3, 3] at the render size, (height, width))."""
    model = domain.cameras[rng.integers(len(domain.cameras))]
    fx = rng.uniform(model.fx_min, model.fx_max)
    fy = fx * (1.0 + rng.uniform(-1.0, 1.0) * domain.pixel_aspect_jitter)
    cx, cy = (np.array([model.width, model.height]) * (0.5 + rng.uniform(-1.0, 1.0, 2) * domain.principal_offset))
    height, width = render_size(model, pixels)
    sx, sy = width / model.width, height / model.height
    K = np.array([[fx * sx, 0.0, cx * sx], [0.0, fy * sy, cy * sy], [0.0, 0.0, 1.0]])
    return K, (height, width)


def draw_distortion(domain: DomainConfig, rng: np.random.Generator) -> np.ndarray:
    """[5] OpenCV distortion (k1, k2, p1, p2, k3 = 0) of a mildly distorting lens."""
    k1, k2 = rng.uniform(*domain.distortion_k1), rng.uniform(*domain.distortion_k2)
    p1, p2 = rng.uniform(-1.0, 1.0, 2) * domain.distortion_tangential
    return np.array([k1, k2, p1, p2, 0.0])


def vehicle_camera_mount(domain: DomainConfig, rng: np.random.Generator) -> np.ndarray:
    """[4, 4] camera-to-vehicle-reference mount at the front edge of the ego vehicle's roof,
    looking forward (the vehicle reference is 0.35 m above the ground)."""
    height = rng.uniform(*domain.vehicle_camera_height)
    if height <= sc.EGO_HEIGHT + 0.02:
        raise ValueError(f"a vehicle camera at {height:.2f} m would be inside the ego vehicle (roof {sc.EGO_HEIGHT} m)")
    yaw = np.deg2rad(rng.uniform(-1.0, 1.0) * domain.vehicle_camera_yaw_deg)
    pitch = np.deg2rad(rng.uniform(*domain.vehicle_camera_pitch_deg))
    R = sc.camera_rotation(yaw, pitch, np.deg2rad(rng.uniform(-1.0, 1.0)))
    # The cabin's front face is 2.22 m ahead of the reference: the camera sits just ahead of it.
    return sc.transform(R, (rng.uniform(2.25, 2.4), rng.uniform(-0.3, 0.3), height - 0.35))


def mount_rotation(domain: DomainConfig, rng: np.random.Generator) -> np.ndarray:
    """[4, 4] a rotation about the camera's centre, Rz Ry Rx of angles uniform within
    +-mount_rotation_deg about the camera's z, y, x axes; right-multiplied onto a camera-to-parent
    pose it turns the camera in its own frame."""
    x, y, z = np.deg2rad(rng.uniform(-1.0, 1.0, 3) * domain.mount_rotation_deg)
    return sc.transform(sc.rpy_matrix(x, y, z), (0.0, 0.0, 0.0))


def roadside_lidar_mount(domain: DomainConfig, rng: np.random.Generator) -> np.ndarray:
    """[4, 4] LiDAR-to-pole mount (pole frame: base on the ground, x along the camera's heading)."""
    tilt = np.deg2rad(rng.uniform(*domain.roadside_lidar_tilt_deg))
    yaw = np.deg2rad(rng.uniform(-20.0, 20.0))
    return sc.transform(sc.rpy_matrix(0.0, tilt, yaw),
                        (0.6, rng.uniform(-0.4, 0.4), sc.KERB_HEIGHT + rng.uniform(*domain.roadside_lidar_height)))


def _light(scene: sc.Scene, domain: DomainConfig, rng: np.random.Generator) -> tuple[sc.Conditions, np.ndarray]:
    """(conditions, sun direction [3]) for the scene's time of day."""
    kind, elevation, azimuth = rng.uniform(), np.deg2rad(rng.uniform(2.0, 10.0)), rng.uniform(0, 2 * np.pi)
    exposure = _log_uniform(rng, domain.exposure)
    conditions, sun = scene.conditions, scene.sun
    if not scene.night and kind < domain.dusk_fraction:
        sun = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
        conditions = conditions._replace(sun=np.array([1.0, 0.58, 0.32]) * 2.0, ambient=np.array([0.3, 0.23, 0.2]),
                                         sky_horizon=np.array([0.95, 0.6, 0.4]), sky_zenith=np.array([0.15, 0.2, 0.42]),
                                         haze_distance=500.0, exposure=1.3, glare=1.5 * domain.sun_glare)
    elif not scene.night and kind < domain.dusk_fraction + domain.overcast_fraction:
        conditions = conditions._replace(sun=conditions.sun * 0.12, ambient=np.array([0.62, 0.64, 0.68]),
                                         sky_horizon=np.array([0.78, 0.79, 0.8]), sky_zenith=np.array([0.62, 0.64, 0.67]),
                                         haze_distance=450.0)
    elif not scene.night:
        conditions = conditions._replace(glare=domain.sun_glare)
    return conditions._replace(exposure=conditions.exposure * exposure), sun


def _weather(conditions: sc.Conditions, night: bool, domain: DomainConfig, rng: np.random.Generator) -> sc.Conditions:
    fog, rain = rng.uniform(), rng.uniform()
    visibility, intensity = _log_uniform(rng, domain.fog_visibility_m), rng.uniform(0.3, 1.0)
    if fog < domain.fog_fraction:
        grey = np.array([0.05, 0.05, 0.055]) if night else np.array([0.7, 0.72, 0.74]) * min(1.0, 2.5 * conditions.ambient.mean())
        conditions = conditions._replace(haze_distance=visibility / 3.912, fog_visibility=visibility, sky_horizon=grey,
                                         sky_zenith=grey * 0.97, sun=conditions.sun * 0.35, glare=0.0)
    if rain < domain.rain_fraction:
        conditions = conditions._replace(rain=intensity, haze_distance=conditions.haze_distance * 0.5,
                                         sun=conditions.sun * 0.3, glare=0.0, surface_tint=conditions.surface_tint * 0.7)
    return conditions


def randomise_scene(scene: sc.Scene, domain: DomainConfig, pixels: int, seed: np.random.SeedSequence) -> sc.Scene:
    """``scene`` (a v1 scene) with ``domain``'s draws applied; the identity for ``DomainConfig()``.

    Args:
      scene: from ``build_scene`` (its camera on the pole, its LiDAR on the ego vehicle).
      domain: what to randomise.
      pixels: the render budget (about width * height of the benchmark's images).
      seed: the scene's domain seed; each aspect draws from a child stream of its own.
    """
    children = seed.spawn(9)  # the ninth (structures) came later: spawning 9 keeps the first 8 streams
    camera_rng, lens_rng, mount_rng, rig_rng, light_rng, weather_rng, material_rng, sensor_rng = (
        np.random.default_rng(child) for child in children[:8])
    changes: dict = {}
    if domain.cameras:
        K, size = draw_camera(domain, pixels, camera_rng)
        changes.update(intrinsics=K, image_size=size)
    if lens_rng.uniform() < domain.distortion_fraction:
        changes["distortion"] = draw_distortion(domain, lens_rng)
    if mount_rng.uniform() < domain.vehicle_camera_fraction:
        mount = vehicle_camera_mount(domain, mount_rng)
        changes.update(camera_to_novatel=mount, camera_to_map=sc.novatel_to_map(scene, 0.0) @ mount)
    if domain.mount_rotation_deg > 0:  # drawn last from its stream: the other mount draws stay as they were
        turn = mount_rotation(domain, mount_rng)
        changes["camera_to_map"] = changes.get("camera_to_map", scene.camera_to_map) @ turn
        if "camera_to_novatel" in changes:
            changes["camera_to_novatel"] = changes["camera_to_novatel"] @ turn
    lidar_to_novatel = scene.lidar_to_novatel.copy()
    lidar_to_novatel[2, 3] = rig_rng.uniform(*domain.vehicle_lidar_height)
    if rig_rng.uniform() < domain.roadside_lidar_fraction:
        changes["lidar_rig_to_map"] = scene.virtuallidar_to_map
        lidar_to_novatel = roadside_lidar_mount(domain, rig_rng)
    elif domain.vehicle_lidar_forward is not None:  # drawn last from its stream: the other rig draws stay as they were
        lidar_to_novatel[0, 3] = rig_rng.uniform(*domain.vehicle_lidar_forward)
    changes["lidar_to_novatel"] = lidar_to_novatel
    # The structures keep out of the view of the camera the scene ends up with (pole or roof, turned or not);
    # the material draws below cover them too.
    scene = add_structures(dataclasses.replace(scene, **changes), domain.gantry_fraction, domain.tree_row_fraction,
                           domain.skyline_fraction, children[8])
    changes = {}
    conditions, changes["sun"] = _light(scene, domain, light_rng)
    conditions = _weather(conditions, scene.night, domain, weather_rng)
    tint = material_rng.uniform(*domain.surface_tint)
    jitter = material_rng.uniform(-1.0, 1.0, (len(scene.colour), 4)) * domain.albedo_jitter
    if domain.albedo_jitter > 0:
        changes["colour"] = np.clip(scene.colour * (1.0 + jitter[:, :3]), 0.0, 1.0)
        changes["gain"] = scene.gain * (1.0 + 0.5 * jitter[:, 3])
    changes["conditions"] = conditions._replace(surface_tint=conditions.surface_tint * tint,
                                                noise_scale=_log_uniform(sensor_rng, domain.noise_scale))
    return dataclasses.replace(scene, **changes)


def draw_lidar(domain: DomainConfig, default: LidarConfig, rng: np.random.Generator) -> LidarConfig:
    """The scene's LiDAR: one of ``domain.lidars``, or ``default`` when there is none."""
    return domain.lidars[rng.integers(len(domain.lidars))] if domain.lidars else default


def draw_jpeg_quality(domain: DomainConfig, default: int, rng: np.random.Generator) -> int:
    """A frame's JPEG quality: uniform in [jpeg_quality_min, default] when set, else ``default``."""
    if domain.jpeg_quality_min <= 0:
        return default
    return int(rng.integers(min(domain.jpeg_quality_min, default), default + 1))
