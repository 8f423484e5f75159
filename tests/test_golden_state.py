"""State files written by respgrid 0.1 still load, bit for bit (tests/data/golden-0.1/).

Each golden file is checked two ways: its arrays against the SHA-256 recorded when 0.1
wrote them (``sha256.json``: the files are what 0.1 wrote), and the grid loaded by the
current code against the same grid rebuilt now from ``readings.csv`` through the public
API (the current code reads them as 0.1 meant them and still computes the same maps).
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray
from respgrid.checkpoint import load_checkpoint

from respgrid import GridSpec, ResponseGrid, SonarModel, TiledGrid
from respgrid.cli import main

GOLDEN = Path(__file__).parent / "data" / "golden-0.1"
# The settings of tests/data/golden-0.1/make.py, restated: a rebuild with other ones fails.
SPEC = GridSpec(resolution=0.1, shape=(15, 20), origin=(0.0, 0.0))
SONAR = SonarModel(beam_width=math.radians(25.0), max_range=1.6, min_range=0.1)
DIRECTIONS = 8
HALF_LIFE = 6.0
CHECKPOINT_DONE = 170
FIXED = {
    "bayes": ("bayes", True, True, None),
    "dempster-shafer": ("dempster-shafer", True, True, None),
    "winner-take-all": ("winner-take-all", True, True, None),
    "dempster-shafer-bare": ("dempster-shafer", False, False, None),
    "bayes-half-life": ("bayes", True, True, HALF_LIFE),
}
ALL = [*FIXED, "tiled-dempster-shafer", "checkpoint-winner-take-all"]


def _readings(count: int | None = None) -> tuple[NDArray[np.float64], ...]:
    data = np.loadtxt(GOLDEN / "readings.csv", delimiter=",", skiprows=1)
    t, x, y, theta, r = data[:count].T
    return x, y, theta, r, t


def _fixed(name: str, count: int | None = None) -> ResponseGrid:
    method, coverage, hits, half_life = FIXED[name]
    grid = ResponseGrid(
        SPEC, SONAR, method, DIRECTIONS, coverage=coverage, hits=hits, half_life=half_life
    )
    x, y, theta, r, t = _readings(count)
    grid.update_many(x, y, theta, r, t=t)
    return grid


def _digest(a: NDArray[Any]) -> str:
    a = np.ascontiguousarray(a)
    h = hashlib.sha256(f"{a.dtype.str}|{a.shape}|".encode())
    h.update(a.tobytes())
    return h.hexdigest()


def _assert_same(got: NDArray[Any], want: NDArray[Any], what: str) -> None:
    """Bitwise equal: dtype, shape and bytes (so -0.0, NaN payloads and ulps all count)."""
    assert got.dtype == want.dtype, f"{what}: dtype {got.dtype}, expected {want.dtype}"
    assert got.shape == want.shape, f"{what}: shape {got.shape}, expected {want.shape}"
    assert np.ascontiguousarray(got).tobytes() == np.ascontiguousarray(want).tobytes(), (
        f"{what}: {int(np.sum(got != want))} elements differ"
    )


def _raw(name: str) -> dict[str, NDArray[Any]]:
    with np.load(GOLDEN / f"{name}.npz") as archive:
        return {k: archive[k] for k in archive.files if k != "__meta__"}


def _assert_grid_equal(
    got: ResponseGrid, want: ResponseGrid, what: str, *, counts: bool = True
) -> None:
    assert (got.spec, got.sonar, got.method, got.directions) == (
        want.spec,
        want.sonar,
        want.method,
        want.directions,
    )
    assert (got.has_coverage, got.has_hits, got.half_life) == (
        want.has_coverage,
        want.has_hits,
        want.half_life,
    )
    if counts:
        assert (got.used, got.skipped, got.clipped, got.time) == (
            want.used,
            want.skipped,
            want.clipped,
            want.time,
        )
    got_state, want_state = got.state_arrays(), want.state_arrays()
    assert sorted(got_state) == sorted(want_state)
    for key, value in want_state.items():
        _assert_same(got_state[key], value, f"{what} {key}")
    _assert_same(got.occupancy(), want.occupancy(), f"{what} occupancy()")
    _assert_same(got.responses(), want.responses(), f"{what} responses()")
    if want.has_coverage:
        _assert_same(got.coverage(), want.coverage(), f"{what} coverage()")


@pytest.mark.parametrize("name", ALL)
def test_arrays_are_what_0_1_wrote(name: str) -> None:
    recorded = json.loads((GOLDEN / "sha256.json").read_text())
    assert recorded["respgrid_version"].startswith("0.1")
    with np.load(GOLDEN / f"{name}.npz") as archive:
        found = {k: _digest(archive[k]) for k in archive.files}
    assert found == recorded[name]


@pytest.mark.parametrize("name", list(FIXED))
def test_fixed_state_loads_as_the_rebuilt_grid(name: str) -> None:
    want = _fixed(name)
    # Not a blank map: most cells were measured, and some hold a response.
    assert want.used > 250
    assert want.skipped == 0
    assert float(np.mean(want.occupancy() != want.occupancy()[0, 0])) > 0.25
    got = ResponseGrid.load(GOLDEN / f"{name}.npz")
    _assert_grid_equal(got, want, name)
    raw = _raw(name)
    stored = want.state_arrays()
    assert sorted(raw) == sorted([*stored, "occupancy"])
    for key, value in stored.items():
        _assert_same(raw[key], value, f"{name}.npz {key}")
    _assert_same(raw["occupancy"], want.occupancy().astype(np.float32), f"{name}.npz occupancy")
    # The loaded grid goes on mapping as the rebuilt one does.
    for grid in (got, want):
        grid.update(1.0, 0.7, 0.3, 0.8, t=20.0)
    _assert_grid_equal(got, want, f"{name} + 1 reading")


def test_tiled_state_loads_as_the_rebuilt_grid() -> None:
    want = TiledGrid(0.2, SONAR, "dempster-shafer", DIRECTIONS, tile_cells=8, hits=True)
    x, y, theta, r, t = _readings()
    want.update_many(x, y, theta, r, t=t)
    got = TiledGrid.load(GOLDEN / "tiled-dempster-shafer.npz")
    assert (got.used, got.skipped, got.time) == (want.used, want.skipped, want.time)
    assert (got.resolution, got.tile_cells, got.origin) == (0.2, 8, (0.0, 0.0))
    assert sorted(got.tiles) == sorted(want.tiles)
    assert len(want.tiles) > 4
    for key, tile in want.tiles.items():
        # A tiled state keeps the grid's counts, not each tile's (0.1's format).
        _assert_grid_equal(got.tiles[key], tile, f"tile {key}", counts=False)
    assert got.extent() == want.extent()
    _assert_same(got.occupancy(), want.occupancy(), "tiled occupancy()")
    raw = _raw("tiled-dempster-shafer")
    stored = want.state_arrays()
    assert sorted(raw) == sorted(stored)
    for key, value in stored.items():
        _assert_same(raw[key], value, key)


def test_checkpoint_resumes_to_the_full_map() -> None:
    checkpoint = load_checkpoint(
        GOLDEN / "checkpoint-winner-take-all.npz", fingerprint="golden-0.1"
    )
    assert checkpoint.done == CHECKPOINT_DONE
    grid = checkpoint.grid
    assert isinstance(grid, ResponseGrid)
    _assert_grid_equal(grid, _fixed("winner-take-all", CHECKPOINT_DONE), "checkpoint")
    x, y, theta, r, t = (a[CHECKPOINT_DONE:] for a in _readings())
    grid.update_many(x, y, theta, r, t=t)
    # Resumed, it is the golden full map of 0.1.
    _assert_grid_equal(grid, ResponseGrid.load(GOLDEN / "winner-take-all.npz"), "resumed")


def test_export_of_a_golden_state_to_map_server(tmp_path: Path) -> None:
    export = ["export", "--format", "map-server", "--out"]
    assert main([*export, str(tmp_path / "golden"), str(GOLDEN / "bayes.npz")]) == 0
    _fixed("bayes").save(tmp_path / "rebuilt.npz")
    assert main([*export, str(tmp_path / "rebuilt"), str(tmp_path / "rebuilt.npz")]) == 0
    images = sorted(p.name for p in tmp_path.glob("golden.*"))
    assert images == ["golden.pgm", "golden.yaml"]
    yaml = (tmp_path / "golden.yaml").read_text()
    assert "resolution: 0.1" in yaml
    assert "golden.pgm" in yaml
    pgm = (tmp_path / "golden.pgm").read_bytes()
    assert pgm.startswith(b"P5\n20 15\n255\n")
    assert len(set(pgm[len(b"P5\n20 15\n255\n") :])) == 3  # trinary: free, occupied, unknown
    assert pgm == (tmp_path / "rebuilt.pgm").read_bytes()
