"""The state layer's free functions: parts of a grid in and out of state files."""

from __future__ import annotations

import doctest
import importlib
from pathlib import Path

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, StateFormatError
from respgrid.fusion import Method
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import TiledGrid
from respgrid.store.persistence import (
    GridParts,
    invalid_metadata,
    layer_layout,
    read_grid_state,
    write_grid_state,
)
from respgrid.store.state import read_state, write_state
from respgrid.store.tiled import read_tiled_state, write_tiled_state

SPEC = GridSpec.from_bounds(0.0, 0.0, 2.0, 1.5, resolution=0.1)
RNG = np.random.default_rng(3)
X, Y = RNG.uniform(0.2, 1.8, 200), RNG.uniform(0.2, 1.3, 200)
THETA, R = RNG.uniform(-3.0, 3.0, 200), RNG.uniform(0.2, 2.0, 200)


@pytest.mark.parametrize("name", ["respgrid.store.persistence", "respgrid.store.tiled"])
def test_module_examples_run(name: str) -> None:
    result = doctest.testmod(importlib.import_module(name), optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0


def test_layout_names_shapes_and_dtypes() -> None:
    every = frozenset({"coverage_bits", "hits", "t_last"})
    layout = layer_layout("dempster-shafer", 9, (3, 4), optional=every)
    assert list(layout) == ["w_response", "w_no_response", "coverage_bits", "hits", "t_last"]
    assert layout["coverage_bits"] == ((2, 3, 4), np.dtype(np.uint8))
    assert layout["hits"] == ((3, 4), np.dtype(np.uint32))
    assert layout["t_last"] == ((9, 3, 4), np.dtype(np.float64))


@pytest.mark.parametrize("method", [m.value for m in Method])
def test_parts_round_trip_through_a_state_file(method: str, tmp_path: Path) -> None:
    grid = ResponseGrid(SPEC, SonarModel(), method=method, directions=6, hits=True, half_life=5.0)
    grid.update_many(X, Y, THETA, R, t=np.linspace(0.0, 9.0, X.size))
    parts = grid.parts()
    assert parts.optional == {"coverage_bits", "hits", "t_last"}
    write_grid_state(tmp_path / "m.npz", parts, grid.occupancy())
    back = read_grid_state(tmp_path / "m.npz")
    assert (back.used, back.skipped, back.clipped, back.time) == (
        grid.used,
        grid.skipped,
        grid.clipped,
        grid.time,
    )
    again = ResponseGrid.from_parts(back)
    for name, layer in grid.state_arrays().items():
        assert np.array_equal(again.state_arrays()[name], layer), name
    assert np.array_equal(again.occupancy(), grid.occupancy())
    # The grid's save is the free function: the same bytes.
    grid.save(tmp_path / "saved.npz")
    assert (tmp_path / "saved.npz").read_bytes() == (tmp_path / "m.npz").read_bytes()


def test_parts_are_views_and_state_arrays_copies() -> None:
    grid = ResponseGrid(SPEC, SonarModel(), directions=4)
    grid.update_many(X, Y, THETA, R)
    assert (
        np.shares_memory(grid.parts().layers["log_odds"], grid.state_arrays()["log_odds"]) is False
    )
    grid.state_arrays()["log_odds"][...] = 7.0
    assert not np.any(grid.parts().layers["log_odds"] == 7.0)


def test_from_parts_refuses_layers_of_another_direction_count() -> None:
    layers = {"log_odds": np.zeros((4, *SPEC.shape), np.float32)}
    parts = GridParts(
        spec=SPEC, sonar=SonarModel(), method=Method.BAYES, directions=5, layers=layers
    )
    with pytest.raises(ConfigError, match=r"the layers hold 4 direction bins, not 5"):
        ResponseGrid.from_parts(parts)


def test_load_names_the_file_and_the_bad_array(tmp_path: Path) -> None:
    grid = ResponseGrid(SPEC, SonarModel(), directions=4, hits=True)
    grid.save(tmp_path / "m.npz")
    meta, arrays = read_state(tmp_path / "m.npz")
    for key in ("format", "version", "checksum"):
        meta.pop(key)
    write_state(tmp_path / "nohits.npz", meta, {k: v for k, v in arrays.items() if k != "hits"})
    with pytest.raises(
        StateFormatError,
        match=r"nohits.npz: array 'hits' should have shape \(15, 20\), got missing",
    ):
        ResponseGrid.load(tmp_path / "nohits.npz")
    write_state(tmp_path / "counts.npz", {**meta, "counts": {"used": 1}}, arrays)
    with pytest.raises(
        StateFormatError, match=r"counts.npz: incomplete or invalid metadata: 'skipped'"
    ):
        ResponseGrid.load(tmp_path / "counts.npz")
    write_state(tmp_path / "method.npz", {**meta, "method": "voting"}, arrays)
    with pytest.raises(
        StateFormatError,
        match=r"method.npz: (incomplete or )?invalid metadata: unknown method 'voting'",
    ):
        ResponseGrid.load(tmp_path / "method.npz")
    big = {k: np.zeros((2000, 15, 20), v.dtype) if v.ndim == 3 else v for k, v in arrays.items()}
    big["coverage_bits"] = np.zeros((250, 15, 20), np.uint8)
    write_state(tmp_path / "n.npz", {**meta, "directions": 2000}, big)
    with pytest.raises(
        StateFormatError, match=r"n.npz: invalid metadata: directions must be in 1..1024"
    ):
        ResponseGrid.load(tmp_path / "n.npz")


def test_invalid_metadata_turns_config_errors_into_state_errors() -> None:
    with (
        pytest.raises(StateFormatError, match=r"^f.npz: invalid metadata: bad$"),
        invalid_metadata("f.npz"),
    ):
        raise ConfigError("bad")


def test_tiled_parts_round_trip(tmp_path: Path) -> None:
    tiled = TiledGrid(
        0.1, SonarModel(), method="winner-take-all", directions=8, tile_cells=8, hits=True
    )
    tiled.update_many(X, Y, THETA, R, t=np.arange(X.size, dtype=float))
    write_tiled_state(tmp_path / "t.npz", tiled.parts())
    back = TiledGrid.from_parts(read_tiled_state(tmp_path / "t.npz"))
    assert sorted(back.tiles) == sorted(tiled.tiles)
    assert back.extent() == tiled.extent()
    assert (back.used, back.skipped, back.time) == (tiled.used, tiled.skipped, tiled.time)
    assert np.array_equal(back.occupancy(), tiled.occupancy())
    tiled.save(tmp_path / "saved.npz")
    assert (tmp_path / "saved.npz").read_bytes() == (tmp_path / "t.npz").read_bytes()


def test_tiled_state_refuses_an_empty_lattice(tmp_path: Path) -> None:
    tiled = TiledGrid(0.1, SonarModel(), directions=4, tile_cells=8)
    tiled.save(tmp_path / "t.npz")
    meta, arrays = read_state(tmp_path / "t.npz")
    for key in ("format", "version", "checksum"):
        meta.pop(key)
    write_state(tmp_path / "zero.npz", {**meta, "directions": 0}, arrays)
    with pytest.raises(
        StateFormatError,
        match=r"zero.npz: invalid metadata: tile_cells and directions must be >= 1 \(got 8, 0\)",
    ):
        TiledGrid.load(tmp_path / "zero.npz")
