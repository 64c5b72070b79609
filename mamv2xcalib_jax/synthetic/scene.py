"""A procedural road intersection: static primitives, moving cars, the ego drive and the sensors.

Frames: the scene is built in a local "map" frame (z up, ground z = 0, road A along x, road B
along y); ``map_to_world`` places it in the world frame the calibration files use. The ego
vehicle drives a lane of road A at constant speed (with a small lane-keeping wobble) and passes
the ground point at the centre of the roadside camera's view at the middle frame of the drive.
"""

from __future__ import annotations

import dataclasses
from typing import NamedTuple

import numpy as np

from mamv2xcalib_jax.synthetic.raycast import GROUND_OBJECT, Geometry, concatenate

# Materials (one per object); the renderer's textures and the LiDAR's intensity depend on them.
GROUND, BLOCK, BUILDING, POLE, SIGN, TRUNK, FOLIAGE, CAR_BODY, CAR_GLASS, TYRE, LAMP = range(11)

LANE_WIDTH = 3.5
SHOULDER = 2.5  # parking strip beside the kerb
SIDEWALK = 4.0
KERB_HEIGHT = 0.15
FRAME_PERIOD = 0.1  # seconds: a 10 Hz LiDAR
EGO_HEIGHT = 1.55  # roof of the ego vehicle's box car; a roof camera sits above it


class Conditions(NamedTuple):
    """What the light and the air do: the renderer's and the LiDAR's photometric parameters.

    ``day_conditions`` and ``night_conditions`` are the v1 benchmark's; the domain randomisation
    (synthetic.domain) draws others. sun [3]: direct sunlight radiance (unused at night); ambient
    [3]: sky (day) or base (night, street lights added) ambient light; sky_horizon, sky_zenith
    [3]: background colours; haze_distance: metres, haze = exp(-distance / haze_distance);
    exposure: linear gain; noise_scale: multiplies the sensor's read and shot noise; glare:
    strength of the veiling glare around the sun (0: none); rain: rain intensity in [0, 1] (image
    streaks, LiDAR clutter and loss); fog_visibility: metres (inf: clear air; the LiDAR loses
    returns beyond it); surface_tint [3]: multiplies the albedo of the road and the pavements.
    """

    sun: np.ndarray
    ambient: np.ndarray
    sky_horizon: np.ndarray
    sky_zenith: np.ndarray
    haze_distance: float
    exposure: float
    noise_scale: float = 1.0
    glare: float = 0.0
    rain: float = 0.0
    fog_visibility: float = float("inf")
    surface_tint: np.ndarray = np.ones(3)


def day_conditions() -> Conditions:
    """The v1 daylight: white sun, blue sky, 700 m haze."""
    return Conditions(sun=np.array([1.0, 0.95, 0.85]) * 2.2, ambient=np.array([0.42, 0.5, 0.62]),
                      sky_horizon=np.array([0.8, 0.85, 0.92]), sky_zenith=np.array([0.25, 0.45, 0.85]),
                      haze_distance=700.0, exposure=1.0)


def night_conditions() -> Conditions:
    """The v1 night: no sun, a faint base light (street lights are added by the renderer)."""
    return Conditions(sun=np.zeros(3), ambient=np.array([0.012, 0.014, 0.022]),
                      sky_horizon=np.array([0.05, 0.04, 0.035]), sky_zenith=np.array([0.004, 0.005, 0.012]),
                      haze_distance=350.0, exposure=1.4)


@dataclasses.dataclass(frozen=True)
class Cars:
    """Cars moving at constant velocity: position(t) = position + velocity * t (map frame).

    position [D, 2], velocity [D, 2], yaw [D], size [D, 3] (length, width, height), objects [D, 3]
    (object ids of body, cabin and wheel block).
    """

    position: np.ndarray
    velocity: np.ndarray
    yaw: np.ndarray
    size: np.ndarray
    objects: np.ndarray


@dataclasses.dataclass(frozen=True)
class Drive:
    """The ego vehicle's drive along a lane of road A (map frame)."""

    lane_y: float
    direction: float  # +1: towards +x, -1: towards -x
    speed: float  # m/s
    mid_x: float  # x of the vehicle reference (novatel) at scene time 0
    wobble_amplitude: float  # lateral lane-keeping wobble, metres
    wobble_period: float  # seconds
    wobble_phase: float
    size: tuple[float, float, float]
    objects: tuple[int, int, int]


@dataclasses.dataclass(frozen=True)
class Scene:
    """One intersection with its sensors. Times are scene seconds; frame k of the drive is at
    ``(k - (frames - 1) / 2) * FRAME_PERIOD``.

    The camera is on a roadside pole (``camera_to_map``, fixed) or, with ``camera_to_novatel``,
    on the ego vehicle's roof (``camera_pose``); the LiDAR is on the ego vehicle
    (``lidar_to_novatel``) or, with ``lidar_rig_to_map``, on a roadside pole, ``lidar_to_novatel``
    then being its mount on that fixed rig (``rig_to_map``).
    """

    static: Geometry
    material: np.ndarray  # [P] int, per object
    colour: np.ndarray  # [P, 3] linear RGB albedo in [0, 1]
    gain: np.ndarray  # [P] LiDAR reflectivity multiplier
    variant: np.ndarray  # [P] float in [0, 1): per-object texture variation
    object_half: np.ndarray  # [P, 3] half extents of each box object (zeros for other shapes)
    cars: Cars
    drive: Drive
    lamps: np.ndarray  # [L, 3] street-light positions (map frame)
    intrinsics: np.ndarray  # [3, 3] K of the rendered image
    image_size: tuple[int, int]  # (height, width)
    camera_to_map: np.ndarray  # [4, 4] the pole camera (a vehicle camera: its pose at time 0)
    virtuallidar_to_map: np.ndarray  # [4, 4] infrastructure virtual LiDAR frame
    map_to_world: np.ndarray  # [4, 4]
    lidar_to_novatel: np.ndarray  # [4, 4] vehicle LiDAR mounting
    sun: np.ndarray  # [3] unit vector towards the sun (map frame)
    night: bool
    half_widths: tuple[float, float]  # half widths of roads A and B (kerb to kerb)
    lanes: tuple[int, int]  # lanes per direction of roads A and B
    conditions: Conditions
    distortion: np.ndarray | None = None  # [5] OpenCV (k1, k2, p1, p2, k3) of the lens; None: pinhole
    camera_to_novatel: np.ndarray | None = None  # [4, 4] roof mount of a vehicle camera
    lidar_rig_to_map: np.ndarray | None = None  # [4, 4] fixed rig of a roadside LiDAR


def yaw_matrix(yaw: float) -> np.ndarray:
    """[3, 3] rotation about +z."""
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rpy_matrix(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """[3, 3] R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp = np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch)
    rx = np.array([[1.0, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1.0, 0], [-sp, 0, cp]])
    return yaw_matrix(yaw) @ ry @ rx


def transform(R: np.ndarray, t) -> np.ndarray:
    """[4, 4] from R [3, 3] and t [3]."""
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def camera_rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """[3, 3] camera-to-parent rotation of an OpenCV camera (x right, y down, z forward) whose
    optical axis has heading ``yaw`` about +z and points ``pitch`` below the horizon, rolled by
    ``roll`` about the optical axis (parent frame z up)."""
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    forward = np.array([np.cos(pitch) * heading[0], np.cos(pitch) * heading[1], -np.sin(pitch)])
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], 1) @ yaw_matrix(roll)  # roll about the optical axis


class Builder:
    """Accumulates primitives and per-object attributes. A new scene's builder starts with object
    0, the ground; ``first_object`` > 0 numbers the objects of additions to a built scene from there
    (``with_additions``)."""

    def __init__(self, first_object: int = 0) -> None:
        self.first_object = first_object
        self.attributes = [(GROUND, (0.30, 0.30, 0.31), 1.0, 0.0)] if first_object == 0 else []
        self.boxes: list[tuple] = []
        self.cylinders: list[tuple] = []
        self.ellipsoids: list[tuple] = []

    def new_object(self, material: int, colour, gain: float, variant: float) -> int:
        self.attributes.append((material, tuple(colour), gain, variant))
        return self.first_object + len(self.attributes) - 1

    def material_of(self, obj: int) -> int:
        return self.attributes[obj - self.first_object][0]

    def box(self, lo, hi, yaw: float, material: int, colour, gain: float = 1.0, variant: float = 0.0) -> int:
        """An axis-aligned (in its own frame) box from corner lo to hi, rotated by yaw about its centre."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        obj = self.new_object(material, colour, gain, variant)
        self.boxes.append(((lo + hi) / 2, (hi - lo) / 2, yaw, obj))
        return obj

    def cylinder(self, x: float, y: float, z0: float, height: float, radius: float, material: int, colour, gain: float = 1.0) -> int:
        obj = self.new_object(material, colour, gain, 0.0)
        self.cylinders.append(((x, y, z0), height, radius, obj))
        return obj

    def ellipsoid(self, centre, radii, material: int, colour, gain: float = 1.0, variant: float = 0.0) -> int:
        obj = self.new_object(material, colour, gain, variant)
        self.ellipsoids.append((tuple(centre), tuple(radii), obj))
        return obj

    def geometry(self) -> Geometry:
        def stack(rows, index, shape):
            return np.array([r[index] for r in rows], float).reshape(shape)

        b, c, e = self.boxes, self.cylinders, self.ellipsoids
        return Geometry(
            stack(b, 0, (-1, 3)), stack(b, 1, (-1, 3)), stack(b, 2, (-1,)), stack(b, 3, (-1,)).astype(np.int32),
            stack(c, 0, (-1, 3)), stack(c, 1, (-1,)), stack(c, 2, (-1,)), stack(c, 3, (-1,)).astype(np.int32),
            stack(e, 0, (-1, 3)), stack(e, 1, (-1, 3)), stack(e, 2, (-1,)).astype(np.int32),
        )


def car_boxes(position: np.ndarray, yaw: np.ndarray, size: np.ndarray, objects: np.ndarray) -> Geometry:
    """Three boxes per car (body, cabin, wheel block). position [D, 2], yaw [D], size [D, 3], objects [D, 3]."""
    length, width, height = size[:, 0], size[:, 1], size[:, 2]
    forward = np.stack([np.cos(yaw), np.sin(yaw)], 1)
    zeros = np.zeros_like(length)
    body = (np.stack([position[:, 0], position[:, 1], zeros + 0.65], 1), np.stack([length / 2, width / 2, zeros + 0.35], 1))
    cabin_x = position - 0.08 * length[:, None] * forward
    cabin = (np.stack([cabin_x[:, 0], cabin_x[:, 1], (1.0 + height) / 2], 1), np.stack([0.28 * length, 0.45 * width, (height - 1.0) / 2], 1))
    wheels = (np.stack([position[:, 0], position[:, 1], zeros + 0.15], 1), np.stack([0.4 * length, 0.47 * width, zeros + 0.15], 1))
    centre = np.concatenate([body[0], cabin[0], wheels[0]])
    half = np.concatenate([body[1], cabin[1], wheels[1]])
    empty3, empty = np.zeros((0, 3)), np.zeros(0)
    return Geometry(
        centre, half, np.concatenate([yaw] * 3), np.concatenate([objects[:, 0], objects[:, 1], objects[:, 2]]).astype(np.int32),
        empty3, empty, empty, np.zeros(0, np.int32), empty3, empty3, np.zeros(0, np.int32),
    )


def novatel_to_map(scene: Scene, time: float) -> np.ndarray:
    """[4, 4] pose of the ego vehicle's reference frame (x forward, y left, z up) at ``time``."""
    d = scene.drive
    x = d.mid_x + d.direction * d.speed * time
    w = 2 * np.pi / d.wobble_period
    lateral = d.wobble_amplitude * np.sin(w * time + d.wobble_phase)
    lateral_rate = d.wobble_amplitude * w * np.cos(w * time + d.wobble_phase)
    heading = (0.0 if d.direction > 0 else np.pi) + np.arctan2(d.direction * lateral_rate, d.speed)
    roll = np.deg2rad(0.3) * np.sin(1.3 * time + d.wobble_phase)
    pitch = np.deg2rad(0.4) * np.sin(0.9 * time + 2 * d.wobble_phase)
    return transform(rpy_matrix(roll, pitch, heading), (x, d.lane_y + d.direction * lateral, 0.35))


def rig_to_map(scene: Scene, time: float) -> np.ndarray:
    """[4, 4] pose of what the LiDAR is mounted on: the ego vehicle's reference frame, or the
    fixed roadside rig."""
    return novatel_to_map(scene, time) if scene.lidar_rig_to_map is None else scene.lidar_rig_to_map


def lidar_to_map(scene: Scene, time: float) -> np.ndarray:
    """[4, 4] pose of the LiDAR at ``time``."""
    return rig_to_map(scene, time) @ scene.lidar_to_novatel


def camera_pose(scene: Scene, time: float) -> np.ndarray:
    """[4, 4] camera-to-map pose at ``time`` (fixed for a roadside camera)."""
    return scene.camera_to_map if scene.camera_to_novatel is None else novatel_to_map(scene, time) @ scene.camera_to_novatel


def dynamic_geometry(scene: Scene, time: float, ego: bool) -> Geometry:
    """The moving cars at ``time``, plus the ego vehicle's box car if ``ego``."""
    cars = scene.cars
    geometry = car_boxes(cars.position + cars.velocity * time, cars.yaw, cars.size, cars.objects)
    if not ego:
        return geometry
    pose = novatel_to_map(scene, time)
    heading = np.arctan2(pose[1, 0], pose[0, 0])
    centre = pose[:2, 3] + 1.3 * pose[:2, 0]  # the reference sits behind the car's centre
    d = scene.drive
    own = car_boxes(centre[None], np.array([heading]), np.array([d.size]), np.array([d.objects]))
    return concatenate(geometry, own)


def frame_time(index: int, frames: int) -> float:
    """Scene time (s) of frame ``index`` of a drive of ``frames`` frames (centred on 0)."""
    return (index - (frames - 1) / 2) * FRAME_PERIOD


def dair_intrinsics(rng: np.random.Generator, height: int, width: int) -> np.ndarray:
    """K like a DAIR-V2X roadside 1920x1080 camera, scaled to (height, width)."""
    fx = rng.uniform(1950.0, 2300.0)
    fy = fx * rng.uniform(1.0, 1.06)
    cx, cy = 960.0 + rng.uniform(-25, 25), 540.0 + rng.uniform(-30, 30)
    sx, sy = width / 1920.0, height / 1080.0
    return np.array([[fx * sx, 0.0, cx * sx], [0.0, fy * sy, cy * sy], [0.0, 0.0, 1.0]])


def _car_colour(rng: np.random.Generator):
    palette = [(0.8, 0.8, 0.82), (0.05, 0.05, 0.06), (0.45, 0.46, 0.48), (0.6, 0.05, 0.04), (0.05, 0.12, 0.45), (0.75, 0.7, 0.6), (0.1, 0.3, 0.15)]
    return palette[rng.integers(len(palette))]


def _add_car(builder: Builder, rng: np.random.Generator) -> tuple[int, int, int]:
    """Objects (body, cabin, wheel block) of one car."""
    colour = _car_colour(rng)
    return (
        builder.new_object(CAR_BODY, colour, 1.0, rng.uniform()),
        builder.new_object(CAR_GLASS, (0.05, 0.06, 0.08), 0.3, 0.0),
        builder.new_object(TYRE, (0.03, 0.03, 0.03), 0.6, 0.0),
    )


def _static_car(builder: Builder, rng: np.random.Generator, x: float, y: float, yaw: float) -> None:
    size = np.array([[rng.uniform(4.0, 4.9), rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.6)]])
    ids = np.array([_add_car(builder, rng)])
    g = car_boxes(np.array([[x, y]]), np.array([yaw]), size, ids)
    builder.boxes.extend(zip(g.box_centre, g.box_half, g.box_yaw, g.box_object))


def _buildings(builder: Builder, rng: np.random.Generator, sx: float, sy: float, along: float, across: float, swap: bool,
               setback_m: tuple[float, float]) -> None:
    """A row of buildings in the quadrant (sx, sy) facing a road. ``along`` is where the row starts
    (distance from the crossing road's centre), ``across`` the kerb distance of the facing road;
    each building stands back from the sidewalk by a distance uniform in ``setback_m``."""
    s = along
    while s < 140:
        width, depth, height = rng.uniform(10, 26), rng.uniform(10, 20), rng.uniform(6, 32)
        setback = across + SIDEWALK + rng.uniform(*setback_m)
        a0, a1 = s, s + width
        b0, b1 = setback, setback + depth
        if swap:
            lo, hi = (sx * b0, sy * a0), (sx * b1, sy * a1)
        else:
            lo, hi = (sx * a0, sy * b0), (sx * a1, sy * b1)
        grey = rng.uniform(0.35, 0.8)
        tint = np.array([1.0, rng.uniform(0.85, 1.0), rng.uniform(0.7, 1.0)]) * grey
        builder.box((min(lo[0], hi[0]), min(lo[1], hi[1]), KERB_HEIGHT), (max(lo[0], hi[0]), max(lo[1], hi[1]), KERB_HEIGHT + height),
                    0.0, BUILDING, tint, 1.0, rng.uniform())
        s += width + rng.uniform(2, 10)


def tree(builder: Builder, rng: np.random.Generator, x: float, y: float, trunk: float, radius: float) -> None:
    """A tree on the pavement at (x, y): a trunk ``trunk`` m tall under a crown of radius ``radius`` m."""
    builder.cylinder(x, y, KERB_HEIGHT, trunk, rng.uniform(0.12, 0.22), TRUNK, (0.25, 0.17, 0.1))
    green = np.array([rng.uniform(0.1, 0.25), rng.uniform(0.3, 0.5), rng.uniform(0.08, 0.18)])
    builder.ellipsoid((x, y, KERB_HEIGHT + trunk + 0.7 * radius), (radius, radius, radius * rng.uniform(0.9, 1.4)),
                      FOLIAGE, green, 0.8, rng.uniform())


def _street_furniture(builder: Builder, rng: np.random.Generator, half_width: float, cross_half: float, along_x: bool, lamps: list) -> None:
    """Street lights, trees and signs along both sidewalks of one road."""
    for side in (-1.0, 1.0):
        for sign_along in (-1.0, 1.0):
            s = cross_half + rng.uniform(4, 10)
            while s < 120:
                kind = rng.uniform()
                offset = side * (half_width + 0.7)
                x, y = (sign_along * s, offset) if along_x else (offset, sign_along * s)
                if kind < 0.45:
                    height = rng.uniform(7, 9)
                    builder.cylinder(x, y, KERB_HEIGHT, height, 0.12, POLE, (0.45, 0.46, 0.48))
                    inward = -side
                    head = (x, y + inward * 1.6) if along_x else (x + inward * 1.6, y)
                    lo = (min(x, head[0]) - 0.12, min(y, head[1]) - 0.12, KERB_HEIGHT + height - 0.25)
                    hi = (max(x, head[0]) + 0.12, max(y, head[1]) + 0.12, KERB_HEIGHT + height - 0.05)
                    builder.box(lo, hi, 0.0, LAMP, (0.85, 0.85, 0.8), 1.2)
                    lamps.append((head[0], head[1], KERB_HEIGHT + height - 0.3))
                elif kind < 0.85:
                    trunk = rng.uniform(2.2, 3.5)
                    radius = rng.uniform(1.4, 2.6)
                    shifted = (x, y + side * 1.5) if along_x else (x + side * 1.5, y)
                    tree(builder, rng, *shifted, trunk, radius)
                else:
                    builder.cylinder(x, y, KERB_HEIGHT, 2.6, 0.04, POLE, (0.5, 0.5, 0.52))
                    plate = [(0.75, 0.05, 0.05), (0.05, 0.2, 0.7), (0.9, 0.9, 0.9), (0.9, 0.7, 0.05)][rng.integers(4)]
                    if along_x:
                        lo, hi = (x - 0.35, y - 0.03, KERB_HEIGHT + 1.9), (x + 0.35, y + 0.03, KERB_HEIGHT + 2.6)
                    else:
                        lo, hi = (x - 0.03, y - 0.35, KERB_HEIGHT + 1.9), (x + 0.03, y + 0.35, KERB_HEIGHT + 2.6)
                    builder.box(lo, hi, 0.0, SIGN, plate, 3.0)
                s += rng.uniform(8, 16)


def build_scene(rng: np.random.Generator, height: int, width: int, frames: int, night: bool,
                pole_height: tuple[float, float] = (5.0, 8.0), pole_pitch_deg: tuple[float, float] = (10.0, 25.0),
                sun_elevation_deg: tuple[float, float] = (25.0, 65.0), lanes_per_direction: tuple[int, int] = (1, 2),
                building_setback_m: tuple[float, float] = (2.0, 8.0)) -> Scene:
    """A random intersection with a roadside camera and an ego drive of ``frames`` frames.

    Args:
      rng: the scene's random generator (the scene is a pure function of its state).
      height, width: rendered image size; K is DAIR-like, scaled to it.
      frames: length of the drive; the vehicle passes the camera's view centre at the middle frame.
      night: night lighting (street lights, lit windows, no sun).
      pole_height, pole_pitch_deg: ranges of the camera's height above the pavement (m) and of
        its pitch below the horizon; sun_elevation_deg: range of the day sun's elevation;
        lanes_per_direction: (fewest, most) lanes each way on either road; building_setback_m:
        range of the buildings' distance behind the sidewalk. The defaults are the v1 benchmark's;
        other bounds draw as many random numbers (but for the lanes, whose count sets how many
        cars are drawn), so the rest of the scene keeps its layout.
    """
    fewest, most = lanes_per_direction
    lanes = (int(rng.integers(fewest, most + 1)), int(rng.integers(fewest, most + 1)))
    half = (lanes[0] * LANE_WIDTH + SHOULDER, lanes[1] * LANE_WIDTH + SHOULDER)
    hw_a, hw_b = half
    b = Builder()
    for sx in (-1.0, 1.0):
        for sy in (-1.0, 1.0):
            x0, x1 = sorted((sx * hw_b, sx * (hw_b + 250)))
            y0, y1 = sorted((sy * hw_a, sy * (hw_a + 250)))
            b.box((x0, y0, 0.0), (x1, y1, KERB_HEIGHT), 0.0, BLOCK, (0.55, 0.55, 0.53), 1.0, rng.uniform())
            _buildings(b, rng, sx, sy, hw_b + rng.uniform(4, 10), hw_a, swap=False, setback_m=building_setback_m)
            _buildings(b, rng, sx, sy, hw_a + 45 + rng.uniform(0, 10), hw_b, swap=True, setback_m=building_setback_m)
    lamps: list = []
    _street_furniture(b, rng, hw_a, hw_b, True, lamps)
    _street_furniture(b, rng, hw_b, hw_a, False, lamps)

    # The roadside camera: on a pole at the kerb of road A, looking along it towards the crossing.
    sx, side = rng.choice([-1.0, 1.0]), rng.choice([-1.0, 1.0])
    direction = rng.choice([-1.0, 1.0])
    lane = int(rng.integers(lanes[0]))
    lane_y = -direction * (LANE_WIDTH / 2 + LANE_WIDTH * lane)  # right-hand traffic
    pole = np.array([sx * (hw_b + rng.uniform(3, 20)), side * (hw_a + 0.8)])
    for _ in range(100):
        cam_height, pitch = rng.uniform(*pole_height), np.deg2rad(rng.uniform(*pole_pitch_deg))
        reach = cam_height / np.tan(pitch)
        if reach > abs(lane_y - pole[1]) + 4:
            break
    look_at = np.array([pole[0] - sx * np.sqrt(reach**2 - (lane_y - pole[1]) ** 2), lane_y])
    yaw = np.arctan2(*(look_at - pole)[::-1]) + np.deg2rad(rng.uniform(-3, 3))
    heading = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    cam_pos = np.array([*(pole + 0.5 * heading[:2]), KERB_HEIGHT + cam_height])
    R_cam = camera_rotation(yaw, pitch, np.deg2rad(rng.uniform(-1.5, 1.5)))
    # Keep the foreground clear: no tree, lamp or sign within a few metres in front of the camera.
    b = _clear_near(b, cam_pos[:2], heading[:2])
    b.cylinder(*pole, KERB_HEIGHT, cam_height + 0.4, 0.15, POLE, (0.5, 0.5, 0.5))

    # Traffic: parked cars in the shoulders, cars waiting on road B, cars moving on road A.
    for sign in (-1.0, 1.0):
        s = hw_b + rng.uniform(10, 20)
        while s < 110:
            if rng.uniform() < 0.6:
                y = rng.choice([-1.0, 1.0]) * (hw_a - SHOULDER / 2)
                _static_car(b, rng, sign * s, y, 0.0 if rng.uniform() < 0.5 else np.pi)
            s += rng.uniform(6, 12)
    for sign in (-1.0, 1.0):
        if rng.uniform() < 0.7:
            y = sign * (hw_a + 3 + rng.uniform(0, 2))
            _static_car(b, rng, -sign * LANE_WIDTH / 2, y, -sign * np.pi / 2)  # right-hand traffic
    speed = rng.uniform(8.0, 15.0)
    positions, velocities, yaws, sizes, objects = [], [], [], [], []
    for lane_index in range(lanes[0]):
        for travel in (-1.0, 1.0):
            y = -travel * (LANE_WIDTH / 2 + LANE_WIDTH * lane_index)
            same_lane = lane_index == lane and travel == direction
            count = 1 if same_lane else int(rng.integers(1, 3))
            for k in range(count):
                size = np.array([rng.uniform(4.0, 4.9), rng.uniform(1.7, 1.9), rng.uniform(1.4, 1.6)])
                if same_lane:  # the car ahead of the ego vehicle, at the ego's speed
                    x0, v = look_at[0] + direction * rng.uniform(22, 35), speed
                else:
                    x0, v = rng.uniform(-90, 90), rng.uniform(6.0, 14.0)
                positions.append((x0, y))
                velocities.append((travel * v, 0.0))
                yaws.append(0.0 if travel > 0 else np.pi)
                sizes.append(size)
                objects.append(_add_car(b, rng))
    cars = Cars(np.array(positions, float), np.array(velocities, float), np.array(yaws, float), np.array(sizes, float), np.array(objects, np.int32))
    ego_size = (4.6, 1.85, EGO_HEIGHT)
    drive = Drive(
        lane_y=float(lane_y), direction=float(direction), speed=float(speed),
        mid_x=float(look_at[0] - direction * 1.3), wobble_amplitude=float(rng.uniform(0.05, 0.25)),
        wobble_period=float(rng.uniform(4, 9)), wobble_phase=float(rng.uniform(0, 2 * np.pi)),
        size=ego_size, objects=_add_car(b, rng),
    )
    if night:
        sun = np.array([0.3, 0.2, 0.93])
    else:
        elevation, azimuth = np.deg2rad(rng.uniform(*sun_elevation_deg)), rng.uniform(0, 2 * np.pi)
        sun = np.array([np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)])
    material, colour, gain, variant = (np.array(v) for v in zip(*b.attributes))
    object_half = np.zeros((len(material), 3))
    for g in (b.geometry(), car_boxes(cars.position, cars.yaw, cars.size, cars.objects),
              car_boxes(np.zeros((1, 2)), np.zeros(1), np.array([ego_size]), np.array([drive.objects]))):
        object_half[g.box_object] = g.box_half
    world_yaw = rng.uniform(-np.pi, np.pi)
    world_t = (rng.uniform(-3000, 3000), rng.uniform(-3000, 3000), rng.uniform(0, 30))
    mount = rpy_matrix(*np.deg2rad(rng.uniform(-0.8, 0.8, 3)))
    return Scene(
        static=b.geometry(), material=material.astype(np.int32), colour=colour.astype(float), gain=gain.astype(float),
        variant=variant.astype(float), object_half=object_half, cars=cars, drive=drive, lamps=np.array(lamps, float).reshape(-1, 3),
        intrinsics=dair_intrinsics(rng, height, width), image_size=(height, width),
        camera_to_map=transform(R_cam, cam_pos),
        virtuallidar_to_map=transform(yaw_matrix(yaw), (*pole, 0.0)),
        map_to_world=transform(yaw_matrix(world_yaw), world_t),
        lidar_to_novatel=transform(mount, (1.1 + rng.uniform(-0.1, 0.1), rng.uniform(-0.05, 0.05), 1.55)),
        sun=sun, night=bool(night), half_widths=half, lanes=lanes,
        conditions=night_conditions() if night else day_conditions(),
    )


def blocks_view(xy, position: np.ndarray, heading: np.ndarray) -> bool:
    """Whether a thing standing at xy [>= 2] (map frame) is within 4 m of a camera at ``position``
    [2] or in the 12 m wedge in front of it (``heading`` [2], unit)."""
    rel = np.asarray(xy[:2]) - position
    ahead = rel @ heading
    return bool(np.linalg.norm(rel) < 4.0 or (0 < ahead < 12.0 and abs(rel @ (-heading[1], heading[0])) < 0.35 * ahead + 3.0))


def _clear_near(builder: Builder, position: np.ndarray, heading: np.ndarray) -> Builder:
    """Drops the poles, trunks, crowns, lamp heads and sign plates that block the camera's view
    (``blocks_view``)."""
    builder.cylinders = [c for c in builder.cylinders if not blocks_view(c[0], position, heading)]
    builder.ellipsoids = [e for e in builder.ellipsoids if not blocks_view(e[0], position, heading)]
    builder.boxes = [x for x in builder.boxes if not (builder.material_of(x[3]) in (LAMP, SIGN) and blocks_view(x[0], position, heading))]
    return builder


def with_additions(scene: Scene, builder: Builder) -> Scene:
    """``scene`` with the static objects of ``builder`` (made with ``first_object=len(scene.material)``) added."""
    if builder.first_object != len(scene.material):
        raise ValueError(f"the builder numbers its objects from {builder.first_object}, the scene has {len(scene.material)}")
    if not builder.attributes:
        return scene
    material, colour, gain, variant = (np.array(v) for v in zip(*builder.attributes))
    added = builder.geometry()
    half = np.zeros((len(material), 3))
    half[added.box_object - builder.first_object] = added.box_half
    return dataclasses.replace(
        scene, static=concatenate(scene.static, added), material=np.concatenate([scene.material, material.astype(np.int32)]),
        colour=np.concatenate([scene.colour, colour.astype(float)]), gain=np.concatenate([scene.gain, gain.astype(float)]),
        variant=np.concatenate([scene.variant, variant.astype(float)]), object_half=np.concatenate([scene.object_half, half]))
