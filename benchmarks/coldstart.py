"""Cold start: respgrid commands in new processes, with a fresh numba cache, and what they compile.

A cold run is the first run on a fresh install (every kernel compiled), a warm run the next
one (kernels loaded from numba's cache). Each command runs in a new process through this
file's ``--trace`` mode, which listens to numba's compile events
(``numba.core.event``, kind ``numba:compile``) and writes every compiled function with its
wall and CPU seconds. On a shared machine the wall time moves with the load; the CPU time of
a compile (one thread) is close to its wall time on an idle one, and the ratio cold / warm
is what issue 17's demo target uses.

Run: ``python benchmarks/coldstart.py [--repeats 3] [--demo]`` (``--demo`` adds
``respgrid demo``, about a minute per cold run). ``benchmarks/run.py`` uses
:func:`run_command` for its "W1 end to end" line.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve()


def _trace(out: Path, argv: list[str]) -> int:
    """Run ``respgrid argv`` in this process and write its compiles to ``out`` (JSON)."""
    from numba.core import event

    units: list[dict[str, Any]] = []
    open_: list[tuple[float, float]] = []

    class Listener(event.Listener):
        def on_start(self, ev: event.Event) -> None:
            open_.append((time.perf_counter(), time.process_time()))

        def on_end(self, ev: event.Event) -> None:
            wall0, cpu0 = open_.pop()
            func = getattr(ev.data["dispatcher"], "py_func", None)
            name = f"{func.__module__}.{func.__qualname__}" if func else str(ev.data["dispatcher"])
            units.append(
                {
                    "name": name,
                    "depth": len(open_),
                    "wall": time.perf_counter() - wall0,
                    "cpu": time.process_time() - cpu0,
                }
            )

    event.register("numba:compile", Listener())  # type: ignore[no-untyped-call]
    from respgrid.cli import main

    try:
        return main(argv)
    finally:
        top = [u for u in units if u["depth"] == 0]
        report = {
            "compile_wall": sum(u["wall"] for u in top),
            "compile_cpu": sum(u["cpu"] for u in top),
            "units": units,
        }
        out.write_text(json.dumps(report))


def run_command(argv: list[str], cache: Path, env: dict[str, str] | None = None) -> dict[str, Any]:
    """``respgrid argv`` in a new process with numba's cache in ``cache``: its wall and CPU
    seconds, and its compiles (``compile_wall``, ``compile_cpu``, ``units``)."""
    with tempfile.TemporaryDirectory(prefix="respgrid-cold-") as tmp:
        report = Path(tmp) / "compiles.json"
        cmd = [sys.executable, str(HERE), "--trace", str(report), "--", *argv]
        environ = {**(os.environ if env is None else env), "NUMBA_CACHE_DIR": str(cache)}
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(cmd, env=environ, check=True, capture_output=True, text=True)
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        result: dict[str, Any] = json.loads(report.read_text())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    result.update(wall=wall, cpu=cpu)
    return result


def compiled_units(result: dict[str, Any], top: int = 4) -> str:
    """The largest compiled entries of a run, ``name seconds`` (wall), largest first."""
    units = sorted((u for u in result["units"] if u["depth"] == 0), key=lambda u: -u["wall"])
    shown = [f"{u['name'].rsplit('.', 1)[-1]} {u['wall']:.1f}" for u in units[:top]]
    rest = len(units) - len(shown)
    return ", ".join(shown) + (f", {rest} more" if rest > 0 else "")


def cold_and_warm(argv: Callable[[str], list[str]], repeats: int) -> dict[str, Any]:
    """``repeats`` pairs of runs of ``respgrid argv(tag)``, each a cold one with a fresh cache
    then a warm one (``tag`` names the run, for its output paths)."""
    runs: list[tuple[dict[str, Any], dict[str, Any]]] = []
    for i in range(repeats):
        with tempfile.TemporaryDirectory(prefix="respgrid-numba-") as cache:
            cold = run_command(argv(f"cold{i}"), Path(cache))
            warm = run_command(argv(f"warm{i}"), Path(cache))
        runs.append((cold, warm))

    def median(which: int, key: str) -> float:
        return float(statistics.median(r[which][key] for r in runs))

    return {
        "cold": median(0, "wall"),
        "cold_cpu": median(0, "cpu"),
        "compile": median(0, "compile_wall"),
        "compile_cpu": median(0, "compile_cpu"),
        "warm": median(1, "wall"),
        "warm_cpu": median(1, "cpu"),
        "ratio": statistics.median(c["wall"] / w["wall"] for c, w in runs),
        "units": compiled_units(runs[len(runs) // 2][0]),
        "runs": runs,
    }


def _w1_csv(folder: Path) -> Path:
    """W1, the simulated paper-lab's 1,440 readings, as benchmarks/run.py writes them."""
    import numpy as np

    from respgrid.io.readings import Readings, write_readings_csv
    from respgrid.sim import simulate

    r = simulate("paper-lab", rng=1).readings
    csv = folder / "w1.csv"
    write_readings_csv(
        csv,
        Readings(
            x=r.x, y=r.y, theta=r.theta, r=r.r, t=np.arange(len(r.x), dtype=np.float64) * 0.05
        ),
    )
    return csv


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--trace":
        return _trace(Path(sys.argv[2]), sys.argv[4:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="cold/warm pairs (default 3)")
    parser.add_argument("--demo", action="store_true", help="also time `respgrid demo`")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="respgrid-coldstart-") as tmp:
        folder = Path(tmp)
        csv = _w1_csv(folder)
        commands: dict[str, Callable[[str], list[str]]] = {
            "build W1": lambda tag: ["build", str(csv), "--out", str(folder / f"w1-{tag}")]
        }
        if args.demo:
            commands["demo"] = lambda tag: ["demo", "--out", str(folder / f"demo-{tag}")]
        load = os.getloadavg()[0]
        print(f"medians of {args.repeats} cold/warm pairs in new processes (load {load:.1f})")
        for label, argv in commands.items():
            m = cold_and_warm(argv, args.repeats)
            print(
                f"  {label:9} cold {m['cold']:6.2f} s (cpu {m['cold_cpu']:.2f} s; compile "
                f"{m['compile']:.2f} s, cpu {m['compile_cpu']:.2f} s: {m['units']}), warm "
                f"{m['warm']:.2f} s (cpu {m['warm_cpu']:.2f} s), cold / warm {m['ratio']:.2f}"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
