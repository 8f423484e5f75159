"""Core throughput: readings/s and cell updates/s per method, and the ratio to the reference.

Readings: uniform sensor positions in a 10 x 10 m map of 4 cm cells, random headings,
ranges uniform in 1-5 m, 20 degree beam (the workload of issue 6's figures). The fast
kernels run on every core numba uses; the reference (the pure-Python oracle) on a small
subset, timed in the same process. Before timing, the fast result is checked against
the reference on that subset, so a fast wrong kernel cannot report a figure.

Run: ``python benchmarks/bench_core.py [--readings 100000] [--repeats 5]``. Medians of
the repeats are printed (the machine is noisy).
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numba
import numpy as np

from respgrid import GridSpec, ResponseGrid, SonarModel
from respgrid.fusion.reference import ReferenceGrid

METHODS = ("bayes", "dempster-shafer", "winner-take-all")


def workload(count: int, seed: int = 0) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    return (
        rng.uniform(0.0, 10.0, count), rng.uniform(0.0, 10.0, count),
        rng.uniform(-math.pi, math.pi, count), rng.uniform(1.0, 5.0, count),
    )  # fmt: skip


def check_against_reference(method: str, n: int, readings: tuple[np.ndarray, ...]) -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 3.0, 3.0, resolution=0.1)
    sonar = SonarModel()
    fast = ResponseGrid(spec, sonar, method, n)
    slow = ReferenceGrid(spec, sonar, method, n)
    x, y, th, r = (a[:20] * 0.3 for a in readings)
    fast.update_many(x, y, th, r + 0.3)
    for args in zip(x, y, th, r + 0.3, strict=True):
        slow.update(*map(float, args))
    tol = dict(rtol=1e-5) if method == "winner-take-all" else dict(atol=1e-5)
    np.testing.assert_allclose(fast.occupancy(), slow.occupancy(), **tol)


def time_fast(
    method: str, n: int, readings: tuple[np.ndarray, ...], repeats: int
) -> tuple[float, float]:
    spec = GridSpec.from_bounds(0.0, 0.0, 10.0, 10.0, resolution=0.04)
    counter = ResponseGrid(spec, SonarModel(), method, n, coverage=False, hits=True)
    counter.update_many(*readings)
    cells = float(counter.hits().sum(dtype=np.int64))
    times = []
    for _ in range(repeats):
        grid = ResponseGrid(spec, SonarModel(), method, n, coverage=False)
        start = time.perf_counter()
        grid.update_many(*readings)
        times.append(time.perf_counter() - start)
    return statistics.median(times), cells


def time_reference(method: str, n: int, readings: tuple[np.ndarray, ...], count: int) -> float:
    spec = GridSpec.from_bounds(0.0, 0.0, 10.0, 10.0, resolution=0.04)
    grid = ReferenceGrid(spec, SonarModel(), method, n)
    start = time.perf_counter()
    for i in range(count):
        grid.update(*(float(a[i]) for a in readings))
    return (time.perf_counter() - start) / count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--readings", type=int, default=100_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--reference-readings", type=int, default=3)
    args = parser.parse_args()
    readings = workload(args.readings)
    print(
        f"threads: {numba.get_num_threads()}, readings: {args.readings}, "
        "10 x 10 m, 4 cm cells, r 1-5 m"
    )
    print(
        f"{'method':16} {'n':>3} {'readings/s':>12} {'Gcells/s':>9} {'cells/rd':>9} "
        f"{'x reference':>12}"
    )
    for method in METHODS:
        for n in (1, 8, 16):
            check_against_reference(method, n, readings)
            ResponseGrid(
                GridSpec.from_bounds(0, 0, 1, 1, resolution=0.1), None, method, n
            ).update_many(*(a[:300] * 0.1 for a in readings))  # compile outside the timing
            seconds, cells = time_fast(method, n, readings, args.repeats)
            per_reading_ref = time_reference(method, n, readings, args.reference_readings)
            rate = args.readings / seconds
            print(
                f"{method:16} {n:>3} {rate:>12,.0f} {cells / seconds / 1e9:>9.3f} "
                f"{cells / args.readings:>9.0f} {rate * per_reading_ref:>12,.0f}"
            )


if __name__ == "__main__":
    main()
