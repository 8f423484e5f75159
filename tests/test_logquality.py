"""The real-log measures on hand-made maps and, where ../shared is present, the Udacity log."""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.errors import ConfigError
from respgrid.logquality import (
    LogEvidence,
    Stretches,
    Wall,
    corridor_measures,
    corridor_walls,
    echo_points,
    echo_support,
    path_cells,
    path_legs,
    path_occupied,
    wall_completeness,
)

SPEC = GridSpec(resolution=0.05, shape=(60, 140), origin=(-1.0, -1.5))  # x -1..6, y -1.5..1.5


def _cells(spec: GridSpec, xy: list[tuple[float, float]]) -> np.ndarray:
    out = np.zeros(spec.shape, dtype=bool)
    for x, y in xy:
        if spec.contains(*spec.to_cell(x, y)):
            out[spec.to_cell(x, y)] = True
    return out


def test_echo_points_are_on_the_beam_axis_of_finite_ranges() -> None:
    x, y = [0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 0.0, 0.0]
    pts = echo_points(x, y, [0.0, math.pi, 0.0, 0.0], [1.5, 0.5, np.inf, np.nan])
    assert pts == pytest.approx(np.array([[1.5, 0.0], [0.5, 1.0]]))


def test_echo_support_hand_computed() -> None:
    # occupied cell centres (0.025, 0.025), (0.225, 0.025), (1.025, 0.025); one echo at
    # (0.1, 0.0): 0.079 m from the first, 0.127 m from the second, 0.93 m from the third.
    occupied = _cells(SPEC, [(0.01, 0.01), (0.21, 0.01), (1.01, 0.01)])
    assert echo_support(occupied, SPEC, [[0.1, 0.0]]) == pytest.approx(2 / 3)
    assert echo_support(occupied, SPEC, [[0.1, 0.0]], radius=0.1) == pytest.approx(1 / 3)
    assert echo_support(occupied, SPEC, np.zeros((0, 2))) == 0.0
    assert math.isnan(echo_support(np.zeros(SPEC.shape, dtype=bool), SPEC, [[0.1, 0.0]]))
    with pytest.raises(ConfigError, match=r"occupied has shape \(2, 2\), the grid is \(60, 140\)"):
        echo_support(np.zeros((2, 2), dtype=bool), SPEC, [[0.0, 0.0]])
    with pytest.raises(ConfigError, match=r"echoes must be an \(N, 2\) array .*got shape \(3,\)"):
        echo_support(occupied, SPEC, [0.0, 1.0, 2.0])


def test_path_cells_and_the_share_occupied() -> None:
    spec = GridSpec(resolution=1.0, shape=(3, 3))
    cells = path_cells(spec, [[0.5, 0.5], [2.5, 2.5], [9.0, 9.0]])
    # the diagonal passes through the three diagonal cells and clips none at the corners
    # (samples every quarter cell land on the corners' cells too); outside marks nothing
    assert cells[0, 0]
    assert cells[1, 1]
    assert cells[2, 2]
    occupied = np.zeros((3, 3), dtype=bool)
    occupied[1, 1] = True
    assert path_occupied(occupied, spec, [[0.5, 0.5], [2.5, 0.5]]) == 0.0
    assert path_occupied(occupied, spec, [[0.5, 1.5], [2.5, 1.5]]) == pytest.approx(1 / 3)
    assert math.isnan(path_occupied(occupied, spec, np.zeros((0, 2))))


def test_path_legs_split_an_l_and_drop_the_turn() -> None:
    path = [[0, 0], [3, 0.2], [6, 0], [6.6, -0.6], [7, -1.5], [7, -6]]
    legs = path_legs(path)
    assert [(a.tolist(), b.tolist()) for a, b in legs] == [
        ([0.0, 0.0], [6.0, 0.0]),
        ([7.0, -1.5], [7.0, -6.0]),
    ]
    assert path_legs([[0, 0]]) == []


def _corridor_echoes(step: float = 0.05) -> np.ndarray:
    xs = np.arange(0.0, 5.0 + 1e-9, step)
    left = np.column_stack([xs, np.full_like(xs, 1.0)])
    right = np.column_stack([xs, np.full_like(xs, -1.2)])
    stray = np.array([[2.0, 0.6], [3.0, 2.5], [4.0, -0.5]])  # ticks and a ghost
    return np.vstack([left, right, stray])


def test_corridor_walls_fit_both_sides_of_a_leg() -> None:
    walls = corridor_walls([[0.0, 0.0], [5.0, 0.0]], _corridor_echoes())
    assert len(walls) == 2
    left, right = walls
    assert left.start == pytest.approx((0.0, 1.0), abs=1e-9)
    assert left.end == pytest.approx((5.0, 1.0), abs=1e-9)
    assert right.start[1] == pytest.approx(-1.2)
    assert (left.stretches, right.points) == (5, 101)
    # too few echoes on a side: no wall there
    few = np.array([[x, 1.0] for x in (0.5, 1.5, 2.5)])
    assert corridor_walls([[0.0, 0.0], [5.0, 0.0]], few) == ()
    with pytest.raises(ConfigError, match=r"path must be an \(N, 2\) array"):
        corridor_walls([0.0, 1.0], few)


def test_wall_completeness_hand_computed() -> None:
    wall = Wall(start=(0.0, 1.0), end=(3.0, 1.0), points=60)
    # metre 1: a cell every 0.1 m (gaps 0.1: held); metre 2: every 0.15 m (touched, not
    # held); metre 3: nothing near the wall, one cell 0.2 m off it.
    xy = [(0.025 + 0.1 * k, 1.01) for k in range(10)]
    xy += [(1.025 + 0.15 * k, 0.9) for k in range(7)]
    xy += [(2.5, 1.2)]
    got = wall_completeness(_cells(SPEC, xy), SPEC, (wall,))
    assert got == Stretches(held=1, touched=2, total=3)
    loose = wall_completeness(_cells(SPEC, xy), SPEC, (wall,), max_gap=0.15)
    assert loose == Stretches(held=2, touched=2, total=3)


def test_a_map_of_echo_points_alone_does_not_pass_completeness() -> None:
    # Echo points every 0.2 m along both walls: their cells touch every stretch (and have
    # full echo support) but hold none; a map that draws the walls holds them all.
    echoes = _corridor_echoes(step=0.2)
    zero = np.zeros(len(echoes))
    path = [[0.0, 0.0], [5.0, 0.0]]
    evidence = LogEvidence.from_readings(path, echoes[:, 0], echoes[:, 1], zero, zero + 1e-9)
    assert len(evidence.walls) == 2
    dots = _cells(SPEC, [tuple(p) for p in evidence.echoes])
    walls = np.zeros(SPEC.shape, dtype=bool)
    walls[SPEC.to_cell(0.0, 1.0)[0], 20:121] = True
    walls[SPEC.to_cell(0.0, -1.2)[0], 20:121] = True
    of_dots = corridor_measures(dots, SPEC, evidence)
    of_walls = corridor_measures(walls, SPEC, evidence)
    assert (of_dots.echo_support, of_dots.touched, of_dots.completeness) == (1.0, 1.0, 0.0)
    assert of_walls.completeness == 1.0
    assert of_walls.path_occupied == 0.0
    # the walls span the echoes beside the 5 m leg, 0 to 4.8 m: four whole metres a side
    assert of_walls.stretches.total == 8
