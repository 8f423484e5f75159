"""Forgetting, two versions of the code taking turns in one process (docs/performance.md,
"Forgetting"): the plain kernel, the other version's forgetting and this one's.

The other version is a copy of its package renamed ``respgrid_old`` (its imports too)::

    mkdir /tmp/old && git archive <commit> src/respgrid | tar -x -C /tmp/old
    mv /tmp/old/src/respgrid /tmp/old/respgrid_old
    find /tmp/old/respgrid_old -name '*.py' -exec sed -i 's/\\brespgrid\\./respgrid_old./g;
        s/^import respgrid$/import respgrid_old/;
        s/from respgrid import/from respgrid_old import/g' {} +
    RESPGRID_NUMPY_KERNELS=never PYTHONPATH=src:/tmp/old python benchmarks/forgetting_ab.py \\
        --rounds 7 --methods bayes,winner-take-all --logs W2,small,robot

One numba thread, processor time (``time.thread_time``) per build, the median of each
contender over the rounds, the order of the three reversed every other round; the plain
kernel is the other version's. The logs: ``W2`` 50,000 random readings in 10 x 10 m, ``small``
20,000 in 3 x 3 m (the state stays in L2), ``robot`` a smooth random walk in 10 x 10 m with a
ring of 8 sonars firing together at 12.5 Hz (50,000 readings in time order); 4 cm cells, n =
8, no coverage layer, 100 readings/s (W2, small) and a 30 s half-life. Each line says whether
the two versions' states are equal bit for bit.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Callable
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray
from respgrid_old.core.grid import GridSpec as OldSpec  # type: ignore[import-not-found]
from respgrid_old.core.sonar import SonarModel as OldSonar  # type: ignore[import-not-found]
from respgrid_old.mapping.mapper import ResponseGrid as Old  # type: ignore[import-not-found]

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.mapping.mapper import ResponseGrid

Log = tuple[float, tuple[NDArray[np.float64], ...], NDArray[np.float64]]


def log_of(name: str) -> Log:
    """The map's side (m), the readings ``x, y, theta, r`` and their times."""
    rng = np.random.default_rng(7)
    if name in ("W2", "small"):
        size, count = (10.0, 50_000) if name == "W2" else (3.0, 20_000)
        readings = (
            rng.uniform(0.0, size, count),
            rng.uniform(0.0, size, count),
            rng.uniform(-math.pi, math.pi, count),
            rng.uniform(1.0, 5.0, count),
        )
        return size, readings, np.arange(count) * 0.01
    if name != "robot":
        raise SystemExit(f"unknown log {name!r}: W2, small or robot")
    size, poses = 10.0, 6_250
    x, y, heading = [5.0], [5.0], [0.0]
    for _ in range(poses - 1):
        h = heading[-1] + rng.normal(0.0, 0.1)
        nx, ny = x[-1] + 0.02 * math.cos(h), y[-1] + 0.02 * math.sin(h)
        if not (0.5 < nx < size - 0.5 and 0.5 < ny < size - 0.5):  # turn back at a wall
            h, nx, ny = h + math.pi, x[-1], y[-1]
        x.append(nx)
        y.append(ny)
        heading.append(h)
    ring = np.tile(np.arange(8) * (2.0 * math.pi / 8.0), poses)
    theta = (np.repeat(heading, 8) + ring + math.pi) % (2.0 * math.pi) - math.pi
    readings = (np.repeat(x, 8), np.repeat(y, 8), theta, rng.uniform(1.0, 5.0, 8 * poses))
    return size, readings, np.repeat(np.arange(poses) * 0.08, 8)


def compare(method: str, log: Log, rounds: int) -> str:
    """One line: each contender's median and the ratios."""
    size, readings, t = log

    def plain() -> Any:
        spec = OldSpec.from_bounds(0, 0, size, size, resolution=0.04)
        return Old(spec, OldSonar(), method, 8, coverage=False)

    def old() -> Any:
        spec = OldSpec.from_bounds(0, 0, size, size, resolution=0.04)
        return Old(spec, OldSonar(), method, 8, coverage=False, half_life=30.0)

    def new() -> ResponseGrid:
        spec = GridSpec.from_bounds(0, 0, size, size, resolution=0.04)
        return ResponseGrid(spec, SonarModel(), method, 8, coverage=False, half_life=30.0)

    makers: dict[str, Callable[[], Any]] = {"plain": plain, "old": old, "new": new}
    first = {}
    for name, make in makers.items():  # compiled outside the timing
        grid = make()
        grid.update_many(*readings) if name == "plain" else grid.update_many(*readings, t=t)
        first[name] = grid.state_arrays()
    same = first["old"].keys() == first["new"].keys() and all(
        first["old"][k].tobytes() == first["new"][k].tobytes() for k in first["old"]
    )
    times: dict[str, list[float]] = {name: [] for name in makers}
    for i in range(rounds):
        for name in list(makers) if i % 2 == 0 else list(makers)[::-1]:
            grid = makers[name]()
            start = time.thread_time()
            grid.update_many(*readings) if name == "plain" else grid.update_many(*readings, t=t)
            times[name].append(time.thread_time() - start)
    med = {name: float(np.median(v)) for name, v in times.items()}
    return (
        f"{method:16s} plain {med['plain'] * 1e3:7.1f} ms  "
        f"old {med['old'] * 1e3:7.1f} ms ({med['old'] / med['plain']:.2f}x)  "
        f"new {med['new'] * 1e3:7.1f} ms ({med['new'] / med['plain']:.2f}x)  "
        f"new / old {med['new'] / med['old']:.3f}  bit for bit: {same}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--methods", default="bayes,dempster-shafer,winner-take-all")
    parser.add_argument("--logs", default="W2,small,robot")
    args = parser.parse_args()
    numba.set_num_threads(1)
    for name in args.logs.split(","):
        log = log_of(name)
        for method in args.methods.split(","):
            print(f"{name:6s} {compare(method, log, args.rounds)}", flush=True)


if __name__ == "__main__":
    main()
