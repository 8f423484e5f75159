"""Redundant readings and the answer rate by off-axis angle (the fifth version's pieces).

The readings of one sweep (consecutive readings from one sensor position) reach a cell many
times; with ``ForwardOptions.redundancy`` their passes of it count once (the mean or the
largest over the group's readings that reach it). Expected values are built from the same
readings run one at a time.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid import ForwardOptions, GridSpec
from respgrid.errors import ConfigError
from respgrid.forward import kernels
from respgrid.forward.model import READING_COLUMNS, AnswerModel, facing_rate, fit_falloff

SPEC = GridSpec(resolution=0.05, shape=(41, 41), origin=(0.0, 0.0))
K = 36


def _rows(poses: list[tuple[float, float, float]]) -> np.ndarray:
    """No-echo reading rows (3 m reach) from the sensor poses ``(x, y, theta)``."""
    out = []
    for x, y, th in poses:
        row = dict(x=x, y=y, theta=th, r=3.0, half=math.radians(10.0), rmin=0.1, rmax=3.0)
        row["no_echo"] = 1.0
        out.append([row.get(name, 0.0) for name in READING_COLUMNS])
    return np.array(out)


def _e_step(params: np.ndarray, options: ForwardOptions) -> kernels.Accumulators:
    p = np.full(SPEC.shape, 0.3)  # below one half: nothing blocks, every reach is a pass
    orient = np.full((K + 1, *SPEC.shape), 1.0 / (K + 1))
    answer = AnswerModel(gamma_bins=3, rho_hi=0.8, rho_lo=0.05, rho_omni=0.3, facing_bins=3)
    state = kernels.cell_state(p, orient, answer, np.full(SPEC.shape, -1))
    acc = kernels.empty_accumulators(K, SPEC.shape, grouped=options.redundancy != "independent")
    grid = np.array([SPEC.origin[0], SPEC.origin[1], SPEC.resolution])
    kernels.e_step(params, state, grid, (answer, options.physics()), acc)
    return acc


def test_group_ends_by_hand() -> None:
    # Two sweeps of three readings (the second 4 cm from the first is still the first's
    # group), a lone reading 1 m away, then a sweep of two.
    poses = [(0.5, 1.0, 0.0), (0.52, 1.0, 0.3), (0.54, 1.0, 0.6)]
    poses += [(0.7, 1.0, 0.0), (0.7, 1.0, 0.3), (0.7, 1.04, 0.6)]
    poses += [(1.7, 1.0, 0.0), (0.5, 0.5, 0.0), (0.5, 0.5, 1.0)]
    ends = kernels.group_ends(_rows(poses))
    assert ends.tolist() == [0, 0, 1, 0, 0, 1, 1, 0, 1]
    assert kernels.group_ends(_rows([])).size == 0


@pytest.mark.parametrize("mode", ["mean", "max"])
def test_a_groups_passes_count_once(mode: str) -> None:
    # Three readings of one sweep, 7.5 degrees apart, and one from elsewhere: each reading's
    # passes alone, then the group's reduced over the readings that reach each cell.
    sweep = [(0.3, 1.0, math.radians(a)) for a in (-7.5, 0.0, 7.5)]
    other = [(1.0, 0.2, math.radians(80.0))]
    alone = [
        _e_step(_rows([pose]), ForwardOptions()).passes.sum(axis=0)[:K].sum(axis=0)
        for pose in sweep + other
    ]
    each = np.stack(alone[:3])
    reached = (each > 0).sum(axis=0)
    reduced = each.max(axis=0) if mode == "max" else each.sum(axis=0) / np.maximum(reached, 1)
    acc = _e_step(_rows(sweep + other), ForwardOptions(redundancy=mode))
    grouped = acc.grouped.sum(axis=0)[:K].sum(axis=0)
    assert reached.max() == 3  # the cones overlap: some cells are reached three times
    np.testing.assert_allclose(grouped, reduced + alone[3], rtol=1e-12, atol=1e-15)
    # The passes themselves stay per reading (what a facing surface pays with scope "lo");
    # the chunks start at groups here, so only their sum is the same.
    independent = _e_step(_rows(sweep + other), ForwardOptions()).passes
    np.testing.assert_allclose(acc.passes.sum(axis=0), independent.sum(axis=0), rtol=1e-12)


def test_the_power_interpolates_between_the_sum_and_the_mean() -> None:
    sweep = _rows([(0.3, 1.0, math.radians(a)) for a in (-7.5, 0.0, 7.5)])
    total = _e_step(sweep, ForwardOptions()).passes.sum(axis=0)
    half = _e_step(sweep, ForwardOptions(redundancy="mean", redundancy_power=0.5))
    mean = _e_step(sweep, ForwardOptions(redundancy="mean"))
    n = np.where(mean.grouped.sum(axis=0) > 0, total / np.maximum(mean.grouped.sum(0), 1e-300), 1)
    np.testing.assert_allclose(half.grouped.sum(axis=0), total / np.sqrt(n), rtol=1e-9)


def test_independent_readings_are_the_default_and_leave_no_groups() -> None:
    acc = _e_step(_rows([(0.3, 1.0, 0.0)]), ForwardOptions())
    assert acc.grouped.shape[1:] == (1, 1, 1)
    assert ForwardOptions().redundancy == "independent"


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"redundancy": "sum"}, "redundancy must be one of independent, mean, max"),
        ({"redundancy_power": 1.5}, "redundancy_power must be in"),
        ({"redundancy_scope": "facing"}, "redundancy_scope must be all or lo"),
        ({"redundancy_causes": 1}, "redundancy_causes must be True or False"),
        ({"answer_falloff": "yes"}, "answer_falloff must be True or False"),
        ({"sweep_scale": 0.0}, "sweep_scale must be in"),
    ],
)
def test_new_options_validate(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        ForwardOptions(**kwargs)  # type: ignore[arg-type]


def test_facing_rate_by_hand() -> None:
    answer = AnswerModel(gamma_bins=5, rho_hi=0.8, rho_lo=0.05, rho_omni=0.3, facing_bins=3)
    assert facing_rate(answer, 3, K) == 0.8  # no falloff: one rate
    steep = answer._replace(falloff=4.0)
    theta = 3.5 * math.pi / K  # the centre of off-axis bin 3: 17.5 degrees
    assert facing_rate(steep, 3, K) == pytest.approx(0.8 * math.exp(-4.0 * theta**2))
    assert facing_rate(answer._replace(falloff=400.0), 3, K) == 0.05  # floored at rho_lo


def test_fit_falloff_recovers_a_profile() -> None:
    theta = (np.arange(5) + 0.5) * math.pi / K
    exposed = np.full(5, 1000.0)
    answered = exposed * 0.7 * np.exp(-3.0 * theta**2)
    answer = AnswerModel(gamma_bins=5, rho_hi=0.8, rho_lo=0.05, rho_omni=0.3, facing_bins=3)
    rho, falloff = fit_falloff(np.append(answered, 9.0), np.append(exposed, 10.0), answer, K)
    assert (rho, falloff) == pytest.approx((0.7, 3.0), abs=1e-9)


@pytest.mark.parametrize("mode", ["mean", "max"])
def test_grouped_e_steps_do_not_depend_on_the_threads(mode: str) -> None:
    import numba

    # Four sweeps of five readings: the chunks start at groups, whatever the threads.
    poses = [(0.3 + 0.3 * s, 1.0, math.radians(15.0 * j)) for s in range(4) for j in range(5)]
    params = _rows(poses)
    threads = numba.get_num_threads()
    try:
        numba.set_num_threads(1)
        one = _e_step(params, ForwardOptions(redundancy=mode))
        numba.set_num_threads(min(2, numba.config.NUMBA_NUM_THREADS))
        two = _e_step(params, ForwardOptions(redundancy=mode))
    finally:
        numba.set_num_threads(threads)
    for name in ("causes", "passes", "grouped", "loglik"):
        np.testing.assert_array_equal(getattr(one, name), getattr(two, name))


def test_the_report_names_a_fitted_falloff() -> None:
    from respgrid.forward.model import FitReport

    report = FitReport(
        iterations=3,
        converged=True,
        log_likelihood=(1.0,),
        critical_angle=0.4,
        rho_hi=0.8,
        rho_lo=0.05,
        rho_omni=0.3,
        falloff=6.25,
    )
    assert "exp(-6.25 theta^2)" in report.lines()[1]
    from dataclasses import replace

    assert "theta" not in replace(report, falloff=0.0).lines()[1]
