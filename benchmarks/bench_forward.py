"""Forward map: speed, memory and quality on the study's worlds (docs/forward-map.md).

Run: ``python benchmarks/bench_forward.py [--quality] [--seeds 1000,1001] [--udacity DIR]``.

Speed (one row per log): compile time apart (a first build of a tiny log), then the warm
build of

- the paper's run: ``paper-lab``, seed 1000, 1,440 readings, 4 cm cells, the study's grid;
- with ``--udacity DIR`` (the folder of ``measurement.txt`` and ``poses.txt``), the Udacity
  corridor at 5 cm over the extent of its readings, as ``respgrid build --method forward``;

with the EM iterations, seconds per iteration, the cone cells walked per iteration (readings
x cone cells: the cost model; counted as the response grid's hits over the same readings)
and the peak memory the build allocates (tracemalloc), against cells and readings. The
response grid (Bayes, n = 8) over the same readings is the baseline of the same run.

``--quality``: mean top-K F1 (the study's scoring) of the forward map (the default options;
``--poses`` / ``--no-poses``: with the sweep pose graph on / off; ``--compare-poses``: both,
paired on each run) and of the best of the nine paper configurations (three methods x n in
{1, 8, 16}; ``--no-paper`` skips them) on paper-lab and mirror-hallway (``--worlds``, e.g.
``office``) at the study's margins (31, 44, 55 dB: critical angles 15, 25, 40 degrees;
``--margins``), on the given seeds, with the study's drifting odometry (``--perfect``: the
true poses logged). ``--no-speed`` skips the speed rows. Tuning uses seeds >= 1000 only;
the scored seeds 0-9 are the study's. With ``--variant NAME:key=value,...`` (``ForwardOptions``
fields, repeatable) each variant is scored beside the forward map on the same runs.

``--variant`` without ``--quality``: the paired comparison, taking turns in one process, of
the default and each variant (mean F1 per cell, the difference to the default, the seeds
above it; ``--perfect``: perfect odometry; ``--no-paper``: without the best of nine;
``--cells WORLD:DB,...``: the cells, all six by default).
"""

from __future__ import annotations

import argparse
import ast
import math
import statistics
import tempfile
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np

from respgrid import ForwardOptions, GridSpec, ResponseGrid, SonarModel, forward_map
from respgrid.evaluate import evaluate_map
from respgrid.experiments.study import Run, Variant, _sonar_for, make_run, score_variant

MARGINS_DB = (31.0, 44.0, 55.0)
PAPER_CONFIGS = [
    (m, n) for m in ("bayes", "dempster-shafer", "winner-take-all") for n in (1, 8, 16)
]


def _compile() -> float:
    spec = GridSpec.from_bounds(0.0, 0.0, 2.0, 2.0, resolution=0.1)
    start = time.perf_counter()
    forward_map(spec, SonarModel(), [1.0, 1.0], [1.0, 1.0], [0.0, 1.0], [0.6, math.inf])
    return time.perf_counter() - start


def _speed_row(label: str, spec: GridSpec, sonar: object, arrays: tuple[np.ndarray, ...]) -> None:
    x, y, th, r = arrays
    models = sonar if isinstance(sonar, list) else None
    base_sonar = models[0] if models else sonar
    warm = ResponseGrid(spec, base_sonar, "bayes", 8, coverage=False, hits=True)  # type: ignore[arg-type]
    warm.update_many(x[:1], y[:1], th[:1], r[:1], sonar=models[:1] if models else None)
    grid = ResponseGrid(spec, base_sonar, "bayes", 8, coverage=False, hits=True)  # type: ignore[arg-type]
    start = time.perf_counter()
    grid.update_many(x, y, th, r, sonar=models)
    baseline = time.perf_counter() - start
    cone_cells = int(grid.hits().sum())
    tracemalloc.start()
    start = time.perf_counter()
    fmap = forward_map(spec, sonar, x, y, th, r)  # type: ignore[arg-type]
    seconds = time.perf_counter() - start
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    it = fmap.iterations
    print(
        f"{label:<12} {len(x):>6} readings {spec.size:>8} cells  {seconds:7.2f} s warm "
        f"({it} iterations, {seconds / it:.3f} s each; Bayes n=8 {baseline:.3f} s)  "
        f"{cone_cells / 1e6:.2f} M cone cells/iteration  "
        f"{1e9 * seconds / it / max(cone_cells, 1):.0f} ns per cone cell  "
        f"peak {peak / 1e6:.1f} MB ({peak / spec.size:.0f} B/cell)"
    )
    print(f"{'':<12} {fmap.report.lines()[1].strip()}")


def _udacity(folder: Path) -> None:
    from respgrid.io.logs import LogOptions, read_log, sonar_models
    from respgrid.io.logspec import Units
    from respgrid.mapping.mapper import readings_bounds

    spec_file = Path(__file__).resolve().parents[1] / "docs/examples/udacity-robond-8sonar.toml"
    # The log spec names its tables relative to itself: a copy in a temporary folder names
    # them by absolute path, so nothing is written beside the user's data (often read-only).
    text = spec_file.read_text(encoding="utf-8")
    for name in ("poses.txt", "measurement.txt"):
        text = text.replace(f'file = "{name}"', f'file = "{(folder / name).resolve().as_posix()}"')
    with tempfile.TemporaryDirectory() as tmp:
        target = Path(tmp) / spec_file.name
        target.write_text(text, encoding="utf-8")
        log = read_log(target, LogOptions(units=Units()))
    rd = log.readings
    models = sonar_models(log, SonarModel(max_range=5.0))
    assert models is not None
    reach = max(m.max_range for m in models)
    bounds = readings_bounds(rd.x, rd.y, rd.theta, rd.r, max_range=reach, margin=0.5)
    spec = GridSpec.from_bounds(*bounds, resolution=0.05)
    _speed_row("udacity", spec, list(models), (rd.x, rd.y, rd.theta, rd.r))


def _forward_f1(run: Run, options: ForwardOptions) -> tuple[float, int]:
    sonar, _, _ = _sonar_for(Variant(method="bayes", directions=8), run)
    rd = run.sim.readings
    fmap = forward_map(run.truth.spec, sonar, rd.x, rd.y, rd.theta, rd.r, options=options)
    truth = run.truth
    metrics = evaluate_map(fmap.occupancy(), "forward", occupied=truth.occupied, seen=truth.seen)
    return metrics.f1, fmap.iterations


def _quality(
    seeds: list[int],
    options: ForwardOptions,
    *,
    worlds: tuple[str, ...] = ("paper-lab", "mirror-hallway"),
    margins: tuple[float, ...] = MARGINS_DB,
    perfect: bool = False,
    compare_poses: bool = False,
    paper_configs: bool = True,
    variants: tuple[tuple[str, ForwardOptions], ...] = (),
) -> None:
    """One row per world and margin; ``compare_poses``: the forward map with ``poses=False``
    and ``poses=True`` on each run, paired (``options`` otherwise); each of ``variants`` on
    a line of its own below, against the last forward contender."""
    contenders = (
        {"no poses": replace(options, poses=False), "poses": replace(options, poses=True)}
        if compare_poses
        else {"forward": options}
    )
    for world in worlds:
        for margin in margins:
            fwd: dict[str, list[float]] = {name: [] for name in contenders}
            iterations: dict[str, list[int]] = {name: [] for name in contenders}
            ceilings: list[float] = []
            paper: dict[str, list[float]] = {}
            others: dict[str, list[float]] = {name: [] for name, _ in variants}
            for seed in seeds:
                run = make_run(world, seed, margin_db=margin, perfect_odometry=perfect)
                for name, opts in contenders.items():
                    f1, its = _forward_f1(run, opts)
                    fwd[name].append(f1)
                    iterations[name].append(its)
                ceilings.append(run.ceiling)
                for name, variant in variants:
                    others[name].append(_forward_f1(run, variant)[0])
                if paper_configs:
                    for method, n in PAPER_CONFIGS:
                        result = score_variant(
                            Variant(method=method, directions=n), run, keep_maps=False
                        )
                        paper.setdefault(f"{method} n={n}", []).append(result.metrics.f1)
            angle = run.critical_angle_deg
            ceiling = statistics.fmean(ceilings)
            parts = [f"{world:<15} {angle:4.0f} deg"]
            if perfect:
                parts.append("perfect")
            for name in contenders:
                each = " ".join(f"{f:.3f}" for f in fwd[name])
                parts.append(
                    f"{name} {statistics.fmean(fwd[name]):.3f} ({each}; iterations "
                    f"{statistics.fmean(iterations[name]):.1f})"
                )
            if compare_poses:
                ups = sum(b > a for a, b in zip(*fwd.values(), strict=True))
                parts.append(f"poses up {ups}/{len(seeds)}")
            if paper:
                best = max(paper, key=lambda k: statistics.fmean(paper[k]))
                best_f1 = statistics.fmean(paper[best])
                target = best_f1 + max(0.03, (ceiling - best_f1) / 3.0)
                last = fwd[list(contenders)[-1]]
                wins = sum(f > b for f, b in zip(last, paper[best], strict=True))
                parts.append(
                    f"best {best} {best_f1:.3f}  diff {statistics.fmean(last) - best_f1:+.3f}  "
                    f"target {target:.3f}  wins {wins}/{len(seeds)}"
                )
            parts.append(f"ceiling {ceiling:.3f}")
            print("  ".join(parts), flush=True)
            last = fwd[list(contenders)[-1]]
            for name, values in others.items():
                up = sum(a > b for a, b in zip(values, last, strict=True))
                line = (
                    f"{'':<15} {'':>8}  {name} {statistics.fmean(values):.3f}  diff "
                    f"{statistics.fmean(values) - statistics.fmean(last):+.3f} "
                    f"({up}/{len(seeds)} above forward)"
                )
                if paper:
                    above = sum(a > b for a, b in zip(values, paper[best], strict=True))
                    line += f"  wins {above}/{len(seeds)}"
                print(line, flush=True)


def _parse_variant(text: str) -> tuple[str, dict[str, object]]:
    """``NAME:key=value,key=value`` (values as Python literals; strings bare)."""
    name, _, body = text.partition(":")
    fields: dict[str, object] = {}
    for item in filter(None, body.split(",")):
        key, _, value = item.partition("=")
        try:
            fields[key.strip()] = ast.literal_eval(value.strip())
        except (ValueError, SyntaxError):
            fields[key.strip()] = value.strip()
    return name, fields


def _paired(
    seeds: list[int],
    variants: list[str],
    *,
    perfect: bool,
    paper: bool,
    cells: list[tuple[str, float]] | None = None,
) -> None:
    """The default and each variant on the same runs, taking turns in one process: mean
    F1 per cell, the difference to the default and the seeds above it."""
    named = [("default", ForwardOptions())] + [
        (name, ForwardOptions(**fields)) for name, fields in map(_parse_variant, variants)
    ]
    table: dict[str, list[float]] = {name: [] for name, _ in named}
    table["best of nine"] = []
    every = [(w, m) for w in ("paper-lab", "mirror-hallway") for m in MARGINS_DB]
    for world, margin in every if cells is None else cells:
        scores: dict[str, list[float]] = {name: [] for name, _ in named}
        best: list[float] = []
        for seed in seeds:
            run = make_run(world, seed, margin_db=margin, perfect_odometry=perfect)
            for name, options in named:
                scores[name].append(_forward_f1(run, options)[0])
            if paper:
                best.append(
                    max(
                        score_variant(
                            Variant(method=m, directions=n), run, keep_maps=False
                        ).metrics.f1
                        for m, n in PAPER_CONFIGS
                    )
                )
        base = scores["default"]
        parts = []
        for name, _ in named:
            mean = statistics.fmean(scores[name])
            table[name].append(mean)
            up = sum(a > b for a, b in zip(scores[name], base, strict=True))
            parts.append(f"{name} {mean:.3f} ({mean - statistics.fmean(base):+.3f}, {up} up)")
        if paper:
            table["best of nine"].append(statistics.fmean(best))
            parts.append(f"best-of-nine {statistics.fmean(best):.3f}")
        print(f"{world:<15} {margin:.0f} dB  " + "  ".join(parts), flush=True)
    for name, values in table.items():
        if values:
            row = " / ".join(f"{v:.3f}" for v in values)
            print(f"{name:<14} {row}  mean {statistics.fmean(values):.3f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--quality", action="store_true")
    parser.add_argument("--seeds", default="1000,1001")
    parser.add_argument("--udacity", type=Path, default=None)
    parser.add_argument(
        "--poses", action="store_true", help="quality: the forward map with poses=True"
    )
    parser.add_argument(
        "--no-poses", action="store_true", help="quality: the forward map with poses=False"
    )
    parser.add_argument(
        "--compare-poses",
        action="store_true",
        help="quality: poses=False and poses=True on each run, paired",
    )
    parser.add_argument("--perfect", action="store_true", help="quality: perfect odometry")
    parser.add_argument("--worlds", default="paper-lab,mirror-hallway")
    parser.add_argument("--margins", default=",".join(f"{m:g}" for m in MARGINS_DB))
    parser.add_argument(
        "--no-paper", action="store_true", help="quality: skip the nine paper configurations"
    )
    parser.add_argument(
        "--no-speed", action="store_true", help="skip the speed rows (quality only)"
    )
    parser.add_argument(
        "--variant",
        action="append",
        default=[],
        help="NAME:key=value,... (ForwardOptions fields): scored beside the default",
    )
    parser.add_argument("--cells", default="", help="paired: WORLD:DB,... (default: all six)")
    args = parser.parse_args()
    if args.poses and args.no_poses:
        parser.error("--poses and --no-poses exclude each other")
    if args.variant and not args.quality:
        seeds = [int(s) for s in args.seeds.split(",")]
        cells = None
        if args.cells:
            cells = [(w, float(m)) for w, m in (c.split(":") for c in args.cells.split(","))]
        _paired(seeds, args.variant, perfect=args.perfect, paper=not args.no_paper, cells=cells)
        return 0
    print(f"compile      {_compile():.1f} s (first build: numba compiles or loads its cache)")
    if not args.no_speed:
        run = make_run("paper-lab", 1000)
        rd = run.sim.readings
        sonar, _, _ = _sonar_for(Variant(method="bayes", directions=8), run)
        _speed_row("paper-lab", run.truth.spec, sonar, (rd.x, rd.y, rd.theta, rd.r))
        if args.udacity is not None:
            _udacity(args.udacity)
    if args.quality:
        options = ForwardOptions()
        if args.poses or args.no_poses:
            options = replace(options, poses=args.poses)
        _quality(
            [int(s) for s in args.seeds.split(",")],
            options,
            worlds=tuple(args.worlds.split(",")),
            margins=tuple(float(m) for m in args.margins.split(",")),
            perfect=args.perfect,
            compare_poses=args.compare_poses,
            paper_configs=not args.no_paper,
            variants=tuple(
                (name, ForwardOptions(**fields))
                for name, fields in map(_parse_variant, args.variant)
            ),
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
