"""Compile ahead of time: run what a fresh install's commands run, so numba caches it.

``python -m respgrid._warmup`` compiles every kernel variant that ``respgrid demo``, ``respgrid
build`` (each method at the defaults, the unbounded tiled grid and a fixed one, small and
large batches, the forward map) and a streaming ``update`` call, into numba's cache beside the
sources (``__pycache__``). The wheel's build hook (``hatch_build.py`` at the repository root)
runs it on a copy of the package and ships the cache files in the wheel, so that the first run
after ``pip install`` loads machine code instead of compiling it (issue 17, item 5).

numba (0.68) keys a cached function by the sha256 of its source file, the numba and Python
versions and the host CPU, not by the file's path or time, so the files stay valid wherever
the package is installed on the machine that built it. Where any of those differ (a wheel
taken to another machine, another numba), numba ignores them and compiles as it would have.

The variants are the ones the commands reach: the work below is what they do, on small
inputs (types, not sizes, select a compiled variant; a batch of 2,048 readings or more takes
the two-thread entry). ``RESPGRID_NUMPY_KERNELS=never`` is set so that every entry compiles
rather than running on its numpy twin.
"""

from __future__ import annotations

import os
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

os.environ["RESPGRID_NUMPY_KERNELS"] = "never"

import numpy as np

if TYPE_CHECKING:
    from respgrid.experiments.study import Run

METHODS = ("bayes", "dempster-shafer", "winner-take-all")


def _say(text: str) -> None:
    print(f"respgrid warm-up: {text}", file=sys.stderr, flush=True)


def _run() -> Run:
    """The simulator and the truth (``make_run``): one run of the demo's preset world."""
    from respgrid.experiments.study import make_run

    return make_run("paper-lab", 0)


def _study(run: Run) -> None:
    """Every map row of the default demo and of the full study but the forward map."""
    from respgrid.experiments.demo import DemoConfig, _variants
    from respgrid.experiments.study import FORWARD, score_variant

    for variant in _variants(DemoConfig()):
        if variant != FORWARD:
            score_variant(variant, run, keep_maps=False)


def _forward(run: Run) -> None:
    """The forward map's row (the full study, ``respgrid build --method forward``)."""
    from respgrid.experiments.study import FORWARD, score_variant

    score_variant(FORWARD, run, keep_maps=False)


def _readings(copies: int) -> tuple[np.ndarray, ...]:
    from respgrid.sim import simulate

    r = simulate("paper-lab", rng=1).readings
    rows = [np.tile(a, copies) for a in (r.x, r.y, r.theta, r.r)]
    t = np.arange(len(rows[0]), dtype=np.float64) * 0.05
    return (*rows, t)


def _grids() -> None:
    """``update_many`` (one thread and two) and ``update`` on fixed and tiled grids at the
    defaults (coverage on), as builds and live nodes call them. Forgetting, the hit layer and
    grids without coverage (options, not defaults) compile on first use."""
    from respgrid.core.grid import GridSpec
    from respgrid.core.sonar import SonarModel
    from respgrid.mapping.mapper import ResponseGrid
    from respgrid.mapping.tiles import TiledGrid

    sonar = SonarModel()
    spec = GridSpec.from_bounds(-1.0, -1.0, 7.0, 5.0, resolution=0.04)
    x, y, th, r, t = _readings(2)  # 2,880 readings: the two-thread entry
    small = slice(0, 200)
    for method in METHODS:
        fixed = ResponseGrid(spec, sonar, method, 8)
        tiled = TiledGrid(resolution=0.04, sonar=sonar, method=method, directions=8)
        for grid in (fixed, tiled):
            grid.update_many(x[small], y[small], th[small], r[small], t=t[small])
            grid.update_many(x, y, th, r, t=t + 100.0)
            grid.update(x[0], y[0], th[0], r[0], t=t[-1] + 101.0)


def _commands(folder: Path) -> None:
    """``respgrid build`` of a readings CSV as a user runs it: each method, unbounded and
    fixed; then ``export``."""
    from respgrid.cli import main
    from respgrid.io.readings import Readings, write_readings_csv

    x, y, th, r, t = _readings(1)
    csv = write_readings_csv(folder / "w1.csv", Readings(x=x, y=y, theta=th, r=r, t=t))
    for method in METHODS:
        prefix = folder / f"w1-{method}"
        main(["build", str(csv), "--out", str(prefix), "--method", method])
        main(["build", str(csv), "--out", f"{prefix}-fixed", "--method", method,
              "--bounds", "-1,-1,7,5"])  # fmt: skip
        main(["export", f"{prefix}.npz", "--out", f"{prefix}-map", "--format", "map-server"])


def warm() -> float:
    """Run every step; return the seconds taken."""
    start = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="respgrid-warmup-") as tmp:
        run: list[Run] = []
        steps: list[tuple[str, Callable[[], object]]] = [
            ("simulator", lambda: run.append(_run())),
            ("study", lambda: _study(run[0])),
            ("forward", lambda: _forward(run[0])),
            ("grids", _grids),
            ("commands", lambda: _commands(Path(tmp))),
        ]
        for name, step in steps:
            t0, c0 = time.perf_counter(), time.process_time()
            step()
            _say(f"{name} {time.perf_counter() - t0:.1f} s ({time.process_time() - c0:.1f} s CPU)")
    return time.perf_counter() - start


if __name__ == "__main__":
    _say(f"compiled in {warm():.1f} s")
