"""Which LiDAR points lie on edges: depth and intensity discontinuities of the scan (NumPy).

The cloud is read as the LiDAR scanned it: points are grouped into scan rows (the beams of a
spinning LiDAR, found as clusters of elevation angle; uniform elevation bands for any other
scanner), each row ordered by azimuth. Every point then has up to four scan neighbours: the
previous and next point of its row, and the nearest-azimuth point of the rows below and above.

Depth edges use disparity (inverse range): on any plane 1 / r varies smoothly with the viewing
angle, so the disparity a point *would* have on the surface through its two neighbours (linear in
angle) is compared with its own, and

    strength = clip(1 - predicted / own, 0, 1)

is positive only on the near side of an occluding contour (the side whose silhouette the camera
sees as an image edge), and zero on flat ground seen at a grazing angle (where consecutive beams
lie metres apart) and on concave creases. A neighbour missing inside the scanned field (sky, a
surface that did not return) has disparity 0, so a pole against the sky is an edge, unless the
point lies beyond half the cloud's reach (then the range limit may have ended the returns: the far
end of a road is no contour). On a scan that is not regular (a cloud thinned at random, whose gaps are
mostly dropped points) a gap counts as empty space only where the adjacent rows returned nothing inside
it either, else it is no evidence either way. Short gaps (a few lost returns) are bridged; beyond the first or
last row, or towards a row too far away in elevation to say where the contour lies, nothing is
known and that direction is skipped.

Intensity edges lie between two scan neighbours on one surface whose reflectivities differ (lane
paint on asphalt, signs): strength = Michelson contrast |a - b| / (a + b), independent of the
sensor's intensity unit; the edge point is their midpoint, the gap between them its span.

Each edge point also carries the direction, across the scan, in which its disparity (or
intensity) changes: projected into an image, it is the normal of the contour, to be matched with
the direction of the image gradient; and its span, the stretch on which the contour may lie.

All tests are relative (range ratios, contrast, angles measured on the scan itself), so the same
code serves 16- to 128-beam, vehicle or roadside LiDARs. Rows are found about z, the spin axis in
the LiDAR's own frame; a cloud stored in a frame turned against it (a vehicle frame, a levelled
"virtual LiDAR" frame) would smear every beam over the tilt, so ``lidar_edges`` first finds the spin
axis (``spin_axis``) and levels the cloud, up to about 15 deg.
"""

from __future__ import annotations

import logging
from typing import NamedTuple

import cv2
import numpy as np

_log = logging.getLogger(__name__)

# Two beams of a spinning LiDAR lie more than 0.05 deg apart (the densest 128-beam units space them
# 0.1 deg or more), while one beam's elevation varies far less than that in the sensor frame.
_BEAM_GAP = np.deg2rad(0.05)
# A depth edge: the near side of a range jump of at least 25 % (one-sided: (1 - 1 / 1.25) / 2).
DEPTH_EDGE_MIN = 0.1
# An intensity edge: one return at least twice as strong as its neighbour's (contrast 1 / 3).
INTENSITY_EDGE_MIN = 1.0 / 3.0
# Lost returns bridged between scan neighbours: up to 3 missing samples in a row, 1 missing row.
_BRIDGED_STEPS = 4.5
_BRIDGED_ROWS = 2
# Rows further apart than this many azimuth steps cannot place a contour between them.
_MAX_ROW_SPACING_STEPS = 5.0
# A scan is regular when this share of its rows' azimuth gaps are single steps (within 1.5 times a
# row's 5th-percentile gap): a spinning LiDAR's raw rows hold 95-98 % (the rest lost returns); a cloud
# thinned at random or a pattern without rows holds about the share of points kept (25 % of them:
# 0.24). On a regular scan every gap says that nothing returned there; on another, only a gap in which
# the adjacent rows returned nothing either (``_empty_gaps``).
_REGULAR_SHARE = 0.8
# The spin axis is estimated from this many points, pairing each with one of the next this many
# points in azimuth (one column of a 128-beam unit, twice); the chords fit a spinning scan when their
# median |chord . axis| is below the residual limit (0.6 deg from perpendicular), and the estimate has
# settled when an iteration moves it less than the last limit.
_SPIN_AXIS_POINTS = 40000
_SPIN_AXIS_WINDOW = 256
_SPIN_AXIS_RESIDUAL_MAX = 0.01
_SPIN_AXIS_SETTLED = 1e-5
_SPIN_AXIS_ITERATIONS = 10


class ScanNeighbours(NamedTuple):
    """Scan structure of a cloud; neighbour indices are -1 where nothing returned there.

    Attributes:
      left, right: [N] int, previous / next point of the same row by azimuth.
      down, up: [N] int, nearest-azimuth point of the row below / above.
      known_down, known_up: [N] bool, whether the scan covers the direction below / above closely
        enough to compare (False on the first / last row and towards distant rows).
      azimuth, elevation: [N] float64 radians; range: [N] float64 metres.
      azimuth_step: [N] float64 radians, the typical azimuth spacing of the point's row.
      row_below, row_above: [N] float64 radians, elevation spacing to the adjacent rows (the
        azimuth step where there is none).
      empty_left, empty_right, empty_down, empty_up: [N] bool, nothing returned in that direction (no
        neighbour there) and the scan says it is empty space: on a regular scan every missing
        neighbour; on one that is not (``regular``), only where the adjacent rows have no return there
        either (a gap in a row), or the adjacent row none within a few of its steps (above, below).
      regular_share: the median over rows (of 50 points or more) of the share of azimuth gaps that
        are single scan steps (within 1.5 times the row's 5th-percentile gap); 1 without such rows.
    """

    left: np.ndarray
    right: np.ndarray
    down: np.ndarray
    up: np.ndarray
    known_down: np.ndarray
    known_up: np.ndarray
    azimuth: np.ndarray
    elevation: np.ndarray
    range: np.ndarray
    azimuth_step: np.ndarray
    row_below: np.ndarray
    row_above: np.ndarray
    empty_left: np.ndarray
    empty_right: np.ndarray
    empty_down: np.ndarray
    empty_up: np.ndarray
    regular_share: float

    @property
    def regular(self) -> bool:
        """Whether the rows are sampled at a regular step, so that a gap means nothing returned."""
        return self.regular_share >= _REGULAR_SHARE


class LidarEdges(NamedTuple):
    """Edge points of one cloud.

    Attributes:
      points: [M, 3] float32, LiDAR frame.
      weights: [M] float32 in (0, 1], the edge strength.
      normals: [M, 3] float32, unit tangent of the viewing sphere (perpendicular to the ray) along
        which the point's disparity or intensity changes: the contour normal, LiDAR frame.
      spans: [M, 3] float32, where the contour may lie: anywhere on points +- spans / 2 (the gap
        between a depth edge's return and its far-side neighbour, or between the two returns of an
        intensity edge), LiDAR frame, metres.
      is_depth: [M] bool, depth edge (else intensity edge).
      angular_step: float, the scan's median azimuth spacing, radians.
    """

    points: np.ndarray
    weights: np.ndarray
    normals: np.ndarray
    spans: np.ndarray
    is_depth: np.ndarray
    angular_step: float


def _wrap(angle: np.ndarray) -> np.ndarray:
    """Angle wrapped to (-pi, pi]."""
    return np.angle(np.exp(1j * angle))


def scan_rows(elevation: np.ndarray) -> np.ndarray:
    """Row index per point (0 = lowest): clusters of elevation split at gaps wider than any beam's
    spread. A cloud without such clusters (not a spinning scan) gets uniform elevation bands as
    wide as the mean angular spacing of its points. [N] radians -> [N] int."""
    order = np.argsort(elevation)
    ordered = elevation[order]
    breaks = np.diff(ordered) > _BEAM_GAP
    rows = np.empty(len(elevation), np.int64)
    rows[order] = np.concatenate([[0], np.cumsum(breaks)])
    # A beam holds hundreds of points over 360 deg; far fewer per cluster means no beam structure.
    if rows.max() > 0 and len(elevation) / (rows.max() + 1) >= 64:
        return rows
    band = max(np.sqrt(4 * np.pi / len(elevation)), _BEAM_GAP)
    bands = np.floor((elevation - ordered[0]) / band).astype(np.int64)
    return np.unique(bands, return_inverse=True)[1].reshape(-1)


def _same_beam_chords(directions: np.ndarray) -> np.ndarray:
    """The chord from each direction to its neighbour on the same beam: among the next
    _SPIN_AXIS_WINDOW points in azimuth, the one of nearest elevation (a beam's slope in elevation is
    far smaller than the gap to the next beam while the tilt is small). [N, 3] unit -> [N, 3] unit."""
    azimuth = np.arctan2(directions[:, 1], directions[:, 0])
    elevation = np.arcsin(np.clip(directions[:, 2], -1.0, 1.0))
    order = np.argsort(azimuth, kind="stable")
    directions, azimuth, elevation = directions[order], azimuth[order], elevation[order]
    n = len(directions)
    nearest, partner = np.full(n, np.inf), np.zeros(n, np.int64)
    for offset in range(1, min(_SPIN_AXIS_WINDOW, n - 1) + 1):
        candidate = (np.arange(n) + offset) % n
        difference = np.where(np.mod(azimuth[candidate] - azimuth, 2 * np.pi) > 0,
                              np.abs(elevation[candidate] - elevation), np.inf)
        closer = difference < nearest
        nearest[closer], partner[closer] = difference[closer], candidate[closer]
    chords = directions[partner] - directions
    return chords / np.maximum(np.linalg.norm(chords, axis=1, keepdims=True), 1e-12)


def _rotation_to_z(axis: np.ndarray) -> np.ndarray:
    """[3, 3] the smallest rotation taking the unit vector axis to +z."""
    turn = np.cross(axis, [0.0, 0.0, 1.0])
    sine = np.linalg.norm(turn)
    if sine < 1e-15:
        return np.eye(3)
    angle = np.arctan2(sine, axis[2])
    return cv2.Rodrigues((turn / sine * angle).reshape(3, 1))[0]


def spin_axis(points: np.ndarray) -> np.ndarray | None:
    """The spin axis of a spinning LiDAR's cloud: the direction every beam's cone is centred on.

    Every chord between two returns of one beam is perpendicular to it, so the axis is the direction
    most perpendicular to the chords to each point's same-beam neighbour (the smallest eigenvector of
    their scatter, pairs across beams left out by their residual); the cloud is turned to the estimate
    and the pairs found again until it settles (each pass reaches nearer: tilts up to about 15 deg).

    Args: points: [N, >=3] LiDAR returns (x, y, z first), none at the origin.
    Returns: [3] unit vector with z >= 0 in the points' frame, or None where the chords do not fit a
    spinning scan (a non-repetitive or solid-state scanner, a cloud of a few points).
    """
    xyz = np.asarray(points, np.float64)[:, :3]
    if len(xyz) < 3:
        return None
    xyz = xyz[np.linspace(0, len(xyz) - 1, min(len(xyz), _SPIN_AXIS_POINTS)).astype(np.int64)]
    directions = xyz / np.linalg.norm(xyz, axis=1, keepdims=True)
    axis, level = np.array([0.0, 0.0, 1.0]), np.eye(3)
    for _ in range(_SPIN_AXIS_ITERATIONS):
        chords = _same_beam_chords(directions @ level.T) @ level
        kept = np.ones(len(chords), bool)
        for _ in range(3):
            eigenvectors = np.linalg.eigh(chords[kept].T @ chords[kept])[1]
            estimate = eigenvectors[:, 0] * np.sign(eigenvectors[2, 0] or 1.0)
            residual = np.abs(chords @ estimate)
            kept = residual <= 3 * np.median(residual)
        settled = np.linalg.norm(estimate - axis) < _SPIN_AXIS_SETTLED
        axis, level = estimate, _rotation_to_z(estimate)
        if settled:
            break
    return axis if np.median(residual) <= _SPIN_AXIS_RESIDUAL_MAX else None


def _elevation(xyz: np.ndarray) -> np.ndarray:
    """Elevation angle above the xy plane, [N, 3] (none at the origin) -> [N] radians."""
    return np.arcsin(np.clip(xyz[:, 2] / np.linalg.norm(xyz, axis=1), -1.0, 1.0))


def _spread_within_rows(elevation: np.ndarray) -> float:
    """How far (radians) points lie from their scan row's median elevation, the 90th percentile (blurred
    beams show even where most rows are sharp): about 0 where the rows are a level LiDAR's beams.
    elevation: [N] radians."""
    rows = scan_rows(elevation)
    order = np.lexsort((elevation, rows))
    first = np.searchsorted(rows[order], np.arange(rows.max() + 1))
    count = np.bincount(rows)
    middle = elevation[order][first + count // 2]
    return float(np.percentile(np.abs(elevation - middle[rows]), 90))


def _rows_are_sharp(xyz: np.ndarray) -> bool:
    """Whether the elevation rows of [N, 3] points are a level LiDAR's beams (90 % of the points within a
    tenth of _BEAM_GAP of their row's elevation)."""
    return _spread_within_rows(_elevation(xyz)) < 0.1 * _BEAM_GAP


def levelling_rotation(points: np.ndarray) -> np.ndarray:
    """[3, 3] rotation R that turns the cloud's spin axis (``spin_axis``) to +z: p_level = R p.

    The identity where the scan rows are already sharp (beams one elevation each: 90 % of the points
    within a tenth of _BEAM_GAP of their row's), where the axis lies within _BEAM_GAP of z, or where
    none is found (with a warning). points: [N, >=3], none at the origin.
    """
    xyz = np.asarray(points, np.float64)[:, :3]
    if len(xyz) < 3 or _rows_are_sharp(xyz):
        return np.eye(3)
    return _level_by_spin_axis(xyz)


def _level_by_spin_axis(xyz: np.ndarray) -> np.ndarray:
    """``levelling_rotation`` of a cloud whose rows are not sharp: [N, 3] -> [3, 3]."""
    axis = spin_axis(xyz)
    if axis is None:
        _log.warning("a cloud of %d points has no spinning LiDAR's beams about z nor a spin axis within about "
                     "15 deg of it: its scan rows are elevation bands (fine for a non-repetitive scanner; a "
                     "spinning LiDAR's cloud is best given in the LiDAR's own frame)", len(xyz))
        return np.eye(3)
    return np.eye(3) if np.arccos(np.clip(axis[2], -1.0, 1.0)) < _BEAM_GAP else _rotation_to_z(axis)


def rows_from_scan_order(points: np.ndarray) -> np.ndarray | None:
    """Scan rows read off the order of the points, for a cloud stored ring after ring with each ring
    swept from behind the sensor (KITTI's Velodyne clouds): a new row starts wherever the azimuth jumps
    back by more than half a turn. Rows are numbered by their median elevation (0 = lowest).

    Args: points: [N, >=3] in the order stored, none at the origin.
    Returns: [N] int rows, or None where the order is not ring after ring (8 to 512 rows, nearly every
    step one small step in one direction, most points in rows that sweep at least 300 deg).
    """
    xyz = np.asarray(points, np.float64)[:, :3]
    if len(xyz) < 64:
        return None
    azimuth = np.arctan2(xyz[:, 1], xyz[:, 0])
    raw = np.diff(azimuth)
    direction = np.sign(np.median(_wrap(raw)))
    if direction == 0:
        return None
    row = np.concatenate([[0], np.cumsum(raw * direction < -np.pi)])
    rows = row[-1] + 1
    within = (raw * direction >= -np.pi) & (raw != 0)
    if not 8 <= rows <= 512 or np.mean(raw[within] * direction > 0) < 0.95:
        return None
    first = np.searchsorted(row, np.arange(rows))
    last = np.concatenate([first[1:], [len(row)]]) - 1
    sweep = np.abs(azimuth[last] - azimuth[first])
    if np.sum((sweep >= np.deg2rad(300))[row]) < 0.9 * len(row):
        return None
    return _rows_by_elevation(row, xyz)


def _rows_by_elevation(labels: np.ndarray, xyz: np.ndarray) -> np.ndarray:
    """Scan rows given as any labels, renumbered 0, 1, ... by their median elevation (0 = lowest).
    labels: [N] ints; xyz: [N, 3], none at the origin. Returns: [N] int64."""
    values, inverse = np.unique(labels, return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    groups = np.split(_elevation(xyz)[order], np.searchsorted(inverse[order], np.arange(1, len(values))))
    by_elevation = np.argsort([np.median(group) for group in groups], kind="stable")
    return np.argsort(by_elevation)[inverse.reshape(-1)]


def rows_from_ring_field(rings: np.ndarray, points: np.ndarray) -> np.ndarray | None:
    """Scan rows from the laser each point was fired by, as a LiDAR driver records it (a PCD's ``ring``
    field, ``readers.read_point_cloud_with_rings``), numbered by their median elevation (0 = lowest):
    a laser's points are one row wherever it fires from, whatever the order the points are stored in.

    Args: rings: [N] ints, one per laser; points: [N, >=3], none at the origin.
    Returns: [N] int rows, or None where the field names fewer than 8 lasers (a driver that writes a
    constant, not a spinning scan).
    """
    rings = np.asarray(rings)
    xyz = np.asarray(points, np.float64)[:, :3]
    if rings.shape != (len(xyz),):
        raise ValueError(f"rings must be [{len(xyz)}] (one per point), got shape {rings.shape}")
    if len(np.unique(rings)) < 8:
        return None
    return _rows_by_elevation(rings, xyz)


def scan_frame(points: np.ndarray, rings: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """How to read a cloud's scan: the levelling rotation (``levelling_rotation``) and, where the levelled
    beams are still no sharp elevation clusters (lasers firing from points off the LiDAR's origin, as a
    Velodyne HDL-64E's: a beam's elevation seen from the origin varies with range), the rows from the
    lasers' ring field (``rows_from_ring_field``) if given, else from the order the points are stored in
    (``rows_from_scan_order``). Warns where none of these gives sharp rows.

    Args: points: [N, >=3], none at the origin; rings: optional [N] ints, each point's laser.
    Returns: ([3, 3] rotation, [N] int rows or None: rows by elevation).
    """
    xyz = np.asarray(points, np.float64)[:, :3]
    if len(xyz) < 3 or _rows_are_sharp(xyz):
        return np.eye(3), None
    level = _level_by_spin_axis(xyz)
    levelled = xyz @ level.T
    spread = _spread_within_rows(_elevation(levelled))
    if spread <= 0.5 * _BEAM_GAP:
        return level, None
    rows = None if rings is None else rows_from_ring_field(rings, levelled)
    if rows is None:
        rows = rows_from_scan_order(levelled)
    if rows is None:
        _log.warning("a cloud of %d points has beams that are no sharp elevation cones (90 %% of the points "
                     "within %.3f deg of their row's elevation), no ring field naming 8 or more lasers, and is "
                     "not stored ring after ring: its lasers may fire from points off the LiDAR's origin (as a "
                     "Velodyne HDL-64E's do), which merges its scan rows; its edges will be noisy",
                     len(xyz), np.rad2deg(spread))
    return level, rows


def scan_neighbours(points: np.ndarray, point_rows: np.ndarray | None = None) -> ScanNeighbours:
    """Scan neighbours of every point (module docstring).

    Args: points: [N, >=3] LiDAR frame (x, y, z first) with z the spin axis (``levelling_rotation``
      turns a tilted cloud so), N > 0, none at the origin; point_rows: [N] int scan rows numbered
      by elevation, or None to find them from the elevations (``scan_rows``).
    Returns: ScanNeighbours of [N] arrays.
    """
    xyz = np.asarray(points, np.float64)[:, :3]
    distance = np.linalg.norm(xyz, axis=1)
    azimuth = np.arctan2(xyz[:, 1], xyz[:, 0])
    elevation = np.arcsin(np.clip(xyz[:, 2] / distance, -1.0, 1.0))
    row = scan_rows(elevation) if point_rows is None else np.asarray(point_rows, np.int64)
    n, rows = len(xyz), row.max() + 1
    left, right, down, up = (np.full(n, -1, np.int64) for _ in range(4))
    known_down, known_up = np.zeros(n, bool), np.zeros(n, bool)
    members, row_azimuth, step, row_elevation, shares = [], [], np.empty(rows), np.empty(rows), []
    typical_gaps = []
    for r in range(rows):
        idx = np.flatnonzero(row == r)
        idx = idx[np.argsort(azimuth[idx], kind="stable")]
        az = azimuth[idx]
        members.append(idx)
        row_azimuth.append(az)
        gaps = np.diff(az)
        gaps = gaps[gaps > 0]
        # The median spacing ignores the long gaps where nothing returned.
        step[r] = np.median(gaps) if len(gaps) else 2 * np.pi
        row_elevation[r] = np.median(elevation[idx])
        if len(gaps) >= 50:
            shares.append(np.mean(gaps <= 1.5 * np.percentile(gaps, 5)))
            typical_gaps.append(np.mean(gaps[gaps <= np.percentile(gaps, 95)]))
        if len(idx) > 1:
            # Cyclic: the scan wraps at +-180 deg. Short gaps (a few lost returns) are bridged.
            following = np.roll(idx, -1)
            close = np.mod(np.roll(az, -1) - az, 2 * np.pi) <= _BRIDGED_STEPS * step[r]
            right[idx[close]] = following[close]
            left[following[close]] = idx[close]
    # Rows too short to judge (a tiny cloud) are read as a raw scan's, as the recorded ones are.
    regular_share = float(np.median(shares)) if shares else 1.0
    regular = regular_share >= _REGULAR_SHARE
    empty_left, empty_right = left < 0, right < 0
    empty_down, empty_up = np.zeros(n, bool), np.zeros(n, bool)
    if not regular and typical_gaps:
        _empty_gaps(members, row_azimuth, float(np.median(typical_gaps)), right, empty_left, empty_right)
    for r in range(rows):
        idx, az = members[r], row_azimuth[r]
        for target, known, empty, direction in ((down, known_down, empty_down, -1), (up, known_up, empty_up, 1)):
            adjacent = r + direction
            if not 0 <= adjacent < rows:
                continue
            if abs(row_elevation[adjacent] - row_elevation[r]) > _MAX_ROW_SPACING_STEPS * step[r]:
                continue
            known[idx] = True
            found = np.zeros(len(idx), bool)
            for other in range(adjacent, adjacent + direction * _BRIDGED_ROWS, direction):
                if not 0 <= other < rows or abs(row_elevation[other] - row_elevation[r]) > _MAX_ROW_SPACING_STEPS * step[r]:
                    break
                nearest, apart = _nearest_in_row(members[other], row_azimuth[other], az, azimuth)
                if other == adjacent:
                    # Where the scan is not regular, a return of the adjacent row within a few of its
                    # steps says the direction is not empty, though too far to be the neighbour.
                    may_be_empty = regular | (apart > _BRIDGED_STEPS * max(step[r], step[adjacent]))
                ok = ~found & (apart <= 1.5 * max(step[r], step[other]))
                target[idx[ok]] = nearest[ok]
                found |= ok
            empty[idx] = ~found & may_be_empty
    spacing = np.diff(row_elevation)
    below = np.concatenate([[step[0]], spacing])
    above = np.concatenate([spacing, [step[-1]]])
    return ScanNeighbours(left=left, right=right, down=down, up=up, known_down=known_down, known_up=known_up,
                          azimuth=azimuth, elevation=elevation, range=distance, azimuth_step=step[row],
                          row_below=below[row], row_above=above[row], empty_left=empty_left,
                          empty_right=empty_right, empty_down=empty_down, empty_up=empty_up,
                          regular_share=regular_share)


def _nearest_in_row(row_points: np.ndarray, row_azimuth: np.ndarray, az: np.ndarray,
                    azimuth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The return of one row nearest in azimuth to each of the azimuths az [M] (cyclic).

    Args: row_points, row_azimuth: the row's point indices and their sorted azimuths (radians);
      az: [M] radians; azimuth: [N] every point's azimuth.
    Returns: ([M] point indices, [M] their angles from az, radians).
    """
    pos = np.searchsorted(row_azimuth, az)
    lo, hi = row_points[(pos - 1) % len(row_points)], row_points[pos % len(row_points)]
    d_lo = np.abs(_wrap(azimuth[lo] - az))
    d_hi = np.abs(_wrap(azimuth[hi] - az))
    return np.where(d_lo <= d_hi, lo, hi), np.minimum(d_lo, d_hi)


def _returns_between(row_azimuth: np.ndarray, start: np.ndarray, length: np.ndarray) -> np.ndarray:
    """Returns of one row (sorted azimuths in [-pi, pi]) strictly inside each azimuth interval
    (start [M] radians, any; length [M] > 0, running towards growing azimuth, cyclic). [M] int."""
    start = _wrap(start)
    end = start + length
    count = np.searchsorted(row_azimuth, end, "left") - np.searchsorted(row_azimuth, start, "right")
    wrapped = end > np.pi
    count[wrapped] += np.searchsorted(row_azimuth, end[wrapped] - 2 * np.pi, "left")
    return count


def _empty_gaps(members, row_azimuth, typical_gap, right, empty_left, empty_right) -> None:
    """On a scan that is not regular, keep a gap in a row as empty space only where both adjacent rows
    (one at the first or last row) have no return inside it either, away from its ends by 1.5 typical
    gaps (where a narrow object's own returns may lie), over at least 4 more of them (a shorter stretch
    may be empty by chance); updates empty_left / empty_right [N] in place.

    Args: members, row_azimuth: per row, its point indices and their sorted azimuths; typical_gap:
      radians, the scan's mean azimuth gap within its rows; right: [N] the right neighbours (-1 across
      a gap).
    """
    margin = 1.5 * typical_gap
    for r, (idx, az) in enumerate(zip(members, row_azimuth)):
        gap = np.flatnonzero(right[idx] < 0)
        if len(idx) < 2 or not len(gap):
            continue
        following = (gap + 1) % len(idx)
        length = np.mod(az[following] - az[gap], 2 * np.pi)
        empty = length - 2 * margin >= 4 * typical_gap
        for adjacent in (r - 1, r + 1):
            if 0 <= adjacent < len(members):
                empty[empty] &= _returns_between(row_azimuth[adjacent], az[gap[empty]] + margin,
                                                 length[empty] - 2 * margin) == 0
        empty_right[idx[gap]] = empty
        empty_left[idx[following]] = empty


def _across(values, angle, before, after, steps, missing):
    """A value and its neighbours on both sides along one scan direction.

    Args: values, angle: [N]; before / after: [N] neighbour indices (-1: nothing returned there,
      read as the value ``missing`` gives that side, one scan step away); steps: ([N], [N]) those
      steps before and after; missing: ([N], [N]) values before and after.
    Returns ([N] value before, [N] value after, [N] angle offset before (< 0), [N] after (> 0)).
    """
    a = np.where(before >= 0, values[before], missing[0])
    b = np.where(after >= 0, values[after], missing[1])
    da = np.where(before >= 0, _wrap(angle[before] - angle), -steps[0])
    db = np.where(after >= 0, _wrap(angle[after] - angle), steps[1])
    # A neighbour at the point's own angle (a double return) gives no direction: one step instead.
    da = np.minimum(da, -1e-6)
    db = np.maximum(db, 1e-6)
    return a, b, da, db


def _edge_terms(values, angle, before, after, steps, missing, usable):
    """Along one scan direction: the value predicted from the two neighbours (linear in angle), the
    slope across, and the angle offset of the neighbour with the lower value. [N] each."""
    a, b, da, db = _across(values, angle, before, after, steps, missing)
    predicted = a + (b - a) * (-da) / (db - da)
    slope = (b - a) / (db - da)
    lower = np.where(a < b, da, db)
    return np.where(usable, predicted, values), np.where(usable, slope, 0.0), np.where(usable, lower, 0.0)


class DepthEdges(NamedTuple):
    """Occluding-contour evidence per point, [N] arrays.

    Attributes:
      strength: in [0, 1], the larger of the two scan directions'.
      slope_azimuth, slope_elevation: d(disparity)/d(angle) along the directions that count as
        edges (strength >= DEPTH_EDGE_MIN), 0 elsewhere.
      offset_azimuth, offset_elevation: angle (radians) to the far-side neighbour along those
        directions, 0 elsewhere. The contour lies somewhere between the point and that neighbour,
        on average half way.
    """

    strength: np.ndarray
    slope_azimuth: np.ndarray
    slope_elevation: np.ndarray
    offset_azimuth: np.ndarray
    offset_elevation: np.ndarray


def depth_edge_strength(nb: ScanNeighbours) -> DepthEdges:
    """Occluding-contour strength of every point (module docstring) and where its contour lies."""
    disparity = 1.0 / nb.range
    # Nothing returned reads as disparity 0 (nothing within reach) where the scan says the direction is
    # empty (``ScanNeighbours.empty_*``), except next to points beyond half the cloud's reach, whose
    # neighbours may have been lost to the range limit (the far end of a road is no contour); else
    # (dropped points, in a scan that is not regular) it reads as the point's own disparity, no evidence.
    reach = np.percentile(nb.range, 99.9)
    within_reach = nb.range < 0.5 * reach
    nothing = lambda empty: np.where(empty & within_reach, 0.0, disparity)
    has_any_h = (nb.left >= 0) | (nb.right >= 0)
    has_any_v = (nb.down >= 0) | (nb.up >= 0)
    along_row, across_rows = (nb.azimuth_step, nb.azimuth_step), (nb.row_below, nb.row_above)
    pred_h, slope_h, far_h = _edge_terms(disparity, nb.azimuth, nb.left, nb.right, along_row,
                                         (nothing(nb.empty_left), nothing(nb.empty_right)), has_any_h)
    pred_v, slope_v, far_v = _edge_terms(disparity, nb.elevation, nb.down, nb.up, across_rows,
                                         (nothing(nb.empty_down), nothing(nb.empty_up)),
                                         nb.known_down & nb.known_up & has_any_v)
    strength_h = np.clip(1.0 - pred_h / disparity, 0.0, 1.0)
    strength_v = np.clip(1.0 - pred_v / disparity, 0.0, 1.0)
    edge_h, edge_v = strength_h >= DEPTH_EDGE_MIN, strength_v >= DEPTH_EDGE_MIN
    return DepthEdges(strength=np.maximum(strength_h, strength_v), slope_azimuth=np.where(edge_h, slope_h, 0.0),
                      slope_elevation=np.where(edge_v, slope_v, 0.0), offset_azimuth=np.where(edge_h, far_h, 0.0),
                      offset_elevation=np.where(edge_v, far_v, 0.0))


class IntensityEdges(NamedTuple):
    """Pairs of scan neighbours on one surface whose reflectivities differ; the edge lies between.

    Attributes: first, second: [P] int point indices (second is the right or upper neighbour);
    contrast: [P] in [INTENSITY_EDGE_MIN, 1].
    """

    first: np.ndarray
    second: np.ndarray
    contrast: np.ndarray


def intensity_edge_pairs(nb: ScanNeighbours, intensity: np.ndarray, is_depth: np.ndarray) -> IntensityEdges:
    """Neighbour pairs (along rows and across them) with reflectivity contrast |a - b| / (a + b) of
    at least INTENSITY_EDGE_MIN, neither of them a depth edge (same surface).

    Args: intensity: [N] >= 0 return strengths (any unit); is_depth: [N] bool depth edges.
    """
    intensity = np.maximum(np.asarray(intensity, np.float64), 0.0)
    firsts, seconds, contrasts = [], [], []
    for other in (nb.right, nb.up):
        i = np.flatnonzero(other >= 0)
        j = other[i]
        total = intensity[i] + intensity[j]
        contrast = np.abs(intensity[i] - intensity[j]) / np.where(total > 0, total, 1.0)
        keep = (contrast >= INTENSITY_EDGE_MIN) & ~is_depth[i] & ~is_depth[j]
        firsts.append(i[keep])
        seconds.append(j[keep])
        contrasts.append(contrast[keep])
    return IntensityEdges(np.concatenate(firsts), np.concatenate(seconds), np.concatenate(contrasts))


def _sphere_tangents(azimuth: np.ndarray, elevation: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit tangents of the viewing sphere towards growing azimuth and elevation, [N, 3] each."""
    ca, sa, ce, se = np.cos(azimuth), np.sin(azimuth), np.cos(elevation), np.sin(elevation)
    along_azimuth = np.stack([-sa, ca, np.zeros_like(sa)], axis=-1)
    along_elevation = np.stack([-se * ca, -se * sa, ce], axis=-1)
    return along_azimuth, along_elevation


def lidar_edges(points: np.ndarray, use_intensity: bool = True, min_range: float = 0.5,
                rings: np.ndarray | None = None) -> LidarEdges:
    """Depth and intensity edge points of one cloud (module docstring).

    Args:
      points: [N, 3] or [N, 4] (x, y, z, intensity) LiDAR frame; non-finite rows and returns
        closer than min_range metres (the sensor's own housing) are ignored. A spin axis away from z
        is found and undone for the scan's structure (``levelling_rotation``); the edges are returned
        in the points' own frame.
      use_intensity: also keep intensity edges (needs the fourth column; skipped when it is
        constant, e.g. a cloud without intensity).
      rings: optional [N] ints, the laser of each point (a PCD's ``ring`` field): the scan rows where
        the beams are no sharp elevation cones (``scan_frame``).
    Returns: LidarEdges (M may be 0).
    """
    points = np.asarray(points, np.float64)
    if points.ndim != 2 or points.shape[1] not in (3, 4):
        raise ValueError(f"points must be [N, 3] or [N, 4], got shape {points.shape}")
    if rings is not None and np.shape(rings) != (len(points),):
        raise ValueError(f"rings must be [{len(points)}] (one per point), got shape {np.shape(rings)}")
    keep = np.all(np.isfinite(points), axis=1) & (np.linalg.norm(points[:, :3], axis=1) > min_range)
    points = points[keep]
    if len(points) < 3:
        return LidarEdges(np.zeros((0, 3), np.float32), np.zeros(0, np.float32), np.zeros((0, 3), np.float32),
                          np.zeros((0, 3), np.float32), np.zeros(0, bool), float("nan"))
    level, rows = scan_frame(points, None if rings is None else np.asarray(rings)[keep])
    levelled = np.concatenate([points[:, :3] @ level.T, points[:, 3:]], axis=1)
    nb = scan_neighbours(levelled, rows)
    depth = depth_edge_strength(nb)
    is_depth = depth.strength >= DEPTH_EDGE_MIN
    along_azimuth, along_elevation = _sphere_tangents(nb.azimuth, nb.elevation)
    rays = levelled[:, :3] / nb.range[:, None]
    # A depth edge point is the last return on the near surface: its contour lies somewhere between
    # it and the far-side neighbour (a beam spacing away, for horizontal contours). The point is moved
    # half way there, at its own range, and the chord across the gap is kept as its span.
    gap = (depth.offset_azimuth * np.cos(nb.elevation))[:, None] * along_azimuth \
        + depth.offset_elevation[:, None] * along_elevation
    moved = rays + 0.5 * gap
    moved = moved / np.linalg.norm(moved, axis=1, keepdims=True) * nb.range[:, None]
    # d/d(azimuth) moves cos(elevation) as far over the sphere as d/d(elevation).
    normals = (depth.slope_azimuth / np.cos(nb.elevation))[:, None] * along_azimuth \
        + depth.slope_elevation[:, None] * along_elevation
    selected = is_depth & (np.linalg.norm(normals, axis=1) > 0)
    parts = [(moved[selected], depth.strength[selected], normals[selected], (gap * nb.range[:, None])[selected],
              np.ones(selected.sum(), bool))]
    if use_intensity and points.shape[1] == 4 and np.ptp(points[:, 3]) > 0:
        pairs = intensity_edge_pairs(nb, points[:, 3], is_depth)
        a, b = levelled[pairs.first, :3], levelled[pairs.second, :3]
        middle = 0.5 * (a + b)
        across = rays[pairs.second] - rays[pairs.first]
        direction = middle / np.linalg.norm(middle, axis=1, keepdims=True)
        across = across - np.sum(across * direction, axis=1, keepdims=True) * direction
        parts.append((middle, pairs.contrast, across, b - a, np.zeros(len(middle), bool)))
    points, weights, normals, spans, kinds = (np.concatenate(column) for column in zip(*parts))
    normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    # Back to the points' own frame (row vectors: p = p_level @ level).
    points, normals, spans = points @ level, normals @ level, spans @ level
    return LidarEdges(points=points.astype(np.float32), weights=weights.astype(np.float32),
                      normals=normals.astype(np.float32), spans=spans.astype(np.float32), is_depth=kinds,
                      angular_step=float(np.median(nb.azimuth_step)))
