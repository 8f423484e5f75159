"""The simulator refuses, before simulating, what no memory holds and worlds of no building."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.errors import ConfigError, WorldFormatError
from respgrid.io.rigs import BUILTIN_RIGS
from respgrid.sim import load_world
from respgrid.sim.motion import Trajectory
from respgrid.sim.output import check_run_outputs
from respgrid.sim.truth import check_truth_memory, default_spec
from respgrid.sim.world import Circle, Polyline


def test_sweeps_that_do_not_fit() -> None:
    trajectory = Trajectory(waypoints=np.array([[0.0, 0.0], [1.0, 0.0]]), sweeps=10**9)
    with pytest.raises(
        ConfigError,
        match=r"1000000000 sweeps of 16 readings needs .* GB, more "
        r"than .*; use fewer sweeps",
    ):
        trajectory.plan(BUILTIN_RIGS["p3dx"])


def test_a_truth_grid_that_does_not_fit() -> None:
    world = load_world("mirror-hallway")
    with pytest.raises(ConfigError, match=r"truth grid of 1e-07 m cells needs .* coarser cells"):
        check_truth_memory(default_spec(world, 1e-7))
    check_truth_memory(default_spec(world, 0.04))


@pytest.mark.parametrize("far", [1e308, 2e6, -1e7])
def test_world_coordinates_beyond_a_building(far: float) -> None:
    with pytest.raises(WorldFormatError, match=r"wall: points must lie within 1e\+06 m"):
        Polyline(name="wall", points=np.array([[0.0, 0.0], [far, 0.0]]), material="plaster")
    with pytest.raises(WorldFormatError, match=r"pole: centre must be a finite \[x, y\] within"):
        Circle(name="pole", centre=(far, 0.0), radius=0.1)
    with pytest.raises(WorldFormatError, match=r"pole: radius must be at most 1e\+06 m"):
        Circle(name="pole", centre=(0.0, 0.0), radius=abs(far))


def test_run_outputs_checked_up_front(tmp_path: Path) -> None:
    spec = GridSpec(resolution=0.1, shape=(10, 10))
    (tmp_path / "afile").write_text("x")
    with pytest.raises(ConfigError, match=r"--out .*afile is a file; simulate writes into a"):
        check_run_outputs(tmp_path / "afile", spec)
    check_run_outputs(tmp_path / "new", spec)
    assert not (tmp_path / "new").exists()
