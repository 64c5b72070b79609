"""Train-free rotation refinement: a coarse search, then gradient ascent over so(3), coarse to fine.

1. Search: a grid of corrections over +-search_deg per axis (rotation vectors; the roll step is
   widened by focal / half-diagonal, the roll that moves the image corners as far as one pitch or
   yaw step moves the centre) is scored at the coarsest scale with ``jax.lax.map`` over batches
   of candidates; the best few distinct ones are kept.
2. Refinement: from each kept candidate and from the start itself, Adam (optax) ascends the
   score on each scale in turn, coarse to fine, the step size tied to the scale, the correction
   kept within the search box (one coarse step beyond it).
3. The candidate with the best finest-scale score wins: ``refine_targets`` scores the candidates
   on the edge points selected around the start; ``refine_rotation`` scores each on the points
   around itself (``alignment_score``), so that a candidate gains nothing by turning more edge
   points into view, and answers from different starts compare fairly; there the start itself
   competes, so the refined extrinsic never scores below it.

The correction R_c is left-multiplied onto the extrinsic, a rotation about the camera centre as in
the architecture notes (T_init = dT T_LC): R' = R_c R, t' = R_c t. Deterministic: no randomness
beyond the seeded subsampling of edge points.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import time
from collections.abc import Sequence
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mamv2xcalib_jax.geometry.rotations import axis_angle_to_matrix
from mamv2xcalib_jax.readers.calibration import corrected_extrinsic
from mamv2xcalib_jax.refinement.objective import EdgePoints, camera_loss, camera_score
from mamv2xcalib_jax.refinement.targets import CameraFrame, CameraScene, CameraTargets, build_targets, prepare_scene


@dataclasses.dataclass(frozen=True)
class RefineConfig:
    """Settings of ``refine_rotation``; angles in degrees.

    Attributes:
      search_deg: half-width of the coarse search per axis, the largest error expected per axis
        of the rotation vector (0: no search, gradient steps only, within one coarse step).
      sigmas_deg: attraction decay lengths, coarse to fine; the search runs on the first, with a
        grid step equal to it. None: from the data (``targets.default_sigmas``).
      steps: Adam steps per scale.
      learning_rate: Adam step size as a fraction of each scale's sigma.
      keep: candidates kept from the search for gradient refinement (the start among them).
      max_points: edge points per frame.
      search_points: the leading (random) share of them scored in the search.
      orientation_bins: orientation channels matched between image and LiDAR edges (1: none).
      use_intensity: use LiDAR intensity edges besides depth edges.
      batch: candidates scored at once in the search (memory bound).
      seed: for the subsampling of edge points.
    """

    search_deg: float = 6.0
    sigmas_deg: tuple[float, ...] | None = None
    steps: int = 40
    learning_rate: float = 0.25
    keep: int = 32
    max_points: int = 4096
    search_points: int = 1024
    orientation_bins: int = 4
    use_intensity: bool = True
    batch: int = 64
    seed: int = 0


class RefinementResult(NamedTuple):
    """Outcome of a refinement.

    Attributes:
      correction: [3, 3] float64 R_c (refined extrinsic: R_c R, R_c t).
      lidar_to_camera: [F, 4, 4] float64, each frame's refined extrinsic.
      score_before, score_after: ``alignment_score`` at the initial and at the refined extrinsic.
      runner_up_score: the ``alignment_score`` of the best refined candidate more than two coarse
        grid steps from the winner (nan if none): close to score_after means the images allow
        two different answers, and the refinement should not be trusted.
      frame_scores_before, frame_scores_after: [F] the same per frame.
      iterations: gradient steps taken along the winning path.
      candidates: corrections scored in the search.
      seconds: wall time, preprocessing included (of a scene passed in, only the rest).
    """

    correction: np.ndarray
    lidar_to_camera: np.ndarray
    score_before: float
    score_after: float
    runner_up_score: float
    frame_scores_before: np.ndarray
    frame_scores_after: np.ndarray
    iterations: int
    candidates: int
    seconds: float


def search_grid(search: float, step: float, roll_step: float) -> np.ndarray:
    """Rotation vectors (x, y, z) on a grid over [-search, search]^3, the z (roll) axis with its own
    step, always holding the zero correction. Radians. Returns: [G, 3] float32."""
    def axis(step_):
        count = max(0, int(np.floor(search / step_ + 1e-9)))
        return np.arange(-count, count + 1) * step_

    return np.array(list(itertools.product(axis(step), axis(step), axis(roll_step))), np.float32).reshape(-1, 3)


def _distinct_best(rotvecs: np.ndarray, scores: np.ndarray, keep: int, separation: np.ndarray,
                   first: int | None = None) -> np.ndarray:
    """Indices of up to ``keep`` best-scoring rotation vectors, greedily skipping any within
    ``separation`` ([3], per axis) of one already kept; ``first``, if given, is kept first
    whatever its score."""
    chosen = [] if first is None else [first]
    for index in np.argsort(-scores):
        if all(np.any(np.abs(rotvecs[index] - rotvecs[c]) > separation) for c in chosen):
            chosen.append(index)
            if len(chosen) == keep:
                break
    return np.array(chosen, np.int64)


@functools.partial(jax.jit, static_argnames=("batch",))
def score_candidates(rotvecs: jax.Array, edges: EdgePoints, maps: jax.Array, map_scale: float, batch: int) -> jax.Array:
    """Camera scores of many corrections. rotvecs: [G, 3]; maps: [F, C, h, w]. Returns: [G]."""
    score = lambda w: camera_score(axis_angle_to_matrix(w), edges, maps, map_scale)[0]
    return jax.lax.map(score, rotvecs, batch_size=batch)


# The scores before and after (per frame), compiled once per shape like the search and the ascent.
_camera_score = jax.jit(camera_score)


@functools.partial(jax.jit, static_argnames=("steps",))
def ascend(rotvecs: jax.Array, edges: EdgePoints, maps: jax.Array, map_scale: float, step_size: float,
           bound: float, steps: int) -> jax.Array:
    """Adam on the loss of each of K corrections independently (vmapped), each rotation-vector
    component kept within +-bound (radians). rotvecs: [K, 3] -> [K, 3]."""
    optimizer = optax.adam(step_size)
    loss_grad = jax.grad(lambda w: camera_loss(axis_angle_to_matrix(w), edges, maps, map_scale))

    def run(w):
        def body(carry, _):
            w, state = carry
            updates, state = optimizer.update(loss_grad(w), state, w)
            return (jnp.clip(optax.apply_updates(w, updates), -bound, bound), state), None

        (w, _), _ = jax.lax.scan(body, (w, optimizer.init(w)), None, length=steps)
        return w

    return jax.vmap(run)(rotvecs)


class SearchOutcome(NamedTuple):
    """What ``refine_targets`` found: rotvec [3] float64, the best correction's rotation vector;
    score and runner_up (see RefinementResult); iterations; candidates; finals: [K, 3] float64,
    every refined candidate's rotation vector."""

    rotvec: np.ndarray
    score: float
    runner_up: float
    iterations: int
    candidates: int
    finals: np.ndarray


def _best_and_runner_up(rotvecs: np.ndarray, scores: np.ndarray, targets: CameraTargets) -> tuple[int, float]:
    """The best-scoring of K rotation vectors [K, 3] and the best score among those more than two
    coarse grid steps (2 ``targets.sigmas[0]``) from it, a different answer (nan if none)."""
    best = int(np.argmax(scores))
    distinct = np.linalg.norm(rotvecs - rotvecs[best], axis=1) > 2.0 * targets.sigmas[0]
    return best, float(scores[distinct].max()) if np.any(distinct) else float("nan")


def search_starts(targets: CameraTargets, config: RefineConfig = RefineConfig(),
                  focal: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The coarse search of ``refine_targets`` (step 1 of the module docstring): the grid [G, 3] it
    scores and the rotation vectors [K, 3] it keeps for the ascent, the zero correction first
    (radians, float32). No search (``config.search_deg`` 0): both are the zero correction alone.
    ``focal``: pixels, for the roll step (default: the first frame's fx)."""
    edges = targets.edges
    focal = float(np.asarray(edges.intrinsics[0], np.float64)[0, 0]) if focal is None else focal
    height, width = targets.image_size
    step = targets.sigmas[0]
    search = np.deg2rad(config.search_deg)
    if search <= 0:
        grid = np.zeros((1, 3), np.float32)
        return grid, grid
    roll_step = step * max(1.0, focal / (0.5 * float(np.hypot(height, width))))
    grid = search_grid(search, step, roll_step)
    leading = slice(0, config.search_points)
    subset = EdgePoints(edges.points[:, leading], edges.normals[:, leading], edges.spans[:, leading],
                        edges.weights[:, leading], edges.intrinsics)
    scores = np.asarray(score_candidates(jnp.asarray(grid), subset, targets.maps[0], targets.map_scales[0], config.batch))
    separation = 1.5 * np.array([step, step, roll_step])
    # The start (where the network or the user puts the answer) is always refined, whatever
    # its coarse score: the best grid points may all lie in one wrong basin.
    zero = int(np.flatnonzero(~grid.any(axis=1))[0])
    return grid, grid[_distinct_best(grid, scores, config.keep, separation, first=zero)]


def refine_targets(targets: CameraTargets, config: RefineConfig = RefineConfig(),
                   focal: float | None = None) -> SearchOutcome:
    """Search and refine on prepared targets (see the module docstring).

    Args: targets: from ``build_targets`` with search = config.search_deg (in radians); focal:
      pixels, for the roll step of the search (default: the first frame's fx).
    Returns: SearchOutcome.
    """
    edges = targets.edges
    grid, starts = search_starts(targets, config, focal)
    rotvecs = jnp.asarray(starts)
    # The answer stays in the box the caller vouched for (a coarse step beyond it): far outside,
    # other parts of the scene come into view and may align by chance.
    bound = float(np.deg2rad(config.search_deg) + targets.sigmas[0])
    for s, sigma in enumerate(targets.sigmas):
        rotvecs = ascend(rotvecs, edges, targets.maps[s], targets.map_scales[s],
                         float(config.learning_rate * sigma), bound, config.steps)
    final = np.asarray(score_candidates(rotvecs, edges, targets.maps[-1], targets.map_scales[-1], config.batch))
    rotvecs = np.asarray(rotvecs, np.float64)
    best, runner_up = _best_and_runner_up(rotvecs, final, targets)
    return SearchOutcome(rotvec=rotvecs[best], score=float(final[best]), runner_up=runner_up,
                         iterations=config.steps * len(targets.sigmas), candidates=int(len(grid)), finals=rotvecs)


def _check_config(config: RefineConfig) -> None:
    if config.sigmas_deg is not None and (not config.sigmas_deg or any(not s > 0 for s in config.sigmas_deg)):
        raise ValueError(f"sigmas_deg must be positive angles, got {config.sigmas_deg}")
    if config.search_deg < 0 or config.steps < 0 or config.keep < 1 or config.max_points < 1:
        raise ValueError(f"invalid RefineConfig {config}")


def _sigmas(config: RefineConfig) -> tuple[float, ...] | None:
    return None if config.sigmas_deg is None else tuple(float(np.deg2rad(s)) for s in config.sigmas_deg)


def prepare_refinement(frames: Sequence[CameraFrame], config: RefineConfig = RefineConfig()) -> CameraScene:
    """The part of ``refine_rotation``'s preprocessing that does not depend on the frames' extrinsics
    (LiDAR edges, image attraction maps), to pass to every refinement of the same frames from
    other starts. Raises as ``refine_rotation``."""
    _check_config(config)
    return prepare_scene(frames, float(np.deg2rad(config.search_deg)), _sigmas(config), config.orientation_bins,
                         config.use_intensity)


def _targets(frames: Sequence[CameraFrame], config: RefineConfig, scene: CameraScene | None) -> CameraTargets:
    return build_targets(frames, float(np.deg2rad(config.search_deg)), _sigmas(config), config.max_points,
                         config.orientation_bins, config.use_intensity, config.seed, scene)


def _score_at_identity(targets: CameraTargets, scale: int = -1) -> tuple[float, np.ndarray]:
    score, per_frame = _camera_score(jnp.eye(3, dtype=jnp.float32), targets.edges, targets.maps[scale],
                                     targets.map_scales[scale])
    return float(score), np.asarray(per_frame, np.float64)


def alignment_score(frames: Sequence[CameraFrame], config: RefineConfig = RefineConfig(),
                    scene: CameraScene | None = None, scale: int = -1) -> tuple[float, np.ndarray]:
    """The alignment score of a camera's frames at their own extrinsics, at one of the scales
    (``scale``: an index into the attraction maps, coarse to fine; -1: the finest, which ranks
    answers near the truth; 0: the coarsest, whose decay length is the search's grid step).

    The edge points are selected (and subsampled, seeded) around the given extrinsics by the rule
    ``refine_rotation`` uses, so the score is a function of the extrinsics alone: the answers of
    refinements from different starts compare fairly. (The search scores every candidate on the
    points selected around its start, and a candidate that turns more of them into view gains
    there, however poorly they align.)

    Args: frames: F CameraFrames of one camera, each with the extrinsic to score; config, scene:
      as ``refine_rotation``.
    Returns: (mean over frames, float; per-frame scores, [F] float64).
    """
    _check_config(config)
    targets = _targets(frames, config, prepare_refinement(frames, config) if scene is None else scene)
    return _score_at_identity(targets, scale)


def refine_rotation(frames: Sequence[CameraFrame], config: RefineConfig = RefineConfig(),
                    scene: CameraScene | None = None) -> RefinementResult:
    """Refine the rotation of one camera's extrinsic from its frames, train-free.

    All frames share one correction R_c (left-multiplied: R' = R_c R, t' = R_c t), found by a coarse
    search and gradient ascent of the edge alignment score (module docstring). Start from the
    network's estimate or the nominal extrinsic, given as each frame's ``lidar_to_camera``.

    Args: frames: F CameraFrames of one camera (one image size); config: RefineConfig; scene:
      ``prepare_refinement(frames, config)`` of the same frames (their extrinsics may differ), when
      the camera is refined from several starts; None: prepared here.
    Returns: RefinementResult.
    Raises: ValueError naming the frame and field for bad shapes or NaN / inf input, or for a
      scene of other frames or another config.
    """
    _check_config(config)
    start = time.perf_counter()
    scene = prepare_refinement(frames, config) if scene is None else scene
    targets = _targets(frames, config, scene)
    outcome = refine_targets(targets, config)
    # The refined candidates are ranked by the score at each answer, on the edge points around it
    # (alignment_score): on the points around the start, an answer that turns more of them into
    # view gains, however poorly they align. The start itself competes (its score is
    # score_before), so the answer never scores below the start.
    before, frames_before = _score_at_identity(targets)
    finals = np.concatenate([np.zeros((1, 3)), outcome.finals])
    corrections = np.asarray(axis_angle_to_matrix(jnp.asarray(finals, jnp.float32)), np.float64)  # [K+1, 3, 3]
    at_answers = [[frame._replace(lidar_to_camera=corrected_extrinsic(C, frame.lidar_to_camera)) for frame in frames]
                  for C in corrections]
    scored = [(before, frames_before)] + [alignment_score(answer, config, scene) for answer in at_answers[1:]]
    best, runner_up = _best_and_runner_up(finals, np.array([score for score, _ in scored]), targets)
    correction, (after, frames_after) = corrections[best], scored[best]
    refined = np.stack([frame.lidar_to_camera for frame in at_answers[best]])
    return RefinementResult(correction=correction, lidar_to_camera=refined, score_before=float(before),
                            score_after=float(after), runner_up_score=runner_up,
                            frame_scores_before=np.asarray(frames_before, np.float64),
                            frame_scores_after=np.asarray(frames_after, np.float64), iterations=outcome.iterations,
                            candidates=outcome.candidates, seconds=time.perf_counter() - start)

