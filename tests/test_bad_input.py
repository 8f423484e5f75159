"""Issue 15's library pieces: memory checks, printable names, plain progress, reading arrays,
output paths, export threshold ranges, paths that jump, and the tiled map's final raster."""

from __future__ import annotations

import io
import os
from pathlib import Path

import numpy as np
import pytest

from respgrid.core.arrays import reading_array
from respgrid.core.atomic import atomic_write_text, check_place, check_writable
from respgrid.core.grid import GridSpec
from respgrid.core.memory import format_bytes, require_memory
from respgrid.core.progress import Progress
from respgrid.core.text import printable
from respgrid.errors import ConfigError, OutputError, ReadingError
from respgrid.mapping.freespace import (
    FreeSpaceThresholds,
    check_threshold_range,
    occupied_summary,
)
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import TiledGrid


def test_require_memory_names_size_and_setting() -> None:
    require_memory(1e3, "a small array", "nothing")
    with pytest.raises(
        ConfigError,
        match=r"^a raster needs 1e\+21 GB, more than the .* GB of "
        r"memory available; use coarser cells$",
    ):
        require_memory(1e30, "a raster", "use coarser cells")
    with pytest.raises(ConfigError, match=r"needs an unbounded number of bytes"):
        require_memory(float("inf"), "a raster", "use coarser cells")
    with pytest.raises(ConfigError, match=r"a raster needs 8 B"):
        require_memory(8, "a raster", "fewer", elements=2.0**63)
    assert format_bytes(3.5e9) == "3.50 GB"
    assert format_bytes(2e6) == "2.00 MB"


@pytest.mark.parametrize(
    ("name", "shown"),
    [
        ("sonar", "sonar"),
        ("/sonar\x1b[2J", "/sonar\\x1b[2J"),
        ("a\nerror: fake", "a\\nerror: fake"),
        ("right\u202eto left", "right\\u202eto left"),
        ("bell\x07", "bell\\x07"),
        ("地図 ünï", "地図 ünï"),
        ("tab\tx", "tab\\tx"),
    ],
)
def test_printable_escapes_control_characters(name: str, shown: str) -> None:
    assert printable(name) == shown


def test_progress_prints_plain_lines_when_not_a_terminal() -> None:
    out = io.StringIO()
    bar = Progress("mapping", total=100, delay=0.0, stream=out, interval=0.0)
    for _ in range(4):
        bar.advance(25)
    bar.close()
    lines = out.getvalue().splitlines()
    assert lines[0].startswith("mapping: 25/100 (25.0 %), eta ")
    assert lines[-1].startswith("mapping: 100/100 (100.0 %)")
    assert "\r" not in out.getvalue()
    quiet = io.StringIO()
    bar = Progress("mapping", total=100, delay=0.0, stream=quiet, interval=3600.0)
    for _ in range(4):
        bar.advance(25)
    assert len(quiet.getvalue().splitlines()) == 1  # then nothing for an hour


def test_progress_draws_a_bar_on_a_terminal() -> None:
    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    out = Tty()
    bar = Progress("mapping", total=10, delay=0.0, stream=out)
    bar.advance(5)
    bar.close()
    assert out.getvalue().startswith("\rmapping [###############---------------]  50.0% 5/10")
    assert out.getvalue().endswith("\n")


@pytest.mark.parametrize(
    ("value", "match"),
    [
        (["a"], r"update_many: x must be real numbers, one per reading \(got \['a'\]"),
        ([None], r"update_many: x must be real numbers"),
        ([[1.0, 2.0], [3.0]], r"update_many: x must be real numbers"),
        ([1j], r"update_many: x must be real numbers"),
        (
            np.zeros((2, 2)),
            r"update_many: x must be 1-D, one value per reading \(got shape \(2, 2\)",
        ),
    ],
)
def test_update_many_refuses_what_is_not_readings(value: object, match: str) -> None:
    for grid in (ResponseGrid(GridSpec(resolution=0.1, shape=(10, 10))), TiledGrid(0.1)):
        with pytest.raises(ConfigError, match=match):
            grid.update_many(value, np.zeros(2), np.zeros(2), np.ones(2))  # type: ignore[arg-type]
    assert reading_array(3.0, "x").tolist() == [3.0]
    with pytest.raises(ConfigError, match=r"update_many: y has shape \(3,\), x has \(2,\)"):
        reading_array([1, 2, 3], "y", 2)


def test_tiled_grid_refuses_a_reading_beyond_any_grid() -> None:
    grid = TiledGrid(0.1)
    with pytest.raises(ReadingError, match=r"reading 1: sensor at \(1e\+308, 0\) m is .* cells"):
        grid.update_many([0.0, 1e308], [0.0, 0.0], [0.0, 0.0], [1.0, 1.0])


def test_tiled_final_raster_is_checked_before_it_is_made() -> None:
    grid = TiledGrid(0.04)
    grid.update_many([0.0, 1e5], [0.0, 0.0], [0.0, 0.0], [1.0, 1.0])
    huge = GridSpec(resolution=0.04, shape=(10**6, 10**7), origin=grid.extent().origin)
    with pytest.raises(
        ConfigError,
        match=r"the 1000000 x 10000000 raster of the tiled map .* "
        r"needs .* GB, more than .*; use coarser cells \(--resolution\), a "
        r"smaller --margin, or map a part \(--bounds\)",
    ):
        grid.to_grid(huge)


def test_an_empty_tiled_grid_says_why() -> None:
    grid = TiledGrid(5.0)
    with pytest.raises(ConfigError, match=r"the tiled grid is empty: .* \(0 skipped"):
        grid.extent()
    grid.update_many([0.0], [0.0], [0.0], [0.3])  # too thin a cone for 5 m cells
    with pytest.raises(ConfigError, match=r"no cone of the 1 applied holds the centre of a 5 m"):
        grid.extent()


@pytest.mark.parametrize(
    ("method", "occupied", "free", "match"),
    [
        ("bayes", 2.0, 0.5, r"occupied threshold 2 is outside \[0, 1\], the range of bayes"),
        ("dempster-shafer", 0.65, -0.1, r"free threshold -0.1 is outside \[0, 1\]"),
        ("winner-take-all", 11.0, 0.05, r"occupied threshold 11 is outside \(0, 1/min_range\]"),
        (
            "winner-take-all",
            0.2,
            0.0,
            r"free threshold 0 is outside \(0, 1/min_range\] = \(0, 10\]",
        ),
    ],
)
def test_thresholds_outside_the_methods_range(
    method: str, occupied: float, free: float, match: str
) -> None:
    th = FreeSpaceThresholds(occupied=occupied, free=min(free, occupied))
    with pytest.raises(ConfigError, match=match):
        check_threshold_range(method, th, 0.1)
    check_threshold_range(method, FreeSpaceThresholds.for_method(method), 0.1)


def test_summary_counts_by_the_export_threshold() -> None:
    occupancy = np.array([[0.9, 0.6], [0.55, 0.7]])
    assert occupied_summary("bayes", occupancy) == (
        "2 cells above 0.65 (the occupied threshold of export)"
    )
    wta = occupied_summary("winner-take-all", occupancy)
    assert wta.endswith("0.2 1/m (the occupied threshold of export)")


def test_output_paths_refused_before_work(tmp_path: Path) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    with pytest.raises(OutputError, match=r"cannot write .*afile/deeper/m\.npz: .*afile is a file"):
        check_place(afile / "deeper" / "m.npz")
    with pytest.raises(ConfigError, match=r"output '' has no file name"):
        check_writable("", overwrite=False)
    with pytest.raises(ConfigError, match=r"output '\.\.' has no file name"):
        check_writable("..", overwrite=False)
    with pytest.raises(OutputError, match=r"cannot write /proc/respgrid-test\.txt: "):
        atomic_write_text("/proc/respgrid-test.txt", "x")
    if os.geteuid() != 0:  # root may write anywhere
        locked = tmp_path / "locked"
        locked.mkdir(mode=0o500)
        with pytest.raises(OutputError, match=r"cannot create files in"):
            check_place(locked / "m.npz")


def test_a_jumping_path_draws(tmp_path: Path) -> None:
    """600,000 readings at random poses overflowed Agg after the .npz was written."""
    from respgrid.viz.maps import MAX_PATH_VERTICES, drawable_path, write_map_png

    rng = np.random.default_rng(0)
    spec = GridSpec(resolution=0.04, shape=(1000, 1000))
    x, y = rng.uniform(0, 40, 600_000), rng.uniform(0, 40, 600_000)
    path = drawable_path(x, y, spec)
    assert path.as_points
    assert len(path.x) <= MAX_PATH_VERTICES
    out = write_map_png(tmp_path / "m.png", np.full(spec.shape, 0.5), spec, "bayes", path_xy=(x, y))
    assert out.read_bytes().startswith(b"\x89PNG")
    # A smooth path stays a line, simplified to the picture's pixels, broken at one jump.
    t = np.linspace(0, 1, 1_000_000)
    sx, sy = 2 + 30 * t, 20 + 5 * np.sin(20 * t)
    sx[500_000:] += 5.0  # a relocalisation
    smooth = drawable_path(sx, sy, spec)
    assert not smooth.as_points
    assert int(np.isnan(smooth.x).sum()) == 1
    assert len(smooth.x) < 5000


@pytest.mark.parametrize(
    ("bounds", "resolution"), [((0, 0, 1, 1), 1e-300), ((0, 0, 1e308, 1e308), 0.04)]
)
def test_bounds_beyond_any_grid(bounds: tuple[float, ...], resolution: float) -> None:
    with pytest.raises(ConfigError, match=r"cells, beyond any grid; use coarser cells or smaller"):
        GridSpec.from_bounds(*bounds, resolution=resolution)


def test_a_short_smooth_path_is_drawn_as_it_is() -> None:
    from respgrid.viz.maps import drawable_path

    spec = GridSpec(resolution=0.04, shape=(100, 100))
    x = np.array([0.5, 0.51, np.nan, 2.0, 3.9])
    y = np.array([0.5, 0.5, np.nan, 2.0, 3.9])
    path = drawable_path(x, y, spec)
    assert path.x is x
    assert path.y is y
    assert not path.as_points
