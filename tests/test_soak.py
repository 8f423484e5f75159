"""Numerical soak: ten million updates on one cell per method, and extreme inputs.

The soak keeps one cell under a mix of readings: echoes whose arc is the cell, echoes
beyond it (the cell in front), and no-echo readings. After every million it checks that
nothing became NaN or infinite, that probabilities stay in [0, 1] and that the
Dempster-Shafer masses sum to 1 within 1e-6.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.fusion.reference import ReferenceGrid
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import TiledGrid

METHODS = ["bayes", "dempster-shafer", "winner-take-all"]
UPDATES = 10_000_000
BATCH = 1_000_000
# Three rows keep the kernel on its serial path (a few cells per reading, no thread start-up).
SPEC = GridSpec(resolution=0.1, shape=(3, 6))
TARGET = (1, 3)  # centre (0.35, 0.15): 0.3 m from the sensor at (0.05, 0.15)


def _check_sane(grid: ResponseGrid) -> None:
    occupancy = grid.occupancy()
    assert np.isfinite(occupancy).all()
    for name, layer in grid.layers().items():
        assert np.isfinite(layer).all(), name
    if grid.method.value == "winner-take-all":
        assert (occupancy >= 0).all()  # a belief in 1/m (eq. 21), not a probability
        return
    assert ((occupancy >= 0) & (occupancy <= 1)).all()
    responses = grid.responses()
    assert np.isfinite(responses).all()
    assert ((responses >= 0) & (responses <= 1)).all()
    if grid.method.value == "dempster-shafer":
        from respgrid.fusion.dempster_shafer import masses

        layers = grid.layers()
        m_r, m_n, m_theta = masses(layers["w_response"], layers["w_no_response"])
        for m in (m_r, m_n, m_theta):
            assert ((m >= 0) & (m <= 1)).all()
        np.testing.assert_allclose(m_r + m_n + m_theta, 1.0, atol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("method", METHODS)
def test_ten_million_updates_on_one_cell(method: str) -> None:
    grid = ResponseGrid(SPEC, SonarModel(max_range=5.0), method=method, directions=8)
    rng = np.random.default_rng(7)
    x = np.full(BATCH, 0.05)
    y = np.full(BATCH, 0.15)
    theta = np.zeros(BATCH)
    for _ in range(UPDATES // BATCH):
        kind = rng.integers(0, 3, BATCH)
        r = np.choose(kind, [0.3, 0.45, np.inf])  # arc on the cell, cell in front, no echo
        grid.update_many(x, y, theta, r)
        _check_sane(grid)
    assert grid.used == UPDATES
    if method == "winner-take-all":
        assert grid.layers()["ev_response"][0][TARGET] > 0
    else:
        assert 0.0 <= grid.occupancy()[TARGET] <= 1.0


@pytest.mark.parametrize("method", METHODS)
def test_only_echoes_or_only_misses_saturate_cleanly(method: str) -> None:
    for r, high in ((0.3, True), (np.inf, False)):
        grid = ResponseGrid(SPEC, SonarModel(max_range=5.0), method=method, directions=1)
        k = 200_000
        grid.update_many(np.full(k, 0.05), np.full(k, 0.15), np.zeros(k), np.full(k, r))
        _check_sane(grid)
        occ = grid.occupancy()[TARGET]
        if method != "winner-take-all":
            assert occ == pytest.approx(1.0 if high else 0.0, abs=1e-6)


@pytest.mark.parametrize("method", METHODS)
def test_range_at_the_blanking_distance_is_used_and_below_it_skipped(method: str) -> None:
    sonar = SonarModel(max_range=5.0, min_range=0.3)
    grid = ResponseGrid(SPEC, sonar, method=method, directions=8)
    summary = grid.update_many([0.05, 0.05], [0.15, 0.15], [0.0, 0.0], [0.3, 0.3 - 1e-12])
    assert (summary.used, summary.skipped) == (1, 1)
    ref = ReferenceGrid(SPEC, sonar, method, 8)
    classes = {(r, c): ref.classify(0.05, 0.15, 0.0, 0.3, r, c) for r in range(3) for c in range(6)}
    assert classes[TARGET] == "arc"
    # Nothing nearer than min_range is updated: only the arc cell (and none in front).
    assert {k for k, v in classes.items() if v is not None} == {TARGET}
    touched = grid.coverage() > 0
    assert {tuple(int(v) for v in rc) for rc in np.argwhere(touched)} == {TARGET}
    _check_sane(grid)


@pytest.mark.parametrize("method", METHODS)
def test_range_at_max_range_is_no_echo(method: str) -> None:
    sonar = SonarModel(max_range=0.4)
    at_max = ResponseGrid(SPEC, sonar, method=method, directions=8)
    at_max.update(0.05, 0.15, 0.0, 0.4)
    no_echo = ResponseGrid(SPEC, sonar, method=method, directions=8)
    no_echo.update(0.05, 0.15, 0.0, math.inf)
    for name, layer in at_max.layers().items():
        np.testing.assert_array_equal(layer, no_echo.layers()[name])
    ignore = ResponseGrid(SPEC, SonarModel(max_range=0.4, no_echo="ignore"), method=method)
    assert ignore.update_many([0.05], [0.15], [0.0], [0.4]).skipped == 1
    just_below = ResponseGrid(SPEC, sonar, method=method, directions=8)
    just_below.update(0.05, 0.15, 0.0, 0.35)
    assert just_below.coverage()[TARGET] > 0  # an echo: the target's arc


@pytest.mark.parametrize(
    "theta",
    [0.0, math.pi / 4, math.pi / 2, math.pi, 3 * math.pi / 4 + 1e-12, -1e-15, 2 * math.pi],
)
def test_grazing_angles_select_exactly_the_oracle_cells(theta: float) -> None:
    # Cell centres on the beam's edges and axis: the kernel and the oracle agree on every cell.
    spec = GridSpec(resolution=0.1, shape=(21, 21), origin=(-1.05, -1.05))
    sonar = SonarModel(max_range=5.0, beam_width=math.radians(90.0) - 1e-12)
    grid = ResponseGrid(spec, sonar, method="winner-take-all", directions=4)
    grid.update(0.0, 0.0, theta, 0.7)
    ref = ReferenceGrid(spec, sonar, "winner-take-all", 4)
    ref.update(0.0, 0.0, theta, 0.7)
    expected = {(r, c) for _, r, c in ref.touched}
    got = {tuple(int(v) for v in rc) for rc in np.argwhere(grid.coverage() > 0)}
    assert got == expected


@pytest.mark.parametrize("method", METHODS)
def test_one_millimetre_cells(method: str) -> None:
    spec = GridSpec.from_bounds(0.0, -0.2, 0.6, 0.2, resolution=0.001)
    grid = ResponseGrid(spec, SonarModel(max_range=5.0), method=method, directions=8)
    grid.update(0.0, 0.0, 0.0, 0.5)
    _check_sane(grid)
    x, y = spec.cell_centres()
    s = np.hypot(x, y)
    arc = (np.abs(s - 0.5) <= 0.0005) & (np.abs(np.arctan2(y, x)) < math.radians(9.0))
    # The arc is one cell thick (tol = half a cell) along the beam's 20 degrees at 0.5 m.
    assert 100 < arc.sum() < 1000
    measured = grid.coverage() > 0
    assert measured[arc].all()
    assert measured.sum() > 30_000  # the cells in front, a sector of about 0.04 m^2
    occupancy = grid.occupancy()
    assert occupancy[arc].min() > occupancy[spec.to_cell(0.25, 0.0)]


@pytest.mark.parametrize("method", METHODS)
def test_one_metre_cells_and_a_tiled_map_of_them(method: str) -> None:
    sonar = SonarModel(max_range=10.0)
    spec = GridSpec.from_bounds(-2.0, -5.0, 10.0, 5.0, resolution=1.0)
    grid = ResponseGrid(spec, sonar, method=method, directions=8)
    tiled = TiledGrid(1.0, sonar, method=method, directions=8, tile_cells=3)
    for g in (grid, tiled):
        g.update_many([0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [0.0, 0.05, 3.0], [6.0, 6.2, np.inf])
    _check_sane(grid)
    np.testing.assert_array_equal(tiled.occupancy(spec), grid.occupancy())
    assert grid.coverage()[spec.to_cell(6.5, 0.5)] > 0
