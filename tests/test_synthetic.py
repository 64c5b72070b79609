"""The synthetic V2X benchmark: layout, determinism, and one geometry for camera and LiDAR."""

import dataclasses
import json
import pathlib

import cv2
import numpy as np
import pytest

from mamv2xcalib_jax import cli
from mamv2xcalib_jax.readers import read_point_cloud
from mamv2xcalib_jax.readers.v2x_seq import read_v2x_seq
from mamv2xcalib_jax.synthetic import scene as sc
from mamv2xcalib_jax.synthetic.config import BenchmarkConfig
from mamv2xcalib_jax.synthetic.lidar import LidarConfig, scan
from mamv2xcalib_jax.synthetic.raycast import concatenate, intersect
from mamv2xcalib_jax.synthetic.render import prepare_view, render
from mamv2xcalib_jax.synthetic.writer import benchmark_scene, is_complete

HEIGHT, WIDTH = 96, 160
ARGS = ["--scenes", "3", "--frames-per-scene", "3", "--seed", "7", "--width", str(WIDTH), "--height", str(HEIGHT),
        "--night-fraction", "0.5", "--save-depth", "--set", "lidar.azimuth_steps=720"]
CONFIG = BenchmarkConfig(scenes=3, frames_per_scene=3, seed=7, width=WIDTH, height=HEIGHT, night_fraction=0.5,
                         save_depth=True, lidar=LidarConfig(azimuth_steps=720))


@pytest.fixture(scope="module")
def bench(tmp_path_factory) -> pathlib.Path:
    root = tmp_path_factory.mktemp("bench")
    assert cli.main(["generate", "--out", str(root), *ARGS]) == 0
    return root


def test_layout_files_exist_and_parse(bench, capsys):
    coop = json.loads((bench / "cooperative" / "data_info.json").read_text())
    infra = {e["frame_id"]: e for e in json.loads((bench / "infrastructure-side" / "data_info.json").read_text())}
    vehicle = {e["frame_id"]: e for e in json.loads((bench / "vehicle-side" / "data_info.json").read_text())}
    assert len(coop) == len(infra) == len(vehicle) == 9
    split = json.loads((bench / "cooperative" / "split.json").read_text())["cooperative_split"]
    assert all(len(split[k]) == 3 for k in ("train", "val", "test"))  # one scene each
    assert sorted(sum(split.values(), [])) == sorted(vehicle)
    for pair in coop:
        assert min(abs(pair["system_error_offset"]["delta_x"]), abs(pair["system_error_offset"]["delta_y"])) > 0.1
        i, v = infra[pair["infrastructure_frame"]], vehicle[pair["vehicle_frame"]]
        assert i["sequence_id"] == v["sequence_id"] and i["image_timestamp"] == v["pointcloud_timestamp"]
        image = cv2.imread(str(bench / pair["infrastructure_image_path"]))
        assert image.shape == (HEIGHT, WIDTH, 3)
        intrinsic = json.loads((bench / "infrastructure-side" / i["calib_camera_intrinsic_path"]).read_text())
        assert (intrinsic["height"], intrinsic["width"]) == (HEIGHT, WIDTH) and len(intrinsic["cam_K"]) == 9
        for key in ("calib_virtuallidar_to_camera_path", "calib_virtuallidar_to_world_path"):
            assert np.array(json.loads((bench / "infrastructure-side" / i[key]).read_text())["rotation"]).shape == (3, 3)
        assert "transform" in json.loads((bench / "vehicle-side" / v["calib_lidar_to_novatel_path"]).read_text())
        points = read_point_cloud(bench / pair["vehicle_pointcloud_path"])
        assert len(points) > 5000 and 0 <= points[:, 3].min() and points[:, 3].max() <= 255
        assert np.linalg.norm(points[:, :3], axis=1).max() <= CONFIG.lidar.max_range + 0.2
    assert b"binary_compressed" in (bench / coop[0]["vehicle_pointcloud_path"]).read_bytes()[:400]
    stamps = [int(vehicle[p["vehicle_frame"]]["pointcloud_timestamp"]) for p in coop[:3]]
    assert np.diff(stamps).tolist() == [100_000, 100_000]  # 10 Hz, microseconds
    assert is_complete(bench, CONFIG) and not is_complete(bench, dataclasses.replace(CONFIG, seed=8))
    capsys.readouterr()
    assert cli.main(["generate", "--out", str(bench), *ARGS]) == 0  # a cache hit: nothing rewritten
    assert "already holds" in capsys.readouterr().out


def test_deterministic_for_a_seed(bench, tmp_path):
    assert cli.main(["generate", "--out", str(tmp_path), *ARGS]) == 0
    files = sorted(p.relative_to(bench) for p in bench.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    assert all((bench / f).read_bytes() == (tmp_path / f).read_bytes() for f in files)


def _depth_agreement(points, lidar_to_camera, K, depth) -> tuple[float, int]:
    """Share of in-view points whose camera depth matches the depth buffer at their pixel."""
    cam = points[:, :3].astype(np.float64) @ lidar_to_camera[:3, :3].T + lidar_to_camera[:3, 3]
    cam = cam[cam[:, 2] > 0.5]
    uv = cam @ K.T
    col, row = np.floor(uv[:, 0] / uv[:, 2]).astype(int), np.floor(uv[:, 1] / uv[:, 2]).astype(int)
    inside = (col >= 0) & (col < depth.shape[1]) & (row >= 0) & (row < depth.shape[0])
    z, rendered = cam[inside, 2], depth[row[inside], col[inside]]
    return float(np.mean(np.abs(rendered - z) < 0.01 * z + 0.03)), int(inside.sum())


def test_reader_chain_projects_lidar_onto_rendered_surfaces(bench):
    """The chain composed from the files by the V2X-Seq reader equals the generator's own poses, and
    projects the generated LiDAR where the renderer put the same surfaces; a 2 degree error does not."""
    records = read_v2x_seq(bench)
    assert len(records) == 9 and {r.image_size for r in records} == {(HEIGHT, WIDTH)}
    for number, record in enumerate(records):
        s, f = divmod(number, CONFIG.frames_per_scene)
        scene = benchmark_scene(CONFIG, s)
        truth = np.linalg.inv(scene.camera_to_map) @ sc.lidar_to_map(scene, sc.frame_time(f, CONFIG.frames_per_scene))
        np.testing.assert_allclose(record.lidar_to_camera, truth, atol=1e-8)
        np.testing.assert_allclose(record.intrinsics, scene.intrinsics, rtol=1e-12)
        assert record.lidar_to_camera_distance <= 50.0
        points = read_point_cloud(record.pointcloud_path)
        depth = np.load(bench / "synthetic" / "depth" / f"{record.frame_id}.npy")
        agree, count = _depth_agreement(points, record.lidar_to_camera, record.intrinsics, depth)
        assert count > 300 and agree > 0.6, (record.frame_id, agree, count)
        wrong = record.lidar_to_camera.copy()
        wrong[:3, :3] = sc.rpy_matrix(np.deg2rad(2.0), 0.0, 0.0) @ wrong[:3, :3]  # tilt about the camera x axis
        assert _depth_agreement(points, wrong, record.intrinsics, depth)[0] < agree - 0.3


def test_camera_ray_through_each_lidar_point_meets_it_first():
    """Noise-free LiDAR: the camera ray through a point's exact projection hits nothing before it, and
    for the points the camera sees (most) it hits that very point."""
    scene = sc.build_scene(np.random.default_rng(3), HEIGHT, WIDTH, 9, night=False)
    config = LidarConfig(azimuth_steps=360, range_noise=0.0, dropout=0.0)
    time = sc.frame_time(2, 9)
    points = scan(scene, config, time, np.random.default_rng(0))
    lidar_to_map = sc.lidar_to_map(scene, time)
    world = points[:, :3].astype(np.float64) @ lidar_to_map[:3, :3].T + lidar_to_map[:3, 3]
    cam = (world - scene.camera_to_map[:3, 3]) @ scene.camera_to_map[:3, :3]
    front = cam[:, 2] > 0.5
    directions = (cam[front] / cam[front, 2:3]) @ scene.camera_to_map[:3, :3].T
    geometry = concatenate(scene.static, sc.dynamic_geometry(scene, time, ego=True))
    seen = intersect(geometry, scene.camera_to_map[:3, 3], directions, chunk=1024).t
    z = cam[front, 2]
    # float32 storage of the points: ~1e-5 m at 100 m.
    assert np.all(seen <= z + 2e-4 * (1 + z / 10))
    assert np.mean(np.abs(seen - z) < 2e-4 * (1 + z / 10)) > 0.6


def test_night_is_darker_than_day():
    means = []
    for night in (False, True):
        scene = sc.build_scene(np.random.default_rng(11), 48, 80, 5, night=night)
        image, depth = render(scene, prepare_view(scene), 0.0, np.random.default_rng(0))
        assert image.shape == (48, 80, 3) and image.dtype == np.uint8 and np.isfinite(depth).mean() > 0.5
        means.append(image.mean())
    assert means[1] < 0.6 * means[0]


def test_ego_vehicle_passes_near_the_camera_and_through_its_view():
    frames = 30
    near, visible = [], []
    for seed in range(12):
        scene = sc.build_scene(np.random.default_rng(seed), 540, 960, frames, night=False)
        for f in range(frames):
            lidar = np.linalg.inv(scene.camera_to_map) @ sc.lidar_to_map(scene, sc.frame_time(f, frames))
            near.append(np.linalg.norm(lidar[:3, 3]) <= 50.0)
            u, v, w = scene.intrinsics @ lidar[:3, 3]
            visible.append(w > 0 and 0 <= u / w < 960 and 0 <= v / w < 540)
    assert np.mean(near) > 0.9 and np.mean(visible) > 0.7


def test_figure_draws_true_and_perturbed_projection(bench, tmp_path):
    out = tmp_path / "figure.png"
    assert cli.main(["figure", "--data", str(bench), "--frame", "000004", "--max-deg", "10", "--seed", "0",
                     "--scale", "1", "--out", str(out)]) == 0
    figure = cv2.imread(str(out))
    assert figure.shape == (HEIGHT, 2 * WIDTH, 3)
    image = cv2.imread(str(bench / "infrastructure-side" / "image" / "100004.jpg"))
    true_panel, perturbed_panel = figure[:, :WIDTH], figure[:, WIDTH:]
    below_label = slice(HEIGHT // 3, HEIGHT)  # the labels differ anyway
    assert np.mean(np.any(true_panel[below_label] != image[below_label], axis=-1)) > 0.02  # points are drawn
    assert np.mean(np.any(true_panel[below_label] != perturbed_panel[below_label], axis=-1)) > 0.02
    assert cli.main(["figure", "--data", str(bench), "--frame", "nope", "--out", str(out)]) == 2
