"""The kernels' numpy twin (cold starts) against the compiled kernels, bit for bit, and the
dispatch that chooses between them."""

from __future__ import annotations

import math
import os
import subprocess
import sys
import textwrap
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numba
import numpy as np
import pytest

from respgrid import ConfigError, GridSpec, ReadingError, ResponseGrid, SonarModel
from respgrid.core.params import FORGETTING_COLUMNS, PARAM_COLUMNS
from respgrid.fusion import dispatch, get_rule, kernels, numpy_path
from respgrid.mapping import batching
from respgrid.mapping.tiles import TiledGrid

METHODS = ("bayes", "dempster-shafer", "winner-take-all")
SPEC = GridSpec.from_bounds(-0.3, 0.2, 5.7, 5.2, resolution=0.05)
MODELS = (
    SonarModel(max_range=5.0),
    SonarModel(beam_width=0.6, max_range=3.0, min_range=0.3, alpha="per-cell"),
    SonarModel(max_range=4.0, no_echo="ignore", tol=0.12),
)
FAINT = SonarModel(alpha=1e-60)  # a Dempster-Shafer weight 0 in float32: bits kept


def _readings(count: int, seed: int, n: int) -> dict[str, np.ndarray]:
    """Poses in and around SPEC; ranges of every kind (echoes, no echo as inf and beyond
    max_range, NaN, negative, below min_range), angles on bin edges and far from 0, edges
    along the rows (the exact path), sensors on cell centres; times."""
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.5, 7.0, count)
    y = rng.uniform(-1.0, 6.5, count)
    theta = rng.uniform(-7.0, 7.0, count)
    r = rng.uniform(0.0, 5.5, count)
    pick = rng.random(count)
    r[pick < 0.08] = np.inf
    r[(pick >= 0.08) & (pick < 0.10)] = np.nan
    r[(pick >= 0.10) & (pick < 0.12)] = -0.5
    r[(pick >= 0.12) & (pick < 0.14)] = 0.05
    x[(pick >= 0.14) & (pick < 0.15)] = np.inf
    edges = (pick >= 0.15) & (pick < 0.25)
    theta[edges] = rng.integers(-2 * n, 2 * n, edges.sum()) * (2 * math.pi / n)
    theta[(pick >= 0.25) & (pick < 0.27)] = 1e4 + rng.random()
    # beam edges at 0 or pi: edge b = theta - half horizontal
    level = (pick >= 0.27) & (pick < 0.31)
    theta[level] = 0.5 * MODELS[0].beam_width + rng.integers(0, 2, level.sum()) * math.pi
    centred = (pick >= 0.31) & (pick < 0.36)
    x[centred] = SPEC.origin[0] + (rng.integers(0, SPEC.cols, centred.sum()) + 0.5) * 0.05
    y[centred] = SPEC.origin[1] + (rng.integers(0, SPEC.rows, centred.sum()) + 0.5) * 0.05
    t = np.cumsum(rng.uniform(0.0, 0.1, count))
    return {"x": x, "y": y, "theta": theta, "r": r, "t": t}


def _sonars(count: int, seed: int) -> list[SonarModel]:
    picks = np.random.default_rng(seed).integers(0, len(MODELS), count)
    return [MODELS[i] for i in picks]


def _fed(grid: ResponseGrid | TiledGrid, readings: dict[str, np.ndarray], seed: int) -> Any:
    """Three batches (one model, one per reading, the default) and single updates."""
    count = readings["x"].shape[0]
    cut = (count // 3, 2 * count // 3)
    summaries = []
    for part, sonar in (
        (slice(0, cut[0]), MODELS[1]),
        (slice(cut[0], cut[1]), _sonars(cut[1] - cut[0], seed)),
        (slice(cut[1], count - 20), None),
    ):
        piece = {k: v[part] for k, v in readings.items()}
        summaries.append(grid.update_many(**piece, sonar=sonar))
    for i in range(count - 20, count):
        one = {k: float(v[i]) for k, v in readings.items()}
        try:
            grid.update(**one, sonar=MODELS[i % len(MODELS)])
        except ReadingError:
            summaries.append(("refused", i))
    return summaries


def _observed(grid: ResponseGrid | TiledGrid) -> dict[str, Any]:
    """Everything a user reads of a grid."""
    out: dict[str, Any] = dict(grid.state_arrays())
    out["occupancy"] = grid.occupancy()
    if grid.has_coverage:
        out["coverage"] = grid.coverage()
    if isinstance(grid, ResponseGrid):
        out.update(grid.layers())
        out["responses"] = grid.responses()
        if grid.has_hits:
            out["hits()"] = grid.hits()
        out["counts"] = np.array([grid.used, grid.skipped, grid.clipped])
    else:
        out["counts"] = np.array([grid.used, grid.skipped, len(grid.tiles)])
    out["time"] = np.array([np.nan if grid.time is None else grid.time])
    return out


def assert_bitwise_equal(got: dict[str, Any], want: dict[str, Any]) -> None:
    assert got.keys() == want.keys()
    for key, value in want.items():
        g, w = np.asarray(got[key]), np.asarray(value)
        assert g.dtype == w.dtype, key
        assert g.shape == w.shape, key
        assert np.array_equal(g.view(np.uint8), w.view(np.uint8)), key


def _both(make: Any, readings: dict[str, np.ndarray], seed: int) -> None:
    """The same build with the numpy twin and with the compiled kernels: equal bits."""
    results = []
    for mode in ("always", "never"):
        with dispatch.numpy_kernels(mode):
            grid = make()
            summaries = _fed(grid, readings, seed)
            results.append((summaries, _observed(grid)))
    assert results[0][0] == results[1][0]
    assert_bitwise_equal(results[0][1], results[1][1])


@pytest.mark.parametrize("layers", [(True, False), (False, True), (True, True)])
@pytest.mark.parametrize("n", [1, 8, 16])
@pytest.mark.parametrize("method", METHODS)
def test_fixed_grid_equals_the_compiled_kernels(
    method: str, n: int, layers: tuple[bool, bool]
) -> None:
    seed = 100 * n + METHODS.index(method)
    readings = _readings(240, seed, n)

    def make() -> ResponseGrid:
        return ResponseGrid(SPEC, MODELS[0], method, n, coverage=layers[0], hits=layers[1])

    _both(make, readings, seed)


@pytest.mark.parametrize("n", [1, 8, 16])
@pytest.mark.parametrize("method", METHODS)
def test_unbounded_tiled_grid_equals_the_compiled_kernels(method: str, n: int) -> None:
    seed = 200 + 10 * n + METHODS.index(method)
    readings = _readings(240, seed, n)

    def make() -> TiledGrid:
        return TiledGrid(0.05, MODELS[0], method, n, tile_cells=24, origin=(0.01, -0.02))

    _both(make, readings, seed)


@pytest.mark.parametrize("method", ["dempster-shafer", "winner-take-all"])
def test_kept_coverage_bits_equal_the_compiled_kernels(method: str) -> None:
    # A batch whose weight rounds to 0 makes the grid keep explicit bits, which the kernels
    # then write for every method.
    readings = _readings(120, 7, 8)
    results = []
    for mode in ("always", "never"):
        with dispatch.numpy_kernels(mode):
            grid = ResponseGrid(SPEC, MODELS[0], method, 8, hits=True)
            grid.update_many(
                readings["x"][:10],
                readings["y"][:10],
                readings["theta"][:10],
                readings["r"][:10],
                sonar=FAINT,
            )
            grid.update_many(readings["x"], readings["y"], readings["theta"], readings["r"])
            results.append(_observed(grid))
    assert_bitwise_equal(results[0], results[1])


def test_a_paper_run_equals_the_compiled_kernels() -> None:
    from respgrid.sim import simulate

    run = simulate("paper-lab", rng=3).readings
    for method in METHODS:
        results = []
        for mode in ("always", "never"):
            with dispatch.numpy_kernels(mode):
                grid = TiledGrid(0.04, method=method, directions=8)
                grid.update_many(run.x, run.y, run.theta, run.r)
                results.append(_observed(grid))
        assert_bitwise_equal(results[0], results[1])


@pytest.mark.parametrize("forget", [False, True])
@pytest.mark.parametrize("no_echo", ["free", "ignore"])
def test_packing_equals_the_compiled_packing(no_echo: str, forget: bool) -> None:
    count = 3000
    rd = _readings(count, 11, 8)
    rd["t"][::17] = np.nan
    rd["t"][5::23] = np.inf
    sonar = SonarModel(no_echo=no_echo, max_range=4.0)
    picks = np.random.default_rng(3).integers(0, 3, count)
    models = np.stack(
        [
            batching.resolve(batching.Packing.for_grid(SPEC, get_rule("bayes"), 8, sonar), m).model[
                0
            ]
            for m in (sonar, *MODELS[1:])
        ]
    )
    arrays = kernels.ReadingArrays(
        rd["x"],
        rd["y"],
        rd["theta"],
        rd["r"],
        rd["t"] if forget else np.empty(0),
        np.linspace(-0.4, 3.0, count),
    )
    for of in (np.empty(0, dtype=np.int64), picks.astype(np.int64)):
        grid = kernels.PackGrid(8, np.array(SPEC.bounds))
        width = len(FORGETTING_COLUMNS) if forget else len(PARAM_COLUMNS)
        out = [np.full((count, width), np.nan) for _ in range(2)]
        got = numpy_path.fill_params(arrays, kernels.Models(models, of), grid, out[0])
        want = kernels.fill_params(arrays, kernels.Models(models, of), grid, out[1])
        assert got == tuple(int(v) for v in want)
        assert 0 < got[0] < count
        assert got[1] > 0
        assert np.array_equal(out[0][: got[0]].view(np.uint64), out[1][: got[0]].view(np.uint64))
        assert numpy_path.count_beyond(out[0][: got[0]], grid.bounds) == got[1]


def test_packing_a_batch_of_nothing_kept() -> None:
    nan = np.full(3, np.nan)
    arrays = kernels.ReadingArrays(nan, nan, nan, nan, np.empty(0), nan)
    models = kernels.Models(np.zeros((1, 8)), np.empty(0, dtype=np.int64))
    grid = kernels.PackGrid(8, np.array(SPEC.bounds))
    assert numpy_path.fill_params(arrays, models, grid, np.empty((3, 15))) == (0, 0)


@pytest.mark.parametrize(
    ("reading", "status"),
    [
        ((1.0, 1.0, 0.3, 2.0, math.nan), kernels.KEPT),
        ((1.0, 1.0, 0.3, math.inf, math.nan), kernels.KEPT),
        ((1.0, 1.0, 0.3, 9.0, math.nan), kernels.KEPT),
        ((-3.0, 1.0, 0.3, 9.0, math.nan), kernels.KEPT),  # reaches off the grid
        ((math.nan, 1.0, 0.3, 2.0, math.nan), kernels.BAD_POSE),
        ((1.0, 1.0, math.inf, math.nan, math.nan), kernels.BAD_POSE),
        ((1.0, 1.0, 0.3, math.nan, math.nan), kernels.BAD_RANGE),
        ((1.0, 1.0, 0.3, 0.01, math.nan), kernels.BAD_RANGE),
        ((1.0, 1.0, 0.3, 2.0, math.inf), kernels.BAD_TIME),
    ],
)
@pytest.mark.parametrize("no_echo", ["free", "ignore"])
def test_single_packing_equals_the_compiled_one(
    reading: tuple[float, ...], status: int, no_echo: str
) -> None:
    sonar = SonarModel(no_echo=no_echo, max_range=6.0)
    forget = status == kernels.BAD_TIME
    packing = batching.Packing.for_grid(SPEC, get_rule("bayes"), 8, sonar, forgetting=forget)
    model = batching.resolve(packing, sonar).model
    results = []
    for mode in ("always", "never"):
        out = np.full((1, packing.width), np.nan)
        with dispatch.numpy_kernels(mode):
            got = dispatch.pack_one(*reading, 0.7, model, 8, packing.bounds, out)
        results.append((got, out.copy()))
    assert results[0][0] == results[1][0]
    if no_echo == "ignore" and status == kernels.KEPT and reading[3] >= 6.0:
        status = kernels.IGNORED
    assert results[0][0][0] == status
    if status == kernels.KEPT:
        assert np.array_equal(results[0][1].view(np.uint64), results[1][1].view(np.uint64))


# -- the dispatch ---------------------------------------------------------------------------


@pytest.fixture
def auto() -> Iterator[None]:
    """The default setting, as a new process has it."""
    dispatch.reset()
    with dispatch.numpy_kernels("auto"):
        yield
    dispatch.reset()


def test_an_entry_neither_compiled_nor_cached_serves_its_budget_in_numpy(auto: None) -> None:
    @numba.njit(cache=False)
    def entry(a: np.ndarray) -> float:
        return float(a.sum())

    args = (np.ones(3),)
    budget = dispatch.BUDGETS["update"]
    assert not dispatch.compiled(entry, args, budget - 10, "update")
    assert not dispatch.compiled(entry, args, 10, "update")
    assert not entry.signatures  # nothing compiled so far
    assert dispatch.compiled(entry, args, 1, "update")  # past the budget: compile
    assert dispatch.compiled(entry, args, 1, "update")
    with dispatch.numpy_kernels("always"):
        assert not dispatch.compiled(entry, args, 1, "update")


def test_a_batch_larger_than_the_budget_compiles_at_once(auto: None) -> None:
    @numba.njit(cache=False)
    def entry(a: np.ndarray) -> float:
        return float(a.sum())

    assert dispatch.compiled(entry, (np.ones(3),), dispatch.BUDGETS["packing"] + 1, "packing")


def test_an_entry_compiled_in_this_process_runs_compiled(auto: None) -> None:
    @numba.njit(cache=False)
    def entry(a: np.ndarray) -> float:
        return float(a.sum())

    entry(np.ones(3))
    assert dispatch.compiled(entry, (np.ones(3),), 1, "update")
    with dispatch.numpy_kernels("never"):
        assert dispatch.compiled(entry, (np.ones(3),), 10**9, "update")


def test_a_cold_small_build_compiles_nothing_and_a_cached_entry_loads(tmp_path: Path) -> None:
    # Two new processes with a fresh numba cache. The first builds a small map cold (nothing
    # compiled) and then compiles count_beyond into the cache; the second finds it there.
    script = textwrap.dedent(
        """
        import sys
        import numpy as np
        from numba.core import event
        compiled = []
        depth = [0]
        class Listener(event.Listener):
            def on_start(self, ev):
                if depth[0] == 0:
                    compiled.append(ev.data["dispatcher"].py_func.__name__)
                depth[0] += 1
            def on_end(self, ev):
                depth[0] -= 1
        event.register("numba:compile", Listener())
        from respgrid import GridSpec, ResponseGrid
        from respgrid.fusion import dispatch, kernels
        from respgrid.mapping.tiles import TiledGrid
        rows = np.zeros((4, 15))
        bounds = np.array([0.0, 0.0, 1.0, 1.0])
        if sys.argv[1] == "first":
            grid = TiledGrid(0.05, tile_cells=16)
            grid.update_many([0.5, 1.0], [0.5, 0.2], [0.3, 2.0], [1.5, np.inf])
            grid.update(0.2, 0.2, 1.0, 0.7)
            spec = GridSpec.from_bounds(0.0, 0.0, 2.0, 2.0, resolution=0.05)
            ResponseGrid(spec).update_many([0.5], [0.5], [0.3], [1.5])
            assert grid.used == 3, grid.used
            assert compiled == [], compiled
            kernels.count_beyond(rows, bounds)
            assert compiled == ["count_beyond"], compiled
        else:
            assert dispatch.compiled(kernels.count_beyond, (rows, bounds), 1, "count_beyond")
            assert kernels.count_beyond.signatures and compiled == [], compiled
        """
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path), "RESPGRID_NUMPY_KERNELS": "auto"}
    for step in ("first", "second"):
        done = subprocess.run(
            [sys.executable, "-c", script, step], env=env, capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr[-2000:]


def test_the_setting_is_checked(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(
        ConfigError, match=r"must be one of auto, never, always \(got 'sometimes'\)"
    ):
        dispatch.set_numpy_kernels("sometimes")
    monkeypatch.setenv(dispatch.ENV_VAR, "fast")
    dispatch.reset()
    try:
        with pytest.raises(
            ConfigError,
            match=r"the environment variable RESPGRID_NUMPY_KERNELS must be one of auto, "
            r"never, always \(got 'fast'\)",
        ):
            dispatch.numpy_kernels_mode()
    finally:
        monkeypatch.undo()
        dispatch.reset()
    assert dispatch.numpy_kernels_mode() == os.environ.get(dispatch.ENV_VAR, "auto")


def test_an_update_entry_whose_sibling_is_compiled_compiles_at_once(
    auto: None, monkeypatch: pytest.MonkeyPatch
) -> None:
    @numba.njit(cache=False)
    def entry(a: np.ndarray) -> float:
        return float(a.sum())

    @numba.njit(cache=False)
    def other(a: np.ndarray) -> float:
        return float(a.sum())

    other(np.ones(3))
    monkeypatch.setattr(kernels, "sibling", lambda e: other if e is entry else None)
    assert dispatch.compiled(entry, (np.ones(3),), 1, "update")


def test_the_serial_and_parallel_entries_of_a_variant_are_siblings() -> None:
    state = kernels.State(np.zeros((8, 4, 4), np.float32), np.zeros((1, 1, 1), np.float32))
    layers = kernels.Layers(np.zeros((1, 4, 4), np.uint8), np.zeros((1, 1), np.uint32), True, False)
    params, grid = np.zeros((0, 15)), np.array([0.0, 0.0, 0.1])
    serial = kernels.serial_call(kernels.BAYES, params, grid, state, layers)[0]
    threads = kernels.Threads(2, 16)
    parallel = kernels.parallel_call(kernels.BAYES, params, grid, state, layers, threads)[0]
    assert kernels.sibling(serial) is parallel
    assert kernels.sibling(parallel) is serial
    assert kernels.sibling(kernels.count_beyond) is None
