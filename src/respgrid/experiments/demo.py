"""``respgrid demo``: the paper's experiment, reproduced as numbers and pictures.

Writes into ``out_dir``: ``figure2.png`` (the paper's Figure 2: methods x n on paper-lab,
seed 0), ``truth.png`` (ground truth and the causes of the readings), ``metrics.json``
(every metric, mean and spread over seeds, every claim's verdict and the forward map's
targets) and ``report.md``. Further worlds add ``figure2-<world>.png``; the full study adds
``figure-forward.png`` (and ``figure-forward-<world>.png``): the forward map beside Bayes
n = 8 and the classic grid at 15 and 40 degrees. The demo replaces its own earlier output
in that folder, and says so; it never touches other files.

Studies: for every world, the rows of :data:`~respgrid.experiments.study.STUDY_ROWS` (the
paper's nine configurations, the classic grid, the forward map) and the three methods at
n in {1, 2, 4, 6, 8, 12, 16, 24, 32}; on the full study (``--worlds all``) also alpha
variants (per-cell and lengths in metres), the walls' critical angle varied (margins 31,
44 and 55 dB: every study row at each) and the office with perfect odometry. Every run
carries its observability ceiling, and every map its share of it.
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
from respgrid.experiments.claims import (
    PERFECT_ODOMETRY_WORLD,
    SENSOR_RATE_HZ,
    check_claims,
    forward_targets,
)
from respgrid.experiments.study import (
    CLASSIC,
    FORWARD,
    PAPER_N,
    STUDY_ROWS,
    MapResult,
    Run,
    Variant,
    aggregate,
    headline,
    make_run,
    score_variant,
)
from respgrid.sim import BUNDLED_WORLDS
from respgrid.viz.figures import PanelMap, write_figure2, write_map_panel, write_truth_figure

__all__ = ["OUTPUTS", "DemoConfig", "run_demo"]

OUTPUTS = ("figure2.png", "truth.png", "metrics.json", "report.md")
METHODS = ("bayes", "dempster-shafer", "winner-take-all")
FIGURE_N = (1, 8, 16)
CURVE_N = (1, 2, 4, 6, 8, 12, 16, 24, 32)
ALPHAS: tuple[float | str, ...] = ("per-cell", 0.5, 1.0, 2.0, 5.0)
MARGINS_DB = (31.0, 44.0)
PRESET_MARGIN_DB = 55.0
PANEL_MARGINS_DB = (31.0, 55.0)  # the forward panel: 15 and 40 degree critical angles
PRIMARY = "paper-lab"
# The default demo (3 seeds, one world) carries the forward row only while its warm run
# stays under 30 s (issue 14); the full study always does. Measured in
# docs/paper-reproduction.md.
QUICK_DEMO_FORWARD = False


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
    forward : bool or None
        Whether every run also gets the forward map's row. ``None`` (default): the full
        study does, the quick demo only while :data:`QUICK_DEMO_FORWARD` says its warm run
        stays under 30 s. ``False`` skips it (a forward build takes seconds per run where
        the response grids take milliseconds).
    """

    out_dir: Path = Path("respgrid-demo")
    seeds: int = 3
    worlds: tuple[str, ...] = (PRIMARY,)
    forward: bool | None = None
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


def _study_rows(config: DemoConfig) -> list[Variant]:
    """The rows every run scores, at every critical angle and odometry."""
    forward = (config.extended or QUICK_DEMO_FORWARD) if config.forward is None else config.forward
    return [v for v in STUDY_ROWS if forward or v != FORWARD]


def _variants(config: DemoConfig) -> list[Variant]:
    """The rows of the preset's runs: the study rows, the rest of the n curve, alphas."""
    extended = config.extended
    out = _study_rows(config)
    out += [Variant(method=m, directions=n) for m in METHODS for n in CURVE_N if n not in PAPER_N]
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
        p.name
        for pattern in ("figure2-*.png", "figure-forward*.png")
        for p in out_dir.glob(pattern)
    )


def _echo_points(run: Run) -> tuple[np.ndarray, np.ndarray]:
    true = run.sim.true_readings
    r = np.where(np.isfinite(true.r), true.r, np.nan)
    return true.x + r * np.cos(true.theta), true.y + r * np.sin(true.theta)


def _figures(config: DemoConfig, results: list[MapResult], runs: list[Run]) -> list[Path]:
    written = []
    for world in config.worlds:
        run = next(r for r in runs if r.world == world and r.seed == 0 and _is_preset(r))
        maps = {
            (r.variant.method, r.variant.directions): r.occupancy
            for r in results
            if r.run is run
            and r.variant.alpha == "per-metre"
            and r.variant.directions in FIGURE_N
            and r.variant.method in METHODS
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
    written += _forward_panels(config, results, runs)
    return written


def _is_preset(run: Run) -> bool:
    return run.margin_db == PRESET_MARGIN_DB and run.odometry == "drift"


def _forward_panels(config: DemoConfig, results: list[MapResult], runs: list[Run]) -> list[Path]:
    """Forward beside Bayes n = 8 and the classic grid at 15 and 40 degrees, seed 0."""
    shown = (CLASSIC, Variant(method="bayes", directions=8), FORWARD)
    names = {CLASSIC: "classic grid (Bayes n = 1, 0.7 / 0.3)", FORWARD: "forward map"}
    primary = PRIMARY if PRIMARY in config.worlds else config.worlds[0]
    written = []
    for world in config.worlds:
        rows = []
        for margin in PANEL_MARGINS_DB:
            maps = {
                r.variant: r
                for r in results
                if r.run.world == world
                and r.run.seed == 0
                and r.run.margin_db == margin
                and r.run.odometry == "drift"
                and r.occupancy is not None
            }
            if all(v in maps for v in shown):
                rows.append([_panel_map(maps[v], names.get(v, v.label)) for v in shown])
        if len(rows) < len(PANEL_MARGINS_DB):
            continue
        run = next(r for r in runs if r.world == world and r.seed == 0 and _is_preset(r))
        odom = run.sim.readings
        name = "figure-forward.png" if world == primary else f"figure-forward-{world}.png"
        written.append(
            write_map_panel(
                config.out_dir / name,
                rows,
                run.truth.spec,
                path_xy=(odom.x, odom.y),
                truth=run.truth.occupied,
                title=f"{world}, seed 0: the forward map beside the response grid and the "
                "classic grid, smooth walls answering to 15 and 40 degrees",
            )
        )
    return written


def _panel_map(result: MapResult, name: str) -> PanelMap:
    assert result.occupancy is not None  # only kept maps reach the panel
    return PanelMap(
        values=result.occupancy,
        method="bayes" if result.variant.method == "classic" else result.variant.method,
        title=f"{name}, {result.run.critical_angle_deg:.0f} deg: top-K F1 "
        f"{result.metrics.f1:.2f} (ceiling {result.run.ceiling:.2f})",
    )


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
        and r["odometry"] == "drift"
        and r["alpha"] == "per-metre"
        and r["critical_angle_deg"] == _main_angle(rows, world)
        and (r["directions"] in FIGURE_N or r["method"] in ("classic", FORWARD.method))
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
        "of ceiling",
        "µs/rd",
    ]
    lines = []
    if markdown:
        lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    else:
        lines.append(
            f"{'method':16} {'n':>3} {'F1 top-K':>14} {'AUC':>6} {'F1 thr':>6} "
            f"{'ghost':>6} {'noise':>6} {'ceil %':>6} {'µs/rd':>8}"
        )
    for r in chosen:
        n = "-" if r["directions"] is None else str(r["directions"])
        if markdown:
            cells = [
                r["method"],
                n,
                _fmt(r["f1"]),
                _fmt(r["auc"]),
                _fmt(r["f1_threshold"]),
                _fmt(r["ghost_cells"], 0),
                _fmt(r["noise_cells"], 0),
                _fmt(r["specular_hard_recall"]),
                _fmt(r["map_score"]),
                _fmt(r["ceiling_share"]),
                _fmt(r["us_per_reading"], 2),
            ]
            lines.append("| " + " | ".join(cells) + " |")
        else:
            lines.append(
                f"{r['method']:16} {n:>3} {_fmt(r['f1']):>14} "
                f"{_mean(r, 'auc'):>6} {_mean(r, 'f1_threshold'):>6} "
                f"{_mean(r, 'ghost_cells', 0):>6} {_mean(r, 'noise_cells', 0):>6} "
                f"{_percent(r['ceiling_share']):>6} {_mean(r, 'us_per_reading', 2):>8}"
            )
    return lines


def _percent(stat: dict[str, float | None]) -> str:
    return "n/a" if stat["mean"] is None else f"{100 * stat['mean']:.0f}"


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
    targets: list[dict[str, Any]],
) -> str:
    lines = [
        "# respgrid demo: the paper's experiment reproduced",
        "",
        f"respgrid {__version__}; worlds {', '.join(config.worlds)}; {config.seeds} seeds; "
        f"{seconds:.1f} s. Rerun: `respgrid demo --out {config.out_dir} --seeds {config.seeds} "
        f"--worlds {'all' if config.extended else ','.join(config.worlds)}"
        + ("" if config.forward is None else " --forward" if config.forward else " --no-forward")
        + "`.",
        "",
        "![Figure 2](figure2.png)",
        "",
        "![truth](truth.png)",
        "",
    ]
    if (config.out_dir / "figure-forward.png").exists():
        lines += ["![the forward map](figure-forward.png)", ""]
    for world in config.worlds:
        wr = [r for r in runs if r.world == world and _is_preset(r)]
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
            and r["odometry"] == "drift"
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
            alt = [
                r
                for r in rows
                if r["world"] == world and r["odometry"] == "drift" and r["alpha"] != "per-metre"
            ]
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
                        and r["odometry"] == "drift"
                        and r["alpha"] == "per-metre"
                        and (r["directions"] == 8 or r["method"] == "classic")
                    ):
                        lines.append(
                            f"| {r['method']} n={r['directions']} "
                            f"| {r['critical_angle_deg']:.1f} | {_fmt(r['f1'])} |"
                        )
                lines.append("")
    lines += _every_row_lines(config, rows)
    lines += _target_lines(targets)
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


def _row_label(row: dict[str, Any]) -> str:
    return row["method"] if row["directions"] is None else f"{row['method']} n={row['directions']}"


def _every_row_lines(config: DemoConfig, rows: list[dict[str, Any]]) -> list[str]:
    """Top-K F1 (and share of the ceiling) of every study row at every critical angle."""
    labels = [v.label for v in _study_rows(config)]
    lines = [
        "## Every study row at every critical angle",
        "",
        "Top-K F1, mean over seeds, and in brackets its share of the run's observability "
        "ceiling (the top-K F1 of the map of exactly the truly occupied seen cells within "
        "one cell of a direct echo's arc: what the sonar let any method see).",
        "",
    ]
    # In the rows' order (drifting odometry first), not a set's: a set of strings iterates
    # in an order that changes from run to run with Python's hash seed.
    groups = sorted(
        dict.fromkeys((r["world"], r["odometry"]) for r in rows), key=lambda g: g[1] != "drift"
    )
    for world, odometry in groups:
        chosen = {
            (_row_label(r), r["critical_angle_deg"]): r
            for r in rows
            if r["world"] == world and r["odometry"] == odometry and r["alpha"] == "per-metre"
        }
        angles = sorted({angle for _, angle in chosen})
        lines += [
            f"### {world}" + ("" if odometry == "drift" else f", {odometry} odometry"),
            "",
            "| row | " + " | ".join(f"{a:.0f} deg" for a in angles) + " |",
            "|---|" + "---|" * len(angles),
        ]
        ceilings = [
            next((r for (_, a), r in chosen.items() if a == angle), None) for angle in angles
        ]
        lines.append(
            "| ceiling | "
            + " | ".join("n/a" if r is None else _fmt(r["ceiling"]) for r in ceilings)
            + " |"
        )
        for label in labels:
            cells = []
            for angle in angles:
                row = chosen.get((label, angle))
                cells.append(
                    "n/a"
                    if row is None
                    else f"{_fmt(row['f1'])} ({_percent(row['ceiling_share'])} %)"
                )
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return lines


def _target_lines(targets: list[dict[str, Any]]) -> list[str]:
    if not targets:
        return []
    lines = [
        "## The forward map against the best of the paper's nine configurations",
        "",
        "Target per cell: forward >= best + max(0.03, (ceiling - best) / 3) and forward above "
        "best in at least 80 % of the paired seeds; with perfect odometry, forward >= best.",
        "",
        "| world | critical angle | best of nine | forward | ceiling | target "
        "| seeds forward > best | verdict |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for t in targets:
        world = t["world"] + ("" if t["odometry"] == "drift" else f" ({t['odometry']} odometry)")
        forward = "n/a" if t["forward_f1"] is None else f"{t['forward_f1']:.3f}"
        above = (
            "n/a"
            if t["forward_above_best_seeds"] is None
            else f"{t['forward_above_best_seeds']} / {t['seeds']}"
        )
        verdict = {None: "not run", True: "**passes**", False: "misses"}[t["passes"]]
        lines.append(
            f"| {world} | {t['critical_angle_deg']:.0f} deg | {t['best']} ({t['best_f1']:.3f}) "
            f"| {forward} | {t['ceiling']:.3f} | {t['target']:.3f} | {above} | {verdict} |"
        )
    return [*lines, ""]


def _target_summary(targets: list[dict[str, Any]]) -> list[str]:
    out = []
    for t in targets:
        if t["forward_f1"] is None:
            continue
        odometry = "" if t["odometry"] == "drift" else f", {t['odometry']} odometry"
        out.append(
            f"target {t['world']} ({t['critical_angle_deg']:.0f} deg{odometry}): forward "
            f"{t['forward_f1']:.3f} vs best {t['best']} {t['best_f1']:.3f}, target "
            f"{t['target']:.3f}, ceiling {t['ceiling']:.3f}, above best in "
            f"{t['forward_above_best_seeds']} / {t['seeds']} seeds: "
            + ("passes" if t["passes"] else "MISSES")
        )
    return out


def _jobs(config: DemoConfig) -> list[tuple[str, int, float, bool]]:
    """(world, seed, margin, perfect odometry) of every run."""
    margins = (PRESET_MARGIN_DB, *MARGINS_DB) if config.extended else (PRESET_MARGIN_DB,)
    jobs = [(w, s, m, False) for w in config.worlds for s in range(config.seeds) for m in margins]
    if config.extended and PERFECT_ODOMETRY_WORLD in config.worlds:
        jobs += [(PERFECT_ODOMETRY_WORLD, s, PRESET_MARGIN_DB, True) for s in range(config.seeds)]
    return jobs


def _keep(run: Run, variant: Variant, primary: str) -> bool:
    """Whether a map's values are kept: for Figure 2, the claims or the forward panel."""
    if run.odometry != "drift":
        return False
    if run.margin_db == PRESET_MARGIN_DB and (
        (run.seed == 0 and variant.directions in FIGURE_N)
        or (run.world == primary and variant.directions == 8)
    ):
        return True
    panel = (CLASSIC, Variant(method="bayes", directions=8), FORWARD)
    return run.seed == 0 and run.margin_db in PANEL_MARGINS_DB and variant in panel


def run_demo(config: DemoConfig) -> dict[str, Any]:
    """Run the study; write the figures, ``metrics.json`` and ``report.md``; return the metrics."""
    start = time.perf_counter()
    replaced = _prepare(config.out_dir)
    if replaced:
        print(f"replacing the earlier demo output in {config.out_dir}: {', '.join(replaced)}")
    jobs = _jobs(config)
    preset_rows, study_rows = _variants(config), _study_rows(config)
    bar = Progress("simulating", len(jobs))
    runs = []
    for world, seed, margin, perfect in jobs:
        runs.append(make_run(world, seed, margin_db=margin, perfect_odometry=perfect))
        bar.advance()
    bar.close()
    primary = config.worlds[0] if PRIMARY not in config.worlds else PRIMARY
    results: list[MapResult] = []
    plan = [(run, preset_rows if _is_preset(run) else study_rows) for run in runs]
    bar = Progress("mapping", sum(len(chosen) for _, chosen in plan))
    for run, chosen in plan:
        for variant in chosen:
            results.append(score_variant(variant, run, keep_maps=_keep(run, variant, primary)))
            bar.advance()
    bar.close()
    rows = aggregate(results)
    paper = [
        r
        for r in results
        if r.run.world == primary
        and r.run.odometry == "drift"
        and r.variant.alpha == "per-metre"
        and r.variant != FORWARD
    ]
    main = [r for r in paper if r.run.margin_db == PRESET_MARGIN_DB]
    other_angles = [r for r in paper if r.run.margin_db != PRESET_MARGIN_DB]
    claims = check_claims(main, other_angles)
    targets = forward_targets(results)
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
            "study_rows": [v.label for v in study_rows],
            "alpha_default": "per-metre",
            "alpha_variants": [str(a) for a in ALPHAS] if config.extended else [],
            "margins_db": list(dict.fromkeys(m for _, _, m, _ in jobs)),
            "perfect_odometry_worlds": sorted({w for w, _, _, p in jobs if p}),
            "sensor_rate_hz": SENSOR_RATE_HZ,
            "claims_world": primary,
            "echo_model": "EchoModel.paper()",
            "odometry": "OdometryModel() default drift",
            "seconds": round(seconds, 2),
        },
        "results": rows,
        "claims": claims,
        "targets": targets,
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
            _report(config, rows, claims, runs, seconds, headline(results), targets),
            overwrite=True,
        )
    )
    print("\n".join(_table(rows, primary, markdown=False)))
    print()
    for line in [*_headline_lines(headline(results)), *_target_summary(targets)]:
        print(line)
    print()
    for c in claims:
        print(f"{c['id']} {'holds' if c['holds'] else 'FAILS'}: {c['text']}")
    print()
    print(f"wrote {', '.join(str(p) for p in written)} in {seconds:.1f} s")
    return metrics
