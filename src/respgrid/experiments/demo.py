"""``respgrid demo``: the paper's experiment, reproduced as numbers and pictures.

Writes into ``out_dir``: ``figure2.png`` (the paper's Figure 2: methods x n on paper-lab,
seed 0), ``truth.png`` (ground truth and the causes of the readings), ``metrics.json``
(every metric, mean and spread over seeds, and every claim's verdict) and ``report.md``.
Further worlds add ``figure2-<world>.png``. The demo replaces its own earlier output in
that folder, and says so; it never touches other files.

Studies: for every world, the three methods at n in {1, 2, 4, 6, 8, 12, 16, 24, 32} and
the classic grid; on the full study (``--worlds all``) also alpha variants (per-cell and
lengths in metres) and the walls' critical angle varied (margins 31, 44 and 55 dB).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from respgrid._version import __version__
from respgrid.core.atomic import atomic_write_text
from respgrid.core.outputs import make_folder
from respgrid.core.progress import Progress
from respgrid.errors import ConfigError
from respgrid.experiments.claims import SENSOR_RATE_HZ, check_claims
from respgrid.experiments.study import (
    MapResult,
    Run,
    Variant,
    aggregate,
    headline,
    make_run,
    score_variant,
)
from respgrid.sim import BUNDLED_WORLDS
from respgrid.viz.figures import write_figure2, write_truth_figure

__all__ = ["OUTPUTS", "DemoConfig", "run_demo"]

OUTPUTS = ("figure2.png", "truth.png", "metrics.json", "report.md")
METHODS = ("bayes", "dempster-shafer", "winner-take-all")
FIGURE_N = (1, 8, 16)
CURVE_N = (1, 2, 4, 6, 8, 12, 16, 24, 32)
ALPHAS: tuple[float | str, ...] = ("per-cell", 0.5, 1.0, 2.0, 5.0)
MARGINS_DB = (31.0, 44.0)
PRIMARY = "paper-lab"


@dataclass(frozen=True, slots=True, kw_only=True)
class DemoConfig:
    """What ``respgrid demo`` runs.

    Parameters
    ----------
    out_dir : Path
        Output folder (created if missing).
    seeds : int
        Simulated runs per world (seeds 0 .. seeds - 1), >= 1; 10 for the full study.
    worlds : tuple of str
        Bundled world names, or ``("all",)``.
    """

    out_dir: Path = Path("respgrid-demo")
    seeds: int = 3
    worlds: tuple[str, ...] = (PRIMARY,)
    extended: bool = field(init=False, default=False)

    def __post_init__(self) -> None:
        if isinstance(self.seeds, bool) or not isinstance(self.seeds, int) or self.seeds < 1:
            raise ConfigError(f"seeds must be an integer >= 1 (got {self.seeds!r})")
        names = (
            tuple(BUNDLED_WORLDS)
            if self.worlds == ("all",)
            else tuple(w.strip() for w in self.worlds)
        )
        unknown = [w for w in names if w not in BUNDLED_WORLDS]
        if unknown or not names:
            valid = ", ".join(sorted(BUNDLED_WORLDS))
            raise ConfigError(
                f"unknown world {', '.join(unknown) or '(none)'}; valid worlds: {valid}, or 'all'"
            )
        object.__setattr__(self, "extended", self.worlds == ("all",))
        object.__setattr__(self, "worlds", names)


def _variants(extended: bool) -> list[Variant]:
    out = [Variant(method=m, directions=n) for m in METHODS for n in CURVE_N]
    out.append(Variant(method="classic", directions=1))
    if extended:
        out += [
            Variant(method=m, directions=8, alpha=a)
            for m in ("bayes", "dempster-shafer")
            for a in ALPHAS
        ]
    return out


def _prepare(out_dir: Path) -> list[str]:
    make_folder(out_dir)
    return [name for name in OUTPUTS if (out_dir / name).exists()] + sorted(
        p.name for p in out_dir.glob("figure2-*.png")
    )


def _echo_points(run: Run) -> tuple[np.ndarray, np.ndarray]:
    true = run.sim.true_readings
    r = np.where(np.isfinite(true.r), true.r, np.nan)
    return true.x + r * np.cos(true.theta), true.y + r * np.sin(true.theta)


def _figures(config: DemoConfig, results: list[MapResult], runs: list[Run]) -> list[Path]:
    written = []
    for world in config.worlds:
        run = next(r for r in runs if r.world == world and r.seed == 0 and r.margin_db == 55.0)
        maps = {
            (r.variant.method, r.variant.directions): r.occupancy
            for r in results
            if r.run is run
            and r.variant.alpha == "per-metre"
            and r.variant.directions in FIGURE_N
            and r.occupancy is not None
        }
        primary = PRIMARY if PRIMARY in config.worlds else config.worlds[0]
        name = "figure2.png" if world == primary else f"figure2-{world}.png"
        odom = run.sim.readings
        written.append(
            write_figure2(
                config.out_dir / name,
                maps,
                run.truth.spec,
                methods=METHODS,
                directions=FIGURE_N,
                path_xy=(odom.x, odom.y),
                truth=run.truth.occupied,
                title=f"{world}, seed 0: {len(odom)} readings, "
                f"{run.truth.spec.resolution * 100:g} cm cells",
            )
        )
        if name == "figure2.png":
            causes = run.sim.readings.cause
            assert causes is not None
            written.append(
                write_truth_figure(
                    config.out_dir / "truth.png",
                    run.truth.spec,
                    run.truth.occupied,
                    true_path=(run.sim.robot_true[:, 0], run.sim.robot_true[:, 1]),
                    echo_xy=_echo_points(run),
                    causes=causes,
                    specular_hard=run.truth.specular_hard,
                    title=f"{world}, seed 0: ground truth (grey: specular-hard) and reading causes",
                )
            )
    return written


def _fmt(stat: dict[str, float | None], digits: int = 3) -> str:
    mean, std = stat["mean"], stat["std"]
    if mean is None:
        return "n/a"
    return f"{mean:.{digits}f}" + ("" if std is None else f" ± {std:.{digits}f}")


def _mean(row: dict[str, Any], key: str, digits: int = 3) -> str:
    value = row[key]["mean"]
    return "n/a" if value is None else f"{value:.{digits}f}"


def _table(rows: list[dict[str, Any]], world: str, *, markdown: bool) -> list[str]:
    chosen = [
        r
        for r in rows
        if r["world"] == world
        and r["alpha"] == "per-metre"
        and r["critical_angle_deg"] == _main_angle(rows, world)
        and (r["directions"] in FIGURE_N or r["method"] == "classic")
    ]
    head = [
        "method",
        "n",
        "F1 top-K",
        "AUC",
        "F1 thr",
        "ghost",
        "noise",
        "spec-hard rec",
        "map score",
        "µs/rd",
    ]
    lines = []
    if markdown:
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    else:
        lines.append(
            f"{'method':16} {'n':>3} {'F1 top-K':>14} {'AUC':>6} {'F1 thr':>6} "
            f"{'ghost':>6} {'noise':>6} {'µs/rd':>6}"
        )
    for r in chosen:
        if markdown:
            cells = [
                r["method"],
                str(r["directions"]),
                _fmt(r["f1"]),
                _fmt(r["auc"]),
                _fmt(r["f1_threshold"]),
                _fmt(r["ghost_cells"], 0),
                _fmt(r["noise_cells"], 0),
                _fmt(r["specular_hard_recall"]),
                _fmt(r["map_score"]),
                _fmt(r["us_per_reading"], 2),
            ]
            lines.append("| " + " | ".join(cells) + " |")
        else:
            lines.append(
                f"{r['method']:16} {r['directions']:>3} {_fmt(r['f1']):>14} "
                f"{_mean(r, 'auc'):>6} {_mean(r, 'f1_threshold'):>6} "
                f"{_mean(r, 'ghost_cells', 0):>6} {_mean(r, 'noise_cells', 0):>6} "
                f"{_mean(r, 'us_per_reading', 2):>6}"
            )
    return lines


def _main_angle(rows: list[dict[str, Any]], world: str) -> float:
    return float(max(r["critical_angle_deg"] for r in rows if r["world"] == world))


def _headline_lines(items: list[dict[str, Any]]) -> list[str]:
    lines = []
    for h in items:
        gain = h["f1_gain"]
        spread = "" if gain["std"] is None else f" ± {gain['std']:.3f}"
        lines.append(
            f"headline {h['world']} (critical angle {h['critical_angle_deg']:.0f} deg): "
            "response grid "
            f"(Bayes, n = 8) top-K F1 {h['response_grid_f1']:.3f} vs classic grid "
            f"{h['classic_f1']:.3f}: gain {gain['mean']:+.3f}{spread} over {h['seeds']} seeds"
        )
    return lines


def _report(
    config: DemoConfig,
    rows: list[dict[str, Any]],
    claims: list[dict[str, Any]],
    runs: list[Run],
    seconds: float,
    headline_items: list[dict[str, Any]],
) -> str:
    lines = [
        "# respgrid demo: the paper's experiment reproduced",
        "",
        f"respgrid {__version__}; worlds {', '.join(config.worlds)}; {config.seeds} seeds; "
        f"{seconds:.1f} s. Rerun: `respgrid demo --out {config.out_dir} --seeds {config.seeds} "
        f"--worlds {'all' if config.extended else ','.join(config.worlds)}`.",
        "",
        "![Figure 2](figure2.png)",
        "",
        "![truth](truth.png)",
        "",
    ]
    for world in config.worlds:
        wr = [r for r in runs if r.world == world and r.margin_db == 55.0]
        counts: dict[str, int] = {}
        for run in wr:
            for cause, c in run.sim.cause_counts().items():
                counts[cause] = counts.get(cause, 0) + c
        total = sum(counts.values())
        lines += [
            f"## {world}",
            "",
            f"Readings per run: {total // max(len(wr), 1)}; causes over all seeds: "
            + ", ".join(f"{k} {100 * v / total:.1f} %" for k, v in counts.items() if v),
            f"Critical angle of smooth walls: {_main_angle(rows, world):.1f} degrees.",
            "",
            *_table(rows, world, markdown=True),
            "",
        ]
        curve = [
            r
            for r in rows
            if r["world"] == world
            and r["alpha"] == "per-metre"
            and r["critical_angle_deg"] == _main_angle(rows, world)
            and r["method"] in METHODS
        ]
        lines += [
            "Top-K F1 against n:",
            "",
            "| method | " + " | ".join(str(n) for n in CURVE_N) + " |",
            "|---|" + "---|" * len(CURVE_N),
        ]
        for method in METHODS:
            vals = {r["directions"]: r["f1"]["mean"] for r in curve if r["method"] == method}
            lines.append(
                f"| {method} | "
                + " | ".join("n/a" if vals.get(n) is None else f"{vals[n]:.3f}" for n in CURVE_N)
                + " |"
            )
        lines.append("")
        if config.extended:
            alt = [r for r in rows if r["world"] == world and r["alpha"] != "per-metre"]
            if alt:
                lines += [
                    "Alpha variants (n = 8):",
                    "",
                    "| method | alpha | F1 top-K | AUC | F1 thr |",
                    "|---|---|---|---|---|",
                ]
                for r in alt:
                    lines.append(
                        f"| {r['method']} | {r['alpha']} | {_fmt(r['f1'])} | {_fmt(r['auc'])} "
                        f"| {_fmt(r['f1_threshold'])} |"
                    )
                lines.append("")
            angles = sorted({r["critical_angle_deg"] for r in rows if r["world"] == world})
            if len(angles) > 1:
                lines += [
                    "Critical angle varied (n = 8, and the classic grid):",
                    "",
                    "| method | critical angle | F1 top-K |",
                    "|---|---|---|",
                ]
                for r in rows:
                    if (
                        r["world"] == world
                        and r["alpha"] == "per-metre"
                        and (r["directions"] == 8 or r["method"] == "classic")
                    ):
                        lines.append(
                            f"| {r['method']} n={r['directions']} "
                            f"| {r['critical_angle_deg']:.1f} | {_fmt(r['f1'])} |"
                        )
                lines.append("")
    lines += ["## Headline: the response grid against the classic grid", ""]
    lines += [f"- {line.removeprefix('headline ')}" for line in _headline_lines(headline_items)]
    lines.append("")
    lines += ["## The paper's claims", ""]
    for claim in claims:
        verdict = "holds" if claim["holds"] else "does not hold"
        lines += [
            f"**{claim['id']}: {claim['text']}**: {verdict}.",
            "",
            f"- criterion: {claim['criterion']}",
            f"- evidence: {claim['evidence']}",
            "",
        ]
    return "\n".join(lines) + "\n"


def run_demo(config: DemoConfig) -> dict[str, Any]:
    """Run the study; write the figures, ``metrics.json`` and ``report.md``; return the metrics."""
    start = time.perf_counter()
    replaced = _prepare(config.out_dir)
    if replaced:
        print(f"replacing the earlier demo output in {config.out_dir}: {', '.join(replaced)}")
    margins = (55.0, *MARGINS_DB) if config.extended else (55.0,)
    jobs = [(w, s, m) for w in config.worlds for s in range(config.seeds) for m in margins]
    variants = _variants(config.extended)
    bar = Progress("simulating", len(jobs))
    runs = []
    for world, seed, margin in jobs:
        runs.append(make_run(world, seed, margin_db=margin))
        bar.advance()
    bar.close()
    primary = config.worlds[0] if PRIMARY not in config.worlds else PRIMARY
    results: list[MapResult] = []
    todo = sum(len(variants) if r.margin_db == 55.0 else 7 for r in runs)
    bar = Progress("mapping", todo)
    for run in runs:
        chosen = (
            variants
            if run.margin_db == 55.0
            else [Variant(method=m, directions=n) for m in METHODS for n in (1, 8)]
            + [Variant(method="classic", directions=1)]
        )
        for variant in chosen:
            keep = (run.seed == 0 and variant.directions in FIGURE_N) or (
                run.world == primary and variant.directions == 8
            )
            results.append(score_variant(variant, run, keep_maps=keep and run.margin_db == 55.0))
            bar.advance()
    bar.close()
    rows = aggregate(results)
    main = [
        r
        for r in results
        if r.run.world == primary and r.run.margin_db == 55.0 and r.variant.alpha == "per-metre"
    ]
    other_angles = [
        r
        for r in results
        if r.run.world == primary and r.run.margin_db != 55.0 and r.variant.alpha == "per-metre"
    ]
    claims = check_claims(main, other_angles)
    written = _figures(config, results, runs)
    seconds = time.perf_counter() - start
    metrics = {
        "version": 1,
        "config": {
            "respgrid_version": __version__,
            "worlds": list(config.worlds),
            "seeds": config.seeds,
            "extended": config.extended,
            "rig": "rotating (48 readings a sweep)",
            "resolution": 0.04,
            "methods": [*METHODS, "classic"],
            "directions": list(CURVE_N),
            "figure_directions": list(FIGURE_N),
            "alpha_default": "per-metre",
            "alpha_variants": [str(a) for a in ALPHAS] if config.extended else [],
            "margins_db": list(margins),
            "sensor_rate_hz": SENSOR_RATE_HZ,
            "claims_world": primary,
            "echo_model": "EchoModel.paper()",
            "odometry": "OdometryModel() default drift",
            "seconds": round(seconds, 2),
        },
        "results": rows,
        "claims": claims,
    }
    written.append(
        atomic_write_text(
            config.out_dir / "metrics.json",
            json.dumps(metrics, indent=1, allow_nan=False) + "\n",
            overwrite=True,
        )
    )
    written.append(
        atomic_write_text(
            config.out_dir / "report.md",
            _report(config, rows, claims, runs, seconds, headline(results)),
            overwrite=True,
        )
    )
    print("\n".join(_table(rows, primary, markdown=False)))
    print()
    for line in _headline_lines(headline(results)):
        print(line)
    print()
    for c in claims:
        print(f"{c['id']} {'holds' if c['holds'] else 'FAILS'}: {c['text']}")
    print()
    print(f"wrote {', '.join(str(p) for p in written)} in {seconds:.1f} s")
    return metrics
