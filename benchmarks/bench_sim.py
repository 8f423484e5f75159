"""Simulator speed: readings per second for the paper's run and for a large office.

Run: ``python benchmarks/bench_sim.py [--readings N]``. Prints the readings/s of the echo
kernel (after a warm-up run that compiles it) for

- the paper's run: ``paper-lab``, rotating head, 30 sweeps x 48 readings;
- a W3-scale office: ``office_world(columns=16, bands=5)`` (~100 x 100 m, 1285 walls,
  640 chair legs), a P3-DX ring firing continuously along the corridors, ``--readings``
  readings (default 1,000,000), with a progress bar on stderr.

and, as a baseline measured in the same run, the paper's run with multipath off.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from respgrid.core.progress import Progress
from respgrid.sim import EchoModel, MotionMode, Trajectory, load_world, simulate
from respgrid.sim.generate import office_world


def timed(label: str, **kwargs: object) -> float:
    start = time.perf_counter()
    run = simulate(**kwargs)  # type: ignore[arg-type]
    seconds = time.perf_counter() - start
    rate = len(run) / seconds
    print(f"{label:<38} {len(run):>9} readings {seconds:8.3f} s {rate:12,.0f} readings/s")
    return rate


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--readings", type=int, default=1_000_000)
    args = parser.parse_args()
    paper = load_world("paper-lab")
    simulate(paper, rng=0)  # compile the kernels (cached on disk afterwards)
    base = timed(
        "paper-lab, multipath off (baseline)",
        world=paper,
        echo=EchoModel.paper().replace(multipath_order=0),
        rng=0,
    )
    full = timed("paper-lab, 30 sweeps x 48 (paper run)", world=paper, rng=0)
    print(f"{'':<38} multipath costs x{base / full:.2f}")
    office = office_world(columns=16, bands=5)
    assert office.path is not None
    length = float(np.hypot(*np.diff(office.path.waypoints, axis=0).T).sum())
    # P3-DX: 16 sonars cycled continuously; spread N readings along the whole path.
    interval = length / 0.4 / args.readings
    trajectory = Trajectory(
        waypoints=office.path.waypoints,
        speed=0.4,
        mode=MotionMode.CONTINUOUS,
        reading_interval=interval,
    )
    bar = Progress("office", args.readings, stream=sys.stderr, delay=0.5)

    def advance(done: int, total: int) -> None:
        bar.total = total
        bar.advance(done - bar.done)

    echo = EchoModel.paper().replace(multipath_order=1)
    timed(
        "office 100 x 100 m, p3dx, multipath 1",
        world=office,
        rig="p3dx",
        trajectory=trajectory,
        echo=echo,
        rng=0,
        progress=advance,
    )
    bar.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
