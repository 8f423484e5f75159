"""The forward model's pieces on hand-made scenes (issue 14, "Done when").

Each scene is a few dozen readings written by hand; each test states what the inverse model
(the response grid, Bayes) does with them and what the forward map must do instead.
"""

from __future__ import annotations

import math

import numpy as np

from respgrid import ForwardOptions, GridSpec, ResponseGrid, SonarModel, forward_map

SONAR = SonarModel(beam_width=math.radians(20.0), max_range=6.0, min_range=0.1)
SPEC = GridSpec.from_bounds(0.0, 0.0, 5.0, 4.0, resolution=0.05)


def _cells(xs: np.ndarray, ys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return SPEC.to_cell(np.asarray(xs, dtype=float), np.asarray(ys, dtype=float))


def _bayes(x: list[float], y: list[float], th: list[float], r: list[float]) -> np.ndarray:
    grid = ResponseGrid(SPEC, SONAR, "bayes", 1)
    grid.update_many(x, y, th, r)
    return grid.occupancy()


def test_a_wall_seen_obliquely_is_kept() -> None:
    # A smooth wall along y = 2.0. From y = 1 the sensor looks straight at it (echo at 1 m),
    # then sweeps it at 60 degrees of incidence: the beam slides off, no echo comes back.
    x, y, th, r = [], [], [], []
    for xi in np.arange(0.5, 4.51, 0.1):
        x.append(xi), y.append(1.0), th.append(math.pi / 2), r.append(0.995)
    for xi in np.arange(0.3, 2.01, 0.05):
        for angle in (math.radians(30.0), math.radians(150.0)):
            x.append(xi + (2.2 if angle > 1.6 else 0.0)), y.append(1.0), th.append(angle)
            r.append(math.inf)
    rows, cols = _cells(np.arange(1.5, 3.51, 0.05), np.full(41, 2.01))
    wall = (rows, cols)
    fmap = forward_map(SPEC, SONAR, x, y, th, r)
    # The inverse model lets the oblique passes clear most of the wall ...
    assert np.mean(_bayes(x, y, th, r)[wall] > 0.5) < 0.5
    # ... the forward model explains them by the wall's orientation and keeps it.
    near = np.maximum.reduce([fmap.occupancy()[rows + d, cols] for d in (-1, 0, 1)])
    assert np.mean(near > 0.5) > 0.9


def test_a_ghost_behind_a_wall_is_removed() -> None:
    # A wall along x = 3. Readings at normal incidence find it; readings at 40 degrees of
    # incidence come back late (a reflection path): their echoes all put a ghost at
    # (3.6, 2.6), behind the wall.
    x, y, th, r = [], [], [], []
    for yi in np.arange(0.4, 3.61, 0.1):
        x.append(1.0), y.append(yi), th.append(0.0), r.append(1.995)
    gx, gy = SPEC.to_world(*SPEC.to_cell(3.6, 2.6))
    for yi in np.arange(0.6, 1.41, 0.1):
        x.append(1.0), y.append(yi), th.append(math.atan2(gy - yi, gx - 1.0))
        r.append(math.hypot(gx - 1.0, gy - yi))
    rows, cols = SPEC.to_cell(gx, gy)
    assert _bayes(x, y, th, r)[rows, cols] > 0.5  # the inverse model's ghost
    fmap = forward_map(SPEC, SONAR, x, y, th, r)
    # Hidden behind the wall, the ghost's cell is not observed at all: 0.5, not occupied.
    assert fmap.occupancy()[rows, cols] <= 0.5
    wall_rows, wall_cols = _cells(np.full(20, 3.01), np.arange(0.6, 3.5, 0.15))
    near = np.maximum(
        fmap.occupancy()[wall_rows, wall_cols], fmap.occupancy()[wall_rows, wall_cols - 1]
    )
    assert np.mean(near > 0.5) > 0.9


def test_a_no_echo_reading_through_an_open_door_clears_it() -> None:
    # A wall along y = 2 with a door from x = 2.0 to 2.8. Readings at the wall beside the
    # door put the door cells on the arcs of their echoes; readings straight through the door
    # come back with no echo.
    x, y, th, r = [], [], [], []
    for xi in np.concatenate([np.arange(0.6, 1.81, 0.1), np.arange(3.0, 4.41, 0.1)]):
        x.append(xi), y.append(0.8), th.append(math.pi / 2), r.append(1.195)
    for xi in np.arange(2.25, 2.56, 0.05):
        x.append(xi), y.append(0.8), th.append(math.pi / 2), r.append(math.inf)
    door_rows, door_cols = _cells(np.arange(2.2, 2.61, 0.05), np.full(9, 2.01))
    fmap = forward_map(SPEC, SONAR, x, y, th, r, options=ForwardOptions())
    assert np.all(fmap.occupancy()[door_rows, door_cols] < 0.5)
    wall_rows, wall_cols = _cells(np.arange(0.8, 1.61, 0.1), np.full(9, 2.01))
    near = np.maximum(
        fmap.occupancy()[wall_rows, wall_cols], fmap.occupancy()[wall_rows - 1, wall_cols]
    )
    assert np.all(near > 0.5)


def test_a_wall_seen_off_axis_is_placed_at_the_foot_of_its_normal() -> None:
    # A smooth wall along y = 2.5, 2 m from the sensor, the beam axis 30 degrees off its
    # normal: the echo comes from the foot of the normal, outside the 10 degree half-beam, so
    # the arc of the range inside the nominal cone lies 3 to 9 cells in front of the wall.
    x = list(np.arange(0.3, 3.51, 0.05))
    y = [0.5] * len(x)
    th = [math.radians(60.0)] * len(x)
    r = [1.995] * len(x)
    rows, cols = _cells(np.arange(0.5, 3.51, 0.05), np.full(61, 2.475))
    front_rows, front_cols = _cells(np.arange(1.5, 4.01, 0.05), np.full(51, 2.225))
    options = ForwardOptions(initial_critical_angle=math.radians(35.0), fit_answer=False)
    fmap = forward_map(SPEC, SONAR, x, y, th, r, options=options)
    # The visibility model (a facing surface within the visibility angle answers, inside the
    # beam's nominal cone or not) puts the wall where it is: the EM's posterior (above 0.5 on
    # it, not surely above 0.6: the continuity prior at its default 2.0 wants a wall one cell
    # thick, and this wall's echoes spread over two rows) ...
    near = np.maximum.reduce([fmap.posterior()[rows + d, cols] for d in (-1, 0, 1)])
    assert np.mean(near > 0.5) > 0.9
    assert np.mean(fmap.posterior()[front_rows, front_cols] > 0.5) < 0.2
    # ... and the map re-ranked with the winner-take-all grid, which put the wall on the arcs
    # in front: the re-ranking gives some of the wall's high values to other cells, but the
    # wall stays above 0.5 and the arcs below.
    near = np.maximum.reduce([fmap.occupancy()[rows + d, cols] for d in (-1, 0, 1)])
    assert np.mean(near > 0.5) > 0.9
    assert np.mean(fmap.occupancy()[front_rows, front_cols] > 0.5) < 0.2
    # ... the narrow-cone model, where the answer must come from the nominal cone, misses it.
    narrow = forward_map(
        SPEC, SONAR, x, y, th, r, options=ForwardOptions(visibility=False, fit_answer=False)
    )
    near = np.maximum.reduce([narrow.occupancy()[rows + d, cols] for d in (-1, 0, 1)])
    assert np.mean(near > 0.6) < 0.2


def test_a_wall_passed_by_many_readings_of_few_sweeps_is_kept() -> None:
    # A wall along y = 2, seen head-on (echo at 1 m) by single readings 25 cm apart, and
    # passed at 22-68 degrees of incidence by sweeps from its two sides: 71 sweeps a side,
    # 7 readings each 7.5 degrees apart, no echo. A wall cell lies in the beams of two or
    # three readings of each sweep; they do not answer for one reason (the wall turns their
    # sound away), so counting each as independent evidence erodes the wall.
    x, y, th, r = [], [], [], []
    for xi in np.arange(1.5, 3.51, 0.25):
        x.append(xi), y.append(1.0), th.append(math.pi / 2), r.append(0.995)
    for xi in np.arange(0.2, 1.61, 0.02):
        for side in (0, 1):
            for a in np.radians(np.arange(22.5, 67.6, 7.5)):
                x.append(5.0 - xi if side else xi), y.append(1.0), r.append(math.inf)
                th.append(math.pi - a if side else a)
    rows, cols = _cells(np.arange(1.5, 3.51, 0.05), np.full(41, 2.01))

    def kept(options: ForwardOptions) -> float:
        # the EM's own posterior: the options below are the EM's
        occ = forward_map(SPEC, SONAR, x, y, th, r, options=options).posterior()
        near = np.maximum.reduce([occ[rows + d, cols] for d in (-1, 0, 1)])
        return float(np.mean(near > 0.5))

    # The continuity prior off on both sides, so that only the counting differs (at its
    # default 2.0 the prior alone keeps 0.78 of the wall counted independently).
    assert kept(ForwardOptions(redundancy="independent", continuity=0.0)) < 0.7
    # Each sweep's passes of a cell counted once (their mean) for the surfaces that turn
    # the sound away: the wall is kept.
    once = ForwardOptions(
        redundancy="mean", redundancy_scope="lo", redundancy_nominal=True, continuity=0.0
    )
    assert kept(once) > 0.95
