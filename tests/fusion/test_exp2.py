"""The vectorised exp2 against hand values and the C library, and forgetting's fast rows
against the cell-by-cell path, bit for bit."""

from __future__ import annotations

import math
import platform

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
from respgrid.fusion import forgetting, get_rule, kernels
from respgrid.fusion.exp2 import EXP2_MIN, exp2, exp2_table
from respgrid.mapping import batching
from respgrid.mapping.mapper import ResponseGrid


def _glibc() -> bool:
    name, version = platform.libc_ver()
    if name != "glibc":
        return False
    major, minor = (int(part) for part in version.split(".")[:2])
    return (major, minor) >= (2, 28)


GLIBC = _glibc()


@numba.njit(cache=True, error_model="numpy")
def _exp2_all(x: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    for i in range(x.shape[0]):  # the loop the kernels run: vectorised
        out[i] = exp2(x[i])


def _exp2(x: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.empty_like(x)
    _exp2_all(np.ascontiguousarray(x, dtype=np.float64), out)
    return out


def test_hand_values() -> None:
    x = np.array([0.0, -0.0, -1.0, -3.0, -0.5, -10.25, -928.0, 5.0, -1e-20, -(2.0**-54)])
    got = _exp2(x)
    want = [1.0, 1.0, 0.5, 0.125, 0.7071067811865476, 2.0**-10 * 2.0**-0.25, 2.0**-928]
    assert got[:5].tolist() == want[:5]
    assert got[5] == pytest.approx(want[5], rel=1e-16)
    assert got[6] == want[6]
    assert got[7] == 32.0
    # |x| < 2 ** -54 is 1.0 + x (1.0); 2 ** -54 itself takes the table path and rounds to 1.
    assert got[8] == 1.0
    assert got[9] == 1.0


def test_table_is_two_to_the_i_over_128() -> None:
    tail, top = exp2_table()
    assert tail.shape == top.shape == (128,)
    assert tail[0] == 0.0
    assert int(top[0]) == int(np.float64(1.0).view(np.uint64))
    # entry 64 is sqrt(2): its bits less 64 << 45, its tail below half an ulp
    assert int(top[64]) + (64 << 45) == int(np.float64(math.sqrt(2.0)).view(np.uint64))
    assert abs(tail[64]) < 2.0**-53
    assert np.all(np.abs(tail) < 2.0**-53)


@pytest.mark.parametrize(
    ("lo", "hi"),
    [(-1.0, 0.0), (-40.0, 0.0), (EXP2_MIN, -EXP2_MIN), (-1e-12, 1e-12), (-1.0 / 256, 1.0 / 256)],
)
def test_matches_the_c_library(lo: float, hi: float) -> None:
    x = np.random.default_rng(17).uniform(lo, hi, 200_000)
    x[:3] = lo, hi, (lo + hi) / 2
    got = _exp2(x)
    lib = np.array([math.exp2(v) for v in x])  # the C library's exp2
    if GLIBC:
        np.testing.assert_array_equal(got.view(np.uint64), lib.view(np.uint64))
    else:  # glibc's algorithm within 0.52 ulp, the platform's within about 1
        assert np.all(np.abs(got - lib) <= 2 * np.spacing(lib))


def test_matches_numba_power_of_two() -> None:
    # What the forgetting kernel computed before, and still computes where it cannot vectorise.
    @numba.njit
    def power(x: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        for i in range(x.shape[0]):
            out[i] = 2.0 ** x[i]

    x = -np.random.default_rng(5).exponential(8.0, 300_000)
    lib = np.empty_like(x)
    power(x, lib)
    got = _exp2(x)
    if GLIBC:
        np.testing.assert_array_equal(got.view(np.uint64), lib.view(np.uint64))
    else:
        assert np.all(np.abs(got - lib) <= 2 * np.spacing(lib))


def test_decay_within_one_float32_ulp_of_the_reference() -> None:
    # The decayed float32 bin with this exp2 against the same formula with numpy's exp2 (the
    # reference factor, decay_factor): at most 1 float32 ulp apart (equal on glibc).
    rng = np.random.default_rng(9)
    count = 200_000
    a = rng.uniform(-40.0, 40.0, count).astype(np.float32)
    prior = np.float64(np.float32(-2.4663034))
    x = -rng.exponential(4.0, count)
    ref = (prior + (a.astype(np.float64) - prior) * forgetting.decay_factor(-x, 1.0)).astype(
        np.float32
    )
    got = (prior + (a.astype(np.float64) - prior) * _exp2(x)).astype(np.float32)
    ulps = np.abs(got.view(np.int32).astype(np.int64) - ref.view(np.int32).astype(np.int64))
    assert int(ulps.max()) <= 1


# The cell-by-cell oracle of the fast rows: every row of every cone through row_spans and
# forgetting._cell (the kernel's exact path, the whole kernel before issue 17).
@numba.njit(cache=True)
def _exact_walk(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: forgetting.ForgettingState,
    decay: forgetting.Decay,
) -> None:
    state_a, state_b, t_last = state
    rows, cols = state_a.shape[1], state_a.shape[2]
    flat = forgetting._Flat(
        state_a.reshape(state_a.size), state_b.reshape(state_b.size), t_last.reshape(t_last.size)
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
        now = forgetting._Now(p[T], decay.half_life, decay.prior, p[D_FRONT], p[D_ARC])
        b = int(p[BIN])
        for row in range(rows):
            dy = oy + (row + 0.5) * res - p[Y]
            for m in range(row_spans(row, geom, grid, cols, spans, 0)):
                for c in range(spans[m, 1], spans[m, 2] + 1):
                    j = (b * rows + row) * cols + c
                    dx = ox + (c + 0.5) * res - p[X]
                    jb = j if method != kernels.BAYES else 0
                    s = math.sqrt(dx * dx + dy * dy)
                    forgetting._cell(method, flat, (j, jb), spans[m, 3] == 1, now, s)


@pytest.mark.parametrize("method", ["bayes", "dempster-shafer", "winner-take-all"])
@pytest.mark.parametrize("directions", [1, 8])
def test_fast_rows_equal_the_cell_by_cell_path_bit_for_bit(method: str, directions: int) -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 3.0, resolution=0.05)
    sonar = SonarModel()
    rng = np.random.default_rng(23)
    count = 400
    t = np.concatenate(
        [
            np.arange(150) * 0.05,  # in order
            rng.permutation(np.arange(150) * 0.05),  # out of order
            np.full(50, 3.0),  # one time stamp for many readings
            np.arange(50) * 500.0,  # ages beyond EXP2_MIN half-lives: the scalar path
        ]
    )
    data = batching.BatchReadings(
        rng.uniform(0.3, 3.7, count),
        rng.uniform(0.3, 2.7, count),
        rng.uniform(-math.pi, math.pi, count),
        np.where(rng.random(count) < 0.1, 20.0, rng.uniform(0.3, 2.5, count)),  # some no echo
        t,
    )
    rule = get_rule(method)
    packing = batching.Packing.for_grid(spec, rule, directions, sonar, forgetting=True)
    params, _ = batching.pack_batch(packing, data)
    grids = [ResponseGrid(spec, sonar, method, directions, half_life=0.5) for _ in range(3)]
    decay = forgetting.Decay(rule.initial(directions)[0], 0.5)
    where = grids[0]._grid_params
    states = [forgetting.ForgettingState(g._a, g._b, g._t_last) for g in grids]
    _exact_walk(rule.code, params, where, states[0], decay)
    layers = kernels.Layers(grids[1]._coverage, grids[1]._hits, False, False)
    forgetting.apply_forgetting(rule.code, params, where, states[1], layers, decay)
    layers = kernels.Layers(grids[2]._coverage, grids[2]._hits, False, False)
    threads = kernels.Threads(2, 16)
    forgetting.apply_forgetting_parallel(
        rule.code, params, where, states[2], layers, decay, threads
    )
    assert np.isfinite(states[0].t_last).any()
    for fast in states[1:]:
        for want, got in zip(states[0], fast, strict=True):
            assert want.tobytes() == got.tobytes()
