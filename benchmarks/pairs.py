"""Contenders taking turns in one process: the same builds under copies of the package.

How a kernel idea is measured before it is built (docs/performance.md): each contender is a
copy of a ``respgrid`` source folder imported under another name, so the code before and
after a change run side by side, on the same readings, in the same process::

    cp -r src/respgrid /tmp/before            # before editing (or another checkout's)
    # ... edit src/respgrid ...
    NUMBA_CACHE_DIR=$(mktemp -d) PYTHONPATH=src python benchmarks/pairs.py \\
        --contender before=/tmp/before --contender after=src/respgrid \\
        --build bayes:coverage --build bayes --rounds 11

Every contender is copied into a temporary folder under its name, with the package's own
imports (``respgrid.``, ``from respgrid import``) renamed; numba caches each copy's kernels
under its own name. One numba thread, ``RESPGRID_NUMPY_KERNELS=never`` (compiled kernels
only), W2's readings (100,000 random, r uniform 1-5 m, 10 x 10 m, 4 cm cells, n = 8), a
fresh grid per build with its pages mapped, processor time (``time.thread_time``) of
``update_many``; each round runs every (contender, build) once in a new random order.
Before timing, each contender's state after one build is compared with the first
contender's, bit for bit (``EQUAL`` or ``DIFFERENT``).

Printed: per (contender, build) the median and minimum milliseconds and the median of the
per-round ratios to the first contender's time for that build, with quartiles; then per
contender, where a method is built with and without coverage, the speed ratio of the two.
"""

from __future__ import annotations

import argparse
import importlib
import math
import os
import re
import shutil
import statistics
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numba
import numpy as np

_IMPORTS = (
    (re.compile(r"\brespgrid\."), "{name}."),
    (re.compile(r"\bfrom respgrid import\b"), "from {name} import"),
    (re.compile(r"\bimport respgrid\b"), "import {name}"),
)


def copy_package(source: Path, name: str, into: Path) -> None:
    """Copy the package folder ``source`` to ``into / name`` with its imports renamed."""
    target = into / name
    shutil.copytree(source, target, ignore=shutil.ignore_patterns("__pycache__"))
    for path in target.rglob("*.py"):
        text = path.read_text()
        for pattern, replacement in _IMPORTS:
            text = pattern.sub(replacement.format(name=name), text)
        path.write_text(text)


def w2_readings(count: int, size: float) -> tuple[np.ndarray, ...]:
    """W2 of ``benchmarks/run.py``: random poses in ``size`` x ``size`` m, r uniform 1-5 m."""
    rng = np.random.default_rng(2)
    return (
        rng.uniform(0.0, size, count),
        rng.uniform(0.0, size, count),
        rng.uniform(-math.pi, math.pi, count),
        rng.uniform(1.0, 5.0, count),
    )


def fresh_grid(package: ModuleType, build: tuple[str, bool], size: float) -> Any:
    """A new grid of ``package`` for ``build = (method, coverage)``, its pages mapped."""
    method, coverage = build
    spec = package.GridSpec.from_bounds(0.0, 0.0, size, size, resolution=0.04)
    grid = package.ResponseGrid(spec, package.SonarModel(), method, 8, coverage=coverage)
    for array in (grid._a, grid._b, grid._coverage, grid._hits):
        raw = array.reshape(-1).view(np.uint8)
        raw[::4096] = raw[::4096].copy()
    return grid


def state_of(grid: Any) -> list[np.ndarray]:
    """The grid's stored arrays as raw bytes (bitwise comparison)."""
    return [np.asarray(a).view(np.uint8).copy() for a in grid.state_arrays().values()]


def parse_build(text: str) -> tuple[str, bool]:
    """``method`` or ``method:coverage``."""
    method, _, flag = text.partition(":")
    if flag not in ("", "coverage"):
        raise SystemExit(f"--build: expected METHOD or METHOD:coverage (got {text!r})")
    return method, flag == "coverage"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--contender", action="append", required=True, metavar="NAME=FOLDER")
    parser.add_argument("--build", action="append", required=True, metavar="METHOD[:coverage]")
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--readings", type=int, default=100_000)
    parser.add_argument("--size", type=float, default=10.0, help="map side, metres")
    args = parser.parse_args()
    os.environ.setdefault("RESPGRID_NUMPY_KERNELS", "never")  # read at the first kernel call
    builds = [parse_build(b) for b in args.build]
    readings = w2_readings(args.readings, args.size)
    workdir = Path(tempfile.mkdtemp(prefix="respgrid-pairs-"))
    sys.path.insert(0, str(workdir))
    names: list[str] = []
    packages: list[ModuleType] = []
    for item in args.contender:
        name, _, folder = item.partition("=")
        if not name.isidentifier() or not folder:
            raise SystemExit(f"--contender: expected NAME=FOLDER (got {item!r})")
        copy_package(Path(folder), name, workdir)
        names.append(name)
        packages.append(importlib.import_module(name))
    numba.set_num_threads(1)
    keys = [(p, b) for b in builds for p in range(len(packages))]
    first: dict[tuple[str, bool], list[np.ndarray]] = {}
    for p, build in keys:  # compiles every kernel before timing
        grid = fresh_grid(packages[p], build, args.size)
        grid.update_many(*readings)
        state = state_of(grid)
        if build not in first:
            first[build] = state
            continue
        same = len(state) == len(first[build]) and all(
            np.array_equal(a, b) for a, b in zip(state, first[build], strict=True)
        )
        verdict = "EQUAL" if same else "DIFFERENT"
        print(f"{names[p]} {build[0]} coverage={build[1]}: state {verdict}")
    times: dict[tuple[int, tuple[str, bool]], list[float]] = {k: [] for k in keys}
    order = np.random.default_rng()
    for _ in range(args.rounds):
        for j in order.permutation(len(keys)):
            p, build = keys[j]
            grid = fresh_grid(packages[p], build, args.size)
            start = time.thread_time()
            grid.update_many(*readings)
            times[keys[j]].append(time.thread_time() - start)
            del grid
    print(f"load {os.getloadavg()[0]:.2f}, {args.rounds} rounds, one numba thread")
    for p, build in keys:
        mine, base = times[(p, build)], times[(0, build)]
        ratios = sorted(a / b for a, b in zip(mine, base, strict=True))
        q1, q3 = ratios[len(ratios) // 4], ratios[(3 * len(ratios)) // 4]
        label = f"{build[0]}{', coverage' if build[1] else ''}"
        print(
            f"{names[p]:>14} {label:<28} median {statistics.median(mine) * 1e3:7.1f} ms"
            f"  min {min(mine) * 1e3:7.1f}  / {names[0]}: {statistics.median(ratios):.3f}"
            f" ({q1:.3f}-{q3:.3f})"
        )
    for p in range(len(packages)):
        for method in dict.fromkeys(b[0] for b in builds):
            on, off = times.get((p, (method, True))), times.get((p, (method, False)))
            if on and off:
                speed = sorted(b / a for a, b in zip(on, off, strict=True))
                print(f"{names[p]:>14} {method}: coverage on / off {statistics.median(speed):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
