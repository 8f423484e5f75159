"""Forgetting: hand-computed decay, the lazy kernel against a slow reference loop, errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from respgrid.core.grid import GridSpec, direction_bin
from respgrid.core.params import PARAM_COLUMNS, T
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, ReadingError
from respgrid.fusion import bayes, forgetting, get_rule, kernels
from respgrid.fusion.forgetting import FORGETTING_COLUMNS, decay_factor, decayed
from respgrid.fusion.reference import ReferenceGrid
from respgrid.mapping import batching
from respgrid.mapping.mapper import ResponseGrid

SPEC = GridSpec.from_bounds(0.0, 0.0, 3.0, 3.0, resolution=0.1)
SONAR = SonarModel()
METHODS = ("bayes", "dempster-shafer", "winner-take-all")


def _cell(x: float, y: float) -> tuple[int, int]:
    return SPEC.to_cell(x, y)


def test_decay_factor_hand_values() -> None:
    assert float(decay_factor(0.0, 5.0)) == 1.0
    assert float(decay_factor(5.0, 5.0)) == 0.5
    assert float(decay_factor(15.0, 5.0)) == 0.125
    assert float(decay_factor(math.inf, 5.0)) == 0.0


def test_decayed_moves_halfway_to_the_prior_per_half_life() -> None:
    a = np.array([[[4.0]], [[-2.0]]], dtype=np.float32)
    b = np.array([[[6.0]], [[0.0]]], dtype=np.float32)
    t_last = np.array([[[0.0]], [[5.0]]])
    now_a, now_b = decayed(a, b, t_last, 10.0, (1.0, 10.0))
    assert now_b is not None
    # bin 0: one half-life; bin 1: half a half-life
    assert now_a[0, 0, 0] == pytest.approx(1.0 + 3.0 / 2)
    assert now_a[1, 0, 0] == pytest.approx(1.0 - 3.0 * 2**-0.5)
    assert now_b[0, 0, 0] == pytest.approx(3.0)
    assert a[0, 0, 0] == 4.0  # inputs unchanged


@pytest.mark.parametrize("method", METHODS)
def test_one_half_life_halves_the_distance_to_the_prior(method: str) -> None:
    grid = ResponseGrid(SPEC, SONAR, method, 4, half_life=8.0)
    grid.update(0.5, 1.5, 0.0, 1.5, t=2.0)
    before = {k: v.copy() for k, v in grid.layers().items() if not k.startswith("m_")}
    grid.advance_time(10.0)
    after = grid.layers()
    prior = np.float32(bayes.prior_log_odds(4)) if method == "bayes" else np.float32(0.0)
    for name, value in before.items():
        touched = value != prior
        assert touched.any()
        np.testing.assert_allclose(
            after[name][touched] - prior, (value[touched] - prior) / 2, rtol=1e-6
        )


def test_bayes_hand_value_after_one_half_life() -> None:
    grid = ResponseGrid(SPEC, SONAR, "bayes", 4, half_life=10.0)
    grid.update(0.55, 1.55, 0.0, 1.0, t=0.0)
    row, col = _cell(1.55, 1.55)  # on the arc: logit(0.95) added to the prior
    prior = bayes.prior_log_odds(4)
    arc = float(bayes.logit(0.95))
    assert grid.layers()["log_odds"][0, row, col] == pytest.approx(prior + arc, abs=1e-5)
    grid.update(0.55, 2.55, math.pi, 1.0, t=10.0)  # another bin: bin 0 of the cell untouched
    assert grid.layers()["log_odds"][0, row, col] == pytest.approx(prior + arc / 2, abs=1e-5)


def test_winner_take_all_max_evidence_decays_toward_zero() -> None:
    grid = ResponseGrid(SPEC, SONAR, "winner-take-all", 4, half_life=4.0)
    grid.update(0.55, 1.55, 0.0, 1.0, t=0.0)
    row, col = _cell(1.55, 1.55)
    assert grid.layers()["ev_response"][0, row, col] == pytest.approx(1.0, rel=1e-6)
    # Four seconds later, a reading from 2 m: fresh evidence 0.5 equals the decayed 0.5.
    grid.update(-0.45, 1.55, 0.0, 2.0, t=4.0)
    assert grid.layers()["ev_response"][0, row, col] == pytest.approx(0.5, rel=1e-6)
    grid.advance_time(12.0)
    assert grid.layers()["ev_response"][0, row, col] == pytest.approx(0.125, rel=1e-6)


def _reference(
    method: str, n: int, half_life: float, readings: list[tuple[float, ...]]
) -> tuple[np.ndarray, np.ndarray]:
    """Slow oracle: every reading's evidence weighted by 2^(-age / h) at the final time.

    Cone classes come from the reference grid's own cone test (atan2, hypot).
    """
    oracle = ReferenceGrid(SPEC, SONAR, method, n)
    prior = bayes.prior_log_odds(n) if method == "bayes" else 0.0
    rows, cols = SPEC.shape
    a = np.full((n, rows, cols), prior)
    b = np.zeros((n, rows, cols))
    final = max(reading[4] for reading in readings)
    p_arc = SONAR.alpha_for(SPEC.resolution)
    for x, y, theta, r, t in readings:
        k = direction_bin(theta, n)
        w = 2.0 ** (-(final - t) / half_life)
        echo = min(p_arc / r, SONAR.echo_cap)
        for row in range(rows):
            for col in range(cols):
                kind = oracle.classify(x, y, theta, r, row, col)
                if kind is None:
                    continue
                cx, cy = SPEC.to_world(row, col)
                s = math.hypot(cx - x, cy - y)
                if method == "bayes":
                    p = SONAR.p_front if kind == "front" else echo
                    a[k, row, col] += w * float(bayes.logit(p))
                elif method == "dempster-shafer":
                    if kind == "front":
                        b[k, row, col] -= w * math.log1p(-SONAR.m_front)
                    else:
                        a[k, row, col] -= w * math.log1p(-echo)
                else:
                    target = b if kind == "front" else a
                    target[k, row, col] = max(target[k, row, col], w / s)
    return a, b


@pytest.mark.parametrize("method", METHODS)
@given(seed=st.integers(0, 10_000), shuffle=st.booleans())
def test_kernel_matches_slow_reference_in_any_order(method: str, seed: int, shuffle: bool) -> None:
    rng = np.random.default_rng(seed)
    count = 10
    t = np.sort(rng.uniform(0.0, 20.0, count))
    readings = [
        (
            float(rng.uniform(0.5, 2.5)),
            float(rng.uniform(0.5, 2.5)),
            float(rng.uniform(-math.pi, math.pi)),
            float(rng.uniform(0.4, 1.5)),
            float(t[i]),
        )
        for i in range(count)
    ]
    order = rng.permutation(count) if shuffle else np.arange(count)
    grid = ResponseGrid(SPEC, SONAR, method, 4, half_life=5.0)
    data = np.array([readings[i] for i in order])
    grid.update_many(data[:, 0], data[:, 1], data[:, 2], data[:, 3], t=data[:, 4])
    ref_a, ref_b = _reference(method, 4, 5.0, readings)
    layers = grid.layers()
    stored = {
        "bayes": ("log_odds",),
        "dempster-shafer": ("w_response", "w_no_response"),
        "winner-take-all": ("ev_response", "ev_no_response"),
    }[method]
    np.testing.assert_allclose(layers[stored[0]], ref_a, atol=2e-5, rtol=1e-5)
    if len(stored) == 2:
        np.testing.assert_allclose(layers[stored[1]], ref_b, atol=2e-5, rtol=1e-5)


def test_without_half_life_the_maps_are_the_papers() -> None:
    rng = np.random.default_rng(3)
    x, y = rng.uniform(0.5, 2.5, 50), rng.uniform(0.5, 2.5, 50)
    th, r = rng.uniform(-math.pi, math.pi, 50), rng.uniform(0.3, 2.0, 50)
    t = np.arange(50.0)
    for method in METHODS:
        plain = ResponseGrid(SPEC, SONAR, method, 8)
        timed = ResponseGrid(SPEC, SONAR, method, 8)
        plain.update_many(x, y, th, r)
        timed.update_many(x, y, th, r, t=t)
        assert timed.half_life is None
        for name, value in plain.layers().items():
            np.testing.assert_array_equal(value, timed.layers()[name])


def test_huge_half_life_equals_no_forgetting() -> None:
    rng = np.random.default_rng(4)
    x, y = rng.uniform(0.5, 2.5, 40), rng.uniform(0.5, 2.5, 40)
    th, r = rng.uniform(-math.pi, math.pi, 40), rng.uniform(0.3, 2.0, 40)
    t = np.arange(40.0)
    for method in METHODS:
        plain = ResponseGrid(SPEC, SONAR, method, 8)
        slow = ResponseGrid(SPEC, SONAR, method, 8, half_life=1e12)
        plain.update_many(x, y, th, r, t=t)
        slow.update_many(x, y, th, r, t=t)
        np.testing.assert_allclose(slow.occupancy(), plain.occupancy(), atol=1e-5)
        np.testing.assert_array_equal(slow.coverage_bits(), plain.coverage_bits())


def test_coverage_fades_with_the_evidence() -> None:
    grid = ResponseGrid(SPEC, SONAR, "bayes", 4, half_life=3.0)
    grid.update(0.55, 1.55, 0.0, 1.0, t=0.0)
    row, col = _cell(1.55, 1.55)
    assert grid.coverage()[row, col] == pytest.approx(0.25)
    grid.advance_time(6.0)
    assert grid.coverage()[row, col] == pytest.approx(0.25 / 4)
    assert grid.coverage_bits()[0, row, col]  # the bit says "was measured", forever


def test_state_round_trip_keeps_the_lazy_times(tmp_path: Path) -> None:
    grid = ResponseGrid(SPEC, SONAR, "dempster-shafer", 8, half_life=6.0, hits=True)
    grid.update_many([0.5, 0.6], [1.5, 1.4], [0.0, 0.3], [1.2, 1.0], t=[1.0, 3.0])
    path = grid.save(tmp_path / "f.npz")
    back = ResponseGrid.load(path)
    assert back.half_life == 6.0
    for a, b in zip(grid.state_arrays().values(), back.state_arrays().values(), strict=True):
        np.testing.assert_array_equal(a, b)
    grid.advance_time(9.0)
    back.advance_time(9.0)
    np.testing.assert_array_equal(grid.occupancy(), back.occupancy())
    np.testing.assert_array_equal(grid.coverage(), back.coverage())


def test_memory_cost_is_reported() -> None:
    plain = ResponseGrid(SPEC, SONAR, "bayes", 8)
    forgetful = ResponseGrid(SPEC, SONAR, "bayes", 8, half_life=10.0)
    # float64 t_last and time scale per bin
    assert forgetful.extra_bytes_per_cell - plain.extra_bytes_per_cell == 128


@pytest.mark.parametrize("bad", [0.0, -1.0, math.inf, math.nan, "10"])
def test_half_life_must_be_positive_and_finite(bad: object) -> None:
    with pytest.raises(ConfigError, match=r"half_life must be a finite time > 0 s.*got"):
        ResponseGrid(SPEC, SONAR, "bayes", 4, half_life=bad)  # type: ignore[arg-type]


def test_forgetting_needs_times() -> None:
    grid = ResponseGrid(SPEC, SONAR, "bayes", 4, half_life=10.0)
    with pytest.raises(ReadingError, match=r"forgetting \(half_life\) needs each reading's time"):
        grid.update(0.5, 1.5, 0.0, 1.0)
    with pytest.raises(ConfigError, match=r"update_many: a grid with forgetting .* needs times"):
        grid.update_many([0.5], [1.5], [0.0], [1.0])


def test_readings_without_finite_time_are_skipped() -> None:
    grid = ResponseGrid(SPEC, SONAR, "bayes", 4, half_life=10.0)
    summary = grid.update_many([0.5, 0.5], [1.5, 1.5], [0.0, 0.0], [1.0, 1.0], t=[math.nan, 1.0])
    assert (summary.used, summary.skipped) == (1, 1)


def test_advance_time_needs_a_finite_time() -> None:
    grid = ResponseGrid(SPEC, SONAR, "bayes", 4, half_life=10.0)
    with pytest.raises(ConfigError, match=r"advance_time: t must be finite \(got inf\)"):
        grid.advance_time(math.inf)
    grid.advance_time(5.0)
    grid.advance_time(1.0)
    assert grid.time == 5.0


def test_forgetting_rows_are_the_update_rows_and_the_time() -> None:
    assert (*PARAM_COLUMNS, "t") == FORGETTING_COLUMNS
    assert FORGETTING_COLUMNS[T] == "t"


@pytest.mark.parametrize("half_life", [None, 5.0])
def test_a_removed_box_leaves_after_the_predicted_time_and_the_wall_stays(
    half_life: float | None,
) -> None:
    # Seconds 0-9: the box at x = 1.55 seen from 0.5 m (Ev(R) = 2 /m). Then it is gone: every
    # second a reading from 1.25 m away passes its cell (Ev(not R) = 0.8 /m) and answers from
    # the wall at x = 2.55. Winner-take-all keeps the box forever without forgetting; with it
    # the box's evidence 2 * 2^(-age / h) loses to the fresh 0.8 /m once
    # age > h log2(2 / 0.8) = 6.6 s.
    grid = ResponseGrid(SPEC, SONAR, "winner-take-all", 4, half_life=half_life)
    box, wall = _cell(1.55, 1.55), _cell(2.55, 1.55)
    for t in range(10):
        grid.update(1.05, 1.55, 0.0, 0.5, t=float(t))
    gone_at = None
    for t in range(10, 40):
        grid.update(0.30, 1.55, 0.0, 2.25, t=float(t))
        if gone_at is None and grid.occupancy()[box] == 0.0:
            gone_at = t
        assert grid.occupancy()[wall] > 0.0
    if half_life is None:
        assert gone_at is None
    else:
        assert gone_at == 9 + 7  # last seen at 9 s, gone at the first reading after 6.6 s


@pytest.mark.parametrize("method", METHODS)
def test_parallel_kernel_equals_the_serial_one_bit_for_bit(method: str) -> None:
    rng = np.random.default_rng(11)
    count = 300
    data = (
        rng.uniform(0.5, 2.5, count),
        rng.uniform(0.5, 2.5, count),
        rng.uniform(-math.pi, math.pi, count),
        rng.uniform(0.3, 2.0, count),
        rng.permutation(np.linspace(0.0, 30.0, count)),  # out of order too
    )
    serial = ResponseGrid(SPEC, SONAR, method, 8, half_life=4.0, hits=True)
    packing = batching.Packing.for_grid(SPEC, get_rule(method), 8, SONAR, forgetting=True)
    params, _ = batching.pack_batch(packing, batching.BatchReadings(*data))
    twin = ResponseGrid(SPEC, SONAR, method, 8, half_life=4.0, hits=True)
    decay = forgetting.Decay(serial._prior32(), 4.0)
    for grid in (serial, twin):
        state = forgetting.ForgettingState(grid._a, grid._b, grid._t_last, grid._t_scale)
        layers = kernels.Layers(grid._coverage, grid._hits, True, True)
        code, where = grid._rule.code, grid._grid_params
        if grid is serial:
            forgetting.apply_forgetting(code, params, where, state, layers, decay)
        else:
            threads = kernels.Threads(3, 2)
            forgetting.apply_forgetting_parallel(code, params, where, state, layers, decay, threads)
    for name, value in serial.state_arrays().items():
        np.testing.assert_array_equal(twin.state_arrays()[name], value)
