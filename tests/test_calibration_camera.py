"""One camera's loaded data: the halves of the consistency check come from what is loaded, and the
refinement's per-camera preprocessing is made once for all calibrations of the camera."""

from types import SimpleNamespace

import numpy as np
import pytest

from mamv2xcalib_jax.calibration import camera
from mamv2xcalib_jax.calibration.camera import CameraData, Method, calibrate_camera, camera_halves
from mamv2xcalib_jax.calibration.ground import rotation_about
from mamv2xcalib_jax.refinement import CameraFrame, RefineConfig, RefinementResult


def test_halves_slice_the_loaded_frames_without_reading_them_again(monkeypatch):
    def no_read(record):
        raise AssertionError(f"frame {record} read again")

    monkeypatch.setattr(camera, "frame_from_record", no_read)
    records, frames = [f"record{i}" for i in range(5)], [f"frame{i}" for i in range(5)]
    data = CameraData("cam", records, [], frames, [("bad", "unreadable")])
    even, odd = camera_halves(data, None, Method(refine=RefineConfig()), None)
    assert (even.records, even.frames) == (records[0::2], frames[0::2])
    assert (odd.records, odd.frames) == (records[1::2], frames[1::2])
    assert even.skipped == odd.skipped == [] and even.batches == odd.batches == []
    assert even.name == odd.name == "cam"


def test_the_refinement_preprocessing_is_made_once_per_camera(monkeypatch):
    prepared, scenes = [], []

    def prepare(frames, config):
        prepared.append(list(frames))
        return SimpleNamespace(name=f"scene{len(prepared)}", sigmas=(0.02,))

    def refine(frames, config, scene):
        scenes.append(scene.name)
        return RefinementResult(np.eye(3), np.stack([f.lidar_to_camera for f in frames]), 0.0, 0.0, float("nan"),
                                np.zeros(1), np.zeros(1), 0, 0, 0.0)

    monkeypatch.setattr(camera, "prepare_refinement", prepare)
    monkeypatch.setattr(camera, "refine_rotation", refine)
    frame = CameraFrame(np.zeros((8, 8)), np.zeros((1, 3)), np.eye(3), np.eye(4))
    data = CameraData("cam", ["record"], [], [frame], [])
    for start in (None, np.diag([1.0, -1.0, -1.0]), np.eye(3)):
        calibrate_camera(data, Method(refine=RefineConfig()), None, start)
    assert prepared == [[frame]] and scenes == ["scene1"] * 3


def test_network_then_refinement_keeps_the_start_whose_refinement_aligns_better(monkeypatch):
    """A stand-in refinement that stays where it starts and scores closeness to the true extrinsic
    (the identity): the kept answer is the better of the network's estimate and the given start."""
    from mamv2xcalib_jax.calibration.network_estimate import Calibration
    from mamv2xcalib_jax.geometry import axis_angle_to_matrix

    def rotation(vector):
        return np.asarray(axis_angle_to_matrix(np.asarray(vector, np.float32)), np.float64)

    def angle(R):
        return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))

    def refine(frames, config, scene):
        score = -angle(frames[0].lidar_to_camera[:3, :3])
        return RefinementResult(np.eye(3), np.stack([f.lidar_to_camera for f in frames]), score - 0.1, score,
                                float("nan"), np.zeros(1), np.zeros(1), 0, 0, 0.0)

    network_correction = {}
    monkeypatch.setattr(camera, "prepare_refinement", lambda frames, config: SimpleNamespace(sigmas=(0.02,)))
    monkeypatch.setattr(camera, "refine_rotation", refine)
    monkeypatch.setattr(camera, "calibrate", lambda stages, batches, mesh, rotation, progress: Calibration(
        network_correction["C"], network_correction["C"][None], np.zeros(1), np.zeros(1)))
    frame = CameraFrame(np.zeros((8, 8)), np.zeros((1, 3)), np.eye(3), np.eye(4))
    data = CameraData("cam", ["record"], [], [frame], [])
    start = rotation([0.03, 0.0, 0.0])  # the given extrinsic is 1.7 deg off

    network_correction["C"] = rotation([0.0, 0.2, 0.0])  # a network that moves it 11 deg away
    both = calibrate_camera(data, Method(("stage",), RefineConfig()), None, start)
    np.testing.assert_allclose(both.correction, np.eye(3), atol=1e-12)
    assert both.refinement_start == "start" and set(both.refinement_scores) == {"network", "start"}
    only = calibrate_camera(data, Method(("stage",), RefineConfig(), refine_start="network"), None, start)
    np.testing.assert_allclose(only.correction, network_correction["C"], atol=1e-12)
    assert only.refinement_start == "network" and set(only.refinement_scores) == {"network"}

    network_correction["C"] = start.T  # a network that finds the error exactly
    both = calibrate_camera(data, Method(("stage",), RefineConfig()), None, start)
    np.testing.assert_allclose(both.correction, start.T, atol=1e-12)
    assert both.refinement_start == "network"


def test_network_passes_compose_and_each_new_estimate_is_a_refinement_start(monkeypatch):
    """A stand-in network that removes half of the error it is given: after k passes a start's
    error is 2^-k of itself, each pass's correction relative to the start. With the refinement
    (stand-in: stays put, scores closeness to the true extrinsic, the identity) every pass's
    estimate is a start, the best kept, and a pass that repeats an earlier estimate is not
    refined again."""
    from mamv2xcalib_jax.calibration.network_estimate import Calibration
    from mamv2xcalib_jax.geometry import axis_angle_to_matrix, matrix_to_axis_angle

    def rotation_of(vector):
        return np.asarray(axis_angle_to_matrix(np.asarray(vector, np.float32)), np.float64)

    halving = {"on": True}

    def network(stages, batches, mesh, rotation, progress):
        residual = np.asarray(matrix_to_axis_angle(np.asarray(rotation, np.float32)), np.float64)
        C = rotation_of(-0.5 * residual if halving["on"] else np.zeros(3))
        return Calibration(C, np.stack([C, C]), np.zeros(2), np.zeros(2))

    refined = []

    def refine(frames, config, scene):
        R = frames[0].lidar_to_camera[:3, :3]
        refined.append(R)
        score = -float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))
        return RefinementResult(np.eye(3), np.stack([f.lidar_to_camera for f in frames]), score, score,
                                float("nan"), np.zeros(1), np.zeros(1), 0, 0, 0.0)

    monkeypatch.setattr(camera, "calibrate", network)
    monkeypatch.setattr(camera, "prepare_refinement", lambda frames, config: SimpleNamespace(sigmas=(np.deg2rad(1.0),)))
    monkeypatch.setattr(camera, "refine_rotation", refine)
    data = CameraData("cam", ["record"], [], [CameraFrame(np.zeros((8, 8)), np.zeros((1, 3)), np.eye(3), np.eye(4))], [])
    start = rotation_of([0.2, -0.1, 0.05])

    result = calibrate_camera(data, Method(("stage",), network_passes=3), None, start)
    for k, estimate in enumerate(result.passes, 1):
        np.testing.assert_allclose(estimate.correction @ start, rotation_of(2.0 ** -k * np.array([0.2, -0.1, 0.05])),
                                   atol=1e-6)
        np.testing.assert_allclose(estimate.per_sample, np.stack([estimate.correction] * 2), atol=1e-12)
    assert result.network is result.passes[-1] and result.refinement is None
    np.testing.assert_allclose(result.correction, result.passes[-1].correction, atol=1e-12)

    result = calibrate_camera(data, Method(("stage",), RefineConfig(), network_passes=2), None, start)
    assert set(result.refinement_scores) == {"network", "network pass 2", "start"}
    assert result.refinement_start == "network pass 2" and len(refined) == 3
    np.testing.assert_allclose(result.correction, result.passes[1].correction, atol=1e-12)

    halving["on"] = False  # a network that leaves its start where it is: pass 2 repeats pass 1
    refined.clear()
    result = calibrate_camera(data, Method(("stage",), RefineConfig(), refine_start="network", network_passes=2),
                              None, start)
    assert set(result.refinement_scores) == {"network"} and len(refined) == 1
    assert len(result.passes) == 2


def test_pan_starts_turn_the_last_estimate_about_the_camera_y_axis_and_rescue_an_uncorrected_pan(monkeypatch):
    """A stand-in network that removes the start's rotation about x and z but leaves its pan (about
    y), as the networks do on real frames; a stand-in refinement that reaches the truth only from
    within 5 deg of it (scores: closeness to the true extrinsic, the identity). A 14 deg pan is out
    of reach from the network's estimate and within reach from the +12 deg pan start."""
    from mamv2xcalib_jax.calibration.network_estimate import Calibration
    from mamv2xcalib_jax.geometry import axis_angle_to_matrix

    def rotation_of(vector):
        return np.asarray(axis_angle_to_matrix(np.asarray(vector, np.float32)), np.float64)

    def angle(R):
        return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))

    pan = rotation_of([0.0, np.deg2rad(-14.0), 0.0])
    start = rotation_of([0.1, 0.0, -0.08]) @ pan

    def network(stages, batches, mesh, rotation, progress):
        C = pan @ np.linalg.inv(rotation)  # leaves exactly the pan
        return Calibration(C, C[None], np.zeros(1), np.zeros(1))

    refined = []

    def refine(frames, config, scene):
        R = frames[0].lidar_to_camera[:3, :3]
        refined.append(R)
        reached = angle(R) < np.deg2rad(5.0)
        correction = R.T if reached else np.eye(3)
        score = 1.0 if reached else -angle(R)
        extrinsics = np.stack([f.lidar_to_camera for f in frames])
        return RefinementResult(correction, extrinsics, -angle(R), score, float("nan"), np.zeros(1), np.zeros(1), 0, 0, 0.0)

    monkeypatch.setattr(camera, "calibrate", network)
    monkeypatch.setattr(camera, "prepare_refinement", lambda frames, config: SimpleNamespace(sigmas=(np.deg2rad(1.0),)))
    monkeypatch.setattr(camera, "refine_rotation", refine)
    data = CameraData("cam", ["record"], [], [CameraFrame(np.zeros((8, 8)), np.zeros((1, 3)), np.eye(3), np.eye(4))], [])

    plain = calibrate_camera(data, Method(("stage",), RefineConfig()), None, start)
    assert np.rad2deg(angle(plain.correction @ start)) > 13.9
    refined.clear()
    result = calibrate_camera(data, Method(("stage",), RefineConfig(), pan_starts_deg=(12.0,), pan_axis="camera-y"),
                              None, start)
    assert set(result.refinement_scores) == {"network", "network pan +12 deg", "network pan -12 deg", "start"}
    assert result.refinement_start == "network pan +12 deg" and len(refined) == 4
    np.testing.assert_allclose(result.correction @ start, np.eye(3), atol=1e-9)
    np.testing.assert_array_equal(result.pan_axis[0], [0.0, 1.0, 0.0])
    assert result.pan_axis[1] == "camera-y"
    # The pan turns the view about the image's vertical: a point on the optical axis moves along x.
    np.testing.assert_allclose(rotation_about([0.0, 1.0, 0.0], 12.0) @ [0.0, 0.0, 1.0],
                               [np.sin(np.deg2rad(12.0)), 0.0, np.cos(np.deg2rad(12.0))], atol=1e-12)
    np.testing.assert_allclose(rotation_about([0.0, 2.0, 0.0], -7.0), rotation_of([0.0, np.deg2rad(-7.0), 0.0]),
                               atol=1e-6)


def test_pan_starts_about_the_ground_normal_rescue_a_pitched_camera_that_the_y_axis_misses(monkeypatch):
    """A roadside camera pitched 30 deg down over a flat road; the stand-in network leaves a 14 deg
    turn about the ground's normal (the rotation that leaves the road's depth map as it was); the
    stand-in refinement reaches the truth only from within 5 deg. Turned about the fitted ground
    normal, the +12 deg start is 2 deg from the truth; turned about the camera's y axis it is more
    than 5 deg off (the two axes are 30 deg apart), so only the ground axis rescues the camera."""
    from mamv2xcalib_jax.calibration.network_estimate import Calibration

    pitch = np.deg2rad(30.0)
    up = np.array([0.0, -np.cos(pitch), -np.sin(pitch)])  # the road's normal in the camera frame
    left, forward = np.array([1.0, 0.0, 0.0]), np.cross(up, [1.0, 0.0, 0.0])
    rng = np.random.default_rng(1)
    road = (rng.uniform(-10, 10, (3000, 1)) * left + rng.uniform(3, 40, (3000, 1)) * forward - 6.0 * up)
    clutter = rng.uniform(-20, 20, (600, 3)) + [0.0, 0.0, 25.0]
    points = np.concatenate([road, clutter])
    turn = rotation_about(up, -14.0)

    def angle(R):
        return float(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1)))

    def network(stages, batches, mesh, rotation, progress):
        C = turn @ np.linalg.inv(rotation)
        return Calibration(C, C[None], np.zeros(1), np.zeros(1))

    def refine(frames, config, scene):
        R = frames[0].lidar_to_camera[:3, :3]
        reached = angle(R) < np.deg2rad(5.0)
        extrinsics = np.stack([f.lidar_to_camera for f in frames])
        return RefinementResult(R.T if reached else np.eye(3), extrinsics, -angle(R), 1.0 if reached else -angle(R),
                                float("nan"), np.zeros(1), np.zeros(1), 0, 0, 0.0)

    monkeypatch.setattr(camera, "calibrate", network)
    monkeypatch.setattr(camera, "prepare_refinement", lambda frames, config: SimpleNamespace(sigmas=(np.deg2rad(1.0),)))
    monkeypatch.setattr(camera, "refine_rotation", refine)
    start = rotation_about([1.0, 0.0, 0.0], 8.0) @ turn
    # The true extrinsic is the identity: the points are the road in the true camera frame, and
    # under the network's estimate (turn) they are turned about the road's normal, which stays.
    data = CameraData("cam", ["record"], [], [CameraFrame(np.zeros((8, 8)), points, np.eye(3), np.eye(4))], [])
    for axis, rescued in (("camera-y", False), ("ground", True)):
        result = calibrate_camera(data, Method(("stage",), RefineConfig(), pan_starts_deg=(12.0,), pan_axis=axis),
                                  None, start)
        assert result.pan_axis[1] == axis
        error = np.rad2deg(angle(result.correction @ start))
        assert (error < 1e-6) if rescued else (error > 5.0), (axis, error)
    np.testing.assert_allclose(result.pan_axis[0], up, atol=1e-3)
    # The result file says which axis the pan starts turned about.
    from mamv2xcalib_jax.calibration.report import camera_confidence

    data.records[0] = SimpleNamespace(lidar_to_camera=np.eye(4))
    method = Method(("stage",), RefineConfig(), pan_starts_deg=(12.0,), pan_axis="ground")
    recorded = camera_confidence(data, result, {}, "ok", [], method)["refinement"]["pan_axis"]
    assert recorded["from"] == "ground"
    np.testing.assert_allclose(recorded["axis_camera_frame"], up, atol=1e-3)


def test_pan_starts_need_the_network_and_the_refinement_and_positive_angles():
    for method in (dict(refine=RefineConfig()), dict(stages=("stage",))):
        with pytest.raises(ValueError, match="pan starts"):
            Method(**method, pan_starts_deg=(10.0,))
    with pytest.raises(ValueError, match="pan starts"):
        Method(("stage",), RefineConfig(), pan_starts_deg=(0.0,))
    with pytest.raises(ValueError, match="pan_axis"):
        Method(("stage",), RefineConfig(), pan_starts_deg=(10.0,), pan_axis="z")


def test_network_passes_must_be_positive():
    with pytest.raises(ValueError, match="network_passes"):
        Method(refine=RefineConfig(), network_passes=0)


def test_the_alignment_gate_keeps_the_network_answer_only_where_the_edges_align_better(monkeypatch):
    """The real alignment score on a rendered street frame (true extrinsic: the frame's own), a
    stand-in network with a fixed answer: an answer that removes the start's error is kept, one
    that turns the camera farther away is refused for the start."""
    from mamv2xcalib_jax.calibration.network_estimate import Calibration
    from mamv2xcalib_jax.geometry import axis_angle_to_matrix
    from tests.fixtures_refinement import street_frame

    def rotation(vector):
        return np.asarray(axis_angle_to_matrix(np.asarray(vector, np.float32)), np.float64)

    answer = {}
    monkeypatch.setattr(camera, "calibrate", lambda stages, batches, mesh, rotation, progress: Calibration(
        answer["C"], answer["C"][None], np.zeros(1), np.zeros(1)))
    data = CameraData("cam", ["record"], [], [street_frame(0)], [])
    start = rotation(np.deg2rad([2.0, -1.5, 1.0]))
    gated = Method(("stage",), alignment_gate=True)
    assert gated.needs_frames and not Method(("stage",)).needs_frames and gated.name == "network+alignment gate"

    answer["C"] = start.T  # the network finds the error
    result = calibrate_camera(data, gated, None, start)
    assert result.gate_kept == "network" and result.gate_scores["network"] > result.gate_scores["start"]
    np.testing.assert_allclose(result.correction, start.T, atol=1e-12)

    answer["C"] = rotation(np.deg2rad([0.0, 6.0, 0.0]))  # the network turns it 6 deg farther
    result = calibrate_camera(data, gated, None, start)
    assert result.gate_kept == "start" and result.gate_scores["network"] < result.gate_scores["start"]
    np.testing.assert_allclose(result.correction, np.eye(3), atol=1e-12)
    assert len(data.scenes) == 1  # the edges and maps were prepared once for both calibrations

    with pytest.raises(ValueError, match="alignment gate"):
        Method(("stage",), RefineConfig(), alignment_gate=True)
    with pytest.raises(ValueError, match="trained models"):
        Method(refine=None, alignment_gate=True)
