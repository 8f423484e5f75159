"""respgrid's benchmark suite: every method and n against its peers, in one run.

Prints a table and writes JSON. Workloads (20 degree beam, 4 cm cells, r uniform 1-5 m
unless simulated):

- W1: the paper's 1,440 readings (the simulated ``paper-lab``), 10 x 10 m;
- W2: 100,000 random readings in the same 10 x 10 m map;
- W3: 1,000,000 readings over a 100 x 100 m simulated office (``office_world(16, 5)``,
  cached after the first run), or random readings there without the simulator;
- streaming: one ``ResponseGrid.update`` call per reading at r = 5 m, median and p99.

Baselines measured in the same run and printed as ratios: the reference implementation
(a few readings), a vectorised numpy implementation, adds over precomputed intervals (the
practical ceiling) and MRPT 2.5 through ``benchmarks/mrpt/`` where it is installed. Every
fast result is first checked against the reference (and the numpy baseline against the
fast kernel) on the same input, so a fast wrong kernel cannot report a figure. Timings
are medians over repeats; the machine may be shared, so rerun before trusting a ratio.

Run: ``python benchmarks/run.py [--quick] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
import tracemalloc
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import baselines
import coldstart
from respgrid import ConfigError, GridSpec, ResponseGrid, SonarModel, TiledGrid
from respgrid.fusion import dispatch, get_rule
from respgrid.fusion.reference import ReferenceGrid
from respgrid.io.readings import Readings, write_readings_csv
from respgrid.mapping import batching
from respgrid.mapping import mapper as respgrid_mapper

METHODS = ("bayes", "dempster-shafer", "winner-take-all")
DIRECTIONS = (1, 8, 16)
RES = 0.04
SONAR = SonarModel()  # 20 degree beam, 10 m max range, 0.1 m min range
CACHE = Path(os.environ.get("RESPGRID_BENCH_CACHE", Path.home() / ".cache" / "respgrid-bench"))
Arrays = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]


# -- workloads --------------------------------------------------------------------------------


def random_readings(count: int, size: float, seed: int) -> Arrays:
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(0.0, size, count),
        rng.uniform(0.0, size, count),
        rng.uniform(-math.pi, math.pi, count),
        rng.uniform(1.0, 5.0, count),
    )


def w1_readings() -> tuple[Arrays, str, float | None]:
    try:
        from respgrid.sim import simulate
    except ImportError as exc:
        return random_readings(1440, 10.0, 1), f"random (no simulator: {exc})", None
    simulate("paper-lab", rng=0)  # compile outside the timing
    start = time.perf_counter()
    run = simulate("paper-lab", rng=1)
    seconds = time.perf_counter() - start
    r = run.readings
    return (r.x, r.y, r.theta, r.r), "simulated paper-lab (rotating rig)", seconds


def w3_readings(count: int) -> tuple[Arrays, str, float | None]:
    path = CACHE / f"w3-office-16x5-{count}.npz"
    if path.is_file():
        data = np.load(path)
        arrays = (data["x"], data["y"], data["theta"], data["r"])
        return arrays, f"simulated office 16 x 5 (cached {path})", float(data["seconds"])
    try:
        from respgrid.core.progress import Progress
        from respgrid.sim import Trajectory, simulate
        from respgrid.sim.generate import office_world
    except ImportError as exc:
        return random_readings(count, 100.0, 3), f"random (no simulator: {exc})", None
    world = office_world(columns=16, bands=5)
    assert world.path is not None
    once = len(simulate(world, rng=0, trajectory=Trajectory.from_path(world.path, sweeps=1)))
    sweeps = max(1, math.ceil(count / once))
    trajectory = Trajectory.from_path(world.path, sweeps=sweeps)
    bar = Progress("simulating W3", count, delay=0.5, force=True)
    start = time.perf_counter()
    run = simulate(
        world,
        rng=0,
        trajectory=trajectory,
        progress=lambda done, total: bar.advance(done - bar.done),
    )
    seconds = time.perf_counter() - start
    bar.close()
    r = run.readings
    arrays = tuple(np.ascontiguousarray(a[:count]) for a in (r.x, r.y, r.theta, r.r))
    CACHE.mkdir(parents=True, exist_ok=True)
    np.savez(path, x=arrays[0], y=arrays[1], theta=arrays[2], r=arrays[3], seconds=seconds)
    return arrays, f"simulated office 16 x 5, {len(run)} readings in {seconds:.0f} s", seconds


# -- measuring --------------------------------------------------------------------------------


def median_time(
    fn: Callable[[], Any], repeats: int, setup: Callable[[], Any] | None = None
) -> float:
    times = []
    for _ in range(repeats):
        arg = setup() if setup is not None else None
        start = time.perf_counter()
        fn() if arg is None else fn(arg)  # type: ignore[call-arg]
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def interleaved(
    contenders: dict[str, tuple[Callable[[], Any], Callable[[Any], Any]]], repeats: int
) -> dict[str, float]:
    """Median seconds of each ``fn(setup())``, the contenders taking turns in every round.

    On a shared machine the load changes from second to second; taking turns puts every
    contender under the same load, so their ratios hold even when absolute figures do not.
    The order is shuffled in every round (seeded): a contender runs slower after some
    others (after the 100 x 100 m grid, whose 215 MB are freed just before, by about 15 %
    here), and a fixed order would charge that to whoever comes next.
    """
    times: dict[str, list[float]] = {name: [] for name in contenders}
    order = np.random.default_rng(0)
    names = list(contenders)
    for _ in range(repeats):
        for k in order.permutation(len(names)):
            name = names[k]
            setup, fn = contenders[name]
            arg = setup()
            start = time.perf_counter()
            fn(arg)
            times[name].append(time.perf_counter() - start)
            del arg
    return {name: statistics.median(values) for name, values in times.items()}


def prefault(grid: ResponseGrid) -> ResponseGrid:
    """Map every page of a fresh grid's arrays (a map in use), untimed, values unchanged.

    A new grid's arrays are zero pages the kernel maps on first write; on a 100 x 100 m grid
    (215 MB, 2 MB huge pages) the first W2 build spends several milliseconds having the
    kernel clear pages, which is allocation, not mapping. The taking-turns block measures
    grids whose pages are mapped (and reports the first-touch figure beside them).
    """
    for arr in (grid._a, grid._b, grid._coverage, grid._hits):
        raw = arr.reshape(-1).view(np.uint8)
        raw[::4096] = raw[::4096].copy()
    return grid


def cells_touched(spec: GridSpec, readings: Arrays) -> int:
    grid = ResponseGrid(spec, SONAR, "bayes", 1, coverage=False, hits=True)
    grid.update_many(*readings)
    return int(grid.hits().sum(dtype=np.int64))


def build_time(
    spec: GridSpec, method: str, n: int, readings: Arrays, repeats: int, coverage: bool = False
) -> float:
    """Median seconds of ``update_many`` over all readings on a fresh grid (not timed)."""
    return median_time(
        lambda grid: grid.update_many(*readings),
        repeats,
        setup=lambda: ResponseGrid(spec, SONAR, method, n, coverage=coverage),
    )


def peak_memory(spec: GridSpec, method: str, n: int, readings: Arrays) -> tuple[int, int]:
    """(peak traced bytes while building, bytes of the grid's arrays)."""
    tracemalloc.start()
    grid = ResponseGrid(spec, SONAR, method, n, coverage=False)
    grid.update_many(*readings)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    held = grid._a.nbytes + grid._b.nbytes + grid._occupancy.nbytes
    held += grid._coverage.nbytes + grid._hits.nbytes
    return peak, held


def check_against_reference(method: str, n: int, readings: Arrays) -> None:
    """Fast == reference on 25 of the readings scaled into a 3 x 3 m grid of 10 cm cells."""
    spec = GridSpec.from_bounds(0.0, 0.0, 3.0, 3.0, resolution=0.1)
    fast = ResponseGrid(spec, SONAR, method, n)
    slow = ReferenceGrid(spec, SONAR, method, n)
    x, y, th, r = (a[:25] for a in readings)
    x, y, r = x * 0.3, y * 0.3, r * 0.4
    fast.update_many(x, y, th, r)
    for args in zip(x, y, th, r, strict=True):
        slow.update(*map(float, args))
    tol = {"rtol": 1e-5} if method == "winner-take-all" else {"atol": 1e-5}
    np.testing.assert_allclose(fast.responses(), slow.responses(), **tol)
    touched = np.zeros((n, *spec.shape), dtype=bool)
    for key in slow.touched:
        touched[key] = True
    assert np.array_equal(fast.coverage_bits(), touched), f"{method} n={n}: cones differ"


def reference_rate(spec: GridSpec, method: str, n: int, readings: Arrays, count: int) -> float:
    grid = ReferenceGrid(spec, SONAR, method, n)
    start = time.perf_counter()
    for i in range(count):
        grid.update(*(float(a[i]) for a in readings))
    return count / (time.perf_counter() - start)


def numpy_rate(spec: GridSpec, method: str, n: int, readings: Arrays, count: int) -> float:
    """Readings/s of the numpy baseline, after checking it equals the fast kernel exactly."""
    fast = ResponseGrid(spec, SONAR, method, n, coverage=False)
    packing = batching.Packing.for_grid(spec, get_rule(method), n, SONAR)
    piece = batching.BatchReadings(*(a[:count] for a in readings))
    params, _ = batching.pack_batch(packing, piece)
    fast.update_many(*(a[:count] for a in readings))
    fresh = ResponseGrid(spec, SONAR, method, n, coverage=False)
    a, b = fresh._a, fresh._b
    code = get_rule(method).code
    start = time.perf_counter()
    baselines.numpy_apply(code, params, fast._grid_params, a, b)
    seconds = time.perf_counter() - start
    assert np.array_equal(a, fast._a), f"numpy {method} differs"
    assert np.array_equal(b, fast._b), f"numpy {method} differs"
    return count / seconds


def streaming(spec: GridSpec, method: str, n: int, count: int) -> tuple[float, float]:
    """Median and p99 latency (s) of one ``update`` call at r = 5 m."""
    grid = ResponseGrid(spec, SONAR, method, n)
    rng = np.random.default_rng(5)
    xs = rng.uniform(2.0, 8.0, count)
    ys = rng.uniform(2.0, 8.0, count)
    ths = rng.uniform(-math.pi, math.pi, count)
    for i in range(200):
        grid.update(float(xs[i]), float(ys[i]), float(ths[i]), 5.0)
    lat = np.empty(count)
    clock = time.perf_counter_ns
    update = grid.update
    for i in range(count):
        x, y, th = float(xs[i]), float(ys[i]), float(ths[i])
        start = clock()
        update(x, y, th, 5.0)
        lat[i] = clock() - start
    return float(np.median(lat)) * 1e-9, float(np.percentile(lat, 99)) * 1e-9


def end_to_end(readings: Arrays, tmp: Path) -> dict[str, Any]:
    """``respgrid build`` on W1's CSV in fresh processes sharing one numba cache: cold (the
    default setting: nothing compiles, the kernels' numpy twin runs), again (still nothing
    in the cache), with ``RESPGRID_NUMPY_KERNELS=never`` (compiling, as respgrid did before;
    its compiles by entry, ``benchmarks/coldstart.py``) and warm (loading that)."""
    csv = tmp / "w1.csv"
    x, y, th, r = readings
    write_readings_csv(csv, Readings(x=x, y=y, theta=th, r=r, t=np.arange(len(x)) * 0.05))
    cache = tmp / "numba-cache"
    out: dict[str, Any] = {}
    for label, mode in (
        ("cold", "auto"),
        ("again", "auto"),
        ("compiling", "never"),
        ("warm", "auto"),
    ):
        env = {**os.environ, dispatch.ENV_VAR: mode}
        argv = ["build", str(csv), "--out", str(tmp / f"w1-{label}")]
        run = coldstart.run_command(argv, cache, env)
        out[label], out[f"{label}_cpu"] = run["wall"], run["cpu"]
        out[f"{label}_compile"] = run["compile_wall"]
        if label == "compiling":
            out["compile"], out["compile_cpu"] = run["compile_wall"], run["compile_cpu"]
            out["compiled"] = coldstart.compiled_units(run)
    start = time.perf_counter()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    subprocess.run([sys.executable, "-c", "import respgrid.cli"], env=env, check=True)
    out["import"] = time.perf_counter() - start
    return out


def mrpt_compare(readings: Arrays, repeats: int, tmp: Path) -> dict[str, Any]:
    binary, why = baselines.mrpt_build(tmp)
    if binary is None:
        return {"skipped": why}
    # Bounds holding every cone, so MRPT never grows its grid and both maps are the same.
    x, y, _th, r = readings
    reach = float(np.max(r)) + RES
    bounds = (
        float(x.min() - reach),
        float(y.min() - reach),
        float(x.max() + reach),
        float(y.max() + reach),
    )
    spec = GridSpec.from_bounds(*bounds, resolution=RES)
    # MRPT and respgrid alternate, so a change of load on a shared machine hits both.
    theirs_s, ours_s, ours_one_s = [], [], []
    for _ in range(repeats):
        result = baselines.mrpt_run(
            binary, np.column_stack(readings), bounds, RES, SONAR.beam_width, SONAR.max_range, 1
        )
        theirs_s += result.seconds
        ours_s.append(build_time(spec, "bayes", 8, readings, 1))
        ours_one_s.append(build_time(spec, "bayes", 1, readings, 1))
    ours, ours_one = statistics.median(ours_s), statistics.median(ours_one_s)
    grid = ResponseGrid(spec, SONAR, "bayes", 8, coverage=True)
    grid.update_many(*readings)
    mine = grid.coverage() > 0
    # Cells MRPT changed, on our lattice (MRPT's cell centres are offset by its own origin).
    prob = result.probability
    rows = np.round((spec.origin[1] - result.origin[1]) / RES + np.arange(spec.rows)).astype(int)
    cols = np.round((spec.origin[0] - result.origin[0]) / RES + np.arange(spec.cols)).astype(int)
    ok_r = (rows >= 0) & (rows < prob.shape[0])
    ok_c = (cols >= 0) & (cols < prob.shape[1])
    theirs = np.zeros(spec.shape, dtype=bool)
    theirs[np.ix_(ok_r, ok_c)] = np.abs(prob[np.ix_(rows[ok_r], cols[ok_c])] - 0.5) > 1e-3
    jaccard = float((mine & theirs).sum() / max((mine | theirs).sum(), 1))
    return {
        "seconds": statistics.median(theirs_s),
        "ours_bayes8": ours,
        "ours_bayes1": ours_one,
        "cells": cells_touched(spec, readings),
        "jaccard": jaccard,
        "grid": list(spec.shape),
    }


def per_core(
    small: GridSpec,
    readings: Arrays,
    ceiling: Callable[[], None],
    rounds: int,
    mrpt_binary: Path | None,
) -> dict[str, float]:
    """Processor seconds of each contender on one thread, taking turns (W2, n = 8).

    What one core does, as a user running one map per core meets it: processor time of the
    calling thread (``time.thread_time``; MRPT's driver reports its own), so a busy host's
    waiting is not charged, though its caches still are. Defaults first: the grid a user gets
    (coverage on), the unbounded tiled grid ``respgrid build`` uses without ``--bounds``, then
    each method without coverage, the adds-only ceiling, and MRPT on a grid holding every
    cone, beside respgrid on that same grid.
    """
    x, y, _th, r = readings
    reach = float(np.max(r)) + RES
    bounds = (
        float(x.min() - reach),
        float(y.min() - reach),
        float(x.max() + reach),
        float(y.max() + reach),
    )
    whole = GridSpec.from_bounds(*bounds, resolution=RES)

    def fixed(spec: GridSpec, method: str, coverage: bool) -> Callable[[], Any]:
        return lambda: prefault(ResponseGrid(spec, SONAR, method, 8, coverage=coverage))

    def tiled() -> Any:
        return TiledGrid(RES, SONAR, "bayes", 8)

    contenders: dict[str, Callable[[], Any]] = {}
    for method in METHODS:
        contenders[f"{method}, coverage (default)"] = fixed(small, method, True)
        contenders[method] = fixed(small, method, False)
    contenders["bayes, unbounded tiled (default)"] = tiled
    contenders["bayes, coverage, every cone"] = fixed(whole, "bayes", True)
    contenders["bayes, MRPT's grid"] = fixed(whole, "bayes", False)
    times: dict[str, list[float]] = {name: [] for name in contenders}
    times["adds only"] = []
    times["MRPT"] = []
    names = list(contenders)
    order = np.random.default_rng(1)
    before = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        for _ in range(rounds):
            for k in order.permutation(len(names) + 2):
                if k == len(names):
                    start = time.thread_time()
                    ceiling()
                    times["adds only"].append(time.thread_time() - start)
                    continue
                if k == len(names) + 1:
                    if mrpt_binary is not None:
                        result = baselines.mrpt_run(
                            mrpt_binary,
                            np.column_stack(readings),
                            bounds,
                            RES,
                            SONAR.beam_width,
                            SONAR.max_range,
                            1,
                        )
                        times["MRPT"] += result.cpu_seconds
                    continue
                grid = contenders[names[k]]()
                start = time.thread_time()
                grid.update_many(*readings)
                times[names[k]].append(time.thread_time() - start)
                del grid
    finally:
        numba.set_num_threads(before)
    out = {name: statistics.median(v) for name, v in times.items() if v}
    out["cells_whole"] = float(cells_touched(whole, readings))
    return out


# -- the run ----------------------------------------------------------------------------------


def state_ratio() -> float:
    """Smallest measured / formula ratio of fusion-state bytes per cell (1.0 when exact)."""
    spec = GridSpec.from_bounds(0.0, 0.0, 2.0, 2.0, resolution=RES)
    worst = math.inf
    for method in METHODS:
        for n in DIRECTIONS:
            grid = ResponseGrid(spec, SONAR, method, n, coverage=False)
            layers = get_rule(method).stored
            held = grid._a.nbytes + (grid._b.nbytes if len(layers) == 2 else 0)
            held += grid._occupancy.nbytes
            formula = 4 * (n + 1) if method == "bayes" else 4 * (2 * n + 1)
            ratio = (held / spec.size) / formula
            worst = min(worst, ratio if ratio <= 1.0 else 1.0 / ratio)
    return worst


def machine() -> dict[str, Any]:
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES") / 2**30
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "numba_threads": numba.get_num_threads(),
        "threading_layer": numba.config.THREADING_LAYER,
        "memory_gib": round(mem, 1),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "numba": numba.__version__,
        "load_average": os.getloadavg(),
        "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="smaller W3, fewer repeats")
    parser.add_argument("--repeats", type=int, default=5, help="repeats per figure (median)")
    parser.add_argument("--json", default="respgrid-bench.json", help="where to write results")
    parser.add_argument("--no-mrpt", action="store_true", help="skip the MRPT baseline")
    args = parser.parse_args()
    # The compiled kernels, as a warm process runs them: no figure is of the numpy twin
    # (the W1 end-to-end line runs new processes at the default setting).
    dispatch.set_numpy_kernels("never")
    reps = 3 if args.quick else args.repeats
    info = machine()
    results: dict[str, Any] = {"machine": info, "rows": [], "baselines": {}, "targets": []}
    print(
        f"machine: {info['cpu']}, {info['cores']} cores, {info['memory_gib']} GiB, "
        f"numba {info['numba']} ({info['numba_threads']} threads), numpy {info['numpy']}, "
        f"load {info['load_average'][0]:.1f}"
    )

    small = GridSpec.from_bounds(0.0, 0.0, 10.0, 10.0, resolution=RES)
    big = GridSpec.from_bounds(0.0, 0.0, 100.0, 100.0, resolution=RES)
    w1, w1_src, w1_sim = w1_readings()
    w1_spec = GridSpec.from_bounds(
        float(w1[0].min()) - 0.5,
        float(w1[1].min()) - 0.5,
        float(w1[0].min()) + 9.5,
        float(w1[1].min()) + 9.5,
        resolution=RES,
    )
    w2 = random_readings(100_000, 10.0, 2)
    w3, w3_src, w3_sim = w3_readings(100_000 if args.quick else 1_000_000)
    workloads = {"W1": (w1_spec, w1), "W2": (small, w2), "W3": (big, w3)}
    print(
        f"W1: {len(w1[0]):,} readings, {w1_src}; W2: 100,000 random, 10 x 10 m; "
        f"W3: {len(w3[0]):,} readings, {w3_src}"
    )

    # Correctness first: a figure is printed only for a kernel that equals the reference.
    for method in METHODS:
        for n in DIRECTIONS:
            check_against_reference(method, n, w2)
    print("checked: fast == reference (values and cone cells) for every method and n")
    for method in METHODS:  # compile outside the timing
        for n in DIRECTIONS:
            ResponseGrid(small, SONAR, method, n, coverage=False).update_many(*w2)

    cells = {name: cells_touched(spec, rd) for name, (spec, rd) in workloads.items()}
    header = (
        f"{'method':16} {'n':>2} {'work':4} {'readings/s':>12} {'Gcells/s':>8} "
        f"{'cells/rd':>8} {'peak MB':>8} {'B/cell':>6} {'stream med':>10} "
        f"{'p99 us':>7}"
    )
    print("\n" + header + "\n" + "-" * len(header))
    rates: dict[tuple[str, int, str], float] = {}
    for method in METHODS:
        for n in DIRECTIONS:
            med, p99 = streaming(small, method, n, 3000 if args.quick else 20000)
            for name, (spec, rd) in workloads.items():
                count = len(rd[0])
                repeats = (
                    max(reps, 15) if name == "W1" else (max(2, reps // 2) if name == "W3" else reps)
                )
                try:
                    seconds = build_time(spec, method, n, rd, repeats)
                except ConfigError as exc:  # memory taken by other processes
                    print(f"{method:16} {n:>2} {name:4} skipped: {exc}")
                    continue
                peak, _ = peak_memory(spec, method, n, rd) if name != "W3" or n == 8 else (0, 0)
                bpc = ResponseGrid(
                    GridSpec.from_bounds(0, 0, 1, 1, resolution=0.5),
                    SONAR,
                    method,
                    n,
                    coverage=False,
                ).state_bytes_per_cell
                rate = count / seconds
                rates[(method, n, name)] = cells[name] / seconds
                stream = f"{med * 1e6:8.1f}us {p99 * 1e6:7.1f}" if name == "W2" else ""
                peak_txt = f"{peak / 2**20:8.1f}" if peak else f"{'-':>8}"
                gcells = cells[name] / seconds / 1e9
                print(
                    f"{method:16} {n:>2} {name:4} {rate:>12,.0f} {gcells:>8.3f} "
                    f"{cells[name] / count:>8.0f} {peak_txt} {bpc:>6} {stream}"
                )
                results["rows"].append(
                    {
                        "method": method,
                        "n": n,
                        "workload": name,
                        "readings": count,
                        "seconds": seconds,
                        "readings_per_s": rate,
                        "cell_updates_per_s": cells[name] / seconds,
                        "cells_per_reading": cells[name] / count,
                        "peak_bytes": peak,
                        "state_bytes_per_cell": bpc,
                        "stream_median_s": med if name == "W2" else None,
                        "stream_p99_s": p99 if name == "W2" else None,
                    }
                )

    # The ratios the targets use: contenders taking turns on W2 (see interleaved()).
    packing = batching.Packing.for_grid(small, get_rule("bayes"), 8, SONAR)
    params, _ = batching.pack_batch(packing, batching.BatchReadings(*w2))
    ivals = baselines.precompute_intervals(
        params,
        np.array([0.0, 0.0, RES]),
        small.shape,
        info["numba_threads"],
        respgrid_mapper._UPDATE_STRIPE_ROWS,  # the kernels' row ownership
    )
    assert ivals.cells == cells["W2"], (ivals.cells, cells["W2"])
    ceiling_state = ResponseGrid(small, SONAR, "bayes", 8, coverage=False)._a
    for parallel in (False, True):  # compile outside the timing
        baselines.adds_only(ivals, params, ceiling_state, parallel)

    def grid_of(
        spec: GridSpec, method: str, coverage: bool = False, warm: bool = True
    ) -> Callable[[], Any]:
        def setup() -> ResponseGrid:
            grid = ResponseGrid(spec, SONAR, method, 8, coverage=coverage)
            return prefault(grid) if warm else grid

        return setup

    def one_thread(grid: ResponseGrid) -> None:
        numba.set_num_threads(1)
        try:
            grid.update_many(*w2)
        finally:
            numba.set_num_threads(info["numba_threads"])

    def build(grid: ResponseGrid) -> None:
        grid.update_many(*w2)

    def ceiling(parallel: bool) -> Callable[[Any], None]:
        return lambda _: baselines.adds_only(ivals, params, ceiling_state, parallel)

    # Forgetting (issue 17): W2 at 100 readings/s (1,000 s of log) with a 30 s half-life, so
    # every touched bin decays; each method against its own plain row above.
    w2_t = np.arange(len(w2[0])) * 0.01

    def forgetful_of(method: str) -> Callable[[], ResponseGrid]:
        def setup() -> ResponseGrid:
            grid = prefault(ResponseGrid(small, SONAR, method, 8, coverage=False, half_life=30.0))
            for times in (grid._t_last, grid._t_scale):
                raw = times.reshape(-1).view(np.uint8)
                raw[::4096] = raw[::4096].copy()
            return grid

        return setup

    def build_forgetting(grid: ResponseGrid) -> None:
        grid.update_many(*w2, t=w2_t)

    for method in METHODS:  # compile outside the timing
        build_forgetting(forgetful_of(method)())

    duel = interleaved(
        {
            "bayes": (grid_of(small, "bayes"), build),
            "dempster-shafer": (grid_of(small, "dempster-shafer"), build),
            "winner-take-all": (grid_of(small, "winner-take-all"), build),
            "bayes, coverage layer": (grid_of(small, "bayes", True), build),
            "dempster-shafer, coverage layer": (grid_of(small, "dempster-shafer", True), build),
            "winner-take-all, coverage layer": (grid_of(small, "winner-take-all", True), build),
            "bayes, unbounded tiled": (lambda: TiledGrid(RES, SONAR, "bayes", 8), build),
            "bayes, one thread": (grid_of(small, "bayes"), one_thread),
            "bayes, 100 x 100 m grid": (grid_of(big, "bayes"), build),
            "bayes, 100 x 100 m, first touch": (grid_of(big, "bayes", warm=False), build),
            "adds only, one thread": (lambda: None, ceiling(False)),
            f"adds only, {info['numba_threads']} threads": (lambda: None, ceiling(True)),
            **{f"forgetting, {m}": (forgetful_of(m), build_forgetting) for m in METHODS},
        },
        # A round takes about a second. With 7 rounds, the ratio of two contenders' medians
        # moved by +-3 % between runs here; a median's spread shrinks with more rounds.
        max(3 * reps, 15),
    )
    t_b8 = duel["bayes"]
    b8 = cells["W2"] / t_b8
    ceil1 = cells["W2"] / duel["adds only, one thread"]
    ceil2 = cells["W2"] / duel[f"adds only, {info['numba_threads']} threads"]
    print("\nW2, n = 8, taking turns (the targets' ratios):")
    for name, seconds in duel.items():
        gcells = cells["W2"] / seconds / 1e9
        if name.startswith("forgetting, "):  # time per reading against the method's plain kernel
            plain = name.removeprefix("forgetting, ")
            ratio = seconds / duel[plain]
            print(f"  {name:28} {gcells:7.3f} Gcells/s  {ratio:5.2f}x the time of {plain}")
            continue
        print(f"  {name:28} {gcells:7.3f} Gcells/s  x{t_b8 / seconds:5.2f} bayes")
    one = ResponseGrid(small, SONAR, "bayes", 8, coverage=True, hits=True)
    one_thread(one)
    two = ResponseGrid(small, SONAR, "bayes", 8, coverage=True, hits=True)
    two.update_many(*w2)
    pairs = ((one._a, two._a), (one._coverage, two._coverage), (one._hits, two._hits))
    same = all(np.array_equal(u, v) for u, v in pairs)
    assert same, "the threads change the result"
    print(f"  {info['numba_threads']} threads give the same state as one, bit for bit")
    peak, held = peak_memory(big, "bayes", 8, w2)
    transient = peak - held
    print(
        f"  100 x 100 m grid: arrays {held / 2**20:.0f} MB; transient while updating "
        f"{transient / 2**20:.1f} MB ({transient / len(w2[0]):.0f} B per reading, none per cell)"
    )
    t_big = duel["bayes, 100 x 100 m grid"]
    results["interleaved_s"] = duel
    results["threads"] = {"identical": same}
    results["scaling"] = {"transient_bytes": transient, "grid_bytes": held}

    # One core: processor time, one thread, taking turns (issue 17's per-core targets).
    with tempfile.TemporaryDirectory(prefix="respgrid-bench-") as tmp:
        binary, why = (None, "--no-mrpt") if args.no_mrpt else baselines.mrpt_build(Path(tmp))
        core = per_core(
            small,
            w2,
            lambda: baselines.adds_only(ivals, params, ceiling_state, False),
            max(3 * reps, 15),
            binary,
        )
    c_b8 = core["bayes"]
    print("\nW2, n = 8, one thread, processor time, taking turns (per core):")
    for name, seconds in core.items():
        if name == "cells_whole":
            continue
        whole = name in ("MRPT", "bayes, MRPT's grid", "bayes, coverage, every cone")
        whole = whole or name.startswith("bayes, unbounded")  # no cone is clipped
        count = core["cells_whole"] if whole else cells["W2"]
        ratio = None if whole else c_b8 / seconds
        tail = f"  x{ratio:5.2f} bayes" if ratio is not None else ""
        print(f"  {name:36} {count / seconds / 1e9:7.3f} Gcells/s{tail}")
    if "MRPT" not in core:
        print(f"  MRPT: skipped: {why}")
    results["per_core_s"] = core

    # Baselines, measured now, on W2's readings.
    print("\nbaselines on W2 (same readings; ratios are respgrid / baseline):")
    base = results["baselines"]
    ref_n = 2 if args.quick else 3
    for method in METHODS:
        ref = reference_rate(small, method, 8, w2, ref_n)
        num = numpy_rate(small, method, 8, w2, 1000 if args.quick else 3000)
        ours = 100_000 / duel[method]
        base[method] = {"reference_readings_per_s": ref, "numpy_readings_per_s": num}
        print(
            f"  {method:16} n=8: reference {ref:9.2f} readings/s (x{ours / ref:,.0f}), "
            f"numpy {num:9,.0f} readings/s (x{ours / num:,.1f})"
        )
    base["adds_only"] = {"one_thread_cells_per_s": ceil1, "all_threads_cells_per_s": ceil2}
    print(
        f"  adds over precomputed intervals (ceiling): {ceil1 / 1e9:.3f} Gcells/s on one thread, "
        f"{ceil2 / 1e9:.3f} on {info['numba_threads']}; bayes n=8 reaches {b8 / ceil2:.0%} of it"
    )
    mrpt = {"skipped": "--no-mrpt"} if args.no_mrpt else None
    if mrpt is None:
        with tempfile.TemporaryDirectory(prefix="respgrid-bench-") as tmp:
            mrpt = mrpt_compare(w2, reps, Path(tmp))
    base["mrpt"] = mrpt
    if "skipped" in mrpt:
        print(f"  MRPT COccupancyGridMap2D: skipped: {mrpt['skipped']}")
        mrpt_ratio = None
    else:
        mc = mrpt["cells"]
        mrpt_ratio = mrpt["seconds"] / mrpt["ours_bayes8"]
        print(
            f"  MRPT COccupancyGridMap2D (one int8 layer, one core) on a {mrpt['grid'][0]} x "
            f"{mrpt['grid'][1]} grid holding every cone: {1e5 / mrpt['seconds']:,.0f} readings/s, "
            f"{mc / mrpt['seconds'] / 1e9:.3f} Gcells/s (our cone's cells); respgrid bayes n=8 "
            f"x{mrpt_ratio:.2f}, n=1 x{mrpt['seconds'] / mrpt['ours_bayes1']:.2f}; cells updated "
            f"by both / by either: {mrpt['jaccard']:.2f}"
        )

    with tempfile.TemporaryDirectory(prefix="respgrid-e2e-") as tmp:
        e2e = end_to_end(w1, Path(tmp))
    results["end_to_end"] = e2e
    print(
        f"\nW1 end to end (respgrid build: read CSV, build, write PNG and state), new processes: "
        f"cold cache {e2e['cold']:.2f} s (cpu {e2e['cold_cpu']:.2f} s, compile "
        f"{e2e['cold_compile']:.1f} s), again {e2e['again']:.2f} s, compiling (never) "
        f"{e2e['compiling']:.2f} s (compile {e2e['compile']:.1f} s, "
        f"cpu {e2e['compile_cpu']:.1f} s: {e2e['compiled']}), "
        f"warm {e2e['warm']:.2f} s (cpu {e2e['warm_cpu']:.2f} s); "
        f"`import respgrid.cli` alone {e2e['import']:.2f} s"
    )
    if w1_sim is not None:
        print(f"simulator: paper-lab's {len(w1[0]):,} readings in {w1_sim:.3f} s", end="")
    if w3_sim is not None:
        print(f"; W3's {len(w3[0]):,} readings in {w3_sim:.0f} s", end="")
    print()
    results["simulator"] = {"w1_s": w1_sim, "w3_s": w3_sim, "w3_source": w3_src}

    # Targets of issue 6, each as a ratio from this run.
    p99_8 = next(
        r["stream_p99_s"]
        for r in results["rows"]
        if (r["method"], r["n"], r["workload"]) == ("bayes", 8, "W2")
    )
    ref8 = base["bayes"]["reference_readings_per_s"] * cells["W2"] / 1e5
    num8 = base["bayes"]["numpy_readings_per_s"] * cells["W2"] / 1e5
    mrpt_core = core["MRPT"] / core["bayes, MRPT's grid"] if "MRPT" in core else None
    targets = [
        ("one thread: bayes n=8 >= MRPT (processor time)", mrpt_core, 1.0),
        ("one thread: bayes n=8 >= 0.9 of adds-only ceiling", core["adds only"] / c_b8, 0.9),
    ]
    for method in METHODS:
        plain, default = core[method], core[f"{method}, coverage (default)"]
        targets.append((f"one thread: {method} coverage >= 0.9x without", plain / default, 0.9))
    targets.append(
        (
            "one thread: unbounded tiled >= 0.9x fixed (every cone, coverage)",
            core["bayes, coverage, every cone"] / core["bayes, unbounded tiled (default)"],
            0.9,
        )
    )
    targets.append(
        ("one thread: winner-take-all >= 0.9x bayes", c_b8 / core["winner-take-all"], 0.9)
    )
    targets.append(
        ("one thread: dempster-shafer >= 0.95x bayes", c_b8 / core["dempster-shafer"], 0.95)
    )
    for method in METHODS:
        plain, default = duel[method], duel[f"{method}, coverage layer"]
        targets.append((f"{method} coverage >= 0.9x without", plain / default, 0.9))
    targets += [
        ("bayes n=8 W2 >= 1.0 Gcells/s", b8 / 1e9, 1.0),
        ("bayes n=8 W2 >= MRPT (ratio)", mrpt_ratio, 1.0),
        ("bayes n=8 W2 >= 70% of adds-only ceiling", b8 / ceil2, 0.70),
        ("winner-take-all n=8 >= 0.9x bayes", t_b8 / duel["winner-take-all"], 0.9),
        ("dempster-shafer n=8 >= 0.95x bayes", t_b8 / duel["dempster-shafer"], 0.95),
        ("bayes n=8 >= 500x reference", b8 / ref8, 500.0),
        ("bayes n=8 >= 30x numpy", b8 / num8, 30.0),
        ("streaming p99 at r = 5 m < 30 us (30 us / p99)", 30e-6 / p99_8, 1.0),
        ("W2 100 x 100 m within 1.3x of 10 x 10 m (1.3 / ratio)", 1.3 / (t_big / t_b8), 1.0),
        ("W1 end to end warm < 2 s (2 s / time)", 2.0 / e2e["warm"], 1.0),
        ("W1 end to end cold <= 6 s, issue 17 (6 s / time)", 6.0 / e2e["cold"], 1.0),
        ("fusion state 4(n+1) / 4(2n+1) B per cell (measured / formula)", state_ratio(), 1.0),
        *(
            (
                f"forgetting <= 2x plain, {m} (2 / time ratio)",
                2.0 / (duel[f"forgetting, {m}"] / duel[m]),
                1.0,
            )
            for m in METHODS
        ),
    ]
    print("\ntargets (pass when value >= goal):")
    for label, value, goal in targets:
        if value is None:
            print(f"  {label:64} skipped")
            results["targets"].append({"target": label, "value": None, "pass": None})
            continue
        ok = value >= goal
        print(f"  {label:64} {value:10.3f} >= {goal:<6g} {'pass' if ok else 'FAIL'}")
        results["targets"].append({"target": label, "value": value, "goal": goal, "pass": ok})
    Path(args.json).write_text(json.dumps(results, indent=1, default=float))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
