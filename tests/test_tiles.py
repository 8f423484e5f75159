"""Tiled (unbounded) grids equal a fixed grid over the same area, cell for cell."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, ReadingError, StateFormatError
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import TiledGrid
from respgrid.store.state import read_state, write_state

METHODS = ["bayes", "dempster-shafer", "winner-take-all"]
SONAR = SonarModel(max_range=5.0)


def _readings(seed: int, count: int = 1500) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-3.0, 3.0, count)
    y = rng.uniform(-3.0, 3.0, count)
    theta = rng.uniform(-4.0, 4.0, count)
    r = rng.uniform(0.0, 6.0, count)  # some below min_range (skipped), some no-echo
    r[::9] = np.inf
    x[5] = np.nan  # an invalid pose, skipped by both
    return x, y, theta, r


def _assert_same(fixed: ResponseGrid, tiled: TiledGrid, spec: GridSpec) -> None:
    as_grid = tiled.to_grid(spec)
    for name, arr in fixed.layers().items():
        np.testing.assert_array_equal(as_grid.layers()[name], arr, err_msg=name)
    np.testing.assert_array_equal(tiled.occupancy(spec), fixed.occupancy())
    np.testing.assert_array_equal(tiled.coverage(spec), fixed.coverage())
    np.testing.assert_array_equal(as_grid.coverage_bits(), fixed.coverage_bits())
    np.testing.assert_array_equal(as_grid.hits(), fixed.hits())
    assert (tiled.used, tiled.skipped) == (fixed.used, fixed.skipped)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("tile_cells", [3, 17, 64])
def test_tiled_equals_fixed_grid_over_the_explored_extent(method: str, tile_cells: int) -> None:
    x, y, theta, r = _readings(1, 150 if tile_cells == 3 else 1500)
    tiled = TiledGrid(
        0.05,
        SONAR,
        method=method,
        directions=8,
        tile_cells=tile_cells,
        origin=(0.3, -0.1),
        hits=True,
    )
    for part in np.array_split(np.arange(x.size), 3):
        tiled.update_many(x[part], y[part], theta[part], r[part])
    spec = tiled.extent()
    fixed = ResponseGrid(spec, SONAR, method=method, directions=8, hits=True)
    fixed.update_many(x, y, theta, r)
    _assert_same(fixed, tiled, spec)


@pytest.mark.parametrize("method", METHODS)
def test_tiled_equals_fixed_grid_on_a_crop_and_with_per_reading_models(method: str) -> None:
    x, y, theta, r = _readings(2, 800)
    wide = SonarModel(max_range=4.0, beam_width=0.6)
    models = [SONAR if i % 3 else wide for i in range(x.size)]
    tiled = TiledGrid(0.04, SONAR, method=method, directions=4, tile_cells=50, hits=True)
    tiled.update_many(x, y, theta, r, sonar=models)
    spec = GridSpec.from_bounds(-2.0, -1.0, 1.0, 2.0, resolution=0.04)
    fixed = ResponseGrid(spec, SONAR, method=method, directions=4, hits=True)
    fixed.update_many(x, y, theta, r, sonar=models)
    _assert_same(fixed, tiled, spec)


@given(
    st.lists(
        st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-7, 7), st.floats(0.1, 5.5)),
        min_size=1,
        max_size=30,
    ),
    st.integers(1, 40),
)
def test_tiled_equals_fixed_property(readings: list[tuple[float, ...]], tile_cells: int) -> None:
    x, y, theta, r = (np.array(v) for v in zip(*readings, strict=True))
    tiled = TiledGrid(0.1, SONAR, method="dempster-shafer", directions=8, tile_cells=tile_cells)
    tiled.update_many(x, y, theta, r)
    spec = GridSpec.from_bounds(-8.0, -8.0, 8.0, 8.0, resolution=0.1)  # holds every cone
    fixed = ResponseGrid(spec, SONAR, method="dempster-shafer", directions=8)
    fixed.update_many(x, y, theta, r)
    np.testing.assert_array_equal(tiled.occupancy(spec), fixed.occupancy())
    assert fixed.clipped == 0


def test_memory_follows_the_explored_area_not_the_bounding_box() -> None:
    tiled = TiledGrid(0.05, SONAR, directions=8, tile_cells=40)  # 2 m tiles
    # Two small explored patches 1 km apart: a bounding box would hold 400 million cells.
    for cx in (0.0, 1000.0):
        tiled.update_many(
            np.full(50, cx), np.full(50, cx), np.linspace(0, 6.2, 50), np.full(50, 1.0)
        )
    assert len(tiled.tiles) <= 8
    assert tiled.nbytes == len(tiled.tiles) * 40 * 40 * (4 * 9 + 1)
    assert tiled.extent().shape[0] > 19_000


def test_update_grows_the_map_and_checks_the_reading() -> None:
    tiled = TiledGrid(0.05, SONAR, tile_cells=16)
    tiled.update(0.0, 0.0, 0.0, 2.0, t=3.0)
    assert sorted(tiled.tiles) == [(-1, 0), (-1, 1), (-1, 2), (0, 0), (0, 1), (0, 2)]
    assert tiled.time == 3.0
    with pytest.raises(ReadingError, match=r"pose must be finite"):
        tiled.update(float("nan"), 0.0, 0.0, 1.0)
    with pytest.raises(ReadingError, match=r"invalid range -1.0 m: must be >= min_range"):
        tiled.update(0.0, 0.0, 0.0, -1.0)
    with pytest.raises(ReadingError, match=r"reading time must be finite"):
        tiled.update(0.0, 0.0, 0.0, 1.0, t=float("inf"))


def test_invalid_arguments_are_refused() -> None:
    with pytest.raises(ConfigError, match=r"tile_cells must be in 1..4096 \(got 0\)"):
        TiledGrid(0.05, tile_cells=0)
    with pytest.raises(ConfigError, match=r"tile_cells must be an integer in 1..4096"):
        TiledGrid(0.05, tile_cells=2.5)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"resolution must be a finite length > 0 m"):
        TiledGrid(0.0)
    with pytest.raises(ConfigError, match=r"unknown method 'nope'"):
        TiledGrid(0.05, method="nope")
    tiled = TiledGrid(0.05, SONAR, tile_cells=16)
    with pytest.raises(ConfigError, match=r"the tiled grid is empty"):
        tiled.extent()
    with pytest.raises(ConfigError, match=r"update_many: y has shape \(2,\), x has \(1,\)"):
        tiled.update_many([0.0], [0.0, 1.0], [0.0], [1.0])
    with pytest.raises(ConfigError, match=r"update_many: t has shape \(2,\), x has \(1,\)"):
        tiled.update_many([0.0], [0.0], [0.0], [1.0], t=[0.0, 1.0])
    with pytest.raises(ConfigError, match=r"got 2 sonar models for 1 readings"):
        tiled.update_many([0.0], [0.0], [0.0], [1.0], sonar=[SONAR, SONAR])
    with pytest.raises(ConfigError, match=r"sonar\[0\] is not a SonarModel \(str\)"):
        tiled.update_many([0.0], [0.0], [0.0], [1.0], sonar=["x"])  # type: ignore[list-item]
    tiled.update(0.0, 0.0, 0.0, 1.0)
    with pytest.raises(ConfigError, match=r"spec resolution 0.1 m differs"):
        tiled.occupancy(GridSpec(resolution=0.1, shape=(2, 2)))
    with pytest.raises(ConfigError, match=r"is not on the lattice"):
        tiled.occupancy(GridSpec(resolution=0.05, shape=(2, 2), origin=(0.01, 0.0)))
    no_cov = TiledGrid(0.05, SONAR, tile_cells=16, coverage=False)
    no_cov.update(0.0, 0.0, 0.0, 1.0)
    with pytest.raises(ConfigError, match=r"coverage=False"):
        no_cov.coverage()
    with pytest.raises(ConfigError, match=r"tile \(0, 0\): spec"):
        tiled._adopt((0, 0), ResponseGrid(GridSpec(resolution=0.05, shape=(2, 2)), SONAR))


@pytest.mark.parametrize("method", METHODS)
def test_save_load_round_trip(method: str, tmp_path) -> None:  # type: ignore[no-untyped-def]
    x, y, theta, r = _readings(3, 300)
    tiled = TiledGrid(0.05, SONAR, method=method, directions=6, tile_cells=30, hits=True)
    tiled.update_many(x, y, theta, r, t=np.arange(x.size, dtype=float))
    path = tiled.save(tmp_path / "tiled.npz")
    back = TiledGrid.load(path)
    assert back.compatible_with(tiled)
    assert sorted(back.tiles) == sorted(tiled.tiles)
    assert (back.used, back.skipped, back.time) == (tiled.used, tiled.skipped, tiled.time)
    assert back.extent() == tiled.extent()
    np.testing.assert_array_equal(back.occupancy(), tiled.occupancy())
    with pytest.raises(OSError, match=r"exists"):
        tiled.save(path)


def test_load_refuses_foreign_and_inconsistent_states(tmp_path) -> None:  # type: ignore[no-untyped-def]
    fixed = ResponseGrid(GridSpec(resolution=0.1, shape=(3, 3)), SONAR)
    fixed.save(tmp_path / "fixed.npz")
    with pytest.raises(StateFormatError, match=r"not a tiled state \(kind None"):
        TiledGrid.load(tmp_path / "fixed.npz")
    tiled = TiledGrid(0.05, SONAR, tile_cells=8)
    tiled.update(0.0, 0.0, 0.0, 0.3)
    tiled.save(tmp_path / "t.npz")
    meta, arrays = read_state(tmp_path / "t.npz")
    for key in ("format", "version", "checksum"):
        meta.pop(key)
    first = "tile_0_0/log_odds"
    write_state(tmp_path / "missing.npz", meta, {k: v for k, v in arrays.items() if k != first})
    with pytest.raises(StateFormatError, match=r"tile_0_0/.* should be \(.*\) .*, got missing"):
        TiledGrid.load(tmp_path / "missing.npz")
    write_state(tmp_path / "extra.npz", meta, {**arrays, "stray": np.zeros(1)})
    with pytest.raises(StateFormatError, match=r"unexpected arrays \['stray'\]"):
        TiledGrid.load(tmp_path / "extra.npz")
    write_state(tmp_path / "nometa.npz", {**meta, "tiles": None}, arrays)
    with pytest.raises(StateFormatError, match=r"incomplete or invalid metadata"):
        TiledGrid.load(tmp_path / "nometa.npz")
    write_state(tmp_path / "badcfg.npz", {**meta, "tile_cells": 0}, arrays)
    with pytest.raises(StateFormatError, match=r"invalid metadata: tile_cells"):
        TiledGrid.load(tmp_path / "badcfg.npz")
    write_state(tmp_path / "badext.npz", {**meta, "extent": [1, 2]}, arrays)
    with pytest.raises(StateFormatError, match=r"extent must hold 4 integers"):
        TiledGrid.load(tmp_path / "badext.npz")


@pytest.mark.parametrize("method", METHODS)
def test_tiled_equals_fixed_with_forgetting(method: str) -> None:
    x, y, theta, r = _readings(4, 600)
    t = np.linspace(0.0, 60.0, x.size)
    tiled = TiledGrid(0.05, SONAR, method=method, directions=8, tile_cells=40, half_life=20.0)
    tiled.update_many(x, y, theta, r, t=t)
    spec = tiled.extent()
    fixed = ResponseGrid(spec, SONAR, method=method, directions=8, half_life=20.0)
    fixed.update_many(x, y, theta, r, t=t)
    # Tiles the late readings never reached still forget to the map's time.
    np.testing.assert_array_equal(tiled.occupancy(), fixed.occupancy())
    as_grid = tiled.to_grid()
    for name, arr in fixed.layers().items():
        np.testing.assert_array_equal(as_grid.layers()[name], arr, err_msg=name)
    assert tiled.half_life == 20.0


def test_a_map_that_would_not_fit_in_memory_is_refused_before_allocating() -> None:
    tiled = TiledGrid(1e-5, SONAR, tile_cells=256)  # 10 micrometre cells: a cone is 1e11 cells
    with pytest.raises(ConfigError, match=r"would grow by \d+ tiles .* needs .* GB, more than"):
        tiled.update(0.0, 0.0, 0.0, 2.0)
    assert len(tiled.tiles) == 0
    assert tiled.used == 0
