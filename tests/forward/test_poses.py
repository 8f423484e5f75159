"""The sweep pose graph (respgrid.forward.poses) on hand-made logs.

The logs are rotating-head sweeps (48 steps of 7.5 degrees) in a square room of smooth walls,
written with the physics of a region of constant range: a wall answers with its perpendicular
distance while its normal is within 15 degrees of the beam axis, and nothing else answers.
"""

from __future__ import annotations

import math
from dataclasses import asdict
from itertools import pairwise

import numpy as np
import pytest

from respgrid import ForwardOptions, GridSpec, SonarModel, forward_map
from respgrid.errors import ConfigError
from respgrid.forward.poses import (
    PoseGraphOptions,
    _Graph,
    _odometry_rows,
    _turns,
    correct_sweep_poses,
    graph_options,
)
from respgrid.forward.rcd import Rcd, find_rcds, sweeps

STEPS = 48
VISIBLE = math.radians(15.0)
# The room: walls x = 0, x = 4, y = 0, y = 3.5 (normal direction from inside, offset).
WALLS = ((0.0, 4.0), (math.pi / 2, 3.5), (math.pi, 0.0), (-math.pi / 2, 0.0))


HALLWAY = ((0.0, 8.0), (math.pi / 2, 2.0), (math.pi, 0.0), (-math.pi / 2, 0.0))


def _sweep(
    px: float, py: float, heading: float, walls: tuple[tuple[float, float], ...] = WALLS
) -> tuple[np.ndarray, np.ndarray]:
    """Bearings and ranges of one sweep from the true pose (px, py, heading)."""
    bearing = heading + 2.0 * math.pi * np.arange(STEPS) / STEPS
    r = np.full(STEPS, math.inf)
    for phi, c in walls:
        distance = c - (px * math.cos(phi) + py * math.sin(phi))
        off = np.abs((bearing - phi + math.pi) % (2.0 * math.pi) - math.pi)
        r = np.where(off < VISIBLE, np.minimum(r, distance), r)
    return bearing, r


def _log(
    true: list[tuple[float, float, float]],
    logged: list[tuple[float, float, float]],
    walls: tuple[tuple[float, float], ...] = WALLS,
) -> tuple[np.ndarray, ...]:
    """Readings taken at the true sweep poses, logged at the logged ones."""
    x, y, th, r, tx, ty, tth = [], [], [], [], [], [], []
    for (px, py, h), (lx, ly, lh) in zip(true, logged, strict=True):
        bearing, ranges = _sweep(px, py, h, walls)
        x.append(np.full(STEPS, lx)), y.append(np.full(STEPS, ly))
        th.append(bearing - h + lh), r.append(ranges)
        tx.append(np.full(STEPS, px)), ty.append(np.full(STEPS, py)), tth.append(bearing)
    return tuple(np.concatenate(a) for a in (x, y, th, r, tx, ty, tth))


# Headings on the head's 7.5 degree grid: each wall's region is symmetric about its normal.
PATH = [(0.8 + 0.4 * k, 1.2 + 0.1 * k, 0.0) for k in range(7)]
# Down the hallway, on the head's grid.
CORRIDOR = [(0.6 + 0.4 * k, 0.9, 0.0) for k in range(18)]
# Odometry that tells nothing: the regions of constant range alone place the sweeps (and
# every correction kept: two sweeps' regions explain too little to pass the test).
LOOSE = PoseGraphOptions(along=(0.5, 0.0), across=(0.5, 0.0), heading=(0.5, 0.0), test_level=0.0)


def _drifted(
    path: list[tuple[float, float, float]], bias: float, scale: float
) -> list[tuple[float, float, float]]:
    """The path as an odometry with a heading bias (rad per metre) and a scale error would
    log it, from the true first pose."""
    out = [path[0]]
    lx, ly, lh = path[0]
    for (px, py, h), (qx, qy, qh) in pairwise(path):
        d = math.hypot(qx - px, qy - py)
        course = math.atan2(qy - py, qx - px) - h
        lh_mid = lh + 0.5 * bias * d
        lx += (1.0 + scale) * d * math.cos(lh_mid + course)
        ly += (1.0 + scale) * d * math.sin(lh_mid + course)
        lh += (qh - h) + bias * d
        out.append((lx, ly, lh))
    return out


def _errors(fix_x, fix_y, fix_th, tx, ty, tth) -> tuple[float, float]:
    position = float(np.hypot(fix_x - tx, fix_y - ty).max())
    heading = float(np.abs((fix_th - tth + math.pi) % (2.0 * math.pi) - math.pi).max())
    return position, heading


def test_sweeps_and_their_regions_of_constant_range() -> None:
    x, y, th, r, *_ = _log(PATH, PATH)
    groups = sweeps(x, y, th)
    assert [g[0] for g in groups] == [STEPS * k for k in range(len(PATH))]
    # from (0.8, 1.2), heading 0: the wall x = 4 at 3.2 m, seen by the readings within
    # 15 degrees of its normal (bearings 352.5, 0 and 7.5 degrees: one region across the wrap)
    regions = find_rcds(th[:STEPS], r[:STEPS], 10.0)
    facing = [(idx.tolist(), b, d) for idx, b, d in regions if abs(d - 3.2) < 1e-9]
    assert len(facing) == 1
    idx, bearing, _ = facing[0]
    assert sorted(idx) == [0, 1, 47]
    assert bearing == pytest.approx(0.0, abs=1e-9)
    assert len(regions) == 4  # one per wall


def test_a_known_pose_offset_is_brought_back() -> None:
    # two sweeps; the second logged 3 cm, -2 cm and 1.5 degrees off its true pose
    true = [PATH[0], PATH[3]]
    px, py, h = PATH[3]
    logged = [PATH[0], (px + 0.03, py - 0.02, h + math.radians(1.5))]
    x, y, th, r, tx, ty, tth = _log(true, logged)
    before = _errors(x, y, th, tx, ty, tth)
    fix = correct_sweep_poses(x, y, th, r, 10.0, LOOSE)
    after = _errors(fix.x, fix.y, fix.theta, tx, ty, tth)
    assert before[0] > 0.035
    assert before[1] > math.radians(1.4)
    assert fix.landmarks == 4
    assert fix.factors == 8
    assert after[0] < 0.002
    assert after[1] < math.radians(0.1)


def test_a_drifting_odometry_is_corrected() -> None:
    # eighteen sweeps down a hallway, logged by an odometry with a heading bias of 0.3 degree
    # per metre and a 0.5 % scale error: the default noise model, with the regions of
    # constant range, brings the sweeps back to within a quarter of the drift
    logged = _drifted(CORRIDOR, math.radians(0.3), 0.005)
    x, y, th, r, tx, ty, tth = _log(CORRIDOR, logged, HALLWAY)
    before = _errors(x, y, th, tx, ty, tth)
    fix = correct_sweep_poses(x, y, th, r, 10.0)
    after = _errors(fix.x, fix.y, fix.theta, tx, ty, tth)
    assert before[0] > 0.12
    assert before[1] > math.radians(2.0)
    assert fix.landmarks == 4
    assert after[0] < before[0] / 4
    assert after[1] < before[1] / 4


def test_a_perfect_log_is_left_alone() -> None:
    x, y, th, r, tx, ty, tth = _log(PATH, PATH)
    fix = correct_sweep_poses(x, y, th, r, 10.0)
    position, heading = _errors(fix.x, fix.y, fix.theta, tx, ty, tth)
    assert position < 0.003
    assert heading < math.radians(0.1)


def test_a_log_without_sweeps_is_unchanged() -> None:
    # a fixed sonar on a driving robot: no sweep, no correction, the map as without it
    x = np.linspace(0.5, 3.5, 60)
    y = np.full(60, 1.0)
    th = np.full(60, math.pi / 2)
    r = np.full(60, 2.5)
    fix = correct_sweep_poses(x, y, th, r, 10.0)
    assert fix.landmarks == 0
    assert fix.shift.size == 0
    assert np.array_equal(fix.x, x)
    assert np.array_equal(fix.theta, th)
    spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.1)
    on = forward_map(spec, SonarModel(), x, y, th, r, options=ForwardOptions(poses=True))
    off = forward_map(spec, SonarModel(), x, y, th, r)
    assert np.array_equal(on.occupancy(), off.occupancy())
    assert on.report.pose_landmarks == 0


def test_forward_map_corrects_the_sweeps_and_reports_it() -> None:
    logged = _drifted(CORRIDOR, math.radians(0.3), 0.005)
    x, y, th, r, *_ = _log(CORRIDOR, logged, HALLWAY)
    spec = GridSpec.from_bounds(-0.2, -0.2, 8.2, 2.2, resolution=0.05)
    options = ForwardOptions(poses=True)
    fmap = forward_map(spec, SonarModel(max_range=6.0), x, y, th, r, options=options)
    assert fmap.report.pose_landmarks == 4
    assert fmap.report.pose_shift > 0.08
    assert fmap.report.pose_turn > math.radians(1.5)
    assert any(line.startswith("poses") for line in fmap.report.lines())
    # a non-finite pose is kept out of the graph and passed through
    x[5] = math.nan
    fmap = forward_map(spec, SonarModel(max_range=6.0), x, y, th, r, options=options)
    assert fmap.skipped == 1
    # on by default; off, the log is mapped at its poses
    assert forward_map(spec, SonarModel(max_range=6.0), x, y, th, r).report.pose_landmarks == 4
    off = ForwardOptions(poses=False)
    unfixed = forward_map(spec, SonarModel(max_range=6.0), x, y, th, r, options=off)
    assert unfixed.report.pose_landmarks == 0


def test_the_fourth_versions_graph_is_kept_as_version_1() -> None:
    assert graph_options(2) == PoseGraphOptions()
    old = graph_options(1)
    assert (old.gate_cap, old.heading_turn, old.test_level) == (math.inf, 0.0, 0.0)
    new = ("gate_cap", "heading_turn", "test_level")
    assert {k: v for k, v in asdict(old).items() if k not in new} == {
        k: v for k, v in asdict(PoseGraphOptions()).items() if k not in new
    }


def test_options_are_checked() -> None:
    with pytest.raises(ConfigError, match="poses must be True or False"):
        ForwardOptions(poses="yes")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match="pose_graph must be 1 or 2"):
        ForwardOptions(pose_graph=3)
    with pytest.raises(ConfigError, match="along must be"):
        PoseGraphOptions(along=(0.0, 0.01))
    with pytest.raises(ConfigError, match="systematic must be"):
        PoseGraphOptions(systematic=(0.01, -1.0))
    with pytest.raises(ConfigError, match="huber must be > 0"):
        PoseGraphOptions(huber=-1.0)
    with pytest.raises(ConfigError, match="gate_drift must be >= 0"):
        PoseGraphOptions(gate_drift=-0.1)
    with pytest.raises(ConfigError, match="gate_cap must be >= 0"):
        PoseGraphOptions(gate_cap=-0.1)
    with pytest.raises(ConfigError, match="heading_turn must be >= 0"):
        PoseGraphOptions(heading_turn=math.nan)
    with pytest.raises(ConfigError, match="min_sweeps must be"):
        PoseGraphOptions(min_sweeps=1)
    with pytest.raises(ConfigError, match="rounds must be"):
        PoseGraphOptions(rounds=0)


def test_the_turn_of_a_step_is_read_from_the_course() -> None:
    # an L: two steps east, two steps north; the heading at the corner sweep is halfway
    # (45 degrees), so each step beside the corner turns by 45 degrees, the others by none
    centre = np.array([[0.0, 0.0], [0.4, 0.0], [0.8, 0.0], [0.8, 0.4], [0.8, 0.8]])
    delta = np.diff(centre, axis=0)
    turns = _turns(delta, np.hypot(delta[:, 0], delta[:, 1]))
    assert turns == pytest.approx([0.0, math.pi / 4, math.pi / 4, 0.0])


def test_a_step_with_a_turn_has_looser_heading_odometry() -> None:
    # the heading factor's standard deviation: a + b d + heading_turn x turn
    centre = np.array([[0.0, 0.0], [0.4, 0.0], [0.8, 0.0], [0.8, 0.4], [0.8, 0.8]])
    empty = np.zeros(0)
    rcd = Rcd(np.zeros(0, dtype=np.int64), empty, empty, empty, empty)
    options = PoseGraphOptions()
    graph = _Graph(centre, rcd, np.zeros(0, dtype=np.int64), np.zeros(0, dtype=bool), options)
    shift = np.zeros((5, 3))
    shift[2:, 2] = 0.01  # a heading correction of 0.01 rad from the corner on
    res, _ = _odometry_rows(graph, shift, np.zeros(2))
    # the step into the corner sweep (the second) turned by 45 degrees
    sigma = 0.001 + 0.006 * 0.4 + 0.02 * math.pi / 4
    assert res[3 * 1 + 2] == pytest.approx(0.01 / sigma)
    assert res[3 * 2 + 2] == pytest.approx(0.0)


def _segments(
    parts: list[tuple[list[tuple[float, float, float]], tuple[tuple[float, float], ...]]],
) -> tuple[np.ndarray, ...]:
    """A perfect log whose consecutive stretches of sweeps see different walls."""
    logs = [_log(path, path, walls) for path, walls in parts]
    return tuple(np.concatenate(column) for column in zip(*logs, strict=True))


def test_a_parallel_wall_seen_far_along_is_not_taken_for_the_first() -> None:
    # down a hallway (its floor-side wall y = 0 and end walls seen throughout): a wall at
    # y = 2.0 beside the first three sweeps and another at y = 2.15 beside the last three,
    # 4.4 m further. A gate that grew with the whole distance (4 cm + 5 cm/m) would take the
    # second for the first (15 cm < 26 cm) and tilt the path to fit one line through both;
    # the capped gate (at most 4 + 10 cm) keeps them apart, and the perfect log stays put
    path = [(0.6 + 0.4 * k, 0.9, 0.0) for k in range(15)]
    ends = ((0.0, 8.0), (math.pi, 0.0), (-math.pi / 2, 0.0))
    parts = [
        (path[:3], ((math.pi / 2, 2.0), *ends)),
        (path[3:12], ends),
        (path[12:], ((math.pi / 2, 2.15), *ends)),
    ]
    x, y, th, r, tx, ty, tth = _segments(parts)
    # every correction kept (test_level 0), so that the matching alone is seen
    fix = correct_sweep_poses(x, y, th, r, 10.0, PoseGraphOptions(test_level=0.0))
    position, heading = _errors(fix.x, fix.y, fix.theta, tx, ty, tth)
    assert fix.landmarks == 5  # y = 0, the two ends, and the two walls beside the hallway
    assert position < 0.001
    assert heading < math.radians(0.01)
    uncapped = correct_sweep_poses(
        x, y, th, r, 10.0, PoseGraphOptions(gate_cap=math.inf, test_level=0.0)
    )
    position, heading = _errors(uncapped.x, uncapped.y, uncapped.theta, tx, ty, tth)
    assert uncapped.landmarks == 4  # the two walls taken for one
    assert position > 0.005  # the end walls hold the path; it still moves by 9 mm


def test_a_ring_of_fixed_sonars_makes_no_sweep() -> None:
    # eight fixed sonars fired in turn from a robot standing still (the Udacity rig's yaws):
    # their bearings cover half a turn and step back at every cycle, and turn on by nothing
    yaws = np.radians([-90.0, -37.5, -22.5, -7.5, 7.5, 22.5, 37.5, 90.0])
    th = np.tile(yaws, 4)
    x, y = np.zeros(th.size), np.zeros(th.size)
    assert sweeps(x, y, th) == []
    # a rotating head's half turn and more is a sweep, either way round
    head = np.radians(np.arange(0.0, 200.0, 7.5))
    assert [g.size for g in sweeps(np.zeros(head.size), np.zeros(head.size), -head)] == [27]


def test_the_noise_gain_counts_the_pose_parameters_the_regions_fix() -> None:
    # Two sweeps seeing four walls: the regions fix the second sweep's three parameters. With
    # odometry that tells nothing, M = (P + D)^-1 D is the identity on them and 0 elsewhere,
    # so a fit to noise gains half a chi-square of 3 degrees of freedom: 1.5 on average; with
    # odometry far tighter than the regions (and no heading bias to solve for), M vanishes
    # and so does the noise gain.
    true = [PATH[0], PATH[3]]
    x, y, th, r, *_ = _log(true, true)
    loose = correct_sweep_poses(x, y, th, r, 10.0, LOOSE)
    assert loose.landmarks == 4
    assert loose.noise_gain == pytest.approx(1.5, abs=0.02)
    tight = PoseGraphOptions(
        along=(1e-7, 0.0), across=(1e-7, 0.0), heading=(1e-7, 0.0), systematic=(0.0, 0.0)
    )
    assert correct_sweep_poses(x, y, th, r, 10.0, tight).noise_gain < 1e-3


def test_a_correction_no_better_than_noise_is_not_kept() -> None:
    # a perfect log: what the graph finds is no more than a fit to noise, so the poses stay
    # exactly as logged (with test_level 0 the small correction would be applied)
    x, y, th, r, *_ = _log(PATH, PATH)
    fix = correct_sweep_poses(x, y, th, r, 10.0)
    assert not fix.kept
    assert fix.landmarks == 4
    assert 0.0 < fix.noise_gain <= 0.5 * (3 * (len(PATH) - 1) + 2)
    assert np.array_equal(fix.x, x)
    assert np.array_equal(fix.theta, th)
    assert not fix.shift.any()
    assert correct_sweep_poses(x, y, th, r, 10.0, PoseGraphOptions(test_level=0.0)).kept
    # a drifting one explains far more than noise would
    logged = _drifted(CORRIDOR, math.radians(0.3), 0.005)
    x, y, th, r, *_ = _log(CORRIDOR, logged, HALLWAY)
    drifting = correct_sweep_poses(x, y, th, r, 10.0)
    assert drifting.kept
    assert drifting.gain > 2.0 * drifting.noise_gain
    # and the map says which
    spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 3.5, resolution=0.1)
    x, y, th, r, *_ = _log(PATH, PATH)
    report = forward_map(spec, SonarModel(max_range=6.0), x, y, th, r).report
    assert (report.pose_landmarks, report.pose_kept, report.pose_shift) == (4, False, 0.0)
    assert report.pose_gain < report.pose_noise * 3.0
    assert any(line.startswith("poses      as logged") for line in report.lines())


# The poses chosen by the forward model (ForwardOptions.pose_choice, the seventh version).


def _corridor_choice(logged, corrected, options=None):
    """_choose_poses on the corridor log taken at the true poses and logged at ``logged``,
    with ``corrected`` offered as the graph's (kept) correction."""
    from respgrid.forward.inference import _choose_poses
    from respgrid.forward.poses import PoseCorrection

    x, y, th, r, *_ = _log(CORRIDOR, logged, HALLWAY)
    cx, cy, cth, *_ = _log(CORRIDOR, corrected, HALLWAY)
    spec = GridSpec.from_bounds(-0.2, -0.2, 8.2, 2.2, resolution=0.05)
    sonar = SonarModel(max_range=6.0)
    shift = np.array(
        [[a[0] - b[0], a[1] - b[1], a[2] - b[2]] for a, b in zip(corrected, logged, strict=True)]
    )
    fix = PoseCorrection(cx, cy, cth, shift, 4, 60, 100.0, 0.0, 5.0, True)
    options = ForwardOptions(pose_choice="likelihood") if options is None else options
    return _choose_poses(
        spec,
        (sonar, None, [sonar] * x.size),
        ((x, y, th), (cx, cy, cth), fix),
        (r, None),
        options,
        None,
    )


def test_corrected_poses_that_explain_the_log_worse_are_not_taken() -> None:
    # A log at its true poses, offered a "correction" that moves every other sweep 10 cm
    # across the hallway: the walls it maps explain the readings worse, the logged poses stay.
    wrong = [(px, py + (0.1 if k % 2 else -0.1), h) for k, (px, py, h) in enumerate(CORRIDOR)]
    fit, fix, choice = _corridor_choice(CORRIDOR, wrong)
    assert choice is not None
    assert choice.corrected < choice.logged
    assert not fix.kept
    assert not fix.shift.any()
    x, y, *_ = _log(CORRIDOR, CORRIDOR, HALLWAY)
    assert np.array_equal(fit.poses[0], x)
    assert np.array_equal(fit.poses[1], y)
    assert choice.test_kept  # what the graph's test said, kept apart from the choice


def test_corrected_poses_that_explain_the_log_better_are_taken() -> None:
    # The drifting log, offered the true poses: they explain the readings better.
    logged = _drifted(CORRIDOR, math.radians(0.3), 0.005)
    fit, fix, choice = _corridor_choice(logged, CORRIDOR)
    assert choice is not None
    assert choice.corrected > choice.logged
    assert fix.kept
    x, *_ = _log(CORRIDOR, CORRIDOR, HALLWAY)
    assert np.array_equal(fit.poses[0], x)
    # the per-reading figures: the log-likelihood of the E-step of the last iteration both
    # EMs ran, over the readings used
    assert 1 <= choice.iteration <= len(fit.history)
    assert choice.corrected == pytest.approx(fit.history[choice.iteration - 1] / fit.used)
    # a handicap larger than the margin keeps the logged poses
    margin = (choice.corrected - choice.logged) * fit.used
    heavy = ForwardOptions(pose_choice="likelihood", pose_penalty=1.01 * margin / 5.0)
    assert not _corridor_choice(logged, CORRIDOR, heavy)[1].kept
    light = ForwardOptions(pose_choice="likelihood", pose_penalty=0.99 * margin / 5.0)
    assert _corridor_choice(logged, CORRIDOR, light)[1].kept


def test_forward_map_reports_the_poses_the_forward_model_chose() -> None:
    # The drifting corridor: the graph's correction (about 10 cm) passes its test, but the
    # forward model explains the readings a little better at the logged poses (smeared walls
    # catch the drifted sweeps' ranges), so "likelihood" maps the log as logged.
    logged = _drifted(CORRIDOR, math.radians(0.3), 0.005)
    x, y, th, r, *_ = _log(CORRIDOR, logged, HALLWAY)
    spec = GridSpec.from_bounds(-0.2, -0.2, 8.2, 2.2, resolution=0.05)
    sonar = SonarModel(max_range=6.0)
    fmap = forward_map(spec, sonar, x, y, th, r, options=ForwardOptions(pose_choice="likelihood"))
    report = fmap.report
    assert report.pose_chosen_by == "likelihood"
    assert report.pose_test_kept
    assert not report.pose_kept
    assert report.pose_loglik_logged > report.pose_loglik_corrected
    assert report.pose_loglik_iteration == report.iterations
    assert (report.pose_landmarks, report.pose_shift, report.pose_turn) == (4, 0.0, 0.0)
    line = next(line for line in report.lines() if line.startswith("poses"))
    assert line.startswith("poses      as logged: chosen by the forward model")
    assert "the graph's test kept the correction" in line
    # chosen against, the map is the one at the logged poses, bit for bit
    off = forward_map(spec, sonar, x, y, th, r, options=ForwardOptions(poses=False))
    assert np.array_equal(fmap.occupancy(), off.occupancy())
    # the graph's test decides by default, and says so
    plain = forward_map(spec, sonar, x, y, th, r)
    assert (plain.report.pose_chosen_by, plain.report.pose_loglik_logged) == ("test", 0.0)
    assert plain.report.pose_kept
    assert plain.report.pose_shift > 0.08
    # "rejected" asks the forward model only where the test rejected: here it kept
    only = forward_map(spec, sonar, x, y, th, r, options=ForwardOptions(pose_choice="rejected"))
    assert only.report.pose_chosen_by == "test"
    assert np.array_equal(only.occupancy(), plain.occupancy())
    # a perfect log, whose correction the test rejects, is asked
    x, y, th, r, *_ = _log(CORRIDOR, CORRIDOR, HALLWAY)
    perfect = forward_map(spec, sonar, x, y, th, r, options=ForwardOptions(pose_choice="rejected"))
    assert perfect.report.pose_chosen_by == "likelihood"
    assert not perfect.report.pose_test_kept


def test_a_log_the_graph_cannot_correct_is_built_once() -> None:
    # no sweep, nothing to choose: the map as without the graph
    x = np.linspace(0.5, 3.5, 60)
    y, th, r = np.full(60, 1.0), np.full(60, math.pi / 2), np.full(60, 2.5)
    spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.1)
    fmap = forward_map(
        spec, SonarModel(), x, y, th, r, options=ForwardOptions(pose_choice="likelihood")
    )
    assert fmap.report.pose_chosen_by == "test"
    off = forward_map(spec, SonarModel(), x, y, th, r, options=ForwardOptions(poses=False))
    assert np.array_equal(fmap.occupancy(), off.occupancy())


def test_the_pose_choice_options_are_checked() -> None:
    with pytest.raises(
        ConfigError, match="pose_choice must be 'test', 'likelihood', 'rejected' or"
    ):
        ForwardOptions(pose_choice="both")
    for bad in (-1.0, math.nan, math.inf, True, "1"):
        with pytest.raises(ConfigError, match="pose_penalty must be a finite number >= 0"):
            ForwardOptions(pose_penalty=bad)  # type: ignore[arg-type]
    assert ForwardOptions(pose_penalty=2).pose_penalty == 2


# The held-out judge (ForwardOptions(pose_choice="held-out"), docs/forward-map.md, 5).


def test_the_sweep_folds_alternate_and_leave_out_readings_outside_every_sweep() -> None:
    from respgrid.forward.inference import _sweep_folds

    th = np.radians(np.arange(0.0, 360.0, 15.0))
    # three sweeps of 24 readings at x = 0, 1, 2, then two readings on the move
    x = np.r_[np.zeros(24), np.ones(24), np.full(24, 2.0), 3.0, 4.0]
    theta = np.r_[th, th, th, 0.0, 0.0]
    even, odd = _sweep_folds((x, np.zeros(x.size), theta))
    assert np.array_equal(np.flatnonzero(even), np.r_[np.arange(24), np.arange(48, 72)])
    assert np.array_equal(np.flatnonzero(odd), np.arange(24, 48))
    assert not (even | odd)[72:].any()


def test_the_held_out_judge_scores_each_fold_under_the_others_map() -> None:
    # _held_out by hand: for each fold, the EM on the other readings, then one E-step of the
    # fold's readings under that map and its fitted answer model
    from respgrid.forward import kernels
    from respgrid.forward.inference import (
        _em,
        _held_out,
        _likely_orientation,
        _reading_rows,
        _sweep_folds,
    )

    x, y, th, r, *_ = _log(CORRIDOR, CORRIDOR, HALLWAY)
    spec = GridSpec.from_bounds(-0.2, -0.2, 8.2, 2.2, resolution=0.05)
    sonar = SonarModel(max_range=6.0)
    options = ForwardOptions(pose_choice="held-out")
    folds = _sweep_folds((x, y, th))
    total, count = _held_out(
        spec, (sonar, None, [sonar] * x.size), (x, y, th), (r, None), folds, options
    )
    expected, rows = 0.0, 0
    grid = np.array([spec.origin[0], spec.origin[1], spec.resolution])
    for fold in folds:
        keep = ~fold
        fit = _em(
            spec,
            (sonar, None, [sonar] * int(keep.sum())),
            (x[keep], y[keep], th[keep]),
            (r[keep], None),
            options,
            None,
        )
        params, _ = _reading_rows((x[fold], y[fold], th[fold], r[fold]), [sonar] * int(fold.sum()))
        state = kernels.cell_state(fit.p, fit.orient, fit.answer, _likely_orientation(fit.orient))
        acc = kernels.empty_accumulators(options.orientations, spec.shape, grouped=False)
        kernels.e_step(params, state, grid, (fit.answer, options.physics()), acc)
        expected += float(acc.loglik.sum())
        rows += params.shape[0]
    assert count == rows == x.size
    assert total == pytest.approx(expected, rel=1e-12)


def test_the_held_out_judge_takes_true_poses_and_refuses_wrong_ones() -> None:
    # Where the log-likelihood of the map's own readings prefers the drifted poses (their
    # smeared walls catch the drifted ranges), the held-out readings prefer the true ones up to
    # 1 degree/m of heading bias and 2 % scale error (at 1.5 degree/m they too prefer the
    # drifted poses: docs/forward-map.md, 5); a "correction" moving every other sweep 10 cm
    # across the hallway is refused.
    held = ForwardOptions(pose_choice="held-out")
    for bias, scale in ((0.3, 0.005), (0.6, 0.01), (1.0, 0.02)):
        logged = _drifted(CORRIDOR, math.radians(bias), scale)
        fit, fix, choice = _corridor_choice(logged, CORRIDOR, held)
        assert choice is not None
        assert choice.corrected > choice.logged
        assert fix.kept
        assert choice.iteration == 0
        x, *_ = _log(CORRIDOR, CORRIDOR, HALLWAY)
        assert np.array_equal(fit.poses[0], x)
        # a handicap larger than the margin keeps the logged poses
        used = sum(f.sum() for f in _folds_of(logged))
        margin = (choice.corrected - choice.logged) * used
        heavy = ForwardOptions(pose_choice="held-out", pose_penalty=1.01 * margin / 5.0)
        assert not _corridor_choice(logged, CORRIDOR, heavy)[1].kept
    wrong = [(px, py + (0.1 if k % 2 else -0.1), h) for k, (px, py, h) in enumerate(CORRIDOR)]
    fit, fix, choice = _corridor_choice(CORRIDOR, wrong, held)
    assert choice is not None
    assert choice.corrected < choice.logged
    assert not fix.kept
    assert not fix.shift.any()


def _folds_of(poses):
    from respgrid.forward.inference import _sweep_folds

    x, y, th, *_ = _log(CORRIDOR, poses, HALLWAY)
    return _sweep_folds((x, y, th))


def test_forward_map_reports_the_held_out_judges_choice() -> None:
    # the drifting corridor: the held-out readings find the graph's 10 cm correction a little
    # worse than the logged poses; the map is then the one at the logged poses, bit for bit
    logged = _drifted(CORRIDOR, math.radians(0.3), 0.005)
    x, y, th, r, *_ = _log(CORRIDOR, logged, HALLWAY)
    spec = GridSpec.from_bounds(-0.2, -0.2, 8.2, 2.2, resolution=0.05)
    sonar = SonarModel(max_range=6.0)
    fmap = forward_map(spec, sonar, x, y, th, r, options=ForwardOptions(pose_choice="held-out"))
    report = fmap.report
    assert report.pose_chosen_by == "held-out"
    assert report.pose_test_kept
    assert not report.pose_kept
    assert report.pose_loglik_iteration == 0
    line = next(line for line in report.lines() if line.startswith("poses"))
    assert line.startswith(
        "poses      as logged: chosen by the forward model (held-out log-likelihood per "
        "reading, odd and even sweeps in turn: -4.4"
    )
    off = forward_map(spec, sonar, x, y, th, r, options=ForwardOptions(poses=False))
    assert np.array_equal(fmap.occupancy(), off.occupancy())
    assert ForwardOptions(pose_choice="held-out").pose_choice == "held-out"
