"""Writes the synthetic benchmark in the V2X-Seq / DAIR-V2X cooperative layout.

One scene = one intersection with one roadside camera and one ego drive (one sequence). Every
frame is a cooperative pair: the vehicle LiDAR cloud (binary_compressed PCD) and the roadside
image (JPEG) at the same instant. Calibration JSONs are written per frame id; each pair gets a
non-zero ``system_error_offset`` and its ``virtuallidar_to_world`` is written shifted by minus that
offset, so only the reader's full chain (offset added back) recovers the true extrinsic.
``benchmark.json`` is written last: its presence marks a complete benchmark, and its content
(generator version, seed, configuration) lets a cache be validated. The configuration and the
named benchmarks ("v1", "randomised") are in synthetic.config.

With domain randomisation the "infrastructure-side" camera may be a vehicle camera and the
"vehicle-side" LiDAR a roadside one: the files keep the layout, and the chain the reader composes
from them is still the exact LiDAR -> camera transform of each frame.
"""

from __future__ import annotations

import dataclasses
import json
import multiprocessing
import pathlib
import time as timer
from concurrent.futures import ProcessPoolExecutor

import cv2
import numpy as np
from tqdm import tqdm

from mamv2xcalib_jax.readers.pointcloud import write_pcd
from mamv2xcalib_jax.synthetic import scene as sc
from mamv2xcalib_jax.synthetic.config import BenchmarkConfig
from mamv2xcalib_jax.synthetic.domain import DomainConfig, draw_jpeg_quality, draw_lidar, randomise_scene
from mamv2xcalib_jax.synthetic.lidar import LidarConfig, scan
from mamv2xcalib_jax.synthetic.render import prepare_view, render

GENERATOR_VERSION = 1
BASE_TIMESTAMP_US = 1_626_155_100_000_000  # July 2021, like V2X-Seq
SCENE_SPACING_US = 3_600_000_000
INFRASTRUCTURE_ID_OFFSET = 100_000  # infrastructure frame ids differ from vehicle ones, as in the release
_NIGHT, _SCENE, _FRAME, _SPLIT, _DOMAIN, _LIDAR_MODEL, _JPEG, _WORLD = range(8)  # random streams


@dataclasses.dataclass(frozen=True)
class Summary:
    """Measurements of one ``generate`` call."""

    frames: int
    seconds: float
    points_per_frame: float
    coverage: float  # mean share of image pixels with >= 1 projected LiDAR point (true extrinsic, pinhole)
    within_50m: float  # share of frames with vehicle-LiDAR-to-camera distance <= 50 m
    splits: dict[str, int]


def _rng(config: BenchmarkConfig, *keys: int) -> np.random.Generator:
    return np.random.default_rng(np.random.SeedSequence([config.seed, *keys]))


def scene_domain(config: BenchmarkConfig, index: int) -> DomainConfig:
    """The domain scene ``index`` is drawn from: ``config.domain`` for a share
    ``domain.randomised_fraction`` of the scenes, the v1 world (``DomainConfig()``) for the rest."""
    if _rng(config, _WORLD, index).uniform() < config.domain.randomised_fraction:
        return config.domain
    return DomainConfig()


def benchmark_scene(config: BenchmarkConfig, index: int) -> sc.Scene:
    """Scene ``index`` of the benchmark; a pure function of (seed, index, image size, frames, domain)."""
    night = bool(_rng(config, _NIGHT, index).uniform() < config.night_fraction)
    domain = scene_domain(config, index)
    scene = sc.build_scene(_rng(config, _SCENE, index), config.height, config.width, config.frames_per_scene, night,
                           domain.pole_height, domain.pole_pitch_deg, domain.sun_elevation_deg,
                           domain.lanes_per_direction, domain.building_setback_m)
    return randomise_scene(scene, domain, config.width * config.height, np.random.SeedSequence([config.seed, _DOMAIN, index]))


def benchmark_lidar(config: BenchmarkConfig, index: int) -> LidarConfig:
    """The LiDAR of scene ``index``."""
    return draw_lidar(scene_domain(config, index), config.lidar, _rng(config, _LIDAR_MODEL, index))


def frame_rng(config: BenchmarkConfig, scene_index: int, frame: int) -> np.random.Generator:
    """The random stream of one frame (sensor noise, LiDAR dropout and noise)."""
    return _rng(config, _FRAME, scene_index, frame)


def split_scenes(config: BenchmarkConfig) -> dict[str, list[int]]:
    """Scenes per split, about 70 / 15 / 15 with at least one val and one test scene when N >= 3."""
    n = config.scenes
    order = _rng(config, _SPLIT).permutation(n).tolist()
    n_val = max(1, round(0.15 * n)) if n >= 3 else 0
    n_test = max(1, round(0.15 * n)) if n >= 2 else 0
    return {"train": sorted(order[n_val + n_test :]), "val": sorted(order[:n_val]), "test": sorted(order[n_val : n_val + n_test])}


def config_record(config: BenchmarkConfig) -> dict:
    """The content of benchmark.json for config. Without randomisation it has no "domain" entry:
    the v1 record, so a cached v1 benchmark (whose output is unchanged) stays valid."""
    record = dataclasses.asdict(config)
    if config.domain == DomainConfig():
        del record["domain"]
    return {"generator": "mamv2xcalib_jax.synthetic", "version": GENERATOR_VERSION, "seed": config.seed, "config": record}


def comparable_record(record: dict) -> dict:
    """A benchmark.json content with its domain entry cut to the fields that differ from
    ``DomainConfig()`` (none: no entry). Two records that agree here generate the same files: a
    field added to ``DomainConfig`` at a default that changes nothing keeps older caches valid
    (and their folder names, see datasets.default_benchmark_dir)."""
    defaults = json.loads(json.dumps(dataclasses.asdict(DomainConfig())))
    record = json.loads(json.dumps(record))
    domain = {k: v for k, v in record["config"].pop("domain", {}).items() if k not in defaults or defaults[k] != v}
    if domain:
        record["config"]["domain"] = domain
    return record


def is_complete(out: str | pathlib.Path, config: BenchmarkConfig) -> bool:
    """Whether ``out`` holds a finished benchmark generated with this config and version (up to
    domain fields at their defaults, ``comparable_record``)."""
    path = pathlib.Path(out) / "benchmark.json"
    try:
        return comparable_record(json.loads(path.read_text())) == comparable_record(config_record(config))
    except (OSError, ValueError, KeyError, TypeError, AttributeError):
        return False


def _rt(T: np.ndarray) -> dict:
    return {"rotation": T[:3, :3].tolist(), "translation": [[float(v)] for v in T[:3, 3]]}


def _write_json(path: pathlib.Path, content) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(content, indent=1))


def _coverage(points: np.ndarray, lidar_to_camera: np.ndarray, K: np.ndarray, height: int, width: int) -> float:
    cam = points[:, :3].astype(np.float64) @ lidar_to_camera[:3, :3].T + lidar_to_camera[:3, 3]
    front = cam[:, 2] > 1e-3
    uv = cam[front] @ K.T
    col, row = np.floor(uv[:, 0] / uv[:, 2]), np.floor(uv[:, 1] / uv[:, 2])
    inside = (col >= 0) & (col < width) & (row >= 0) & (row < height)
    return len(np.unique(row[inside] * width + col[inside])) / (height * width)


@dataclasses.dataclass
class _SceneFiles:
    """What one scene contributes to the index files and the summary."""

    infra_info: list
    vehicle_info: list
    cooperative: list
    vehicle_ids: list
    points: int
    coverage: float
    near: int


def _write_scene(root: pathlib.Path, config: BenchmarkConfig, s: int) -> _SceneFiles:
    """Renders, scans and writes the frames of scene ``s`` (a pure function of config and s)."""
    infra, vehicle = root / "infrastructure-side", root / "vehicle-side"
    scene, domain = benchmark_scene(config, s), scene_domain(config, s)
    lidar = benchmark_lidar(config, s)
    moving_camera = scene.camera_to_novatel is not None
    view = None if moving_camera else prepare_view(scene)
    sequence = f"{s:04d}"
    il_to_world = scene.map_to_world @ scene.virtuallidar_to_map
    K, (height, width) = scene.intrinsics, scene.image_size
    distortion = [0.0] * 5 if scene.distortion is None else [float(v) for v in scene.distortion]
    out = _SceneFiles([], [], [], [], 0, 0.0, 0)
    for f in range(config.frames_per_scene):
        index = s * config.frames_per_scene + f
        vid, iid = f"{index:06d}", f"{index + INFRASTRUCTURE_ID_OFFSET:06d}"
        t = sc.frame_time(f, config.frames_per_scene)
        stamp = str(BASE_TIMESTAMP_US + s * SCENE_SPACING_US + f * round(sc.FRAME_PERIOD * 1e6))
        camera_to_map_inv = np.linalg.inv(sc.camera_pose(scene, t))
        rng = frame_rng(config, s, f)
        image, depth = render(scene, prepare_view(scene, sc.camera_pose(scene, t)) if moving_camera else view, t, rng)
        points = scan(scene, lidar, t, rng)
        lidar_to_camera = camera_to_map_inv @ sc.lidar_to_map(scene, t)
        out.points += len(points)
        out.coverage += _coverage(points, lidar_to_camera, K, height, width)
        out.near += np.linalg.norm(lidar_to_camera[:3, 3]) <= 50.0

        image_file = infra / "image" / f"{iid}.jpg"
        image_file.parent.mkdir(parents=True, exist_ok=True)
        quality = draw_jpeg_quality(domain, config.jpeg_quality, _rng(config, _JPEG, s, f))
        if not cv2.imwrite(str(image_file), image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality]):
            raise OSError(f"cannot write {image_file}")
        write_pcd(vehicle / "velodyne" / f"{vid}.pcd", points)
        if config.save_depth:
            (root / "synthetic" / "depth").mkdir(parents=True, exist_ok=True)
            np.save(root / "synthetic" / "depth" / f"{vid}.npy", depth)
        offset = rng.uniform(0.2, 1.5, 2) * rng.choice([-1.0, 1.0], 2)
        written_il_to_world = il_to_world.copy()
        written_il_to_world[:2, 3] -= offset
        _write_json(infra / "calib" / "camera_intrinsic" / f"{iid}.json",
                    {"cam_K": K.ravel().tolist(), "cam_D": distortion, "height": height, "width": width})
        _write_json(infra / "calib" / "virtuallidar_to_camera" / f"{iid}.json", _rt(camera_to_map_inv @ scene.virtuallidar_to_map))
        _write_json(infra / "calib" / "virtuallidar_to_world" / f"{iid}.json", _rt(written_il_to_world))
        _write_json(vehicle / "calib" / "lidar_to_novatel" / f"{vid}.json", {"transform": _rt(scene.lidar_to_novatel)})
        _write_json(vehicle / "calib" / "novatel_to_world" / f"{vid}.json", _rt(scene.map_to_world @ sc.rig_to_map(scene, t)))
        out.infra_info.append({
            "frame_id": iid, "image_path": f"image/{iid}.jpg", "pointcloud_path": None,
            "image_timestamp": stamp, "pointcloud_timestamp": stamp,
            "calib_camera_intrinsic_path": f"calib/camera_intrinsic/{iid}.json",
            "calib_virtuallidar_to_camera_path": f"calib/virtuallidar_to_camera/{iid}.json",
            "calib_virtuallidar_to_world_path": f"calib/virtuallidar_to_world/{iid}.json",
            "sequence_id": sequence, "night": scene.night,
        })
        out.vehicle_info.append({
            "frame_id": vid, "image_path": None, "pointcloud_path": f"velodyne/{vid}.pcd",
            "image_timestamp": stamp, "pointcloud_timestamp": stamp, "sequence_id": sequence,
            "calib_lidar_to_novatel_path": f"calib/lidar_to_novatel/{vid}.json",
            "calib_novatel_to_world_path": f"calib/novatel_to_world/{vid}.json",
        })
        out.cooperative.append({
            "infrastructure_image_path": f"infrastructure-side/image/{iid}.jpg", "infrastructure_pointcloud_path": None,
            "vehicle_image_path": None, "vehicle_pointcloud_path": f"vehicle-side/velodyne/{vid}.pcd",
            "infrastructure_frame": iid, "vehicle_frame": vid,
            "infrastructure_sequence": sequence, "vehicle_sequence": sequence,
            "system_error_offset": {"delta_x": float(offset[0]), "delta_y": float(offset[1])},
        })
        out.vehicle_ids.append(vid)
    return out


def generate(out: str | pathlib.Path, config: BenchmarkConfig, progress: bool = True, workers: int = 1) -> Summary:
    """Generates the benchmark into ``out`` (created; files of the same names are overwritten).

    ``workers`` > 1 writes scenes in that many processes; the files are the same (every scene is
    a pure function of the config and its index).

    Returns the measurements (time, points per frame, image coverage by LiDAR points).
    """
    root = pathlib.Path(out)
    splits = split_scenes(config)
    split_of = {s: name for name, scenes in splits.items() for s in scenes}
    start = timer.perf_counter()
    bar = tqdm(total=config.scenes * config.frames_per_scene, desc="generate", unit="frame", disable=not progress)
    workers = max(1, min(workers, config.scenes))
    if workers == 1:
        scenes = []
        for s in range(config.scenes):
            scenes.append(_write_scene(root, config, s))
            bar.update(config.frames_per_scene)
    else:
        # "spawn": a forked copy of a process that has started JAX's threads may deadlock.
        with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
            futures = [pool.submit(_write_scene, root, config, s) for s in range(config.scenes)]
            for future in futures:
                future.add_done_callback(lambda _: bar.update(config.frames_per_scene))
            scenes = [future.result() for future in futures]
    bar.close()
    split_ids: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for s, files in enumerate(scenes):
        split_ids[split_of[s]].extend(files.vehicle_ids)
    _write_json(root / "infrastructure-side" / "data_info.json", [e for f in scenes for e in f.infra_info])
    _write_json(root / "vehicle-side" / "data_info.json", [e for f in scenes for e in f.vehicle_info])
    _write_json(root / "cooperative" / "data_info.json", [e for f in scenes for e in f.cooperative])
    _write_json(root / "cooperative" / "split.json", {"cooperative_split": split_ids})
    _write_json(root / "benchmark.json", config_record(config))
    frames = max(1, config.scenes * config.frames_per_scene)
    return Summary(
        frames=config.scenes * config.frames_per_scene, seconds=timer.perf_counter() - start,
        points_per_frame=sum(f.points for f in scenes) / frames, coverage=sum(f.coverage for f in scenes) / frames,
        within_50m=sum(f.near for f in scenes) / frames, splits={k: len(v) for k, v in splits.items()},
    )
