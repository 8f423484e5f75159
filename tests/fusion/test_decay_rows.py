"""Forgetting's decay by time scales: the factor against ``decay_factor``, the decayed values
against the reference kernel's exact factor (per step and over many steps), the epochs, and
the fast rows against the cell-by-cell path, bit for bit."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from numpy.typing import NDArray

from respgrid.core.cone import Cone, cone_setup, row_spans
from respgrid.core.grid import GridSpec
from respgrid.core.params import (
    BIN,
    COS_A,
    COS_B,
    D_ARC,
    D_FRONT,
    FRONT_INCLUSIVE,
    R_FRONT,
    R_OUTER,
    RMIN,
    SIN_A,
    SIN_B,
    T,
    X,
    Y,
)
from respgrid.core.sonar import SonarModel
from respgrid.fusion import decay_rows, forgetting, get_rule, kernels
from respgrid.fusion.decay_rows import EPOCH_HALF_LIVES, reading_now, time_scale, time_scales
from respgrid.fusion.forgetting import decay_factor
from respgrid.mapping import batching
from respgrid.mapping.mapper import ResponseGrid

METHODS = ("bayes", "dempster-shafer", "winner-take-all")


@numba.njit(cache=True)
def _factors(
    t_last: NDArray[np.float64], t: NDArray[np.float64], half_life: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """The kernel's factor of each bin ``t_last[i]`` for a reading at ``t[i]``, and whether
    the bin takes the exact factor instead."""
    out = np.empty(t.size)
    exact = np.empty(t.size, dtype=np.bool_)
    for i in range(t.size):
        now = reading_now(t[i], half_life, 0.0, (0.0, 0.0))
        exact[i] = decay_rows._exact(t_last[i], now)
        out[i] = decay_rows._by_scale(t_last[i], time_scale(t_last[i], half_life), now)
    return out, exact


def _ulps32(a: NDArray[np.float32], b: NDArray[np.float32]) -> NDArray[np.int64]:
    return np.abs(a.view(np.int32).astype(np.int64) - b.view(np.int32).astype(np.int64))


@pytest.mark.parametrize(
    ("start", "half_life"), [(0.0, 30.0), (1.7e9, 30.0), (-5e4, 0.7), (1.7e9, 0.01)]
)
def test_factor_within_a_few_float64_ulps_of_decay_factor(start: float, half_life: float) -> None:
    rng = np.random.default_rng(3)
    t = start + rng.uniform(0.0, 200.0 * half_life, 200_000)
    t_last = t - rng.exponential(3.0 * half_life, t.size)
    t_last[:3] = t[:3]  # no age
    got, exact = _factors(t_last, t, half_life)
    want = decay_factor(t - t_last, half_life)
    fast = ~exact
    assert fast.mean() > 0.999  # ages below an epoch take the multiply
    ulps = np.abs(got[fast] - want[fast]) / np.spacing(want[fast])
    assert ulps.max() <= 64  # measured: 43 at most, 4.3 on average
    assert np.all(got <= 1.0)
    # no age: within an ulp of 1 (the kernel does not decay a bin updated at the same time)
    assert np.all(got[:3] >= 1.0 - 2.0**-52)


def test_decayed_values_within_one_float32_ulp_of_the_exact_factor() -> None:
    rng = np.random.default_rng(9)
    t = rng.uniform(0.0, 1e4, 400_000)
    t_last = t - rng.exponential(20.0, t.size)
    got_f, _ = _factors(t_last, t, 10.0)
    want_f = decay_factor(t - t_last, 10.0)
    for prior, v in (
        (np.float64(np.float32(-2.4663034)), rng.uniform(-40.0, 40.0, t.size)),
        (0.0, rng.exponential(5.0, t.size)),
    ):
        v32 = v.astype(np.float32).astype(np.float64)
        got = (prior + (v32 - prior) * got_f).astype(np.float32)
        want = (prior + (v32 - prior) * want_f).astype(np.float32)
        assert int(_ulps32(got, want).max()) <= 1


def test_epochs_tile_time_and_the_scale_is_the_power_within_one() -> None:
    h = 0.25
    span = EPOCH_HALF_LIVES * h
    for k in (-3.0, -1.0, 0.0, 1.0, 7.0, 1e9):
        start = k * span
        below = np.nextafter(start, -np.inf)
        assert time_scale(start, h) == 1.0
        # the last time of the epoch before: 2 ** 32 less an ulp of the time (1e-6 s at 8e9 s)
        assert time_scale(below, h) == pytest.approx(2.0**EPOCH_HALF_LIVES, rel=1e-5)
        assert time_scale(below, h) <= 2.0**EPOCH_HALF_LIVES
    assert time_scale(-math.inf, h) == 0.0  # never updated
    assert time_scale(1e300, h) == 0.0  # no epoch: the exact factor serves
    grid = np.array([[[-math.inf, 0.0], [4.5, 1e300]]])
    np.testing.assert_array_equal(time_scales(grid, h), [[[0.0, 1.0], [2.0**18, 0.0]]])


def test_times_without_an_epoch_take_the_exact_factor() -> None:
    h, t = 1.0, 1e300
    now = reading_now(t, h, 0.0, (0.0, 0.0))
    assert (now.e_cur, now.e_prev, now.g) == (t, t, 0.0)
    assert decay_rows._exact(np.nextafter(t, 0.0), now)
    assert not decay_rows._exact(t, now)
    assert not decay_rows._exact(-math.inf, now)


# The exact factor per bin, as the kernel computed it before the time scales (the reference of
# the 1-ulp claim): cell() with 2 ** (-(t - t_last) / h) for every bin.
@numba.njit(cache=True)
def _reference_cell(
    method: int,
    arrays: tuple[NDArray[np.float32], ...],
    t_last: NDArray[np.float64],
    j: tuple[int, int],
    arc: bool,
    now: decay_rows.Now,
    s: float,
) -> None:
    fa, fb = arrays
    ja, jb = j
    tl = t_last[ja]
    scale = 1.0
    if now.t >= tl:
        if now.t > tl:
            f = 0.0 if tl == -math.inf else 2.0 ** (-(now.t - tl) / now.half_life)
            fa[ja] = np.float32(now.prior + (np.float64(fa[ja]) - now.prior) * f)
            if method != kernels.BAYES:
                fb[jb] = np.float32(np.float64(fb[jb]) * f)
            t_last[ja] = now.t
    else:
        scale = 2.0 ** (-(tl - now.t) / now.half_life)
    if method == kernels.BAYES:
        fa[ja] += np.float32(scale * (now.d_arc if arc else now.d_front))
    elif method == kernels.DEMPSTER_SHAFER:
        if arc:
            fa[ja] += np.float32(scale * now.d_arc)
        else:
            fb[jb] += np.float32(scale * now.d_front)
    else:
        ev = np.float32(scale / s)
        if arc:
            fa[ja] = max(fa[ja], ev)
        else:
            fb[jb] = max(fb[jb], ev)


# Every row of every cone through row_spans: with decay_rows.cell (the kernel's exact path)
# or with _reference_cell.
@numba.njit(cache=True)
def _walk(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: forgetting.ForgettingState,
    decay: forgetting.Decay,
    reference: bool,
) -> None:
    state_a, state_b, t_last, scale = state
    rows, cols = state_a.shape[1], state_a.shape[2]
    flat = decay_rows.Flat(
        state_a.reshape(state_a.size),
        state_b.reshape(state_b.size),
        t_last.reshape(t_last.size),
        scale.reshape(scale.size),
    )
    geom = np.empty(32, dtype=np.float64)
    spans = np.empty((4, 4), dtype=np.int64)
    ox, oy, res = grid[0], grid[1], grid[2]
    for i in range(params.shape[0]):
        p = params[i]
        cone = Cone(
            p[X],
            p[Y],
            p[COS_A],
            p[SIN_A],
            p[COS_B],
            p[SIN_B],
            p[RMIN],
            p[R_FRONT],
            p[R_OUTER],
            p[FRONT_INCLUSIVE],
        )
        cone_setup(cone, grid, rows, geom)
        now = reading_now(p[T], decay.half_life, decay.prior, (p[D_FRONT], p[D_ARC]))
        b = int(p[BIN])
        for row in range(rows):
            dy = oy + (row + 0.5) * res - p[Y]
            for m in range(row_spans(row, geom, grid, cols, spans, 0)):
                for c in range(spans[m, 1], spans[m, 2] + 1):
                    j = (b * rows + row) * cols + c
                    dx = ox + (c + 0.5) * res - p[X]
                    jb = j if method != kernels.BAYES else 0
                    s = math.sqrt(dx * dx + dy * dy)
                    arc = spans[m, 3] == 1
                    if reference:
                        _reference_cell(method, (flat.a, flat.b), flat.t, (j, jb), arc, now, s)
                    else:
                        decay_rows.cell(method, flat, (j, jb), arc, now, s)


def _setup(
    method: str, directions: int, times: NDArray[np.float64], seed: int, half_life: float
) -> tuple[NDArray[np.float64], list[ResponseGrid], forgetting.Decay, NDArray[np.float64]]:
    spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 3.0, resolution=0.05)
    sonar = SonarModel()
    rng = np.random.default_rng(seed)
    count = times.size
    data = batching.BatchReadings(
        rng.uniform(0.3, 3.7, count),
        rng.uniform(0.3, 2.7, count),
        rng.uniform(-math.pi, math.pi, count),
        np.where(rng.random(count) < 0.1, 20.0, rng.uniform(0.3, 2.5, count)),  # some no echo
        times,
    )
    rule = get_rule(method)
    packing = batching.Packing.for_grid(spec, rule, directions, sonar, forgetting=True)
    params, _ = batching.pack_batch(packing, data)
    grids = [ResponseGrid(spec, sonar, method, directions, half_life=half_life) for _ in range(3)]
    decay = forgetting.Decay(rule.initial(directions)[0], half_life)
    return params, grids, decay, grids[0]._grid_params


def _state(grid: ResponseGrid) -> forgetting.ForgettingState:
    return forgetting.ForgettingState(grid._a, grid._b, grid._t_last, grid._t_scale)


def _no_layers(grid: ResponseGrid) -> kernels.Layers:
    return kernels.Layers(grid._coverage, grid._hits, False, False)


@pytest.mark.parametrize("method", METHODS)
def test_each_step_within_one_float32_ulp_of_the_exact_factor(method: str) -> None:
    # From the same state, one reading by the kernel and by the exact factor: the layers at
    # most 1 float32 ulp apart, the times equal. Over the whole run (each side from its own
    # state) the rounding differences stay within a few ulps.
    rng = np.random.default_rng(5)
    times = np.sort(rng.uniform(0.0, 60.0, 300))
    params, (kernel, ref, alone), decay, where = _setup(method, 8, times, 5, 4.0)
    worst_step = 0
    for i in range(params.shape[0]):
        one = params[i : i + 1]
        # state_arrays() gives copies: the reference takes the kernel's own arrays
        for mine, theirs in zip(_state(kernel), _state(ref), strict=True):
            if mine is not None:
                theirs[...] = mine
        forgetting.apply_forgetting(
            kernel._rule.code, one, where, _state(kernel), _no_layers(kernel), decay
        )
        _walk(ref._rule.code, one, where, _state(ref), decay, True)
        _walk(alone._rule.code, one, where, _state(alone), decay, True)
        for name, value in kernel.state_arrays().items():
            if value.dtype == np.float32:
                worst_step = max(worst_step, int(_ulps32(value, ref.state_arrays()[name]).max()))
            else:
                np.testing.assert_array_equal(value, ref.state_arrays()[name])
    assert worst_step <= 1
    for name, value in kernel.state_arrays().items():
        if value.dtype == np.float32:
            assert int(_ulps32(value, alone.state_arrays()[name]).max()) <= 4


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("directions", [1, 8])
def test_fast_rows_equal_the_cell_by_cell_path_bit_for_bit(method: str, directions: int) -> None:
    rng = np.random.default_rng(23)
    t = np.concatenate(
        [
            np.arange(150) * 0.05,  # in order
            rng.permutation(np.arange(150) * 0.05),  # out of order: the exact factor
            np.full(50, 3.0),  # one time stamp for many readings
            np.arange(50) * 500.0,  # ages beyond two epochs: the exact factor
        ]
    )
    params, grids, decay, where = _setup(method, directions, t, 23, 0.5)
    code = grids[0]._rule.code
    states = [_state(g) for g in grids]
    _walk(code, params, where, states[0], decay, False)
    forgetting.apply_forgetting(code, params, where, states[1], _no_layers(grids[1]), decay)
    threads = kernels.Threads(2, 16)
    forgetting.apply_forgetting_parallel(
        code, params, where, states[2], _no_layers(grids[2]), decay, threads
    )
    assert np.isfinite(states[0].t_last).any()
    for fast in states[1:]:
        for want, got in zip(states[0], fast, strict=True):
            assert want.tobytes() == got.tobytes()
    # The scales the kernel kept are those of its times, as a loaded grid computes them.
    np.testing.assert_array_equal(states[1].scale, time_scales(states[1].t_last, 0.5))


def test_a_row_blocks_first_loops_by_hand() -> None:
    # Bayes, prior 0, half-life 2 s; every bin 1.0 as of t_last = 0 (time scale 1). A
    # reading at t = 2 halves it (factor 2 ** -1), then adds -0.25 in front, 0.75 on the arc.
    # Row 0: cells 1..4, front 1..2, cell 3 unseen; row 1 empty; row 2: cells 0..2 on the
    # arc, cell 1 updated at t = 5 (later than the reading: left for the exact factor).
    cols = 10
    a = np.ones(3 * cols, dtype=np.float32)
    t_last = np.zeros(3 * cols)
    t_last[2 * cols + 1] = 5.0
    g = time_scales(t_last, 2.0)
    flat = decay_rows.Flat(a, np.zeros(1, dtype=np.float32), t_last, g)
    rows = np.zeros((7, 16), dtype=np.int32)  # status, lo, hi, front lo, hi, unseen lo, hi
    rows[:, 0] = (1, 1, 4, 1, 2, 3, 3)
    rows[:, 2] = (1, 0, 2, 0, -1, 0, -1)
    left = np.full(16, -1, dtype=np.int64)
    now = reading_now(2.0, 2.0, 0.0, (-0.25, 0.75))
    block = decay_rows.Block(rows, 3, 0, 0, cols, left)
    assert decay_rows.bayes_rows(flat, block, now) == 1
    assert left[:3].tolist() == [0, 0, 1]
    want = np.ones(3 * cols, dtype=np.float32)
    want[[1, 2]] = 0.25
    want[[4, 20, 22]] = 1.25
    np.testing.assert_array_equal(a, want)
    moved = [1, 2, 4, 20, 22]
    want_t = np.zeros(3 * cols)
    want_t[moved] = 2.0
    want_t[21] = 5.0
    np.testing.assert_array_equal(t_last, want_t)
    np.testing.assert_array_equal(g, time_scales(want_t, 2.0))  # 2 ** (2 / 2) where moved
    assert g[1] == 2.0
