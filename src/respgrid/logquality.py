"""Map quality on a real log, where no ground truth exists: the map against its own echoes.

Three measures of a map's occupied cells (``(rows, cols)`` bool, usually occupancy above
the export threshold) on a corridor log, all in the map frame, metres:

``echo_support``
    Share of the occupied cells whose centre lies within ``radius`` (0.15 m) of a
    beam-axis echo point (the sensor position plus the range along the beam's axis). A map
    that invents surfaces where no reading echoed scores low. On its own it rewards a map
    of the echo points themselves (100 %), which is why completeness exists.
``path_occupied``
    Share of the driven path's cells (the cells the robot's position passed through, the
    polyline between logged positions) that are occupied. The robot drove there, so they
    are free; a map that fills the corridor with the arcs of oblique readings scores high.
``completeness``
    Share of 1 m stretches along the corridor's walls that *hold the wall*: occupied cells
    within ``tolerance`` (0.15 m) of the wall line along the whole stretch, no gap between
    them (or from the stretch's ends) longer than ``max_gap`` (0.1 m, two 5 cm cells). The
    walls are estimated from the echo points (:func:`corridor_walls`): the driven path is
    cut into straight legs (:func:`path_legs`); on each side of a leg the wall is the line
    fitted (least squares) to the echo points within 0.15 m of the densest offset from the
    leg. It spans the along-leg extent of those points, cut where more than 1 m passes
    without one (an opening), and each piece of at least 1 m and ten echo points is laid
    out in whole 1 m stretches from its start.
``touched``
    The looser reading of completeness: the share of those stretches that hold at least one
    occupied cell within ``tolerance`` of the wall.

Why the gap rule: the walls are fitted to the echo points, so a "map" of nothing but the
cells of the beam-axis echo points has one within 0.15 m of the wall in almost every
stretch (on the Udacity corridor it touches all 34, more than Bayes n = 8's 33) and 100 %
echo support, yet it draws each wall as dots where a side sonar happened to echo. Asking
for the wall along the stretch, not one cell of it, tells the two apart: the echo points
hold 7 of those 34 stretches, Bayes n = 8 26 (docs/real-logs.md).

:class:`LogEvidence` holds what the measures read from a log (path, echo points, walls);
:func:`corridor_measures` computes the three for one map.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.core.grid import GridSpec
from respgrid.errors import ConfigError

__all__ = [
    "CorridorMeasures",
    "LogEvidence",
    "Stretches",
    "Wall",
    "corridor_measures",
    "corridor_walls",
    "echo_points",
    "echo_support",
    "path_cells",
    "path_legs",
    "path_occupied",
    "wall_completeness",
]

SUPPORT_RADIUS = 0.15  # m, echo support
WALL_TOLERANCE = 0.15  # m, completeness: an occupied cell this close to the wall line
MAX_GAP = 0.1  # m, completeness: the longest stretch of wall without an occupied cell
STRETCH = 1.0  # m, the length of a wall stretch
LEG_TOLERANCE = 0.5  # m, how far the path may bend within one straight leg
MIN_LEG = 4.0  # m, shorter legs (turns) carry no walls
WALL_OFFSETS = (0.3, 3.0)  # m, where a corridor wall may lie beside a leg
MIN_WALL_POINTS = 10  # echo points that make a wall


def _xy(points: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ConfigError(
            f"{name} must be an (N, 2) array of (x, y) points (got shape {arr.shape})"
        )
    return arr


def echo_points(x: ArrayLike, y: ArrayLike, theta: ArrayLike, r: ArrayLike) -> NDArray[np.float64]:
    """Beam-axis echo points ``(K, 2)`` of readings (sensor poses in the map frame): the
    sensor position plus ``r`` along ``theta``, for the finite positive ranges.

    Examples
    --------
    >>> echo_points([0.0, 1.0], [0.0, 0.0], [0.0, np.pi / 2], [2.0, np.inf]).tolist()
    [[2.0, 0.0]]
    """
    xs, ys, ths, rs = (np.asarray(v, dtype=np.float64).ravel() for v in (x, y, theta, r))
    ok = np.isfinite(rs) & (rs > 0.0)
    return np.column_stack([xs[ok] + rs[ok] * np.cos(ths[ok]), ys[ok] + rs[ok] * np.sin(ths[ok])])


def _nearest_distance(
    points: NDArray[np.float64], targets: NDArray[np.float64], reach: float
) -> NDArray[np.float64]:
    """Distance from each point to its nearest target (``inf`` beyond ``reach``).

    Targets are hashed into square buckets of side ``reach``; each point looks at its 3 x 3
    buckets, so the cost is that of the pairs closer than about ``2 reach``.
    """
    out = np.full(points.shape[0], np.inf)
    if not points.size or not targets.size:
        return out
    key_t = np.floor(targets / reach).astype(np.int64)
    key_p = np.floor(points / reach).astype(np.int64)
    buckets: dict[tuple[int, int], list[int]] = {}
    for i, (kx, ky) in enumerate(key_t.tolist()):
        buckets.setdefault((kx, ky), []).append(i)
    lists = {k: np.array(v) for k, v in buckets.items()}
    for j, (kx, ky) in enumerate(key_p.tolist()):
        near = [
            lists[(kx + dx, ky + dy)]
            for dx in (-1, 0, 1)
            for dy in (-1, 0, 1)
            if (kx + dx, ky + dy) in lists
        ]
        if near:
            d = targets[np.concatenate(near)] - points[j]
            best = float(np.sqrt(np.min(np.einsum("ij,ij->i", d, d))))
            out[j] = best if best <= reach else np.inf
    return out


def _check_map(occupied: NDArray[np.bool_], spec: GridSpec) -> NDArray[np.bool_]:
    occ = np.asarray(occupied, dtype=bool)
    if occ.shape != spec.shape:
        raise ConfigError(f"occupied has shape {occ.shape}, the grid is {spec.shape}")
    return occ


def _occupied_centres(occupied: NDArray[np.bool_], spec: GridSpec) -> NDArray[np.float64]:
    rows, cols = np.nonzero(occupied)
    x, y = spec.to_world(rows, cols)
    return np.column_stack([x, y])


def echo_support(
    occupied: NDArray[np.bool_],
    spec: GridSpec,
    echoes: ArrayLike,
    radius: float = SUPPORT_RADIUS,
) -> float:
    """Share of occupied cells whose centre is within ``radius`` m of an echo point
    (NaN for a map with no occupied cell).

    Examples
    --------
    >>> spec = GridSpec(resolution=0.1, shape=(1, 4))
    >>> echo_support(np.array([[True, False, True, True]]), spec, [[0.05, 0.0]])
    0.3333333333333333
    """
    occ = _check_map(occupied, spec)
    centres = _occupied_centres(occ, spec)
    if not centres.shape[0]:
        return math.nan
    d = _nearest_distance(centres, _xy(echoes, "echoes"), radius)
    return float(np.mean(d <= radius))


def path_cells(spec: GridSpec, path: ArrayLike) -> NDArray[np.bool_]:
    """Cells the polyline through the path's positions ``(M, 2)`` passes through.

    Each segment is sampled every quarter cell (both ends included); samples outside the
    grid mark nothing.

    Examples
    --------
    >>> spec = GridSpec(resolution=1.0, shape=(2, 3))
    >>> path_cells(spec, [[0.5, 0.5], [2.5, 0.5]]).astype(int).tolist()
    [[1, 1, 1], [0, 0, 0]]
    """
    pts = _xy(path, "path")
    out = np.zeros(spec.shape, dtype=bool)
    if not pts.shape[0]:
        return out
    samples = [pts[:1]]
    for a, b in itertools.pairwise(pts):
        count = max(1, math.ceil(float(np.hypot(*(b - a))) / (0.25 * spec.resolution)))
        f = np.arange(1, count + 1)[:, None] / count
        samples.append(a + f * (b - a))
    xy = np.vstack(samples)
    rows, cols = spec.to_cell(xy[:, 0], xy[:, 1])
    inside = spec.contains(rows, cols)
    out[rows[inside], cols[inside]] = True
    return out


def path_occupied(occupied: NDArray[np.bool_], spec: GridSpec, path: ArrayLike) -> float:
    """Share of the path's cells (:func:`path_cells`) that are occupied (NaN without any).

    Examples
    --------
    >>> spec = GridSpec(resolution=1.0, shape=(1, 4))
    >>> path_occupied(np.array([[False, True, False, True]]), spec, [[0.5, 0.5], [2.5, 0.5]])
    0.3333333333333333
    """
    occ = _check_map(occupied, spec)
    cells = path_cells(spec, path)
    count = int(cells.sum())
    return float((occ & cells).sum() / count) if count else math.nan


@dataclass(frozen=True, slots=True, kw_only=True)
class Wall:
    """A straight wall estimated from echo points: from ``start`` to ``end`` (map frame, m),
    ``points`` the echo points it was fitted to."""

    start: tuple[float, float]
    end: tuple[float, float]
    points: int

    @property
    def length(self) -> float:
        """Length in metres."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def stretches(self) -> int:
        """Whole stretches of :data:`STRETCH` metres along it (at least one)."""
        return max(1, math.floor(self.length / STRETCH + 1e-9))


def _douglas_peucker(pts: NDArray[np.float64], tolerance: float) -> list[int]:
    """Indices of the vertices that keep the polyline within ``tolerance`` m of ``pts``."""
    keep = {0, pts.shape[0] - 1}
    stack = [(0, pts.shape[0] - 1)]
    while stack:
        i, j = stack.pop()
        if j <= i + 1:
            continue
        a, b = pts[i], pts[j]
        ab = b - a
        length = float(np.hypot(*ab))
        rel = pts[i + 1 : j] - a
        if length > 0.0:
            dist = np.abs(ab[0] * rel[:, 1] - ab[1] * rel[:, 0]) / length
        else:
            dist = np.hypot(rel[:, 0], rel[:, 1])
        k = int(np.argmax(dist))
        if dist[k] > tolerance:
            keep.add(i + 1 + k)
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return sorted(keep)


def path_legs(
    path: ArrayLike, *, tolerance: float = LEG_TOLERANCE, min_length: float = MIN_LEG
) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """The straight legs of a driven path: ``(start, end)`` points of the segments of its
    Douglas-Peucker simplification (``tolerance`` m) at least ``min_length`` m long.

    Examples
    --------
    >>> legs = path_legs([[0, 0], [2, 0.1], [5, 0], [5, -3], [5, -6]])
    >>> [(a.tolist(), b.tolist()) for a, b in legs]
    [([0.0, 0.0], [5.0, 0.0]), ([5.0, 0.0], [5.0, -6.0])]
    """
    pts = _xy(path, "path")
    if pts.shape[0] < 2:
        return []
    idx = _douglas_peucker(pts, tolerance)
    return [
        (pts[i], pts[j])
        for i, j in itertools.pairwise(idx)
        if float(np.hypot(*(pts[j] - pts[i]))) >= min_length
    ]


def _side_walls(
    start: NDArray[np.float64], end: NDArray[np.float64], side: int, echoes: NDArray[np.float64]
) -> list[Wall]:
    """The walls on one side (+1 left, -1 right) of a leg: one line, cut at openings."""
    u = (end - start) / float(np.hypot(*(end - start)))
    n = np.array([-u[1], u[0]]) * side
    rel = echoes - start
    along, across = rel @ u, rel @ n
    length = float(np.hypot(*(end - start)))
    lo, hi = WALL_OFFSETS
    near = (along >= 0.0) & (along <= length) & (across >= lo) & (across <= hi)
    if int(near.sum()) < MIN_WALL_POINTS:
        return []
    # the densest offset: the most echo points within the tolerance of it, nearest first
    offsets = np.arange(lo, hi + 1e-9, 0.025)
    counts = [int(np.sum(np.abs(across[near] - o) <= WALL_TOLERANCE)) for o in offsets]
    best = float(offsets[int(np.argmax(counts))])
    inlier = near & (np.abs(across - best) <= WALL_TOLERANCE)
    if int(inlier.sum()) < MIN_WALL_POINTS:
        return []
    order = np.argsort(along[inlier], kind="stable")
    a, c = along[inlier][order], across[inlier][order]
    slope, offset = np.polyfit(a, c, 1) if np.ptp(a) > 0 else (0.0, float(c.mean()))
    walls = []
    # an opening: more than a stretch of the line without an echo on it
    for part in np.split(np.arange(a.size), np.flatnonzero(np.diff(a) > STRETCH) + 1):
        a0, a1 = float(a[part[0]]), float(a[part[-1]])
        if part.size < MIN_WALL_POINTS or a1 - a0 < STRETCH:
            continue
        p0 = start + a0 * u + (offset + slope * a0) * n
        p1 = start + a1 * u + (offset + slope * a1) * n
        walls.append(
            Wall(
                start=(float(p0[0]), float(p0[1])),
                end=(float(p1[0]), float(p1[1])),
                points=int(part.size),
            )
        )
    return walls


def corridor_walls(path: ArrayLike, echoes: ArrayLike) -> tuple[Wall, ...]:
    """The walls on both sides of every straight leg of the path (see the module docstring).

    Examples
    --------
    >>> xs = np.arange(0.0, 6.0, 0.1)
    >>> left, right = np.column_stack([xs, xs * 0 + 1.0]), np.column_stack([xs, xs * 0 - 1.2])
    >>> echoes = np.vstack([left, right])
    >>> walls = corridor_walls([[0.0, 0.0], [6.0, 0.0]], echoes)
    >>> [(round(w.start[1], 2), round(w.length, 1), w.stretches) for w in walls]
    [(1.0, 5.9, 5), (-1.2, 5.9, 5)]
    """
    pts = _xy(path, "path")
    points = _xy(echoes, "echoes")
    walls = []
    for start, end in path_legs(pts):
        for side in (1, -1):
            walls += _side_walls(start, end, side, points)
    return tuple(walls)


@dataclass(frozen=True, slots=True, kw_only=True)
class Stretches:
    """How many of the walls' whole stretches a map holds (no gap over ``max_gap``) and
    touches (any occupied cell near the wall), out of ``total``."""

    held: int
    touched: int
    total: int


def wall_completeness(
    occupied: NDArray[np.bool_],
    spec: GridSpec,
    walls: tuple[Wall, ...],
    tolerance: float = WALL_TOLERANCE,
    max_gap: float = MAX_GAP,
) -> Stretches:
    """The walls' whole stretches (:attr:`Wall.stretches`, laid from each wall's start)
    that the map holds and touches (module docstring).

    Occupied cell centres within ``tolerance`` m of a wall line are projected onto it; a
    stretch is held when the gaps between consecutive projections, and from the stretch's
    ends to the nearest one, are all at most ``max_gap`` m.

    Examples
    --------
    >>> spec = GridSpec(resolution=0.1, shape=(10, 40), origin=(0.0, 0.0))
    >>> occupied = np.zeros(spec.shape, dtype=bool)
    >>> occupied[5, 0:10] = True  # y = 0.55: the whole first metre of the wall at y = 0.5
    >>> occupied[5, 13] = True  # one cell in the second
    >>> wall = Wall(start=(0.0, 0.5), end=(3.0, 0.5), points=30)
    >>> wall_completeness(occupied, spec, (wall,))
    Stretches(held=1, touched=2, total=3)
    """
    occ = _check_map(occupied, spec)
    centres = _occupied_centres(occ, spec)
    held = touched = total = 0
    for wall in walls:
        start = np.array(wall.start)
        u = (np.array(wall.end) - start) / max(wall.length, 1e-12)
        rel = centres - start
        along = rel @ u
        near = along[np.abs(rel @ np.array([-u[1], u[0]])) <= tolerance]
        for k in range(wall.stretches):
            lo, hi = k * STRETCH, (k + 1) * STRETCH
            inside = np.sort(near[(near >= lo) & (near < hi)])
            total += 1
            if inside.size:
                touched += 1
                gaps = np.diff(np.concatenate([[lo], inside, [hi]]))
                held += bool(gaps.max() <= max_gap + 1e-9)
    return Stretches(held=held, touched=touched, total=total)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class LogEvidence:
    """What the measures read from a log: the driven path ``(M, 2)``, the beam-axis echo
    points ``(K, 2)`` and the walls estimated from them."""

    path: NDArray[np.float64]
    echoes: NDArray[np.float64]
    walls: tuple[Wall, ...]

    @classmethod
    def from_readings(
        cls, path: ArrayLike, x: ArrayLike, y: ArrayLike, theta: ArrayLike, r: ArrayLike
    ) -> LogEvidence:
        """From the robot's positions and the map-frame readings (sensor poses, ranges)."""
        pts = _xy(path, "path")
        echoes = echo_points(x, y, theta, r)
        return cls(path=pts, echoes=echoes, walls=corridor_walls(pts, echoes))


@dataclass(frozen=True, slots=True, kw_only=True)
class CorridorMeasures:
    """The three measures of one map (module docstring); shares in [0, 1]."""

    occupied_cells: int
    echo_support: float
    path_occupied: float
    completeness: float
    touched: float
    stretches: Stretches


def corridor_measures(
    occupied: NDArray[np.bool_], spec: GridSpec, evidence: LogEvidence
) -> CorridorMeasures:
    """Echo support, path occupancy and completeness of one map's occupied cells."""
    stretches = wall_completeness(occupied, spec, evidence.walls)
    total = stretches.total
    return CorridorMeasures(
        occupied_cells=int(np.count_nonzero(occupied)),
        echo_support=echo_support(occupied, spec, evidence.echoes),
        path_occupied=path_occupied(occupied, spec, evidence.path),
        completeness=stretches.held / total if total else math.nan,
        touched=stretches.touched / total if total else math.nan,
        stretches=stretches,
    )
