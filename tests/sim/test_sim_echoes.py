"""The echo physics of issue 3, item 7: each test against a number computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from respgrid.io.rigs import Rig, SensorMount
from respgrid.sim import (
    EchoModel,
    Material,
    OdometryModel,
    Polyline,
    Trajectory,
    World,
    echo_paths,
    first_echoes,
    load_world,
    simulate,
)
from respgrid.sim.world import Circle

KA = 2.0 * math.pi * 0.0192 / (343.3 / 49400.0)
PERFECT = {"perfect": Material(name="perfect", reflection=1.0, roughness=0.0)}


def envelope_angle(budget_db: float) -> float:
    """Degrees where the two-way side-lobe envelope 2 sqrt(2/pi) x^-1.5 falls budget_db."""
    x = (2.0 * math.sqrt(2.0 / math.pi) * 10.0 ** (budget_db / 40.0)) ** (2.0 / 3.0)
    return math.degrees(math.asin(x / KA))


def residual_db(range_m: float) -> float:
    """20 % of spreading and 1.6 dB/m absorption left over, relative to 1 m (path 2 m)."""
    path = 2.0 * range_m
    return 0.2 * (20.0 * math.log10(path / 2.0) + 1.6 * (path - 2.0))


def long_wall(distance: float) -> World:
    line = Polyline(name="wall", points=[[-60.0, distance], [60.0, distance]], material="perfect")
    return World(name="wall", materials=PERFECT, polylines=(line,))


@pytest.mark.parametrize(
    ("margin", "distance"), [(55.0, 1.0), (44.0, 1.0), (31.0, 1.0), (55.0, 3.0)]
)
def test_long_wall_seen_only_within_visibility_angle_at_perpendicular_range(
    margin: float, distance: float
) -> None:
    echo = EchoModel.ideal().replace(margin_db=margin, multipath_order=0)
    critical = envelope_angle(margin - residual_db(distance))
    tilt = np.arange(0.0, 60.0, 0.25)
    tilt = tilt[np.abs(tilt - critical) > 0.05]
    e = first_echoes(long_wall(distance), 0.0, 0.0, np.radians(90.0 + tilt), echo=echo)
    seen = np.isfinite(e.range)
    np.testing.assert_array_equal(seen, tilt < critical)
    np.testing.assert_allclose(e.range[seen], distance, atol=1e-12)
    assert set(e.cause[seen]) == {"plane"}
    assert set(e.cause[~seen]) == {"no-echo"}


def test_blanking_and_maximum_range_hide_a_wall() -> None:
    echo = EchoModel.ideal().replace(margin_db=90.0)
    near = first_echoes(long_wall(0.3), 0.0, 0.0, math.pi / 2, echo=echo)
    far = first_echoes(long_wall(11.0), 0.0, 0.0, math.pi / 2, echo=echo)
    just_in = first_echoes(long_wall(0.42), 0.0, 0.0, math.pi / 2, echo=echo)
    assert list(near.cause) == ["no-echo"]
    assert list(far.cause) == ["no-echo"]
    assert near.range[0] == math.inf
    assert far.range[0] == math.inf
    assert just_in.range[0] == pytest.approx(0.42)


def test_late_threshold_crossing_of_a_weak_echo() -> None:
    # At 35 deg off normal a perfect plane at 1 m is 55 + 40 log10(0.06241 * ...) dB over the
    # threshold; the echo crosses it (343.3 / 2) * 0.32 ms * 10^(-level / 20) late.
    echo = EchoModel.ideal().replace(rise_time=0.32e-3, multipath_order=0)
    phi = math.radians(35.0)
    x = KA * math.sin(phi)
    level = 55.0 + 40.0 * math.log10(2.0 * math.sqrt(2.0 / math.pi) * x**-1.5)
    assert 0.0 < level < 10.0  # a weak echo
    e = first_echoes(long_wall(1.0), 0.0, 0.0, math.pi / 2 + phi, echo=echo)
    assert e.level[0] == pytest.approx(level, abs=1e-9)
    late = 0.5 * 343.3 * 0.32e-3 * 10.0 ** (-level / 20.0)
    assert e.range[0] - 1.0 == pytest.approx(late, rel=1e-9)
    assert 0.02 < late < 0.06  # a few centimetres


def corner(rotation_deg: float) -> World:
    """A right-angle corner at the origin, walls 0.5 m long, opening towards +45 deg."""
    a, b = math.radians(rotation_deg), math.radians(rotation_deg + 90.0)
    pts = [
        [0.5 * math.cos(a), 0.5 * math.sin(a)],
        [0.0, 0.0],
        [0.5 * math.cos(b), 0.5 * math.sin(b)],
    ]
    return World(
        name="corner",
        materials=PERFECT,
        polylines=(Polyline(name="c", points=pts, material="perfect"),),
    )


@pytest.mark.parametrize("rotation", [-30.0, -15.0, 0.0, 15.0, 30.0])
def test_corner_answers_over_the_whole_main_lobe_whatever_the_wall_angle(rotation: float) -> None:
    # The sensor is 3 m out along +45 deg; rotating the corner turns its walls by up to 30 deg
    # about the vertex while the sensor stays inside it. A retro-reflector sends the echo
    # back from the vertex at 3 m for every beam direction whose two-way main lobe is over
    # the threshold: 55 - 3.19 dB (range 3 m) leaves the whole lobe up to 12.6 deg.
    echo = EchoModel.ideal().replace(side_lobes="none", edge_coefficient=0.0, multipath_order=0)
    sx, sy = 3.0 * math.cos(math.pi / 4), 3.0 * math.sin(math.pi / 4)
    to_vertex = math.atan2(-sy, -sx)
    offsets = np.radians(np.arange(-12.0, 12.01, 0.5))
    e = first_echoes(corner(rotation), sx, sy, to_vertex + offsets, echo=echo)
    np.testing.assert_allclose(e.range, 3.0, atol=1e-12)
    assert set(e.cause) == {"corner"}
    # Beyond the first null (12.75 deg) nothing answers: the walls face away from the beam.
    outside = first_echoes(
        corner(rotation), sx, sy, to_vertex + np.radians([14.0, -14.0]), echo=echo
    )
    assert set(outside.cause) == {"no-echo"}


def mirror_and_pole() -> World:
    mirror = Polyline(name="mirror", points=[[-1.0, 1.0], [6.0, 1.0]], material="perfect")
    pole = Circle(name="pole", centre=(3.0, 0.0), radius=0.05, material="perfect")
    return World(name="ghost", materials=PERFECT, polylines=(mirror,), circles=(pole,))


def test_ghost_range_equals_its_mirror_path_and_vanishes_without_multipath() -> None:
    # Sensor at the origin, mirror y = 1, pole (r = 5 cm) at (3, 0). The sensor's image is
    # (0, 2); the beam aimed at the mirror point (1.5, 1), atan(1 / 1.5) = 33.69 deg, sees
    # the pole in the mirror at |(0, 2) - (3, 0)| - 0.05 = sqrt(13) - 0.05 = 3.55555 m. With
    # the main lobe only, neither the pole (33.7 deg off) nor the mirror's normal (56.3 deg
    # off) is in the beam.
    echo = EchoModel.ideal().replace(side_lobes="none")
    aim = math.atan2(1.0, 1.5)
    on = first_echoes(mirror_and_pole(), 0.0, 0.0, aim, echo=echo)
    assert list(on.cause) == ["ghost"]
    assert on.range[0] == pytest.approx(math.sqrt(13.0) - 0.05, abs=1e-12)
    off = first_echoes(mirror_and_pole(), 0.0, 0.0, aim, echo=echo.replace(multipath_order=0))
    assert list(off.cause) == ["no-echo"]


def test_two_wall_ghost_range_is_half_its_image_path() -> None:
    # Walls y = 2 (x in [-1, 6]) and the line through (4, -1) and (6, 3) (slope 2). The
    # sensor's image in y = 2 is (0, 4); reflected in the slanted wall (normal (2, -1)/sqrt 5,
    # offset 2*4 - (-1) = 9 -> 2x - y = 9): (0, 4) -> (0, 4) - 2 (2*0 - 4 - 9)/5 (2, -1)
    # = (10.4, -1.2). Path |(10.4, -1.2)| = 10.469, range 5.2345 m.
    slanted = Polyline(name="slant", points=[[4.0, -1.0], [6.0, 3.0]], material="perfect")
    top = Polyline(name="top", points=[[-1.0, 2.0], [6.0, 2.0]], material="perfect")
    world = World(name="two", materials=PERFECT, polylines=(top, slanted))
    expected = 0.5 * math.hypot(10.4, -1.2)
    paths = echo_paths(world, 0.0, 0.0, 0.0, echo=EchoModel.ideal().replace(side_lobes="omni"))
    ghosts = paths["half_path"][paths["cause"] == "ghost"]
    assert np.any(np.abs(ghosts - expected) < 1e-9)


def test_no_echo_readings_are_flagged_in_a_run() -> None:
    # One wall ahead; the head's other directions face open space.
    stay = Trajectory(waypoints=[[0.0, 0.0]], sweeps=1)
    run = simulate(
        long_wall(2.0),
        "rotating",
        trajectory=stay,
        echo=EchoModel.ideal(),
        odometry=OdometryModel.perfect(),
    )
    cause = run.readings.cause
    assert cause is not None
    no_echo = cause == "no-echo"
    assert no_echo.sum() > 30
    assert np.all(np.isinf(run.readings.r[no_echo]))
    assert np.all(np.isfinite(run.readings.r[~no_echo]))


def fixed_sensor_run(echo: EchoModel, n: int, seed: int = 0) -> np.ndarray:
    rig = Rig(
        name="one", sensors=(SensorMount(name="s", yaw=math.pi / 2, max_range=10.7, min_range=0.1),)
    )
    run = simulate(
        long_wall(2.0),
        rig,
        trajectory=Trajectory(waypoints=[[0.0, 0.0]], sweeps=n),
        echo=echo,
        odometry=OdometryModel.perfect(),
        rng=seed,
    )
    return run.readings.r


def test_range_noise_statistics_match_the_model() -> None:
    # std = 5 mm + 0.5 % of 2 m = 15 mm; n = 4000 gives a 1.1 % std error on the std.
    echo = EchoModel.ideal().replace(noise_floor=0.005, noise_fraction=0.005)
    r = fixed_sensor_run(echo, 4000)
    assert r.mean() == pytest.approx(2.0, abs=4 * 0.015 / math.sqrt(4000))
    assert r.std(ddof=1) == pytest.approx(0.015, rel=0.05)


def test_ranges_are_rounded_to_the_quantum() -> None:
    echo = EchoModel.ideal().replace(noise_floor=0.005, quantum=0.01)
    r = fixed_sensor_run(echo, 200)
    np.testing.assert_allclose(r * 100.0, np.round(r * 100.0), atol=1e-9)


def test_spurious_short_readings_at_their_rate() -> None:
    echo = EchoModel.ideal().replace(spurious_rate=0.2)
    rig = Rig(
        name="one", sensors=(SensorMount(name="s", yaw=math.pi / 2, max_range=10.7, min_range=0.1),)
    )
    run = simulate(
        long_wall(2.0),
        rig,
        trajectory=Trajectory(waypoints=[[0.0, 0.0]], sweeps=2000),
        echo=echo,
        odometry=OdometryModel.perfect(),
        rng=3,
    )
    cause = run.readings.cause
    assert cause is not None
    spurious = cause == "spurious"
    # Binomial(2000, 0.2): mean 400, std 17.9.
    assert abs(int(spurious.sum()) - 400) < 4 * 17.9
    assert np.all(run.readings.r[spurious] <= 2.0)
    assert np.all(run.readings.r[spurious] >= 0.41)
    np.testing.assert_allclose(run.readings.r[~spurious], 2.0)


def test_same_seed_same_run_other_seed_other_run() -> None:
    a = simulate("paper-lab", rng=5)
    b = simulate("paper-lab", rng=5)
    c = simulate("paper-lab", rng=6)
    np.testing.assert_array_equal(a.readings.r, b.readings.r)
    np.testing.assert_array_equal(a.readings.x, b.readings.x)
    assert not np.array_equal(a.readings.r, c.readings.r)


def test_multipath_off_no_ghosts_on_some_ghosts() -> None:
    on = simulate("paper-lab", rng=0)
    off = simulate("paper-lab", echo=EchoModel.paper().replace(multipath_order=0), rng=0)
    assert on.cause_counts()["ghost"] > 0
    assert off.cause_counts()["ghost"] == 0


@settings(max_examples=30, deadline=None)
@given(x=st.floats(-3.0, 3.0), y=st.floats(0.5, 3.5), tilt=st.floats(-33.0, 33.0))
def test_any_pose_sees_a_wall_at_its_perpendicular_distance(
    x: float, y: float, tilt: float
) -> None:
    # Wall y = 4: within 33 deg of its normal (inside the critical angle at every range up
    # to 3.5 m: 55 - 3.78 dB there gives 34.2 deg, more nearer) a perfect wall answers at
    # exactly 4 - y.
    echo = EchoModel.ideal().replace(multipath_order=0)
    e = first_echoes(long_wall(4.0), x, y, math.radians(90.0 + tilt), echo=echo)
    assert e.cause[0] == "plane"
    assert e.range[0] == pytest.approx(4.0 - y, abs=1e-9)


@settings(max_examples=30, deadline=None)
@given(x=st.floats(0.3, 5.7), y=st.floats(0.3, 3.7), theta=st.floats(0.0, 2 * math.pi))
def test_every_reading_is_heard_between_blanking_and_max_range_or_flagged(
    x: float, y: float, theta: float
) -> None:
    e = first_echoes(load_world("paper-lab"), x, y, theta)
    r, level, cause = float(e.range[0]), float(e.level[0]), str(e.cause[0])
    if cause == "no-echo":
        assert r == math.inf
    else:
        assert 0.41 <= r <= 10.7
        assert level > 0.0
