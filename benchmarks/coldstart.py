"""Cold start: respgrid commands in new processes, with a fresh numba cache, and what they compile.

A cold run is the first run on a fresh install (every kernel compiled), a warm run the next
one (kernels loaded from numba's cache). Each command runs in a new process through this
file's ``--trace`` mode, which listens to numba's compile events
(``numba.core.event``, kind ``numba:compile``) and writes every compiled function with its
wall and CPU seconds. On a shared machine the wall time moves with the load; the CPU time of
a compile (one thread) is close to its wall time on an idle one, and the ratio cold / warm
is what issue 17's demo target uses.

Each sequence of runs shares one fresh numba cache and sets ``RESPGRID_NUMPY_KERNELS`` per
run (:data:`W1_STEPS`, :data:`DEMO_STEPS`): the default ``auto`` runs a cold start's small
batches on the kernels' numpy twin instead of compiling (``respgrid.fusion.dispatch``),
``never`` compiles as respgrid did before. CPU seconds are the process's (user + system),
the steadier figure on a shared machine.

Run: ``python benchmarks/coldstart.py [--repeats 3] [--demo] [--demo-never]`` (``--demo``
adds ``respgrid demo`` cold and warm, about a minute per cold run; ``--demo-never`` the
same with ``never``). ``benchmarks/run.py`` uses :func:`run_command` for its "W1 end to
end" line.

``--install`` measures a fresh install instead, as a user makes one: a new venv, ``pip
install`` of this checkout (its time: the wheel's build hook compiles the kernels, see
``hatch_build.py``), then ``respgrid demo`` and the W1 build twice each in it, with numba's
own cache (no ``NUMBA_CACHE_DIR``), listing what each run compiles. ``--install --no-aot``
installs with ``RESPGRID_AOT=0`` (no compiled kernels in the wheel), for comparison.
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


def _traced(
    python: str, argv: list[str], env: dict[str, str], *, in_tmp: bool = False
) -> dict[str, Any]:
    """``respgrid argv`` run by ``python`` through this file's ``--trace`` mode in a new
    process (started in a temporary folder if ``in_tmp``): its wall and CPU seconds, and its
    compiles (``compile_wall``, ``compile_cpu``, ``units``)."""
    with tempfile.TemporaryDirectory(prefix="respgrid-cold-") as tmp:
        report = Path(tmp) / "compiles.json"
        cmd = [python, str(HERE), "--trace", str(report), "--", *argv]
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(
            cmd, env=env, check=True, capture_output=True, text=True, cwd=tmp if in_tmp else None
        )
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        result: dict[str, Any] = json.loads(report.read_text())
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    result.update(wall=wall, cpu=cpu)
    return result


def run_command(argv: list[str], cache: Path, env: dict[str, str] | None = None) -> dict[str, Any]:
    """``respgrid argv`` in a new process with numba's cache in ``cache`` (see
    :func:`_traced`)."""
    environ = {**(os.environ if env is None else env), "NUMBA_CACHE_DIR": str(cache)}
    return _traced(sys.executable, argv, environ)


def compiled_units(result: dict[str, Any], top: int = 4) -> str:
    """The largest compiled entries of a run, ``name seconds`` (wall), largest first."""
    units = sorted((u for u in result["units"] if u["depth"] == 0), key=lambda u: -u["wall"])
    shown = [f"{u['name'].rsplit('.', 1)[-1]} {u['wall']:.1f}" for u in units[:top]]
    rest = len(units) - len(shown)
    return ", ".join(shown) + (f", {rest} more" if rest > 0 else "")


# Runs of one command in a row, each with the setting of ``RESPGRID_NUMPY_KERNELS``, sharing
# a numba cache made fresh for the first. W1: cold (the default: the numpy twin, nothing
# compiled), again (nothing was cached, so the same), compiling (``never``: what a cold run
# did before the numpy twin, and the cache filled) and warm (the compiled kernels loaded).
W1_STEPS = (("cold", "auto"), ("again", "auto"), ("compiling", "never"), ("warm", "auto"))
DEMO_STEPS = (("cold", "auto"), ("warm", "auto"))
DEMO_NEVER_STEPS = (("cold never", "never"), ("warm never", "never"))


def cold_and_warm(
    argv: Callable[[str], list[str]], repeats: int, steps: tuple[tuple[str, str], ...]
) -> dict[str, dict[str, Any]]:
    """``repeats`` sequences of runs of ``respgrid argv(tag)``, one per step ``(label,
    setting)``, each sequence with a fresh numba cache (``tag`` names the run, for its output
    paths); by label, the medians of wall and CPU seconds and of the compiles', and the
    compiled units of the middle sequence."""
    runs: list[dict[str, dict[str, Any]]] = []
    for i in range(repeats):
        with tempfile.TemporaryDirectory(prefix="respgrid-numba-") as cache:
            seq = {}
            for label, mode in steps:
                env = {**os.environ, "RESPGRID_NUMPY_KERNELS": mode}
                tag = f"{label.replace(' ', '-')}{i}"
                seq[label] = run_command(argv(tag), Path(cache), env)
        runs.append(seq)

    def median(label: str, key: str) -> float:
        return float(statistics.median(r[label][key] for r in runs))

    return {
        label: {
            "wall": median(label, "wall"),
            "cpu": median(label, "cpu"),
            "compile": median(label, "compile_wall"),
            "compile_cpu": median(label, "compile_cpu"),
            "units": compiled_units(runs[len(runs) // 2][label]),
        }
        for label, _ in steps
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


def _installed(python: Path, argv: list[str]) -> dict[str, Any]:
    """``respgrid argv`` with an installed package's ``python``, numba's own cache."""
    env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_CACHE")}
    env.pop("PYTHONPATH", None)
    return _traced(str(python), argv, env, in_tmp=True)


def fresh_install(aot: bool) -> int:
    """A new venv with this checkout installed; the first and second run of the demo and of
    the W1 build in it (see the module)."""
    repo = HERE.parents[1]
    with tempfile.TemporaryDirectory(prefix="respgrid-install-") as tmp:
        folder = Path(tmp)
        venv = folder / "venv"
        subprocess.run([sys.executable, "-m", "venv", str(venv)], check=True)
        python = venv / "bin" / "python"
        env = {**os.environ, "RESPGRID_AOT": "1" if aot else "0"}
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        start = time.perf_counter()
        subprocess.run(
            [str(python), "-m", "pip", "install", "-q", f"{repo}[viz]"],
            env=env, check=True, capture_output=True, text=True,
        )  # fmt: skip
        wall = time.perf_counter() - start
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        load = os.getloadavg()
        print(
            f"pip install {'with' if aot else 'without (RESPGRID_AOT=0)'} the compiled kernels: "
            f"{wall:.1f} s (cpu {cpu:.1f} s; load {load[0]:.1f})"
        )
        csv = _w1_csv(folder)
        for name, argv in (
            ("demo", lambda tag: ["demo", "--out", str(folder / f"demo-{tag}")]),
            ("build W1", lambda tag: ["build", str(csv), "--out", str(folder / f"w1-{tag}")]),
        ):
            runs = [_installed(python, argv(tag)) for tag in ("first", "second")]
            for tag, f in zip(("first", "second"), runs, strict=True):
                units = compiled_units(f)
                print(
                    f"  {name:8} {tag:6} {f['wall']:6.2f} s (cpu {f['cpu']:6.2f} s); compiling "
                    f"{f['compile_wall']:5.2f} s (cpu {f['compile_cpu']:5.2f} s)"
                    + (f", {units}" if units else "")
                )
            print(
                f"  {name:8} first / second: wall {runs[0]['wall'] / runs[1]['wall']:.2f}, "
                f"cpu {runs[0]['cpu'] / runs[1]['cpu']:.2f}"
            )
    return 0


def main() -> int:
    if len(sys.argv) > 2 and sys.argv[1] == "--trace":
        return _trace(Path(sys.argv[2]), sys.argv[4:])
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="sequences of runs (default 3)")
    parser.add_argument("--demo", action="store_true", help="also time `respgrid demo`")
    parser.add_argument(
        "--demo-never", action="store_true", help="and the demo with RESPGRID_NUMPY_KERNELS=never"
    )
    parser.add_argument(
        "--install", action="store_true", help="measure a fresh venv install instead"
    )
    parser.add_argument(
        "--no-aot", action="store_true", help="--install with RESPGRID_AOT=0 (nothing compiled)"
    )
    args = parser.parse_args()
    if args.install:
        return fresh_install(aot=not args.no_aot)
    with tempfile.TemporaryDirectory(prefix="respgrid-coldstart-") as tmp:
        folder = Path(tmp)
        csv = _w1_csv(folder)
        commands: dict[str, tuple[Callable[[str], list[str]], tuple[tuple[str, str], ...]]] = {
            "build W1": (
                lambda tag: ["build", str(csv), "--out", str(folder / f"w1-{tag}")],
                W1_STEPS,
            )
        }

        def demo(tag: str) -> list[str]:
            return ["demo", "--out", str(folder / f"demo-{tag}")]

        if args.demo:
            commands["demo"] = (demo, DEMO_STEPS)
        if args.demo_never:
            commands["demo (never)"] = (demo, DEMO_NEVER_STEPS)
        load = os.getloadavg()
        print(
            f"medians of {args.repeats} sequences of runs in new processes, each sequence with "
            f"a fresh numba cache (load {load[0]:.1f} {load[1]:.1f} {load[2]:.1f})"
        )
        for name, (argv, steps) in commands.items():
            m = cold_and_warm(argv, args.repeats, steps)
            print(f"  {name}")
            for label, setting in steps:
                f = m[label]
                compiled = f", {f['units']}" if f["units"] else ""
                print(
                    f"    {label:11} ({setting:6}) {f['wall']:6.2f} s (cpu {f['cpu']:6.2f} s); "
                    f"compiling {f['compile']:5.2f} s (cpu {f['compile_cpu']:5.2f} s){compiled}"
                )
            first, last = steps[0][0], steps[-1][0]
            print(
                f"    {first} / {last}: wall {m[first]['wall'] / m[last]['wall']:.2f}, "
                f"cpu {m[first]['cpu'] / m[last]['cpu']:.2f}"
            )
        load = os.getloadavg()
        print(f"load after: {load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
