"""Trajectories and drifting odometry."""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid.errors import ConfigError
from respgrid.io.rigs import BUILTIN_RIGS
from respgrid.sim import OdometryModel, Trajectory, simulate
from respgrid.sim.motion import odometry_poses


def test_stops_mode_sweeps_the_head_at_each_stop() -> None:
    plan = Trajectory(waypoints=[[0, 0], [3, 0], [3, 2]], sweeps=6).plan(BUILTIN_RIGS["rotating"])
    assert len(plan) == 6 * 48
    np.testing.assert_allclose(np.degrees(plan.head_angle[:48]), np.arange(48) * 7.5)
    # Path length 5 m, six stops every 1 m; the fifth (4 m) is on the second leg, facing +y,
    # and the fourth, on the corner, already faces the next leg.
    np.testing.assert_allclose(plan.robot2map[4 * 48], [3.0, 1.0, math.pi / 2])
    np.testing.assert_allclose(plan.robot2map[3 * 48], [3.0, 0.0, math.pi / 2])
    np.testing.assert_allclose(plan.robot2map[2 * 48], [2.0, 0.0, 0.0])
    assert np.all(np.diff(plan.t) > 0)
    # 48 readings 0.05 s apart, then 1 m at 0.2 m/s.
    assert plan.t[48] - plan.t[47] == pytest.approx(0.05 + 5.0)


def test_continuous_mode_moves_while_the_ring_fires() -> None:
    traj = Trajectory(
        waypoints=[[0, 0], [2, 0]], mode="continuous", speed=0.5, reading_interval=0.1
    )
    plan = traj.plan(BUILTIN_RIGS["p3dx"])
    assert len(plan) == 41  # 4 s of travel, a reading every 0.1 s
    np.testing.assert_array_equal(plan.sensor[:17], [*range(16), 0])
    np.testing.assert_allclose(plan.robot2map[10], [0.5, 0.0, 0.0])
    cycles = Trajectory(waypoints=[[0, 0], [2, 0]], mode="continuous", sweeps=2).plan(
        BUILTIN_RIGS["p3dx"]
    )
    assert len(cycles) == 32


def test_paper_run_is_1440_readings() -> None:
    run = simulate("paper-lab", rng=0)
    assert len(run.readings) == 1440
    assert run.readings.sensor is not None
    assert set(run.readings.sensor) == {"head"}


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"waypoints": [[0, 0, 0]]},
            r"waypoints must be finite \[x, y\] pairs \(got shape \(1, 3\)\)",
        ),
        (
            {"waypoints": [[0, 0]], "mode": "hover"},
            r"mode must be 'stops' or 'continuous' \(got 'hover'\)",
        ),
        ({"waypoints": [[0, 0]], "speed": -1.0}, r"speed must be > 0 m/s \(got -1\.0\)"),
        ({"waypoints": [[0, 0]], "reading_interval": 0.0}, r"reading_interval must be > 0 s"),
        ({"waypoints": [[0, 0]], "sweeps": 0}, r"sweeps must be >= 1 \(got 0\)"),
    ],
)
def test_trajectory_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        Trajectory(**kwargs)  # type: ignore[arg-type]


def test_perfect_odometry_is_the_truth_and_stops_do_not_drift() -> None:
    plan = Trajectory(waypoints=[[0, 0], [4, 0]], sweeps=5).plan(BUILTIN_RIGS["rotating"])
    rng = np.random.default_rng(0)
    perfect = odometry_poses(plan.robot2map, OdometryModel.perfect(), rng)
    np.testing.assert_allclose(perfect, plan.robot2map, atol=1e-12)
    noisy = odometry_poses(plan.robot2map, OdometryModel(), rng)
    # Within a sweep the robot stands still: its logged pose does not change either.
    np.testing.assert_array_equal(noisy[48:96], np.repeat(noisy[48:49], 48, axis=0))
    assert np.abs(noisy[-1, :2] - plan.robot2map[-1, :2]).max() > 0.0


def test_scale_error_and_heading_bias_by_hand() -> None:
    # A straight 10 m run in one step: odometry reports 10 * (1 + 0.01) = 10.1 m, turned by
    # half the heading bias before the step and half after: 0.01 rad/m * 10 m / 2 each.
    truth = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    model = OdometryModel(
        translation_noise=0.0,
        rotation_noise=0.0,
        drift_noise=0.0,
        scale_error=0.01,
        heading_bias=0.01,
    )
    odo = odometry_poses(truth, model, np.random.default_rng(0))
    np.testing.assert_allclose(
        odo[1], [10.1 * math.cos(0.05), 10.1 * math.sin(0.05), 0.1], atol=1e-12
    )


def test_odometry_drift_grows_and_logged_poses_differ_from_true_ones() -> None:
    run = simulate("paper-lab", rng=0)
    err = np.hypot(*(run.robot_odom[:, :2] - run.robot_true[:, :2]).T)
    assert err[0] == 0.0
    assert err[-1] > err[len(err) // 4]
    true_r = run.true_readings
    assert np.abs(run.readings.x - true_r.x).max() > 0.0
    np.testing.assert_array_equal(run.readings.r, true_r.r)


def test_odometry_model_validation() -> None:
    with pytest.raises(
        ConfigError, match=r"odometry: drift_noise must be finite and >= 0 \(got -0\.1\)"
    ):
        OdometryModel(drift_noise=-0.1)
    with pytest.raises(
        ConfigError, match=r"odometry: scale_error must be finite with \|value\| < 1 \(got 2\.0\)"
    ):
        OdometryModel(scale_error=2.0)


def test_world_without_path_needs_a_trajectory() -> None:
    from respgrid.sim import Polyline, World

    world = World(name="w", polylines=(Polyline(name="a", points=[[0, 0], [1, 0]]),))
    with pytest.raises(ConfigError, match=r"world 'w' has no \[robot\] path; pass a trajectory"):
        simulate(world)


def test_progress_is_reported_up_to_the_total() -> None:
    calls: list[tuple[int, int]] = []
    run = simulate("paper-lab", rng=0, progress=lambda done, total: calls.append((done, total)))
    assert calls[-1] == (len(run), len(run))
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
