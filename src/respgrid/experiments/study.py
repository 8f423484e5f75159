"""The reproduction study: simulated runs, every method's map, metrics over seeds.

One *run* is a simulated log (the paper's rig: one rotating sonar, 48 readings a sweep,
about 30 sweeps along the world's path, odometry poses) and its ground truth on 4 cm
cells. Every map of a run is built from the same logged readings, so methods and settings
are compared on identical data. A *variant* is one map configuration: method, directions,
alpha rule; the sensor physics (critical angle) varies per run.

The ``"classic"`` variant is the textbook occupancy grid (Elfes; Thrun's log-odds form):
``n = 1``, constant inverse sensor model ``p = 0.7`` on the arc and ``0.3`` in front,
expressed as a Bayesian response grid with ``echo_cap = 0.7`` (alpha large enough that
the cap always binds) and ``p_front = 0.3``.

:data:`STUDY_ROWS` is the one list of the maps every cell of the study scores (world x
critical angle x odometry): the paper's nine configurations (:data:`PAPER_CONFIGS`), the
classic grid and the forward map. Each run also carries its *observability ceiling*
(:func:`run_ceiling`): the top-K F1 of the best map its direct echoes allow.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.evaluate import (
    MapMetrics,
    arc_cells,
    evaluate_map,
    no_evidence_value,
    observability_ceiling,
    top_k_mask,
)
from respgrid.forward import forward_map
from respgrid.mapping.mapper import ResponseGrid
from respgrid.sim import (
    EchoModel,
    OdometryModel,
    SimRun,
    load_world,
    plane_visibility_angle,
    simulate,
)
from respgrid.sim.truth import Truth, default_spec

__all__ = [
    "CLASSIC",
    "DIRECT_CAUSES",
    "FORWARD",
    "METRIC_NAMES",
    "PAPER_CONFIGS",
    "STUDY_ROWS",
    "MapResult",
    "Run",
    "Variant",
    "aggregate",
    "build_map",
    "classic_sonar",
    "make_run",
    "run_ceiling",
    "score_variant",
]

METRIC_NAMES = (
    "auc",
    "f1",
    "precision",
    "recall",
    "f1_threshold",
    "ghost_cells",
    "noise_cells",
    "specular_hard_recall",
    "map_score",
    "us_per_reading",
    "bytes_per_cell",
    "ceiling",
    "ceiling_share",
    "iterations",
)
PAPER_METHODS = ("bayes", "dempster-shafer", "winner-take-all")
PAPER_N = (1, 8, 16)
# The echoes that come straight back from a surface (not multipath, spurious or none).
DIRECT_CAUSES = ("plane", "corner", "edge", "pole")


@dataclass(frozen=True, slots=True, kw_only=True)
class Variant:
    """One map configuration: method, number of direction bins and alpha rule.

    ``directions`` is ``None`` for the forward map, which is no response grid.
    """

    method: str
    directions: int | None
    alpha: float | str = "per-metre"

    @property
    def label(self) -> str:
        """Short name, e.g. ``bayes n=8`` or ``forward``."""
        if self.directions is None:
            return self.method
        alpha = "" if self.alpha == "per-metre" else f" alpha={self.alpha}"
        return f"{self.method} n={self.directions}{alpha}"


PAPER_CONFIGS = tuple(Variant(method=m, directions=n) for m in PAPER_METHODS for n in PAPER_N)
CLASSIC = Variant(method="classic", directions=1)
FORWARD = Variant(method="forward", directions=None)
STUDY_ROWS = (*PAPER_CONFIGS, CLASSIC, FORWARD)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Run:
    """A simulated log with its truth, the critical angle of its walls and its ceiling.

    ``odometry`` is ``"drift"`` (the default model) or ``"perfect"`` (the true poses);
    ``ceiling`` and ``ceiling_map`` are those of :func:`run_ceiling`.
    """

    world: str
    seed: int
    sim: SimRun
    truth: Truth
    critical_angle_deg: float
    margin_db: float
    odometry: str = "drift"
    ceiling: float = math.nan
    ceiling_map: NDArray[np.bool_] | None = None


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class MapResult:
    """One map of one run: its metrics and cost, and (when kept) its values.

    ``occupancy`` and ``top_k`` are ``None`` unless the map was scored with
    ``keep_maps=True``: a full study holds thousands of maps and keeps only the few that
    its figures and claims draw.
    """

    variant: Variant
    run: Run
    metrics: MapMetrics
    us_per_reading: float
    bytes_per_cell: int | None  # None for the forward map (no fusion state per cell)
    min_value: float
    share_below_half: float  # share of all cells with a value below 0.5
    occupied_below_half: float  # share of the truly occupied seen cells below 0.5
    occupancy: NDArray[np.float64] | None = None
    top_k: NDArray[np.bool_] | None = None
    iterations: int | None = None  # the forward map's inference iterations

    @property
    def ceiling_share(self) -> float:
        """This map's top-K F1 as a share of its run's observability ceiling."""
        ceiling = self.run.ceiling
        return self.metrics.f1 / ceiling if ceiling > 0 else math.nan


def classic_sonar(beam_width: float) -> SonarModel:
    """The textbook inverse sensor model (0.7 on the arc, 0.3 in front) as a SonarModel."""
    return SonarModel(beam_width=beam_width, alpha=1e6, echo_cap=0.7, p_front=0.3, max_range=10.0)


def run_ceiling(sim: SimRun, truth: Truth) -> tuple[float, NDArray[np.bool_]]:
    """The observability ceiling of a run: top-K F1 of the best map its echoes allow.

    The map marks exactly the truly occupied seen cells within one cell of the arc of at
    least one direct echo (:data:`DIRECT_CAUSES`): the arc at the simulator's noise-free
    echo range (``sim.echo_range``) about the true sensor pose, across the sensor's beam
    (:func:`respgrid.evaluate.arc_cells`, :func:`respgrid.evaluate.observability_ceiling`).
    A reading the electronics turned spurious or lost (beyond the rig's range) carries no
    direct echo. Returns the F1 and the map, ``(rows, cols)`` bool.
    """
    true = sim.true_readings
    assert true.cause is not None  # the simulator always records causes
    direct = np.isin(true.cause, DIRECT_CAUSES)
    beam = np.array([s.beam_width for s in sim.rig.sensors])[sim.sensor_index]
    poses = np.column_stack([true.x, true.y, true.theta])[direct]
    arcs = arc_cells(truth.spec, poses, sim.echo_range[direct], beam[direct])
    return observability_ceiling(arcs, truth.occupied, truth.seen)


def make_run(
    world: str, seed: int, *, margin_db: float | None = None, perfect_odometry: bool = False
) -> Run:
    """Simulate one run of the paper's rig in ``world`` (bundled name or path).

    ``perfect_odometry`` logs the true poses (:meth:`OdometryModel.perfect`) instead of
    the default drifting odometry.
    """
    world_obj = load_world(world)
    echo = (
        EchoModel.paper() if margin_db is None else EchoModel.paper().replace(margin_db=margin_db)
    )
    odometry = OdometryModel.perfect() if perfect_odometry else None
    sim = simulate(world_obj, "rotating", echo=echo, odometry=odometry, rng=seed)
    truth = sim.truth(default_spec(world_obj))
    critical = math.degrees(plane_visibility_angle(echo))
    ceiling, ceiling_map = run_ceiling(sim, truth)
    return Run(
        world=world,
        seed=seed,
        sim=sim,
        truth=truth,
        critical_angle_deg=critical,
        margin_db=echo.margin_db,
        odometry="perfect" if perfect_odometry else "drift",
        ceiling=ceiling,
        ceiling_map=ceiling_map,
    )


def _sonar_for(variant: Variant, run: Run) -> tuple[SonarModel, str, int]:
    rig_sensor = run.sim.rig.sensors[0]
    beam = rig_sensor.beam_width
    if variant.method == "classic":
        return classic_sonar(beam), "bayes", 1
    sonar = SonarModel(
        beam_width=beam,
        max_range=min(10.0, rig_sensor.max_range),
        min_range=rig_sensor.min_range,
        alpha=variant.alpha,
    )
    return sonar, variant.method, variant.directions or 1


def build_map(
    variant: Variant, run: Run, spec: GridSpec | None = None
) -> tuple[ResponseGrid, float]:
    """Build ``variant``'s response grid from the run's logged readings; return it and µs
    per reading.

    The time is the median of three builds of ``update_many`` over all readings.
    """
    spec = run.truth.spec if spec is None else spec
    sonar, method, n = _sonar_for(variant, run)
    readings = run.sim.readings
    times = []
    grid = ResponseGrid(spec, sonar, method=method, directions=n, coverage=True)
    for repeat in range(3):
        trial = (
            grid
            if repeat == 0
            else ResponseGrid(spec, sonar, method=method, directions=n, coverage=True)
        )
        start = time.perf_counter()
        trial.update_many(readings.x, readings.y, readings.theta, readings.r, t=readings.t)
        times.append(time.perf_counter() - start)
    return grid, 1e6 * statistics.median(times) / max(len(readings), 1)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class _Built:
    values: NDArray[np.float64]
    us_per_reading: float
    bytes_per_cell: int | None
    iterations: int | None = None


def _response_grid(variant: Variant, run: Run) -> _Built:
    grid, us = build_map(variant, run)
    return _Built(
        values=grid.occupancy(), us_per_reading=us, bytes_per_cell=grid.state_bytes_per_cell
    )


def _forward(variant: Variant, run: Run) -> _Built:
    """The forward map from the same readings and sensor model as the response grids.

    Timed once (a build takes seconds, not microseconds); a first build in the process
    includes the kernels' compilation.
    """
    sonar, _, _ = _sonar_for(Variant(method="bayes", directions=1), run)
    readings = run.sim.readings
    start = time.perf_counter()
    fmap = forward_map(
        run.truth.spec,
        sonar,
        readings.x,
        readings.y,
        readings.theta,
        readings.r,
        t=readings.t,
        seed=run.seed,
    )
    seconds = time.perf_counter() - start
    return _Built(
        values=fmap.occupancy(),
        us_per_reading=1e6 * seconds / max(len(readings), 1),
        bytes_per_cell=None,
        iterations=fmap.iterations,
    )


# How each kind of row is built; every other method is a response grid.
_BUILDERS: dict[str, Callable[[Variant, Run], _Built]] = {FORWARD.method: _forward}


def score_variant(variant: Variant, run: Run, *, keep_maps: bool = True) -> MapResult:
    """Build and score one map; ``keep_maps`` keeps its values and top-K cells."""
    built = _BUILDERS.get(variant.method, _response_grid)(variant, run)
    values = built.values
    truth = run.truth
    metrics = evaluate_map(
        values,
        variant.method,
        occupied=truth.occupied,
        seen=truth.seen,
        specular_hard=truth.specular_hard,
    )
    occ_seen = truth.occupied & truth.seen
    top = top_k_mask(values, truth.seen, int(occ_seen.sum()), no_evidence_value(variant.method))
    return MapResult(
        variant=variant,
        run=run,
        metrics=metrics,
        us_per_reading=built.us_per_reading,
        bytes_per_cell=built.bytes_per_cell,
        min_value=float(values.min()),
        share_below_half=float((values < 0.5).mean()),
        occupied_below_half=float((values[occ_seen] < 0.5).mean()) if occ_seen.any() else math.nan,
        occupancy=values if keep_maps else None,
        top_k=top if keep_maps else None,
        iterations=built.iterations,
    )


def _stats(values: Iterable[float | None]) -> dict[str, float | None]:
    vals = [
        float(v) for v in values if v is not None and not (isinstance(v, float) and math.isnan(v))
    ]
    if not vals:
        return {"mean": None, "std": None}
    std = statistics.stdev(vals) if len(vals) > 1 else None
    return {"mean": statistics.fmean(vals), "std": std}


def aggregate(results: list[MapResult]) -> list[dict[str, Any]]:
    """One metrics.json row per (world, odometry, variant, critical angle), each metric
    ``{mean, std}``; ``directions`` is None for the forward map."""
    groups: dict[tuple[str, str, str, int | None, str, float], list[MapResult]] = {}
    for res in results:
        key = (
            res.run.world,
            res.run.odometry,
            res.variant.method,
            res.variant.directions,
            str(res.variant.alpha),
            round(res.run.critical_angle_deg, 1),
        )
        groups.setdefault(key, []).append(res)
    rows = []
    for (world, odometry, method, n, alpha, critical), items in groups.items():
        row: dict[str, Any] = {
            "world": world,
            "odometry": odometry,
            "method": method,
            "directions": n,
            "seeds": len(items),
            "alpha": alpha,
            "critical_angle_deg": critical,
        }
        for name in METRIC_NAMES:
            if name == "us_per_reading":
                row[name] = _stats(r.us_per_reading for r in items)
            elif name == "bytes_per_cell":
                row[name] = _stats(
                    None if r.bytes_per_cell is None else float(r.bytes_per_cell) for r in items
                )
            elif name == "ceiling":
                row[name] = _stats(r.run.ceiling for r in items)
            elif name == "ceiling_share":
                row[name] = _stats(r.ceiling_share for r in items)
            elif name == "iterations":
                row[name] = _stats(
                    None if r.iterations is None else float(r.iterations) for r in items
                )
            else:
                row[name] = _stats(r.metrics.to_dict()[name] for r in items)
        rows.append(row)
    return rows


def headline(results: list[MapResult]) -> list[dict[str, Any]]:
    """How much better the response grid (Bayes, n = 8) is than the classic grid, per world.

    For every world and critical angle: the paired difference of top-K F1 between the two
    maps of the same run, mean and standard deviation over seeds (``std`` None for one seed).
    """
    out = []
    drift = [r for r in results if r.run.odometry == "drift"]
    keys = sorted({(r.run.world, round(r.run.critical_angle_deg, 1)) for r in drift})
    for world, angle in keys:

        def f1_of(
            method: str, n: int, world: str = world, angle: float = angle
        ) -> dict[int, float]:
            return {
                r.run.seed: r.metrics.f1
                for r in results
                if r.run.world == world
                and r.run.odometry == "drift"
                and round(r.run.critical_angle_deg, 1) == angle
                and r.variant.method == method
                and r.variant.directions == n
                and r.variant.alpha == "per-metre"
            }

        grid, classic = f1_of("bayes", 8), f1_of("classic", 1)
        seeds = sorted(set(grid) & set(classic))
        diffs = [grid[s] - classic[s] for s in seeds if not math.isnan(grid[s] - classic[s])]
        if not diffs:
            continue
        out.append(
            {
                "world": world,
                "critical_angle_deg": angle,
                "seeds": len(diffs),
                "response_grid_f1": statistics.fmean(grid[s] for s in seeds),
                "classic_f1": statistics.fmean(classic[s] for s in seeds),
                "f1_gain": _stats(diffs),
            }
        )
    return out
