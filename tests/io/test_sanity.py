"""Sanity checks on readings: each warning and each refusal, with the file and line named."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.errors import ConfigError, ReadingError
from respgrid.io.readings import Readings, read_readings_csv
from respgrid.io.sanity import (
    MapPlan,
    check_angles,
    check_bounds,
    check_extent,
    check_ranges,
    check_readings,
    check_resolution,
    duplicate_inputs,
    duplicate_maps,
    locate,
    plan_for,
)
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import GridRecipe

PLAN = MapPlan(resolution=0.04, max_range=10.0, bytes_per_cell=94)


def _rd(x: list[float], y: list[float], theta: list[float], r: list[float]) -> Readings:
    n = len(x)
    return Readings(
        x=np.array(x, dtype=float),
        y=np.array(y, dtype=float),
        theta=np.array(theta, dtype=float),
        r=np.array(r, dtype=float),
        line=np.arange(2, n + 2),
    )


def test_readings_csv_keeps_line_numbers(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    path.write_text("# a comment\nt,x,y,theta,range\n0,1,1,0,2\n\n1,1,1,0,2\n")
    rd = read_readings_csv(path)
    assert rd.line is not None
    assert rd.line.tolist() == [3, 5]
    assert rd.select(np.array([False, True])).line.tolist() == [5]  # type: ignore[union-attr]
    assert locate(rd, "run.csv", 1) == "run.csv:5"
    bare = Readings(x=np.zeros(1), y=np.zeros(1), theta=np.zeros(1), r=np.ones(1))
    assert locate(bare, "a.bag", 0) == "a.bag: reading 1"


def test_degrees_are_a_warning() -> None:
    rd = _rd([0] * 4, [0] * 4, [0.0, 90.0, 180.0, 270.0], [1] * 4)
    (warning,) = check_angles(rd, "run.csv")
    assert "theta is beyond +-2 pi in 3 of 4 readings (up to 270): did you pass degrees?" in warning
    assert check_angles(_rd([0] * 3, [0] * 3, [0.0, -3.0, 6.0], [1] * 3), "run.csv") == []


@pytest.mark.parametrize("theta", [1e308, -2e3, 1001.0])
def test_an_angle_that_is_no_angle_is_an_error(theta: float) -> None:
    rd = _rd([0, 0, 0], [0, 0, 0], [0.0, 0.1, theta], [1, 1, 1])
    with pytest.raises(ReadingError, match=r"run\.csv:4: theta = .* is no angle in radians"):
        check_angles(rd, "run.csv")


@pytest.mark.parametrize("scale", [100.0, 1000.0])
def test_ranges_in_cm_or_mm_are_a_warning(scale: float) -> None:
    rd = _rd([0] * 10, [0] * 10, [0] * 10, [2.3 * scale] * 10)
    (warning,) = check_ranges(rd, "run.csv", 10.0)
    assert "10 of 10 readings are no echo" in warning
    assert "ranges in mm or cm, or max range too small?" in warning
    assert check_ranges(_rd([0] * 10, [0] * 10, [0] * 10, [2.3] * 9 + [math.inf]), "r", 10.0) == []


def test_negative_and_nan_ranges_name_their_lines() -> None:
    r = [1.0, -1.0, math.nan] + [-2.0] * 6
    (warning,) = check_ranges(_rd([0] * 9, [0] * 9, [0] * 9, r), "run.csv", 10.0)
    assert warning.startswith("8 readings with a negative or NaN range are skipped: run.csv:3, ")
    assert warning.endswith("run.csv:7 and 3 more")


def test_every_reading_outside_the_bounds_is_an_error() -> None:
    rd = _rd([50, 60], [50, 60], [0, 0], [1, 1])
    plan = MapPlan(resolution=0.04, max_range=10.0, bytes_per_cell=94, bounds=(0, 0, 5, 5))
    with pytest.raises(
        ConfigError, match=r"every one of the 2 readings is more than the max range"
    ):
        check_bounds(rd, "run.csv", plan)
    check_bounds(_rd([50, 14], [2, 2], [0, 0], [1, 1]), "run.csv", plan)  # one reaches


def test_cells_larger_than_the_max_range_are_an_error() -> None:
    with pytest.raises(ConfigError, match=r"--resolution 1e\+06 m is larger than the max range"):
        check_resolution(MapPlan(resolution=1e6, max_range=10.0, bytes_per_cell=94))


@pytest.mark.parametrize(("far", "axis"), [(1e5, "x"), (1e308, "x"), (3e6, "y")])
def test_an_extent_no_raster_holds_names_the_two_farthest_lines(far: float, axis: str) -> None:
    x, y = ([0.0, 1.0, far], [0.0, 0.0, 0.0]) if axis == "x" else ([0.0] * 3, [0.0, 1.0, far])
    rd = _rd(x, y, [0, 0, 0], [1, 1, 1])
    with pytest.raises(
        ConfigError,
        match=rf"run\.csv:2 \({axis} = 0 m\) and run\.csv:4 \({axis} = .*\) are .* m "
        r"apart: the map over them and 10 m around \(the max range 10 m and the margin 0 m\), "
        r".* cells of 0\.04 m, needs .*; check the units",
    ):
        check_extent(rd, "run.csv", PLAN)


def test_utm_coordinates_are_fine_with_a_warning() -> None:
    rd = _rd([512000.0, 512010.0], [5.4e6, 5.4e6 + 5], [0, 0], [1, 1])
    (warning,) = check_extent(rd, "run.csv", PLAN)
    assert "coordinates reach 5.4e+06 m" in warning
    assert "subtract an origin" in warning
    assert check_extent(_rd([0, 10], [0, 10], [0, 0], [1, 1]), "run.csv", PLAN) == []


def test_check_readings_runs_every_check() -> None:
    rd = _rd([0, 0], [0, 0], [0, 1e4], [1, 1])
    with pytest.raises(ReadingError, match="is no angle"):
        check_readings(rd, "run.csv", PLAN)


def test_plan_for_takes_the_largest_max_range() -> None:
    from respgrid.core.sonar import SonarModel

    recipe = GridRecipe(resolution=0.04)
    plan = plan_for(recipe, [SonarModel(max_range=5.0), SonarModel(max_range=25.0)], 0.5)
    assert plan.max_range == 25.0
    assert plan.margin == 0.5
    assert plan.bounds is None
    assert plan.bytes_per_cell == 2 * (4 * 9 + 1) + 20  # Bayes n = 8 with coverage
    bounded = GridRecipe(resolution=0.5, bounds=GridSpec.from_bounds(0, 0, 2, 2, resolution=0.5))
    assert plan_for(bounded).bounds == (0.0, 0.0, 2.0, 2.0)


def test_the_same_input_twice_is_a_warning(tmp_path: Path) -> None:
    a = tmp_path / "a.csv"
    a.write_text("t,x,y,theta,range\n0,0,0,0,1\n")
    copy = tmp_path / "copy.csv"
    copy.write_bytes(a.read_bytes())
    other = tmp_path / "b.csv"
    other.write_text("t,x,y,theta,range\n0,0,0,0,2\n")
    warnings = duplicate_inputs([str(a), str(other), str(copy), str(a)])
    assert len(warnings) == 2
    assert warnings[0].endswith("its readings are mapped twice (their evidence counted twice)")
    assert duplicate_inputs([str(a), str(other), str(tmp_path / "missing.csv")]) == []


def test_a_map_merged_with_itself_is_refused() -> None:
    spec = GridSpec(resolution=0.1, shape=(20, 20))
    a, b = ResponseGrid(spec), ResponseGrid(spec)
    a.update(0.5, 1.0, 0.0, 1.0)
    b.update(0.5, 1.0, 0.5, 1.0)
    copy = ResponseGrid.from_layers(spec, a.sonar, a.method, a.state_arrays())
    copy.used = a.used
    duplicate_maps([a, b], ["a.npz", "b.npz"], allow=False)
    with pytest.raises(ConfigError, match=r"c\.npz holds the same map as a\.npz .*--allow-dupl"):
        duplicate_maps([a, b, copy], ["a.npz", "b.npz", "c.npz"], allow=False)
    duplicate_maps([a, copy], ["a.npz", "c.npz"], allow=True)
