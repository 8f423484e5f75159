"""Merging maps: hand states, halves of a log against the whole, frames, forgetting, errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import respgrid
from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError
from respgrid.fusion import bayes
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.merge import Transform2D, is_exact, merge, transform_grid, union_spec

METHODS = ("bayes", "dempster-shafer", "winner-take-all")
SPEC = GridSpec.from_bounds(0.0, 0.0, 4.0, 3.0, resolution=0.05)
SONAR = SonarModel(max_range=3.0)
STORED = {
    "bayes": ("log_odds",),
    "dempster-shafer": ("w_response", "w_no_response"),
    "winner-take-all": ("ev_response", "ev_no_response"),
}


def _readings(count: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(0.5, 3.5, count)
    y = rng.uniform(0.5, 2.5, count)
    theta = rng.uniform(-math.pi, math.pi, count)
    r = rng.uniform(0.3, 2.0, count)
    r[::7] = math.inf  # some readings without an echo
    t = np.sort(rng.uniform(0.0, 60.0, count))
    return x, y, theta, r, t


def _build(
    spec: GridSpec, method: str, n: int, data: tuple[np.ndarray, ...], **kw: float
) -> ResponseGrid:
    grid = ResponseGrid(spec, SONAR, method, n, hits=True, **kw)  # type: ignore[arg-type]
    grid.update_many(*data[:4], t=data[4])
    return grid


def _assert_same(a: ResponseGrid, b: ResponseGrid, atol: float = 1e-5) -> None:
    assert a.spec == b.spec
    for name in STORED[a.method.value]:
        np.testing.assert_allclose(a.layers()[name], b.layers()[name], atol=atol, rtol=1e-5)
    np.testing.assert_allclose(a.occupancy(), b.occupancy(), atol=atol)
    np.testing.assert_array_equal(a.coverage_bits(), b.coverage_bits())


def _part(data: tuple[np.ndarray, ...], index: np.ndarray | slice) -> tuple[np.ndarray, ...]:
    return tuple(column[index] for column in data)


# -- hand-computed merges ------------------------------------------------------------------


def test_bayes_hand_merge_subtracts_the_prior_k_minus_one_times() -> None:
    spec = GridSpec(resolution=1.0, shape=(1, 1))
    prior = np.float32(bayes.prior_log_odds(2))
    values = [1.0, -0.5, 2.0]
    grids = [
        ResponseGrid.from_layers(
            spec, SONAR, "bayes", {"log_odds": np.full((2, 1, 1), v, np.float32)}
        )
        for v in values
    ]
    merged = merge(*grids)
    expected = sum(values) - 2 * float(prior)
    np.testing.assert_allclose(merged.layers()["log_odds"][:, 0, 0], expected, rtol=1e-6)
    # p(R) per bin follows: the odds multiply, divided by the prior odds twice
    odds = math.prod(math.exp(v) for v in values) / math.exp(float(prior)) ** 2
    assert merged.responses()[0, 0, 0] == pytest.approx(odds / (1 + odds), rel=1e-6)


def test_dempster_shafer_hand_merge_adds_weights() -> None:
    spec = GridSpec(resolution=1.0, shape=(1, 1))
    a = ResponseGrid.from_layers(
        spec,
        SONAR,
        "dempster-shafer",
        {
            "w_response": np.full((1, 1, 1), 0.5, np.float32),
            "w_no_response": np.full((1, 1, 1), 0.0, np.float32),
        },
    )
    b = ResponseGrid.from_layers(
        spec,
        SONAR,
        "dempster-shafer",
        {
            "w_response": np.full((1, 1, 1), 0.25, np.float32),
            "w_no_response": np.full((1, 1, 1), 1.0, np.float32),
        },
    )
    merged = merge(a, b)
    assert merged.layers()["w_response"][0, 0, 0] == pytest.approx(0.75)
    assert merged.layers()["w_no_response"][0, 0, 0] == pytest.approx(1.0)
    # Dempster's rule on the masses: m(R) = (1-u) v / (1 - (1-u)(1-v))
    u, v = math.exp(-0.75), math.exp(-1.0)
    assert merged.layers()["m_response"][0, 0, 0] == pytest.approx(
        (1 - u) * v / (1 - (1 - u) * (1 - v)), rel=1e-6
    )


def test_winner_take_all_hand_merge_takes_the_maximum() -> None:
    spec = GridSpec(resolution=1.0, shape=(1, 2))
    ev = {
        "ev_response": np.array([[[0.5, 0.1]]], np.float32),
        "ev_no_response": np.array([[[0.2, 0.3]]], np.float32),
    }
    other = {
        "ev_response": np.array([[[0.25, 0.4]]], np.float32),
        "ev_no_response": np.array([[[0.6, 0.0]]], np.float32),
    }
    merged = merge(
        ResponseGrid.from_layers(spec, SONAR, "winner-take-all", ev),
        ResponseGrid.from_layers(spec, SONAR, "winner-take-all", other),
    )
    np.testing.assert_allclose(merged.layers()["ev_response"], [[[0.5, 0.4]]], rtol=1e-7)
    np.testing.assert_allclose(merged.layers()["ev_no_response"], [[[0.6, 0.3]]], rtol=1e-7)
    np.testing.assert_allclose(
        merged.occupancy(), [[0.0, 0.4]], rtol=1e-7
    )  # eq. 22: 0.5 < 0.6 loses


def test_optional_layers_counts_and_time_combine() -> None:
    data = _readings(40, 1)
    a = _build(SPEC, "bayes", 8, _part(data, slice(0, 20)))
    b = _build(SPEC, "bayes", 8, _part(data, slice(20, 40)))
    merged = merge(a, b)
    np.testing.assert_array_equal(merged.hits(), a.hits() + b.hits())
    np.testing.assert_array_equal(merged.coverage_bits(), a.coverage_bits() | b.coverage_bits())
    assert merged.used == a.used + b.used
    assert merged.time == b.time
    plain = ResponseGrid(SPEC, SONAR, "bayes", 8, coverage=False)
    assert not merge(a, plain).has_coverage
    assert not merge(a, plain).has_hits


# -- halves of a log equal the whole log -----------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("n", [1, 8])
def test_merged_halves_equal_the_whole_log(method: str, n: int) -> None:
    data = _readings(300, 2)
    whole = _build(SPEC, method, n, data)
    first = _build(SPEC, method, n, _part(data, slice(0, 150)))
    second = _build(SPEC, method, n, _part(data, slice(150, 300)))
    merged = merge(first, second)
    _assert_same(merged, whole)
    np.testing.assert_array_equal(merged.hits(), whole.hits())
    assert merged.used == whole.used


@pytest.mark.parametrize("method", METHODS)
def test_merging_many_shards_in_any_split(method: str) -> None:
    data = _readings(240, 3)
    whole = _build(SPEC, method, 8, data)
    shards = [_build(SPEC, method, 8, _part(data, np.arange(k, 240, 5))) for k in range(5)]
    _assert_same(merge(*shards), whole)


@pytest.mark.parametrize("method", METHODS)
def test_halves_on_their_own_extents_merge_onto_the_union(method: str) -> None:
    rng = np.random.default_rng(4)
    count = 100
    # Left half of the room from the left, right half from the right; short ranges, so no
    # cone leaves its own grid.
    x = np.concatenate([rng.uniform(0.8, 1.2, count), rng.uniform(2.8, 3.2, count)])
    y = rng.uniform(1.3, 1.7, 2 * count)
    theta = rng.uniform(-math.pi, math.pi, 2 * count)
    r = rng.uniform(0.3, 0.6, 2 * count)
    t = np.arange(2.0 * count)
    left = GridSpec.from_bounds(0.0, 0.5, 2.0, 2.5, resolution=0.05)
    right = GridSpec(resolution=0.05, shape=(40, 40), origin=(2.0, 0.5))
    a = _build(left, method, 8, (x[:count], y[:count], theta[:count], r[:count], t[:count]))
    b = _build(right, method, 8, (x[count:], y[count:], theta[count:], r[count:], t[count:]))
    assert a.clipped == b.clipped == 0
    merged = merge(a, b)
    assert merged.spec == GridSpec(resolution=0.05, shape=(40, 80), origin=(0.0, 0.5))
    _assert_same(merged, _build(merged.spec, method, 8, (x, y, theta, r, t)))


def test_union_of_grids_on_a_lattice() -> None:
    a = GridSpec(resolution=0.1, shape=(10, 10), origin=(0.0, 0.0))
    b = GridSpec(resolution=0.1, shape=(5, 20), origin=(-0.3, 0.7))
    spec = union_spec([a, b])
    assert spec.shape == (12, 20)
    assert spec.origin == pytest.approx((-0.3, 0.0))


def test_merge_onto_a_given_spec_crops() -> None:
    data = _readings(60, 5)
    a = _build(SPEC, "bayes", 8, data)
    window = GridSpec(resolution=0.05, shape=(20, 30), origin=(1.0, 1.0))
    cropped = merge(a, spec=window)
    row, col = SPEC.to_cell(1.0 + 0.025, 1.0 + 0.025)
    np.testing.assert_array_equal(
        cropped.layers()["log_odds"], a.layers()["log_odds"][:, row : row + 20, col : col + 30]
    )


# -- forgetting -----------------------------------------------------------------------------


@pytest.mark.parametrize("method", METHODS)
def test_forgetting_halves_merge_exactly(method: str) -> None:
    data = _readings(300, 6)
    whole = _build(SPEC, method, 8, data, half_life=15.0)
    halves = [
        _build(SPEC, method, 8, _part(data, part), half_life=15.0)
        for part in (slice(0, 150), slice(150, 300))
    ]
    merged = merge(*halves)
    assert merged.half_life == 15.0
    assert merged.time == whole.time
    _assert_same(merged, whole)
    np.testing.assert_allclose(merged.coverage(), whole.coverage(), atol=1e-9)
    # an interleaved split too: each bin combines the contributions at its latest time
    odd_even = [
        _build(SPEC, method, 8, _part(data, np.arange(k, 300, 2)), half_life=15.0) for k in (0, 1)
    ]
    _assert_same(merge(*odd_even), whole)


def test_forgetting_merge_differs_from_the_plain_sum() -> None:
    data = _readings(200, 7)
    whole = _build(SPEC, "bayes", 8, data, half_life=5.0)
    plain = merge(
        _build(SPEC, "bayes", 8, _part(data, slice(0, 100))),
        _build(SPEC, "bayes", 8, _part(data, slice(100, 200))),
    )
    assert np.abs(plain.occupancy() - whole.occupancy()).max() > 0.1


def test_forgetting_and_none_do_not_merge() -> None:
    a = ResponseGrid(SPEC, SONAR, "bayes", 8, half_life=5.0)
    b = ResponseGrid(SPEC, SONAR, "bayes", 8)
    with pytest.raises(ConfigError, match=r"grid 1 has half_life None, grid 0 has 5\.0"):
        merge(a, b)


# -- frames ---------------------------------------------------------------------------------


def test_bins_rotate_a_quarter_turn_n4() -> None:
    spec = GridSpec(resolution=1.0, shape=(1, 1))
    log_odds = np.arange(4, dtype=np.float32).reshape(4, 1, 1)
    grid = ResponseGrid.from_layers(spec, SONAR, "bayes", {"log_odds": log_odds})
    moved = transform_grid(grid, Transform2D.from_degrees(0.0, 0.0, 90.0))
    # what looked along bin 0 (0..90 deg) now looks along bin 1 (90..180 deg)
    assert moved.layers()["log_odds"][:, 0, 0].tolist() == [3.0, 0.0, 1.0, 2.0]


def test_bins_rotate_a_quarter_turn_n8_and_back() -> None:
    spec = GridSpec(resolution=1.0, shape=(1, 1))
    log_odds = np.arange(8, dtype=np.float32).reshape(8, 1, 1)
    grid = ResponseGrid.from_layers(spec, SONAR, "bayes", {"log_odds": log_odds})
    quarter = Transform2D.from_degrees(0.0, 0.0, 90.0)
    moved = transform_grid(grid, quarter)
    assert moved.layers()["log_odds"][:, 0, 0].tolist() == [6, 7, 0, 1, 2, 3, 4, 5]
    back = transform_grid(moved, quarter.inverse())
    assert back.layers()["log_odds"][:, 0, 0].tolist() == list(range(8))
    eighth = Transform2D.from_degrees(0.0, 0.0, -45.0)
    half = transform_grid(grid, eighth)
    x, y = eighth.apply(0.5, 0.5)
    row, col = half.spec.to_cell(float(x), float(y))
    assert half.layers()["log_odds"][:, row, col].tolist() == [1, 2, 3, 4, 5, 6, 7, 0]


def test_coverage_bits_rotate_with_the_bins() -> None:
    grid = ResponseGrid(GridSpec(resolution=0.1, shape=(30, 30)), SONAR, "bayes", 8)
    grid.update(0.55, 1.55, 0.0, 1.0)
    moved = transform_grid(grid, Transform2D.from_degrees(0.0, 0.0, 90.0))
    row, col = moved.spec.to_cell(-1.55, 1.55)
    assert moved.coverage_bits()[:, row, col].tolist() == [
        False,
        False,
        True,
        False,
        False,
        False,
        False,
        False,
    ]


def _moved_readings(data: tuple[np.ndarray, ...], t: Transform2D) -> tuple[np.ndarray, ...]:
    x, y = t.apply(data[0], data[1])
    return x, y, data[2] + t.yaw, data[3], data[4]


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize(
    ("x", "y", "yaw"),
    [(0.0, 0.0, 90.0), (1.0, -0.35, 180.0), (-0.2, 2.05, 270.0), (0.5, 0.25, 0.0)],
)
def test_exact_transforms_equal_building_in_the_target_frame(
    method: str, x: float, y: float, yaw: float
) -> None:
    data = _readings(200, 8)
    t = Transform2D.from_degrees(x, y, yaw)
    source = _build(SPEC, method, 8, data)
    moved = transform_grid(source, t)
    assert is_exact(SPEC, 8, t, moved.spec)
    direct = _build(moved.spec, method, 8, _moved_readings(data, t))
    _assert_same(moved, direct)
    np.testing.assert_array_equal(moved.hits(), direct.hits())


def test_merge_through_a_transform_equals_the_whole_log() -> None:
    data = _readings(200, 9)
    t = Transform2D.from_degrees(4.0, 0.0, 90.0)  # robot b's frame, a quarter turn off
    a = _build(SPEC, "dempster-shafer", 8, _part(data, slice(0, 100)))
    b_spec = GridSpec.from_bounds(0.0, 0.0, 3.0, 4.0, resolution=0.05)  # in b's frame
    b = _build(
        b_spec, "dempster-shafer", 8, _moved_readings(_part(data, slice(100, 200)), t.inverse())
    )
    merged = merge(a, b, transforms=[None, t])
    whole = _build(merged.spec, "dempster-shafer", 8, data)
    _assert_same(merged, whole)


def test_inexact_transform_loses_but_little() -> None:
    data = _readings(300, 10)
    t = Transform2D.from_degrees(0.0, 0.0, 45.0)
    source = _build(SPEC, "bayes", 8, data)
    moved = transform_grid(source, t)
    assert not is_exact(SPEC, 8, t, moved.spec)
    direct = _build(moved.spec, "bayes", 8, _moved_readings(data, t))
    diff = np.abs(moved.occupancy() - direct.occupancy())
    touched = (direct.coverage() > 0) | (moved.coverage() > 0)
    assert 0.0 < diff[touched].mean() < 0.1  # measured 0.03-0.04 (docs/beyond-the-paper.md)


def test_is_exact_needs_bins_that_land_on_bins() -> None:
    spec = GridSpec(resolution=0.1, shape=(5, 5))
    assert is_exact(spec, 4, Transform2D.from_degrees(0.2, 0.0, 180.0), spec)
    assert not is_exact(spec, 3, Transform2D.from_degrees(0.0, 0.0, 90.0), spec)
    assert not is_exact(spec, 8, Transform2D.from_degrees(0.05, 0.0, 0.0), spec)  # half a cell
    coarse = GridSpec(resolution=0.2, shape=(5, 5))
    assert not is_exact(spec, 8, Transform2D(), coarse)


def test_transform_inverse_round_trip() -> None:
    t = Transform2D(x=1.5, y=-0.5, yaw=0.7)
    x, y = t.inverse().apply(*t.apply(0.3, 2.0))
    assert (float(x), float(y)) == pytest.approx((0.3, 2.0))


# -- errors ---------------------------------------------------------------------------------


def test_mismatched_maps_are_refused() -> None:
    a = ResponseGrid(SPEC, SONAR, "bayes", 8)
    with pytest.raises(
        ConfigError, match=r"grid 1 has method 'dempster-shafer', grid 0 has 'bayes'"
    ):
        merge(a, ResponseGrid(SPEC, SONAR, "dempster-shafer", 8))
    with pytest.raises(ConfigError, match=r"grid 1 has directions n 4, grid 0 has 8"):
        merge(a, ResponseGrid(SPEC, SONAR, "bayes", 4))
    with pytest.raises(ConfigError, match=r"grid 1 has sensor model .*same method, n, sensor"):
        merge(a, ResponseGrid(SPEC, SonarModel(max_range=5.0), "bayes", 8))
    with pytest.raises(ConfigError, match=r"merge: argument 1 is not a ResponseGrid \(str\)"):
        merge(a, "b.npz")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"merge: argument 0 is not a ResponseGrid \(int\)"):
        merge(3)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"merge: no grids given"):
        merge()


def test_grids_off_the_lattice_need_a_transform() -> None:
    a = ResponseGrid(SPEC, SONAR, "bayes", 8)
    shifted = GridSpec(resolution=0.05, shape=SPEC.shape, origin=(0.01, 0.0))
    with pytest.raises(ConfigError, match=r"grid 1 .* is not on the lattice of grid 0.*transform"):
        merge(a, ResponseGrid(shifted, SONAR, "bayes", 8))
    coarse = GridSpec(resolution=0.1, shape=(4, 4))
    with pytest.raises(ConfigError, match=r"expected the same resolution"):
        merge(a, ResponseGrid(coarse, SONAR, "bayes", 8))
    with pytest.raises(ConfigError, match=r"merge: grid 0 .* is not on the lattice of spec"):
        merge(a, spec=shifted)
    with pytest.raises(ConfigError, match=r"union_spec: no grids given"):
        union_spec([])
    # a transform resamples it onto the lattice (one more column for the overhang)
    merged = merge(a, ResponseGrid(shifted, SONAR, "bayes", 8), transforms=[None, Transform2D()])
    assert merged.spec == GridSpec(resolution=0.05, shape=(60, 81), origin=(0.0, 0.0))


def test_transform_arguments_are_checked() -> None:
    a = ResponseGrid(SPEC, SONAR, "bayes", 8)
    with pytest.raises(ConfigError, match=r"got 1 transforms for 2 grids"):
        merge(a, a, transforms=[None])
    with pytest.raises(ConfigError, match=r"source2target must be a Transform2D \(got tuple\)"):
        transform_grid(a, (0.0, 0.0, 0.0))  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"Transform2D: yaw must be a finite number \(got nan\)"):
        Transform2D(yaw=math.nan)


def test_from_layers_checks_its_layers() -> None:
    spec = GridSpec(resolution=1.0, shape=(2, 2))
    w = np.zeros((4, 2, 2), np.float32)
    with pytest.raises(ConfigError, match=r"needs layers \['w_response', 'w_no_response'\]"):
        ResponseGrid.from_layers(spec, SONAR, "dempster-shafer", {"w_response": w})
    layers = {"ev_response": w, "ev_no_response": w, "log_odds": w}
    with pytest.raises(ConfigError, match=r"unknown layers \['log_odds'\]"):
        ResponseGrid.from_layers(spec, SONAR, "winner-take-all", layers)
    with pytest.raises(ConfigError, match=r"layer 'hits' should have shape \(2, 2\)"):
        ResponseGrid.from_layers(spec, SONAR, "bayes", {"log_odds": w, "hits": np.zeros(3)})
    with pytest.raises(ConfigError, match=r"half_life needs the layer 't_last'"):
        ResponseGrid.from_layers(spec, SONAR, "bayes", {"log_odds": w}, half_life=3.0)
    with pytest.raises(ConfigError, match=r"'t_last' is given but half_life is None"):
        ResponseGrid.from_layers(spec, SONAR, "bayes", {"log_odds": w, "t_last": w * 1.0})


def test_merge_is_public() -> None:
    assert respgrid.merge is merge
    assert respgrid.Transform2D is Transform2D


@pytest.mark.parametrize("method", METHODS)
@given(seed=st.integers(0, 10_000), parts=st.integers(2, 4))
def test_any_random_split_in_any_order_merges_to_the_whole(
    method: str, seed: int, parts: int
) -> None:
    data = _readings(60, seed)
    rng = np.random.default_rng(seed)
    label = rng.integers(0, parts, 60)
    whole = _build(SPEC, method, 4, data)
    shards = [_build(SPEC, method, 4, _part(data, label == k)) for k in range(parts)]
    order = rng.permutation(parts)
    _assert_same(merge(*(shards[k] for k in order)), whole)


@pytest.mark.parametrize("method", METHODS)
@given(
    quarter=st.integers(0, 3),
    dx=st.integers(-20, 20),
    dy=st.integers(-20, 20),
    seed=st.integers(0, 1000),
)
def test_exact_transform_and_back_is_the_identity(
    method: str, quarter: int, dx: int, dy: int, seed: int
) -> None:
    grid = _build(SPEC, method, 8, _readings(30, seed), half_life=20.0)
    t = Transform2D.from_degrees(dx * 0.05, dy * 0.05, 90.0 * quarter)
    back = transform_grid(transform_grid(grid, t), t.inverse(), spec=SPEC)
    for name, value in grid.state_arrays().items():
        np.testing.assert_array_equal(back.state_arrays()[name], value)
