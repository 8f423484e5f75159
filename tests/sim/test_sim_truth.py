"""Ground truth: occupied, seen and specular-hard cells, and the truth file."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.errors import MapFormatError, OutputExistsError
from respgrid.io.rigs import Rig, SensorMount
from respgrid.sim import (
    EchoModel,
    Material,
    OdometryModel,
    Polyline,
    Trajectory,
    Truth,
    World,
    ground_truth,
    simulate,
)
from respgrid.sim.simulate import SimRun

SPEC = GridSpec.from_bounds(-1.0, -1.0, 3.0, 3.0, resolution=0.1)
SMOOTH = {"smooth": Material(name="smooth", reflection=1.0, roughness=0.0)}


def wall_world() -> World:
    wall = Polyline(name="wall", points=[[-5.0, 2.05], [5.0, 2.05]], material="smooth")
    return World(name="wall", materials=SMOOTH, polylines=(wall,))


def one_reading(world: World, yaw_deg: float) -> SimRun:
    rig = Rig(
        name="one", sensors=(SensorMount(name="s", yaw=math.radians(yaw_deg), max_range=10.7),)
    )
    stay = Trajectory(waypoints=[[1.05, 0.05]], sweeps=1)
    return simulate(
        world, rig, trajectory=stay, echo=EchoModel.ideal(), odometry=OdometryModel.perfect()
    )


def test_occupied_cells_of_a_wall() -> None:
    truth = ground_truth(wall_world(), SPEC, one_reading(wall_world(), 90.0))
    # y = 2.05 is row (2.05 + 1) / 0.1 = 30.5 -> 30, across every column.
    rows, cols = np.nonzero(truth.occupied)
    assert set(rows.tolist()) == {30}
    assert len(cols) == SPEC.cols
    assert not truth.interior.any()


def test_seen_and_hit_cells_of_a_reading_at_normal_incidence() -> None:
    truth = ground_truth(wall_world(), SPEC, one_reading(wall_world(), 90.0))
    # The 20 degree cone from (1.05, 0.05) meets the wall 2 m away over x = 1.05 -/+ 2 tan(10
    # deg) = 0.697 .. 1.403: columns 16 .. 24.
    hit_rows, hit_cols = np.nonzero(truth.hit)
    assert set(hit_rows.tolist()) == {30}
    assert (hit_cols.min(), hit_cols.max()) == (16, 24)
    assert truth.seen[10, 20]  # on the axis, 1 m out
    assert not truth.seen[31:].any()  # nothing behind the wall
    assert not truth.seen[:, :5].any()  # nothing far outside the cone
    assert not truth.specular_hard.any()  # within the critical angle
    assert truth.surface_names == ("wall",)
    assert truth.surface_seen.tolist() == [True]
    assert truth.surface_specular_hard.tolist() == [False]


def test_a_wall_seen_only_obliquely_is_specular_hard() -> None:
    # Axis 60 deg off the wall's normal: the cone's rays meet it at 50 .. 70 deg, all beyond
    # the 40.5 deg critical angle.
    spec = GridSpec.from_bounds(-1.0, -1.0, 9.0, 3.0, resolution=0.1)
    truth = ground_truth(wall_world(), spec, one_reading(wall_world(), 30.0))
    assert truth.hit.any()
    np.testing.assert_array_equal(truth.specular_hard, truth.hit)
    assert truth.surface_specular_hard.tolist() == [True]


def test_truth_save_load_round_trip_and_same_bytes(tmp_path: Path) -> None:
    run = simulate("paper-lab", rng=0)
    truth = run.truth()
    a = truth.save(tmp_path / "a.npz")
    b = truth.save(tmp_path / "b.npz")
    assert a.read_bytes() == b.read_bytes()
    again = Truth.load(a)
    assert again.spec == truth.spec
    assert again.surface_names == truth.surface_names
    for name in (
        "occupied",
        "seen",
        "hit",
        "specular_hard",
        "robot_true",
        "robot_odom",
        "sensor_true",
    ):
        np.testing.assert_array_equal(getattr(again, name), getattr(truth, name))
    assert truth.robot_true.shape == (1440, 3)
    assert 0 < truth.specular_hard.sum() < truth.hit.sum()
    with pytest.raises(OutputExistsError, match=r"a\.npz exists"):
        truth.save(a)


def test_truth_load_errors(tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match=r"nothing\.npz: no such file"):
        Truth.load(tmp_path / "nothing.npz")
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.zeros(3))
    with pytest.raises(MapFormatError, match=r"foreign\.npz: not a respgrid truth file \(missing"):
        Truth.load(foreign)
    junk = tmp_path / "junk.npz"
    junk.write_bytes(b"not a zip")
    with pytest.raises(MapFormatError, match=r"junk\.npz: not a truth \.npz file"):
        Truth.load(junk)


def test_truth_load_rejects_bad_metadata_and_other_versions(tmp_path: Path) -> None:
    arrays = {name: np.zeros(1) for name in Truth._ARRAYS}
    bad = tmp_path / "bad.npz"
    np.savez(bad, meta=np.array([], dtype=str), **arrays)
    with pytest.raises(
        MapFormatError, match=r"bad\.npz: not a respgrid truth file \(bad metadata\)"
    ):
        Truth.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, meta=np.array('{"format": "respgrid-sim-truth", "version": 99}'), **arrays)
    with pytest.raises(
        MapFormatError, match=r"expected format 'respgrid-sim-truth' version 1, got .* version 99"
    ):
        Truth.load(other)
