"""Domain randomisation of the synthetic benchmark: off leaves v1 unchanged, every field has the
effect it documents, and randomised frames stay geometrically exact."""

from __future__ import annotations

import dataclasses
import json
import pathlib

import cv2
import numpy as np
import pytest

from mamv2xcalib_jax.datasets import DEFAULT_BENCHMARK, default_benchmark_dir
from mamv2xcalib_jax.geometry import matrix_to_euler_xyz
from mamv2xcalib_jax.readers import read_point_cloud
from mamv2xcalib_jax.readers.v2x_seq import read_v2x_seq
from mamv2xcalib_jax.synthetic import scene as sc
from mamv2xcalib_jax.synthetic import writer
from mamv2xcalib_jax.synthetic.config import RANDOMISED_DOMAIN, BenchmarkConfig, benchmark_preset
from mamv2xcalib_jax.synthetic.domain import CAMERA_MODELS, LIDAR_MODELS, DomainConfig, randomise_scene, render_size
from mamv2xcalib_jax.synthetic.lidar import LidarConfig, scan
from mamv2xcalib_jax.synthetic.render import camera_rays, prepare_view, render
from mamv2xcalib_jax.synthetic.texture import albedo_and_emission

TINY_LIDAR = LidarConfig(beams=16, azimuth_steps=360)
V1_TINY = BenchmarkConfig(scenes=2, frames_per_scene=2, seed=0, width=96, height=64, night_fraction=0.5, lidar=TINY_LIDAR)
# Seed 9 gives the four camera / LiDAR mount pairs, distorted lenses and rain (checked below),
# every mount turned about the camera's centre.
DOMAIN = dataclasses.replace(RANDOMISED_DOMAIN, vehicle_camera_fraction=0.5, roadside_lidar_fraction=0.5,
                             distortion_fraction=0.5, fog_fraction=0.0, rain_fraction=0.3, mount_rotation_deg=10.0)
RANDOMISED_TINY = BenchmarkConfig(scenes=4, frames_per_scene=2, seed=9, width=160, height=96, save_depth=True,
                                  domain=DOMAIN)
H, W = 48, 80


@pytest.fixture(scope="module")
def bench(tmp_path_factory):
    root = tmp_path_factory.mktemp("randomised")
    writer.generate(root, RANDOMISED_TINY, progress=False)
    return root


@pytest.fixture(scope="module")
def day_scene() -> sc.Scene:
    return sc.build_scene(np.random.default_rng(5), H, W, 3, night=False)


def files_of(root):
    return {p.relative_to(root): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


def randomised(scene: sc.Scene, **fields) -> sc.Scene:
    return randomise_scene(scene, DomainConfig(**fields), H * W, np.random.SeedSequence(1))


def rendered(scene: sc.Scene, seed: int = 0) -> np.ndarray:
    return render(scene, prepare_view(scene), 0.0, np.random.default_rng(seed))[0].astype(np.float64)


def frame_image(config: BenchmarkConfig, s: int, f: int) -> np.ndarray:
    """The generator's image of frame f of scene s, rendered again."""
    scene = writer.benchmark_scene(config, s)
    t = sc.frame_time(f, config.frames_per_scene)
    return render(scene, prepare_view(scene, sc.camera_pose(scene, t)), t, writer.frame_rng(config, s, f))[0]


# Off: v1 unchanged.
def test_off_domain_leaves_the_v1_benchmark_unchanged(tmp_path, monkeypatch):
    """DomainConfig() generates exactly what the generator writes without the randomisation step;
    benchmark.json keeps v1's record, and the cached v1 benchmark keeps its folder name."""
    writer.generate(tmp_path / "v1", V1_TINY, progress=False)
    monkeypatch.setattr(writer, "randomise_scene", lambda scene, *args: scene)
    writer.generate(tmp_path / "bypassed", V1_TINY, progress=False)
    assert files_of(tmp_path / "v1") == files_of(tmp_path / "bypassed")
    record = json.loads((tmp_path / "v1" / "benchmark.json").read_text())
    assert record["version"] == 1 and "domain" not in record["config"]
    assert writer.is_complete(tmp_path / "v1", V1_TINY)
    assert not writer.is_complete(tmp_path / "v1", dataclasses.replace(V1_TINY, domain=DomainConfig(fog_fraction=0.5)))
    assert default_benchmark_dir(tmp_path, benchmark_preset("v1")).name == "synthetic_v1_seed0_80x8_480x272"
    randomised_dir = default_benchmark_dir(tmp_path, benchmark_preset("randomised"))
    assert randomised_dir.name.startswith("synthetic_v1_seed0_80x8_400x225_") and randomised_dir != default_benchmark_dir(
        tmp_path, dataclasses.replace(benchmark_preset("randomised"), domain=DOMAIN))


def test_a_mixed_benchmark_draws_each_scene_from_one_of_the_two_worlds(tmp_path):
    """With randomised_fraction 0.5 every scene's files are byte for byte those of the fully
    randomised benchmark or of the v1 benchmark of the same seed and size, and both occur."""
    randomised_config = dataclasses.replace(RANDOMISED_TINY, scenes=8, frames_per_scene=1, width=64, height=48,
                                            save_depth=False, lidar=TINY_LIDAR)
    worlds = {"mixed": dataclasses.replace(randomised_config, domain=dataclasses.replace(DOMAIN, randomised_fraction=0.5)),
              "randomised": randomised_config, "v1": dataclasses.replace(randomised_config, domain=DomainConfig())}
    for name, config in worlds.items():
        writer.generate(tmp_path / name, config, progress=False)
    files = {name: files_of(tmp_path / name) for name in worlds}
    drawn_from = []
    for s in range(randomised_config.scenes):
        iid = f"{s + writer.INFRASTRUCTURE_ID_OFFSET:06d}"
        scene_files = [pathlib.Path(f"infrastructure-side/image/{iid}.jpg"), pathlib.Path(f"vehicle-side/velodyne/{s:06d}.pcd"),
                       pathlib.Path(f"infrastructure-side/calib/camera_intrinsic/{iid}.json"),
                       pathlib.Path(f"infrastructure-side/calib/virtuallidar_to_camera/{iid}.json")]
        of = {name: [files[name][path] for path in scene_files] for name in worlds}
        matches = [name for name in ("randomised", "v1") if of[name] == of["mixed"]]
        assert len(matches) == 1, f"scene {s} matches {matches}"
        assert writer.scene_domain(worlds["mixed"], s) == (DomainConfig() if matches == ["v1"] else worlds["mixed"].domain)
        drawn_from.append(matches[0])
    assert set(drawn_from) == {"randomised", "v1"}
    assert benchmark_preset("mixed").domain == dataclasses.replace(RANDOMISED_DOMAIN, randomised_fraction=0.5)
    with pytest.raises(ValueError, match="randomised_fraction"):
        DomainConfig(randomised_fraction=1.5)


def test_a_domain_field_at_its_default_keeps_a_cache_valid_and_its_name(tmp_path):
    """A benchmark.json written before a domain field existed (the field missing, its default
    changing nothing) still validates the cache; a field off its default does not. The cache
    folders' names are pinned: they are where users' generated benchmarks live."""
    config = dataclasses.replace(RANDOMISED_TINY, scenes=1, frames_per_scene=1, width=32, height=24, save_depth=False)
    writer.generate(tmp_path, config, progress=False)
    record = json.loads((tmp_path / "benchmark.json").read_text())
    del record["config"]["domain"]["randomised_fraction"]
    (tmp_path / "benchmark.json").write_text(json.dumps(record))
    assert writer.is_complete(tmp_path, config)
    assert not writer.is_complete(tmp_path, dataclasses.replace(config, domain=dataclasses.replace(DOMAIN, randomised_fraction=0.5)))
    names = {name: default_benchmark_dir(tmp_path, benchmark_preset(name)).name for name in ("randomised", "randomised_mounts", "mixed", "open", "arterial")}
    assert names == {"randomised": "synthetic_v1_seed0_80x8_400x225_b50ef409ed",
                     "randomised_mounts": "synthetic_v1_seed0_80x8_400x225_f128ee8f50",
                     "mixed": "synthetic_v1_seed0_80x8_400x225_f5797bc26a",
                     "open": "synthetic_v1_seed0_80x8_400x225_6faac076f9",
                     "arterial": "synthetic_v1_seed0_80x8_400x225_ccfc5717fa"}
    # The default: the open world at 320 drives, in the folder of `--benchmark open --benchmark-set scenes=320`,
    # which is the randomised world's with the layout fields widened.
    assert DEFAULT_BENCHMARK == dataclasses.replace(benchmark_preset("open"), scenes=320)
    assert benchmark_preset("open") == dataclasses.replace(benchmark_preset("randomised"), domain=dataclasses.replace(
        benchmark_preset("randomised").domain, lanes_per_direction=(1, 4), building_setback_m=(2.0, 50.0)))
    assert default_benchmark_dir(tmp_path).name == "synthetic_v1_seed0_320x8_400x225_6faac076f9"
    assert benchmark_preset("arterial") == dataclasses.replace(benchmark_preset("open"), domain=dataclasses.replace(
        benchmark_preset("open").domain, gantry_fraction=0.6, tree_row_fraction=0.5, skyline_fraction=0.6))


def test_parallel_generation_writes_the_same_files(tmp_path):
    config = dataclasses.replace(RANDOMISED_TINY, scenes=2, frames_per_scene=1, width=64, height=48, save_depth=False)
    writer.generate(tmp_path / "one", config, progress=False, workers=1)
    writer.generate(tmp_path / "two", config, progress=False, workers=2)
    assert files_of(tmp_path / "one") == files_of(tmp_path / "two")


# Geometry stays exact.
def _depth_agreement(points, lidar_to_camera, K, D, depth) -> tuple[float, float, int]:
    """Projects the points with (K, D): the share whose camera depth lies within the depth range of
    the 3x3 pixels around their pixel, the share in front of all of them (a surface the camera
    should have seen), and the count in view. The neighbourhood allows for the depth change
    across one pixel (grazing ground in a 68-row image changes by a few per cent)."""
    cam = points[:, :3].astype(np.float64) @ lidar_to_camera[:3, :3].T + lidar_to_camera[:3, 3]
    cam = cam[cam[:, 2] > 0.5]
    uv = cv2.projectPoints(cam, np.zeros(3), np.zeros(3), K, np.zeros(5) if D is None else D)[0][:, 0]
    col, row = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    inside = (col >= 0) & (col < depth.shape[1]) & (row >= 0) & (row < depth.shape[0])
    z = cam[inside, 2]
    padded = np.pad(depth, 1, mode="edge")
    around = np.stack([padded[row[inside] + 1 + a, col[inside] + 1 + b] for a in (-1, 0, 1) for b in (-1, 0, 1)])
    tolerance = 0.01 * z + 0.03
    low, high = around.min(axis=0) - tolerance, around.max(axis=0) + tolerance
    return float(np.mean((z >= low) & (z <= high))), float(np.mean(z < low)), int(inside.sum())


def test_randomised_frames_are_geometrically_exact(bench):
    """For every mount pair, lens and camera: the reader's chain is the generator's pose, and the
    LiDAR projected with it (and the written distortion) lands on the rendered depth."""
    scenes = [writer.benchmark_scene(RANDOMISED_TINY, s) for s in range(RANDOMISED_TINY.scenes)]
    mounts = {(s.camera_to_novatel is not None, s.lidar_rig_to_map is not None) for s in scenes}
    assert mounts == {(False, False), (False, True), (True, False), (True, True)}
    assert any(s.distortion is not None for s in scenes) and any(s.conditions.rain > 0 for s in scenes)
    records = read_v2x_seq(bench)
    assert len(records) == 8
    for number, record in enumerate(records):
        s, f = divmod(number, RANDOMISED_TINY.frames_per_scene)
        scene, t = scenes[s], sc.frame_time(f, RANDOMISED_TINY.frames_per_scene)
        truth = np.linalg.inv(sc.camera_pose(scene, t)) @ sc.lidar_to_map(scene, t)
        np.testing.assert_allclose(record.lidar_to_camera, truth, atol=1e-8)
        np.testing.assert_allclose(record.intrinsics, scene.intrinsics, rtol=1e-12)
        assert record.image_size == scene.image_size
        expected_D = np.zeros(5) if scene.distortion is None else scene.distortion
        np.testing.assert_allclose(record.distortion, expected_D, atol=0)
        points = read_point_cloud(record.pointcloud_path)
        depth = np.load(bench / "synthetic" / "depth" / f"{record.frame_id}.npy")
        agree, in_front, count = _depth_agreement(points, record.lidar_to_camera, record.intrinsics, scene.distortion, depth)
        assert count > 1000 and agree > 0.75 and in_front < 0.015, (record.frame_id, agree, in_front, count)
        wrong = record.lidar_to_camera.copy()
        wrong[:3, :3] = sc.rpy_matrix(np.deg2rad(2.0), 0.0, 0.0) @ wrong[:3, :3]  # tilt about the camera x axis
        assert _depth_agreement(points, wrong, record.intrinsics, scene.distortion, depth)[1] > in_front + 0.03


def test_distorted_rays_project_back_onto_their_pixel_centres():
    K = np.array([[90.0, 0.0, 41.0], [0.0, 91.0, 23.0], [0.0, 0.0, 1.0]])
    D = np.array([-0.15, 0.15, 0.001, -0.001, 0.0])
    origin, directions, pixels = camera_rays(K, np.eye(4), H, W, D)
    uv = cv2.projectPoints(directions, np.zeros(3), np.zeros(3), K, D)[0][:, 0]
    centres = np.stack([pixels % W + 0.5, pixels // W + 0.5], 1)
    np.testing.assert_allclose(uv, centres, atol=1e-6)
    pinhole = camera_rays(K, np.eye(4), H, W)[1]
    corner = np.argmax(np.linalg.norm(pinhole[:, :2], axis=1))
    assert np.linalg.norm(directions[corner, :2]) > np.linalg.norm(pinhole[corner, :2]) * 1.01  # barrel


def test_distortion_fraction_and_ranges():
    domain = DomainConfig(distortion_fraction=0.5, distortion_k1=(-0.1, -0.05), distortion_k2=(0.02, 0.04),
                          distortion_tangential=0.002)
    config = dataclasses.replace(V1_TINY, scenes=40, domain=domain)
    lenses = [writer.benchmark_scene(config, s).distortion for s in range(config.scenes)]
    drawn = np.array([D for D in lenses if D is not None])
    assert 10 < len(drawn) < 30
    assert np.all((-0.1 <= drawn[:, 0]) & (drawn[:, 0] <= -0.05) & (0.02 <= drawn[:, 1]) & (drawn[:, 1] <= 0.04))
    assert np.all(np.abs(drawn[:, 2:4]) <= 0.002) and np.all(drawn[:, 4] == 0)


# Cameras and mounts.
@pytest.mark.parametrize("model", CAMERA_MODELS, ids=lambda m: m.name)
def test_camera_model_sets_size_focal_length_and_principal_point(model):
    domain = DomainConfig(cameras=(model,), principal_offset=0.03, pixel_aspect_jitter=0.02)
    config = dataclasses.replace(V1_TINY, scenes=8, width=160, height=90, domain=domain)
    fx_drawn = []
    for s in range(config.scenes):
        scene = writer.benchmark_scene(config, s)
        h, w = scene.image_size
        assert (h, w) == render_size(model, 160 * 90) and abs(h * w - 160 * 90) < 0.03 * 160 * 90
        assert abs(w / h - model.width / model.height) < 0.02 * model.width / model.height
        K = scene.intrinsics
        fx = K[0, 0] * model.width / w  # on the real sensor
        fx_drawn.append(fx)
        assert model.fx_min <= fx <= model.fx_max
        assert abs(K[1, 1] * model.height / h / fx - 1) <= 0.02 + 1e-9
        assert abs(K[0, 2] / w - 0.5) <= 0.03 + 1e-9 and abs(K[1, 2] / h - 0.5) <= 0.03 + 1e-9
    assert np.ptp(fx_drawn) > 0.3 * (model.fx_max - model.fx_min)


def test_cameras_are_drawn_from_every_model():
    config = dataclasses.replace(V1_TINY, scenes=24, domain=DomainConfig(cameras=CAMERA_MODELS))
    fx_per_size = {}
    for s in range(config.scenes):
        scene = writer.benchmark_scene(config, s)
        fx_per_size.setdefault(scene.image_size, []).append(scene.intrinsics[0, 0] / scene.image_size[1])
    assert set(fx_per_size) == {render_size(m, 96 * 64) for m in CAMERA_MODELS}  # nuScenes shares the 16:9 size
    assert writer.benchmark_scene(V1_TINY, 0).image_size == (64, 96)


def test_pole_ranges_move_the_camera_and_keep_the_layout():
    config = dataclasses.replace(V1_TINY, scenes=6, domain=DomainConfig(pole_height=(8.5, 9.0), pole_pitch_deg=(4.0, 5.0),
                                                                          sun_elevation_deg=(70.0, 71.0)))
    for s in range(config.scenes):
        scene, v1 = writer.benchmark_scene(config, s), writer.benchmark_scene(V1_TINY, s)
        forward = scene.camera_to_map[:3, 2]
        assert 8.5 <= scene.camera_to_map[2, 3] - sc.KERB_HEIGHT <= 9.0
        assert 4.0 <= np.degrees(-np.arcsin(forward[2])) <= 5.0 + 1e-9
        assert scene.night or 70.0 <= np.degrees(np.arcsin(scene.sun[2])) <= 71.0 + 1e-9
        np.testing.assert_array_equal(scene.static.box_centre, v1.static.box_centre)  # same draws, same city


def test_layout_ranges_widen_the_roads_and_set_the_buildings_back():
    config = dataclasses.replace(V1_TINY, scenes=4, domain=DomainConfig(lanes_per_direction=(3, 4), building_setback_m=(30.0, 40.0)))
    for s in range(config.scenes):
        scene = writer.benchmark_scene(config, s)
        assert all(3 <= lanes <= 4 for lanes in scene.lanes)
        np.testing.assert_allclose(scene.half_widths, np.array(scene.lanes) * sc.LANE_WIDTH + sc.SHOULDER)
        buildings = scene.material[scene.static.box_object] == sc.BUILDING
        centre, half = scene.static.box_centre[buildings], scene.static.box_half[buildings]
        assert len(centre) > 0
        # Each building faces one of the roads: its near face lies 30-40 m behind that road's sidewalk.
        near_face = np.abs(centre[:, :2]) - half[:, :2]  # distance from road B's (x) and road A's (y) centre lines
        behind_a = near_face[:, 1] - (scene.half_widths[0] + sc.SIDEWALK)
        behind_b = near_face[:, 0] - (scene.half_widths[1] + sc.SIDEWALK)
        facing = np.where(np.abs(behind_a - 35.0) <= 5.0 + 1e-9, behind_a, behind_b)
        assert np.all((facing >= 30.0 - 1e-9) & (facing <= 40.0 + 1e-9))


def test_building_setback_moves_only_the_buildings_away_from_the_road():
    v1 = writer.benchmark_scene(V1_TINY, 1)
    config = dataclasses.replace(V1_TINY, domain=DomainConfig(building_setback_m=(20.0, 26.0)))
    scene = writer.benchmark_scene(config, 1)  # the same draws: the buildings 18 m farther back, all else in place
    buildings = v1.material[v1.static.box_object] == sc.BUILDING
    assert np.array_equal(scene.material, v1.material) and scene.lanes == v1.lanes and buildings.sum() > 0
    np.testing.assert_array_equal(scene.static.box_centre[~buildings], v1.static.box_centre[~buildings])
    np.testing.assert_allclose(scene.static.box_half, v1.static.box_half, atol=1e-9)
    moved = np.abs(scene.static.box_centre[buildings, :2]) - np.abs(v1.static.box_centre[buildings, :2])
    np.testing.assert_allclose(np.sort(moved, axis=1), np.tile([0.0, 18.0], (int(buildings.sum()), 1)), atol=1e-9)


STRUCTURES = ("gantry_fraction", "tree_row_fraction", "skyline_fraction")


def added_primitives(scene: sc.Scene, base: sc.Scene) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per kind (box, cyl, ell): (centre or base [n, 3], extent [n, 3] or radius/height, object ids) of the primitives
    ``scene`` has and ``base`` has not (the structures number their objects after the scene's)."""
    first = len(base.material)
    g = scene.static
    out = {}
    for kind, centre, extent, obj in (("box", g.box_centre, g.box_half, g.box_object),
                                      ("cyl", g.cyl_base, np.stack([g.cyl_radius, g.cyl_radius, g.cyl_height], 1), g.cyl_object),
                                      ("ell", g.ell_centre, g.ell_radii, g.ell_object)):
        new = obj >= first
        out[kind] = (centre[new], extent[new], obj[new])
    return out


@pytest.mark.parametrize("field", STRUCTURES)
def test_each_structure_adds_objects_of_its_own_after_the_scene(field):
    config = dataclasses.replace(V1_TINY, scenes=4, domain=DomainConfig(vehicle_camera_fraction=0.5))  # pole and roof cameras
    assert {writer.benchmark_scene(config, s).camera_to_novatel is None for s in range(config.scenes)} == {True, False}
    for s in range(config.scenes):
        base = writer.benchmark_scene(config, s)
        scene = writer.benchmark_scene(dataclasses.replace(config, domain=dataclasses.replace(config.domain, **{field: 1.0})), s)
        first = len(base.material)
        # The scene is kept: its objects, their attributes and primitives, and every sensor.
        np.testing.assert_array_equal(scene.material[:first], base.material)
        np.testing.assert_array_equal(scene.colour[:first], base.colour)
        np.testing.assert_array_equal(scene.static.box_centre[: len(base.static.box_centre)], base.static.box_centre)
        np.testing.assert_array_equal(scene.camera_to_map, base.camera_to_map)
        added = added_primitives(scene, base)
        ids = np.concatenate([a[2] for a in added.values()])
        assert len(ids) > 0 and len(scene.material) == ids.max() + 1 and set(ids) == set(range(first, len(scene.material)))
        materials = set(scene.material[first:].tolist())
        pose = sc.camera_pose(scene, 0.0)
        position, heading = pose[:2, 3], pose[:2, 2] / np.linalg.norm(pose[:2, 2])
        half_a, half_b = scene.half_widths
        if field == "skyline_fraction":  # far buildings only
            centre, half, _ = added["box"]
            assert materials == {sc.BUILDING} and len(centre) >= 30
            assert np.all(np.linalg.norm(centre[:, :2], axis=1) >= 260.0) and np.all(centre[:, 2] - half[:, 2] == 0.0)
        elif field == "tree_row_fraction":  # trunks, crowns and hedges behind the sidewalks, none in the camera's way
            assert materials <= {sc.TRUNK, sc.FOLIAGE}
            for centre in (added["cyl"][0], added["ell"][0]):
                assert not any(sc.blocks_view(c, position, heading) for c in centre)
                beside_a = np.abs(centre[:, 1]) >= half_a + sc.SIDEWALK
                beside_b = np.abs(centre[:, 0]) >= half_b + sc.SIDEWALK
                assert np.all(beside_a | beside_b)
        else:  # poles beside the roads; over the lanes, nothing lower than 4 m
            assert materials <= {sc.POLE, sc.SIGN}
            base_xy = added["cyl"][0][:, :2]
            assert len(base_xy) > 0 and np.all((np.abs(base_xy[:, 1]) > half_a) | (np.abs(base_xy[:, 0]) > half_b))
            assert not any(sc.blocks_view(c, position, heading) for c in base_xy)
            centre, half, _ = added["box"]
            over_lanes = (np.abs(centre[:, 1]) < half_a) | (np.abs(centre[:, 0]) < half_b)
            assert np.all(centre[over_lanes, 2] - half[over_lanes, 2] > 4.0)


def test_structures_keep_out_of_a_roof_cameras_view():
    """The view kept clear is the camera's the scene ends up with: on roof cameras (scene 3 here had
    a signal pole in front of its camera when the pole camera's view was checked instead)."""
    config = dataclasses.replace(V1_TINY, scenes=4, domain=DomainConfig(vehicle_camera_fraction=1.0, gantry_fraction=1.0))
    for s in range(config.scenes):
        scene = writer.benchmark_scene(config, s)
        base = writer.benchmark_scene(dataclasses.replace(config, domain=DomainConfig(vehicle_camera_fraction=1.0)), s)
        pose = sc.camera_pose(scene, 0.0)
        assert scene.camera_to_novatel is not None
        poles = added_primitives(scene, base)["cyl"][0]
        assert len(poles) > 0
        assert not any(sc.blocks_view(c, pose[:2, 3], pose[:2, 2] / np.linalg.norm(pose[:2, 2])) for c in poles)


def test_structures_draw_from_streams_of_their_own():
    """Turning one kind on changes no draw of another: all three on add exactly the primitives of
    each on alone; all off leave the scene as it was."""
    config = dataclasses.replace(V1_TINY, scenes=1)
    base = writer.benchmark_scene(config, 0)
    scene_with = lambda **f: writer.benchmark_scene(dataclasses.replace(config, domain=DomainConfig(**f)), 0)
    off = scene_with(**{f: 0.0 for f in STRUCTURES})
    np.testing.assert_array_equal(off.material, base.material)
    for field in off.static._fields:
        np.testing.assert_array_equal(getattr(off.static, field), getattr(base.static, field))
    with pytest.raises(ValueError, match="numbers its objects from 3"):
        sc.with_additions(base, sc.Builder(first_object=3))
    alone = [added_primitives(scene_with(**{f: 1.0}), base) for f in STRUCTURES]
    together = added_primitives(scene_with(**{f: 1.0 for f in STRUCTURES}), base)
    for kind in ("box", "cyl", "ell"):
        expected = np.concatenate([a[kind][0] for a in alone])
        np.testing.assert_allclose(np.sort(together[kind][0], axis=0), np.sort(expected, axis=0))


def test_structures_are_seen_by_camera_and_lidar():
    """The structures are part of the scene both sensors see: they change the upper half of a
    vehicle camera's image more than the lower, and the LiDAR gets more returns above its own height."""
    config = dataclasses.replace(V1_TINY, scenes=1, domain=DomainConfig(cameras=(CAMERA_MODELS[1],), vehicle_camera_fraction=1.0))
    base = writer.benchmark_scene(config, 0)
    full = writer.benchmark_scene(dataclasses.replace(config, domain=dataclasses.replace(
        config.domain, **{f: 1.0 for f in STRUCTURES})), 0)
    changed = np.abs(rendered(full) - rendered(base)).mean(axis=(1, 2))
    upper, lower = changed[: len(changed) // 2].mean(), changed[len(changed) // 2 :].mean()
    assert upper > 2.0 and upper > lower
    lidar = LidarConfig(beams=32, azimuth_steps=720)
    high = [int((scan(s, lidar, 0.0, np.random.default_rng(0))[:, 2] > 1.0).sum()) for s in (base, full)]
    assert high[1] > high[0] + 50


def test_vehicle_camera_rides_on_the_roof_looking_forward():
    domain = DomainConfig(vehicle_camera_fraction=1.0, vehicle_camera_height=(1.7, 1.8), vehicle_camera_pitch_deg=(2.0, 3.0),
                          vehicle_camera_yaw_deg=4.0)
    config = dataclasses.replace(V1_TINY, scenes=4, frames_per_scene=5, domain=domain)
    for s in range(config.scenes):
        scene = writer.benchmark_scene(config, s)
        poses = [sc.camera_pose(scene, sc.frame_time(f, 5)) for f in range(5)]
        for f, pose in enumerate(poses):
            vehicle = sc.novatel_to_map(scene, sc.frame_time(f, 5))
            assert 1.7 - 0.02 <= pose[2, 3] <= 1.8 + 0.02
            forward = pose[:3, 2]
            assert np.degrees(np.arccos(forward @ vehicle[:3, 0])) <= np.hypot(4.0, 3.0) + 1.0
            assert 2.0 - 0.5 <= np.degrees(-np.arcsin(forward[2])) <= 3.0 + 0.5  # the vehicle pitches a little
        travelled = np.linalg.norm(poses[-1][:2, 3] - poses[0][:2, 3])
        np.testing.assert_allclose(travelled, scene.drive.speed * 4 * sc.FRAME_PERIOD, rtol=0.02)


@pytest.mark.parametrize("vehicle", [False, True], ids=["pole", "vehicle"])
def test_mount_rotation_turns_the_camera_about_its_own_centre(vehicle):
    """The turned camera sits where the unturned one does, turned by one fixed rotation in its own
    frame (every frame of a drive) of per-axis angles within the bound; nothing else is drawn anew."""
    base = DomainConfig(cameras=CAMERA_MODELS, vehicle_camera_fraction=float(vehicle), lidars=LIDAR_MODELS)
    turned = dataclasses.replace(base, mount_rotation_deg=15.0)
    angles = []
    for s in range(8):
        config = dataclasses.replace(V1_TINY, scenes=8, frames_per_scene=3, domain=base)
        plain, scene = writer.benchmark_scene(config, s), writer.benchmark_scene(dataclasses.replace(config, domain=turned), s)
        assert (scene.camera_to_novatel is not None) == vehicle
        np.testing.assert_array_equal(scene.intrinsics, plain.intrinsics)
        np.testing.assert_array_equal(scene.lidar_to_novatel, plain.lidar_to_novatel)
        turns = []
        for f in range(3):
            t = sc.frame_time(f, 3)
            pose, plain_pose = sc.camera_pose(scene, t), sc.camera_pose(plain, t)
            np.testing.assert_allclose(pose[:3, 3], plain_pose[:3, 3], atol=1e-9)
            turns.append(plain_pose[:3, :3].T @ pose[:3, :3])
        np.testing.assert_allclose(turns[0], turns[2], atol=1e-9)
        angles.append(np.degrees(np.asarray(matrix_to_euler_xyz(turns[0]), np.float64)))  # Rz Ry Rx, as scene.rpy_matrix
    angles = np.array(angles)
    assert np.all(np.abs(angles) <= 15.0 + 1e-9)
    assert np.all(np.abs(angles).max(axis=0) > 7.0)  # every axis is turned, not one


def test_mount_rotation_is_bounded():
    with pytest.raises(ValueError, match="mount_rotation_deg"):
        DomainConfig(mount_rotation_deg=-1.0)
    assert benchmark_preset("randomised_mounts").domain == dataclasses.replace(RANDOMISED_DOMAIN, mount_rotation_deg=20.0)


def test_roadside_lidar_stands_on_the_pole_and_sees_the_ego_vehicle():
    domain = DomainConfig(roadside_lidar_fraction=1.0, roadside_lidar_height=(5.0, 6.0), roadside_lidar_tilt_deg=(8.0, 10.0))
    config = dataclasses.replace(V1_TINY, scenes=3, frames_per_scene=3, domain=domain)
    for s in range(config.scenes):
        scene = writer.benchmark_scene(config, s)
        poses = [sc.lidar_to_map(scene, sc.frame_time(f, 3)) for f in range(3)]
        np.testing.assert_array_equal(poses[0], poses[2])
        assert 5.0 <= poses[0][2, 3] - sc.KERB_HEIGHT <= 6.0
        assert 8.0 - 1e-9 <= np.degrees(np.arccos(poses[0][2, 2])) <= 10.0 + 1e-9
        assert np.linalg.norm(poses[0][:2, 3] - scene.virtuallidar_to_map[:2, 3]) < 1.0
        points = scan(scene, TINY_LIDAR, 0.0, np.random.default_rng(0))[:, :3].astype(np.float64)
        world = points @ poses[0][:3, :3].T + poses[0][:3, 3]
        ego = sc.novatel_to_map(scene, 0.0)
        local = (world - ego[:3, 3]) @ ego[:3, :3]  # vehicle frame; the box spans x -1.0..3.6
        on_ego = (local[:, 0] > -1.1) & (local[:, 0] < 3.7) & (np.abs(local[:, 1]) < 1.0) & (world[:, 2] < 1.6)
        assert on_ego.sum() > 5


def test_vehicle_lidar_height():
    config = dataclasses.replace(V1_TINY, domain=DomainConfig(vehicle_lidar_height=(1.8, 1.9)))
    for s in range(config.scenes):
        scene = writer.benchmark_scene(config, s)
        assert 1.8 <= scene.lidar_to_novatel[2, 3] <= 1.9 and scene.lidar_rig_to_map is None


def test_vehicle_lidar_forward_moves_only_the_lidar_along_the_vehicle():
    """The LiDAR's position ahead of the vehicle reference is drawn in the range; its height and
    orientation, the camera and every other draw stay as without the field; roadside LiDARs stay."""
    base = DomainConfig(cameras=CAMERA_MODELS, vehicle_camera_fraction=0.5, lidars=LIDAR_MODELS, roadside_lidar_fraction=0.3,
                        vehicle_lidar_height=(1.4, 1.9))
    moved = dataclasses.replace(base, vehicle_lidar_forward=(1.9, 2.1))
    kinds = set()
    for s in range(8):
        config = dataclasses.replace(V1_TINY, scenes=8, domain=base)
        plain, scene = writer.benchmark_scene(config, s), writer.benchmark_scene(dataclasses.replace(config, domain=moved), s)
        np.testing.assert_array_equal(sc.camera_pose(scene, 0.1), sc.camera_pose(plain, 0.1))
        np.testing.assert_array_equal(scene.intrinsics, plain.intrinsics)
        np.testing.assert_array_equal(scene.sun, plain.sun)
        roadside = scene.lidar_rig_to_map is not None
        kinds.add(roadside)
        if roadside:
            np.testing.assert_array_equal(scene.lidar_to_novatel, plain.lidar_to_novatel)
            continue
        assert 1.9 <= scene.lidar_to_novatel[0, 3] <= 2.1 and 1.0 <= plain.lidar_to_novatel[0, 3] <= 1.2
        keep = np.ones((4, 4), bool)
        keep[0, 3] = False
        np.testing.assert_array_equal(scene.lidar_to_novatel[keep], plain.lidar_to_novatel[keep])
    assert kinds == {True, False}
    with pytest.raises(ValueError, match="vehicle_lidar_forward"):
        DomainConfig(vehicle_lidar_forward=(2.0, 1.0))


# LiDARs.
@pytest.mark.parametrize("model", LIDAR_MODELS, ids=lambda m: f"{m.beams}beams_{m.elevation_min_deg:g}_{m.elevation_max_deg:g}")
def test_lidar_beams_show_in_the_elevation_histogram(day_scene, model):
    config = dataclasses.replace(model, azimuth_steps=360, range_noise=0.0, dropout=0.0)
    points = scan(day_scene, config, 0.0, np.random.default_rng(0))[:, :3].astype(np.float64)
    elevation = np.degrees(np.arcsin(points[:, 2] / np.linalg.norm(points, axis=1)))
    beams = np.linspace(model.elevation_min_deg, model.elevation_max_deg, model.beams)
    nearest = np.argmin(np.abs(elevation[:, None] - beams), axis=1)
    assert np.abs(elevation - beams[nearest]).max() < 1e-3
    occupied = np.unique(nearest)
    assert occupied[0] == 0 and model.beams // 2 < len(occupied) <= model.beams  # the lowest beam meets the ground


def test_lidar_models_are_drawn_per_scene():
    config = dataclasses.replace(V1_TINY, scenes=30, domain=DomainConfig(lidars=LIDAR_MODELS))
    drawn = [writer.benchmark_lidar(config, s) for s in range(config.scenes)]
    assert set(drawn) == set(LIDAR_MODELS)
    assert writer.benchmark_lidar(V1_TINY, 0) == TINY_LIDAR


# Light.
def test_dusk_is_warm_and_low(day_scene):
    dusk = randomised(day_scene, dusk_fraction=1.0)
    assert 2.0 <= np.degrees(np.arcsin(dusk.sun[2])) <= 10.0
    ratio = lambda image: image[..., 0].mean() / image[..., 2].mean()  # noqa: E731
    assert ratio(rendered(dusk)) > ratio(rendered(day_scene)) + 0.15


def test_overcast_softens_the_shadows():
    def lit_to_shadow(scene):
        """Mean light on sunlit surfaces over that on surfaces in shadow or facing away."""
        view = prepare_view(scene)
        seen = np.isfinite(view.hit.t)
        lit = seen & (view.direct.max(axis=1) > 0)
        light = (view.ambient + view.direct).mean(axis=1)
        assert lit.sum() > 100 and (seen & ~lit).sum() > 100
        return light[lit].mean() / light[seen & ~lit].mean()

    shadowed = sc.build_scene(np.random.default_rng(6), H, W, 3, night=False)  # a view with sun and shade
    assert (lit_to_shadow(randomised(shadowed, overcast_fraction=1.0)) - 1) < 0.25 * (lit_to_shadow(shadowed) - 1)


def test_glare_brightens_the_image_around_the_sun(day_scene):
    level = sc.camera_rotation(np.arctan2(day_scene.camera_to_map[1, 2], day_scene.camera_to_map[0, 2]), 0.0, 0.0)
    scene = dataclasses.replace(day_scene, camera_to_map=sc.transform(level, day_scene.camera_to_map[:3, 3]))
    forward = level[:, 2]
    scene = dataclasses.replace(scene, sun=np.array([forward[0] * np.cos(0.06), forward[1] * np.cos(0.06), np.sin(0.06)]))
    glare = randomised(scene, sun_glare=1.0)
    assert glare.conditions.glare == 1.0 and randomised(scene).conditions.glare == 0.0
    u, v, w = scene.intrinsics @ (level.T @ scene.sun)
    row, col = int(v / w), int(u / w)
    window = (slice(max(row - 3, 0), row + 4), slice(max(col - 3, 0), col + 4))
    assert rendered(glare)[window].mean() > rendered(scene)[window].mean() + 30


def test_exposure_scales_the_brightness(day_scene):
    bright = rendered(randomised(day_scene, exposure=(1.5, 1.5)))
    dark = rendered(randomised(day_scene, exposure=(0.7, 0.7)))
    assert bright.mean() > 1.3 * dark.mean()


# Materials.
def test_albedo_jitter_varies_colours_and_reflectivity_within_bounds(day_scene):
    jittered = randomised(day_scene, albedo_jitter=0.2)
    unclipped = day_scene.colour * 1.2 < 1.0
    ratio = jittered.colour[unclipped & (day_scene.colour > 0)] / day_scene.colour[unclipped & (day_scene.colour > 0)]
    assert np.all((0.8 - 1e-9 <= ratio) & (ratio <= 1.2 + 1e-9)) and ratio.std() > 0.05
    gain = jittered.gain / day_scene.gain
    assert np.all((0.9 - 1e-9 <= gain) & (gain <= 1.1 + 1e-9)) and gain.std() > 0.02


def test_surface_tint_scales_road_and_pavement(day_scene):
    tinted = randomised(day_scene, surface_tint=(0.6, 0.6))
    view = prepare_view(day_scene)
    points = view.origin + np.where(np.isfinite(view.hit.t), view.hit.t, 0)[:, None] * view.directions
    before, _ = albedo_and_emission(day_scene, view.hit, points)
    after, _ = albedo_and_emission(tinted, view.hit, points)
    road = view.hit.object == 0
    np.testing.assert_allclose(after[road], 0.6 * before[road], rtol=1e-12)
    assert road.sum() > 100


# Weather.
def test_fog_lowers_the_contrast_and_the_lidar_range(day_scene):
    foggy = randomised(day_scene, fog_fraction=1.0, fog_visibility_m=(40.0, 40.0))
    assert foggy.conditions.fog_visibility == pytest.approx(40.0)
    assert rendered(foggy).std() < 0.6 * rendered(day_scene).std()
    far = lambda scene: (np.linalg.norm(scan(scene, TINY_LIDAR, 0.0, np.random.default_rng(0))[:, :3], axis=1) > 40).sum()  # noqa: E731
    assert far(foggy) < 0.3 * far(day_scene)


def test_rain_draws_streaks_wets_the_road_and_clutters_the_lidar(day_scene):
    rainy = randomised(day_scene, rain_fraction=1.0)
    assert 0.3 <= rainy.conditions.rain <= 1.0
    np.testing.assert_allclose(rainy.conditions.surface_tint, 0.7)
    big = lambda scene: dataclasses.replace(scene, image_size=(96, 160), intrinsics=scene.intrinsics * [[2], [2], [1]])  # noqa: E731
    wet, dry = rendered(big(rainy)), rendered(big(dataclasses.replace(rainy, conditions=rainy.conditions._replace(rain=0.0))))
    assert np.mean(wet.mean(axis=2) > dry.mean(axis=2) + 8) > 0.01  # bright streaks
    lidar = LidarConfig(azimuth_steps=900)
    near = lambda scene: (np.linalg.norm(scan(scene, lidar, 0.0, np.random.default_rng(0))[:, :3], axis=1) < 4).sum()  # noqa: E731
    assert near(rainy) > near(day_scene) + 10


# Sensor.
def test_noise_scale_multiplies_the_sensor_noise(day_scene):
    def residual(scale):
        scene = dataclasses.replace(day_scene, conditions=day_scene.conditions._replace(noise_scale=scale))
        return rendered(scene, seed=3) - rendered(dataclasses.replace(scene, conditions=scene.conditions._replace(noise_scale=0.0)))

    assert randomised(day_scene, noise_scale=(3.0, 3.0)).conditions.noise_scale == pytest.approx(3.0)
    ratio = residual(3.0).std() / residual(1.0).std()
    assert 2.5 < ratio < 3.3


def test_jpeg_quality_is_drawn_per_frame(bench):
    qualities = []
    records = read_v2x_seq(bench)
    for number, record in enumerate(records):
        s, f = divmod(number, RANDOMISED_TINY.frames_per_scene)
        quality = writer.draw_jpeg_quality(DOMAIN, RANDOMISED_TINY.jpeg_quality, writer._rng(RANDOMISED_TINY, writer._JPEG, s, f))
        image = frame_image(RANDOMISED_TINY, s, f)
        encoded = cv2.imencode(".jpg", image[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])[1].tobytes()
        assert record.image_path.read_bytes() == encoded
        qualities.append(quality)
    assert min(qualities) >= DOMAIN.jpeg_quality_min and max(qualities) <= RANDOMISED_TINY.jpeg_quality
    assert len(set(qualities)) >= 4


def test_domain_config_rejects_bad_values():
    with pytest.raises(ValueError, match="fog_fraction"):
        DomainConfig(fog_fraction=1.5)
    with pytest.raises(ValueError, match="skyline_fraction"):
        DomainConfig(skyline_fraction=-0.1)
    with pytest.raises(ValueError, match="pole_height"):
        DomainConfig(pole_height=(9.0, 5.0))
    with pytest.raises(ValueError, match="lanes_per_direction"):
        DomainConfig(lanes_per_direction=(0, 2))
    with pytest.raises(ValueError, match="lanes_per_direction"):
        DomainConfig(lanes_per_direction=(3, 2))
    with pytest.raises(ValueError, match="building_setback_m"):
        DomainConfig(building_setback_m=(-1.0, 5.0))
    with pytest.raises(ValueError, match="dusk_fraction"):
        DomainConfig(dusk_fraction=0.6, overcast_fraction=0.6)
    with pytest.raises(ValueError, match="inside the ego vehicle"):
        writer.benchmark_scene(dataclasses.replace(V1_TINY, domain=DomainConfig(vehicle_camera_fraction=1.0,
                                                                                vehicle_camera_height=(1.4, 1.5))), 0)


# Command line.
def test_generate_and_train_name_the_benchmark(tmp_path):
    from mamv2xcalib_jax import cli
    from mamv2xcalib_jax.commands.common import benchmark_from_args

    out = tmp_path / "bench"
    assert cli.main(["generate", "--out", str(out), "--benchmark", "randomised", "--scenes", "1", "--frames-per-scene", "1",
                     "--width", "64", "--height", "48", "--set", "lidar.azimuth_steps=90", "domain.lidars=[]"]) == 0
    record = json.loads((out / "benchmark.json").read_text())["config"]
    assert record["domain"]["fog_fraction"] == RANDOMISED_DOMAIN.fog_fraction and record["domain"]["lidars"] == []
    assert (record["scenes"], record["width"], record["lidar"]["azimuth_steps"]) == (1, 64, 90)

    parse = lambda *argv: cli.build_parser(["train", *argv]).parse_args(["train", *argv])  # noqa: E731
    chosen = benchmark_from_args(parse("--benchmark", "randomised", "--benchmark-set", "scenes=320", "domain.fog_fraction=0.3"))
    assert chosen == dataclasses.replace(benchmark_preset("randomised"), scenes=320,
                                         domain=dataclasses.replace(RANDOMISED_DOMAIN, fog_fraction=0.3))
    assert benchmark_from_args(parse()) == DEFAULT_BENCHMARK
    with pytest.raises(ValueError, match="do not apply with --data"):
        benchmark_from_args(parse("--data", str(out), "--benchmark", "randomised"))
