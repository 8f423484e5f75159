"""Beyond the paper, reproduced: one function (and one ``respgrid figures`` command) each.

- :func:`diagnostics_reproduction`: the diagnostic layers of a ``paper-lab`` map, with the
  per-direction responses of a smooth wall cell (it answers from one direction only), a
  box corner and the hat-stand.
- :func:`forgetting_reproduction`: ``paper-lab`` driven there and back, box-2 taken away
  halfway through; how long the box stays in the map for several half-lives, and how
  much of the static walls stays.
- :func:`headline_reproduction`: ``mirror-hallway`` mapped by the classic grid (``n = 1``,
  the textbook 0.7 / 0.3 inverse sensor model) and the response grid (Bayes, ``n = 8``),
  side by side, with the wall cells the classic grid erases marked.
- :func:`transform_losses`: what merging through a transform that does not land cells on
  cells costs, against building in the target frame.
- :func:`corridor_reproduction`: a real corridor log (the Udacity one, or any), mapped by
  the paper's nine configurations and the forward map, each map's occupied cells measured
  against the log's own echoes (:mod:`respgrid.logquality`).

Each returns a JSON-ready dict of its numbers and writes ``<name>.png`` and ``<name>.json``
into an output folder. ``docs/beyond-the-paper.md`` shows the figures and the numbers.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.core.atomic import atomic_write_text, check_writable
from respgrid.core.grid import GridSpec
from respgrid.core.outputs import make_folder
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError
from respgrid.evaluate import dilate
from respgrid.forward import forward_map
from respgrid.io.readings import Readings
from respgrid.mapping.diagnostics import diagnose
from respgrid.mapping.freespace import FreeSpaceThresholds
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.merge import Transform2D, is_exact, transform_grid
from respgrid.sim import EchoModel, Trajectory, World, load_world, simulate
from respgrid.sim.truth import default_spec, occupied_cells
from respgrid.viz import pyplot
from respgrid.viz.diagnostics import diagnostics_figure
from respgrid.viz.maps import draw_map, figure_to_png

__all__ = [
    "FIGURES",
    "LOG_FIGURES",
    "corridor_reproduction",
    "corridor_table",
    "diagnostics_reproduction",
    "forgetting_reproduction",
    "headline_reproduction",
    "run_figure",
    "transform_losses",
]

FIGURES = ("diagnostics", "forgetting", "headline", "transforms")
LOG_FIGURES = ("corridor",)  # these read a log: ``respgrid figures corridor --log LOG``
CORRIDOR_RESOLUTION = 0.05
_REMOVED_BOX = "box-2"


def _sonar() -> SonarModel:
    return SonarModel(beam_width=math.radians(20.0), max_range=10.0, min_range=0.1)


def _build(spec: GridSpec, readings: Readings, method: str, n: int, **options: Any) -> ResponseGrid:
    grid = ResponseGrid(spec, options.pop("sonar", _sonar()), method, n, **options)
    grid.update_many(readings.x, readings.y, readings.theta, readings.r, t=readings.t)
    return grid


def _write(out_dir: Path, name: str, numbers: dict[str, Any], overwrite: bool) -> None:
    atomic_write_text(
        out_dir / f"{name}.json", json.dumps(numbers, indent=2) + "\n", overwrite=overwrite
    )


def _strongest_cell(
    grid: ResponseGrid, score: NDArray[np.float64], near: tuple[float, float], radius: float
) -> tuple[float, float]:
    """World centre of the cell maximising ``score`` within ``radius`` metres of ``near``."""
    x, y = grid.spec.cell_centres()
    masked = np.where(np.hypot(x - near[0], y - near[1]) <= radius, np.nan_to_num(score), -1.0)
    row, col = np.unravel_index(int(np.argmax(masked)), masked.shape)
    cx, cy = grid.spec.to_world(int(row), int(col))
    return round(cx, 3), round(cy, 3)


def diagnostics_reproduction(
    out_dir: str | Path, *, seed: int = 0, overwrite: bool = False
) -> dict[str, Any]:
    """The diagnostic layers of the ``paper-lab`` map (Dempster-Shafer, ``n = 8``).

    Writes ``diagnostics.png`` and ``diagnostics.json`` (per cell shown: responses, measured
    bins, specularity; per region: median specularity).
    """
    out = Path(out_dir)
    for name in ("diagnostics.png", "diagnostics.json"):
        check_writable(out / name, overwrite=overwrite)
    world = load_world("paper-lab")
    run = simulate(world, "rotating", rng=seed)
    spec = default_spec(world)
    grid = _build(spec, run.readings, "dempster-shafer", 8, hits=True)
    d = diagnose(grid, pool=0)
    pooled = diagnose(grid, pool=1)
    occupancy = grid.occupancy()
    wall_score = np.where(occupancy > 0.65, np.nan_to_num(d.specularity) + occupancy, 0.0)
    cells = {
        "top wall": _strongest_cell(grid, wall_score, (2.0, 4.0), 0.4),
        "box-1 corner": _strongest_cell(grid, occupancy, (1.0, 1.1), 0.1),
        "hat-stand": _strongest_cell(grid, occupancy, (4.5, 3.0), 0.1),
    }
    make_folder(out)
    diagnostics_figure(
        grid,
        out / "diagnostics.png",
        cells=cells,
        overwrite=overwrite,
        pool=1,
        title=f"paper-lab, seed {seed}: what each cell tells",
    )
    responses = grid.responses()
    measured = grid.coverage_bits()
    numbers: dict[str, Any] = {
        "world": "paper-lab",
        "seed": seed,
        "method": "dempster-shafer",
        "directions": 8,
        "cells": {},
    }
    for label, (x, y) in cells.items():
        row, col = spec.to_cell(x, y)
        numbers["cells"][label] = {
            "xy": [x, y],
            "responses": [round(float(v), 4) for v in responses[:, row, col]],
            "measured_bins": [int(b) for b in np.flatnonzero(measured[:, row, col])],
            "specularity": _finite(d.specularity[row, col]),
            "specularity_pool1": _finite(pooled.specularity[row, col]),
            "conflict": _finite(d.conflict[row, col]) if d.conflict is not None else None,
            "hits": int(d.hits[row, col]) if d.hits is not None else None,
        }
    numbers["median_specularity_of_occupied_cells"] = _finite(np.nanmedian(d.specularity))
    numbers["median_specularity_pool1"] = _finite(np.nanmedian(pooled.specularity))
    _write(out, "diagnostics", numbers, overwrite)
    return numbers


def _finite(value: Any) -> float | None:
    v = float(value)
    return round(v, 4) if math.isfinite(v) else None


def _without(world: World, name: str) -> World:
    kept = tuple(p for p in world.polylines if p.name != name)
    return dataclasses.replace(world, polylines=kept)


def _splice(first: Readings, second: Readings, t_switch: float) -> Readings:
    """Readings of ``first`` before ``t_switch`` and of ``second`` from it on (same plan)."""
    assert first.t is not None
    before = first.t < t_switch
    return Readings(
        x=np.where(before, first.x, second.x),
        y=np.where(before, first.y, second.y),
        theta=np.where(before, first.theta, second.theta),
        r=np.where(before, first.r, second.r),
        t=first.t,
    )


def forgetting_reproduction(
    out_dir: str | Path,
    *,
    seed: int = 0,
    half_lives: Sequence[float | None] = (None, 120.0, 60.0, 30.0),
    methods: Sequence[str] = ("dempster-shafer", "winner-take-all"),
    overwrite: bool = False,
) -> dict[str, Any]:
    """A box taken away halfway through a run: does it leave the map, do the walls stay?

    The robot drives the ``paper-lab`` path there and back twice (four legs, 60 sweeps); at
    half time box-2 is removed (the readings from then on come from the world without it;
    the same plan, odometry and noise). The map is read after every sweep; reported per
    method and half-life: the number of occupied cells on or next to box-2 over time, when
    it drops to zero for good ("leaves", seconds after the removal), and how many of the
    static surfaces' seen cells have an occupied cell within one cell at the removal and at
    the end, and the latter as a share of the same count without forgetting. Writes
    ``forgetting.png`` and ``forgetting.json``.
    """
    out = Path(out_dir)
    for name in ("forgetting.png", "forgetting.json"):
        check_writable(out / name, overwrite=overwrite)
    world = load_world("paper-lab")
    assert world.path is not None
    there = world.path.waypoints
    legs = [there if k % 2 == 0 else there[::-1] for k in range(4)]
    waypoints = np.vstack([legs[0], *(leg[1:] for leg in legs[1:])])
    trajectory = Trajectory(waypoints=waypoints, sweeps=60)
    empty = _without(world, _REMOVED_BOX)
    run_box = simulate(world, "rotating", trajectory=trajectory, rng=seed)
    run_empty = simulate(empty, "rotating", trajectory=trajectory, rng=seed)
    readings = run_box.readings
    assert readings.t is not None
    t_switch = float(0.5 * (readings.t[0] + readings.t[-1]))
    log = _splice(readings, run_empty.readings, t_switch)
    spec = default_spec(world)
    occupied_all, _ = occupied_cells(world, spec)
    occupied_empty, _ = occupied_cells(empty, spec)
    masks = {
        "box": dilate(occupied_all & ~occupied_empty, 1),
        "static": occupied_empty & run_empty.truth(spec).seen,
    }
    series: dict[str, Any] = {}
    finals: dict[tuple[str, str], NDArray[np.float64]] = {}
    for method in methods:
        series[method] = {}
        for h in half_lives:
            key = "none" if h is None else f"{h:g}"
            grid = ResponseGrid(spec, _sonar(), method, 8, half_life=h)
            series[method][key] = _replay(grid, log, masks, t_switch)
            finals[(method, key)] = grid.occupancy()
        plain = series[method].get("none", {}).get("static_found_at_end")
        for run in series[method].values():
            run["static_vs_no_forgetting"] = (
                None if not plain else round(run["static_found_at_end"] / plain, 4)
            )
    assert log.t is not None
    numbers = {
        "world": "paper-lab",
        "seed": seed,
        "directions": 8,
        "removed": _REMOVED_BOX,
        "removed_at_s": round(t_switch, 2),
        "end_s": round(float(log.t[-1]), 2),
        "runs": series,
    }
    make_folder(out)
    _forgetting_figure(out / "forgetting.png", numbers, finals, spec, overwrite)
    _write(out, "forgetting", numbers, overwrite)
    return numbers


def _replay(
    grid: ResponseGrid, log: Readings, masks: dict[str, NDArray[np.bool_]], t_switch: float
) -> dict[str, Any]:
    """Feed ``log`` sweep by sweep (48 readings), counting box and static cells found."""
    assert log.t is not None
    threshold = FreeSpaceThresholds.for_method(grid.method.value).occupied
    times: list[float] = []
    box_counts: list[int] = []
    static_at_switch = 0
    for start in range(0, len(log), 48):
        part = slice(start, start + 48)
        grid.update_many(log.x[part], log.y[part], log.theta[part], log.r[part], t=log.t[part])
        occupied = grid.occupancy() > threshold
        times.append(float(log.t[part][-1]))
        box_counts.append(int((occupied & masks["box"]).sum()))
        if not static_at_switch and times[-1] >= t_switch:
            static_at_switch = int((masks["static"] & dilate(occupied, 1)).sum())
    final = grid.occupancy() > threshold
    return {
        "half_life_s": grid.half_life,
        "times_s": times,
        "box_cells_occupied": box_counts,
        "box_cells_at_removal": _at(times, box_counts, t_switch),
        "box_leaves_after_s": _leaves(times, box_counts, t_switch),
        "box_cells_at_end": box_counts[-1],
        "static_found_at_removal": static_at_switch,
        "static_found_at_end": int((masks["static"] & dilate(final, 1)).sum()),
    }


def _at(times: list[float], counts: list[int], t: float) -> int:
    for ti, c in zip(times, counts, strict=True):
        if ti >= t:
            return c
    return counts[-1]


def _leaves(times: list[float], counts: list[int], t_switch: float) -> float | None:
    """Seconds after the removal from which no box cell is occupied any more (None: never)."""
    last_present = None
    for ti, c in zip(times, counts, strict=True):
        if ti >= t_switch and c > 0:
            last_present = ti
    if counts[-1] > 0:
        return None
    after = [ti for ti in times if ti >= t_switch and (last_present is None or ti > last_present)]
    return round(after[0] - t_switch, 2) if after else None


def _forgetting_figure(
    path: Path,
    numbers: dict[str, Any],
    finals: dict[tuple[str, str], NDArray[np.float64]],
    spec: GridSpec,
    overwrite: bool,
) -> None:
    plt = pyplot()
    methods = list(numbers["runs"])
    keys = list(numbers["runs"][methods[0]])
    xmin, ymin, xmax, ymax = spec.bounds
    aspect = (ymax - ymin) / (xmax - xmin)
    fig = plt.figure(figsize=(3.6 * len(keys), len(methods) * (3.6 * aspect + 2.6) + 0.6))
    gs = fig.add_gridspec(2 * len(methods), len(keys), height_ratios=[aspect, 0.7] * len(methods))
    box = next(p for p in load_world("paper-lab").polylines if p.name == _REMOVED_BOX)
    pts = np.vstack([box.points, box.points[:1]])
    for m, method in enumerate(methods):
        for k, key in enumerate(keys):
            run = numbers["runs"][method][key]
            ax = fig.add_subplot(gs[2 * m, k])
            draw_map(ax, finals[(method, key)], spec, method)
            ax.plot(pts[:, 0], pts[:, 1], "--", color="tab:red", linewidth=1.0)
            leaves = run["box_leaves_after_s"]
            label = "no forgetting" if run["half_life_s"] is None else f"half-life {key} s"
            left = run["box_cells_at_end"]
            gone = (
                f"box: {left} cell{'s' if left != 1 else ''} left"
                if leaves is None
                else f"box gone {leaves:g} s after"
            )
            kept = run["static_vs_no_forgetting"]
            walls = "" if kept is None else f", walls {100 * kept:.0f} %"
            ax.set_title(f"{method}, {label}\n{gone}{walls}", fontsize=8)
            ax.tick_params(labelsize=6)
            ax.set_xlabel("")
            ax.set_ylabel("")
        ax = fig.add_subplot(gs[2 * m + 1, :])
        for key in keys:
            run = numbers["runs"][method][key]
            label = "no forgetting" if run["half_life_s"] is None else f"half-life {key} s"
            ax.plot(run["times_s"], run["box_cells_occupied"], label=label)
        ax.axvline(numbers["removed_at_s"], color="tab:red", linestyle=":", label="box removed")
        ax.set_xlabel("log time (s)", fontsize=8)
        ax.set_ylabel(f"{_REMOVED_BOX} cells\noccupied ({method})", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.legend(fontsize=7, ncol=len(keys) + 1)
    fig.suptitle(
        f"paper-lab there and back twice, {_REMOVED_BOX} (dashed) removed halfway; "
        "n = 8, maps at the end; walls: static cells found, share of no forgetting",
        fontsize=9,
    )
    fig.tight_layout()
    figure_to_png(fig, path, overwrite=overwrite, dpi=110)


def headline_reproduction(
    out_dir: str | Path, *, seed: int = 0, overwrite: bool = False
) -> dict[str, Any]:
    """``mirror-hallway``: the classic grid (n = 1) against the response grid (n = 8).

    Both maps are built from the same simulated log (the paper's rotating sonar); a wall
    cell is *found* by a map when one of its top-K cells (K = the number of seen occupied
    truth cells) lies within one cell, and *erased* by the classic grid when the response
    grid finds it and the classic grid does not. Writes ``headline.png`` and
    ``headline.json``.
    """
    from respgrid.experiments.study import Variant, make_run, score_variant

    out = Path(out_dir)
    for name in ("headline.png", "headline.json"):
        check_writable(out / name, overwrite=overwrite)
    run = make_run("mirror-hallway", seed)
    classic = score_variant(Variant(method="classic", directions=1), run)
    response = score_variant(Variant(method="bayes", directions=8), run)
    truth = run.truth.occupied & run.truth.seen
    # score_variant keeps the maps by default
    assert classic.top_k is not None
    assert response.top_k is not None
    assert classic.occupancy is not None
    assert response.occupancy is not None
    found_classic = truth & dilate(classic.top_k, 1)
    found_response = truth & dilate(response.top_k, 1)
    erased = found_response & ~found_classic
    numbers = {
        "world": "mirror-hallway",
        "seed": seed,
        "truth_cells": int(truth.sum()),
        "classic": {"f1": round(classic.metrics.f1, 4), "found": int(found_classic.sum())},
        "response": {"f1": round(response.metrics.f1, 4), "found": int(found_response.sum())},
        "erased_by_classic": int(erased.sum()),
        "specularity_pool1": _region_specularity(
            run,
            {
                "south wall": (0.5, -0.1, 3.8, 0.1),
                "north wall": (3.1, 1.7, 5.4, 1.9),
                "extinguisher": (4.05, 0.0, 4.35, 0.25),
            },
        ),
    }
    make_folder(out)
    _headline_figure(
        out / "headline.png", run, classic.occupancy, response.occupancy, erased, numbers, overwrite
    )
    _write(out, "headline", numbers, overwrite)
    return numbers


def _region_specularity(
    run: Any, regions: dict[str, tuple[float, float, float, float]]
) -> dict[str, float | None]:
    """Median specularity (pool 1, Dempster-Shafer n = 8) of the occupied cells per box."""
    spec = run.truth.spec
    d = diagnose(_build(spec, run.sim.readings, "dempster-shafer", 8), pool=1)
    out: dict[str, float | None] = {}
    for name, (x0, y0, x1, y1) in regions.items():
        (r0, c0), (r1, c1) = spec.to_cell(x0, y0), spec.to_cell(x1, y1)
        values = d.specularity[r0 : r1 + 1, c0 : c1 + 1]
        out[name] = _finite(np.nanmedian(values)) if np.isfinite(values).any() else None
    return out


def _headline_figure(
    path: Path,
    run: Any,
    classic: NDArray[np.float64],
    response: NDArray[np.float64],
    erased: NDArray[np.bool_],
    numbers: dict[str, Any],
    overwrite: bool,
) -> None:
    plt = pyplot()
    spec = run.truth.spec
    xmin, ymin, xmax, ymax = spec.bounds
    aspect = (ymax - ymin) / (xmax - xmin)
    fig, axes = plt.subplots(2, 1, figsize=(10.0, 2 * 10.0 * aspect + 1.6))
    path_xy = (run.truth.robot_true[:, 0], run.truth.robot_true[:, 1])
    ey, ex = np.nonzero(erased)
    wx, wy = spec.to_world(ey, ex)
    for ax, values, title in (
        (
            axes[0],
            classic,
            f"classic grid (n = 1, 0.7 / 0.3): F1 {numbers['classic']['f1']:.2f}, "
            f"{numbers['erased_by_classic']} wall cells erased (red)",
        ),
        (axes[1], response, f"response grid (Bayes, n = 8): F1 {numbers['response']['f1']:.2f}"),
    ):
        draw_map(ax, values, spec, "bayes", path_xy)
        ax.set_title(title, fontsize=10)
        ax.tick_params(labelsize=7)
    axes[0].scatter(wx, wy, s=6, color="tab:red", marker="s", linewidths=0)
    fig.suptitle("mirror-hallway: the walls a classic occupancy grid erases", fontsize=11)
    fig.tight_layout()
    figure_to_png(fig, path, overwrite=overwrite, dpi=110)


def transform_losses(
    out_dir: str | Path | None = None,
    *,
    seed: int = 0,
    overwrite: bool = False,
    transforms: Sequence[tuple[float, float, float]] = (
        (0.0, 0.0, 90.0),
        (0.4, -0.08, 180.0),
        (0.04, 0.0, 0.0),
        (0.02, 0.0, 0.0),
        (0.01, 0.01, 0.0),
        (0.0, 0.0, 45.0),
        (0.0, 0.0, 30.0),
        (0.0, 0.0, 10.0),
        (0.0, 0.0, 1.0),
    ),
) -> dict[str, Any]:
    """The cost of moving a ``paper-lab`` map (Bayes, n = 8) through each transform.

    For each ``(x, y, yaw_deg)``: the map built in the source frame and moved by
    :func:`~respgrid.mapping.merge.transform_grid`, against the map built from the moved readings in
    the target frame, on the measured cells of either: the mean and largest absolute
    difference of ``p(O)``, the share of occupied cells (``p(O) > 0.65``) that disagree
    (1 - intersection over union), and the share of occupied cells of either map with no
    occupied cell of the other within one cell. The target cells are on the source's own
    lattice, as when merging with a map on it. Writes ``transforms.json`` when ``out_dir``
    is given.
    """
    world = load_world("paper-lab")
    run = simulate(world, "rotating", echo=EchoModel.paper(), rng=seed)
    spec = default_spec(world)
    readings = run.readings
    source = _build(spec, readings, "bayes", 8)
    rows = []
    for x, y, yaw_deg in transforms:
        t = Transform2D.from_degrees(x, y, yaw_deg)
        # onto the source's own lattice, as merging with a map on it does
        moved = transform_grid(source, t, spec=_lattice_spec(source.spec, t))
        mx, my = t.apply(readings.x, readings.y)
        direct = _build(
            moved.spec,
            dataclasses.replace(readings, x=mx, y=my, theta=readings.theta + t.yaw),
            "bayes",
            8,
        )
        a, b = moved.occupancy(), direct.occupancy()
        seen = (moved.coverage() > 0) | (direct.coverage() > 0)
        diff = np.abs(a - b)[seen]
        occ_a, occ_b = a > 0.65, b > 0.65
        union = int((occ_a | occ_b).sum())
        rows.append(
            {
                "x": x,
                "y": y,
                "yaw_deg": yaw_deg,
                "exact": is_exact(spec, 8, t, moved.spec),
                "mean_abs_dp": round(float(diff.mean()), 5),
                "max_abs_dp": round(float(diff.max()), 5),
                "occupied_disagree": round(1.0 - int((occ_a & occ_b).sum()) / max(union, 1), 4),
                "occupied_disagree_1cell": round(
                    int(((occ_a & ~dilate(occ_b, 1)) | (occ_b & ~dilate(occ_a, 1))).sum())
                    / max(union, 1),
                    4,
                ),
            }
        )
    numbers = {
        "world": "paper-lab",
        "seed": seed,
        "method": "bayes",
        "directions": 8,
        "resolution": spec.resolution,
        "transforms": rows,
    }
    if out_dir is not None:
        out = Path(out_dir)
        make_folder(out)
        _write(out, "transforms", numbers, overwrite)
    return numbers


def _lattice_spec(spec: GridSpec, t: Transform2D) -> GridSpec:
    """Cells on ``spec``'s lattice covering ``spec``'s extent moved by ``t``."""
    xmin, ymin, xmax, ymax = spec.bounds
    xs, ys = t.apply([xmin, xmax, xmax, xmin], [ymin, ymin, ymax, ymax])
    res = spec.resolution
    c0 = math.floor((float(xs.min()) - spec.origin[0]) / res + 1e-6)
    c1 = math.ceil((float(xs.max()) - spec.origin[0]) / res - 1e-6)
    r0 = math.floor((float(ys.min()) - spec.origin[1]) / res + 1e-6)
    r1 = math.ceil((float(ys.max()) - spec.origin[1]) / res - 1e-6)
    return GridSpec(
        resolution=res,
        shape=(r1 - r0, c1 - c0),
        origin=(spec.origin[0] + c0 * res, spec.origin[1] + r0 * res),
    )


def _log_extent(readings: Readings, reach: float, resolution: float) -> GridSpec:
    """The cells within ``reach`` of any sensor position, on a lattice through (0, 0)."""
    lo = [
        math.floor((float(v.min()) - reach) / resolution) * resolution
        for v in (readings.x, readings.y)
    ]
    hi = [
        math.ceil((float(v.max()) + reach) / resolution) * resolution
        for v in (readings.x, readings.y)
    ]
    return GridSpec.from_bounds(lo[0], lo[1], hi[0], hi[1], resolution=resolution)


def _corridor_maps(
    spec: GridSpec, readings: Readings, models: list[SonarModel]
) -> dict[str, tuple[NDArray[np.float64], str]]:
    """Every map of the corridor study: values and the method that reads them, by label."""
    from respgrid.experiments.study import PAPER_CONFIGS

    out = {}
    for variant in PAPER_CONFIGS:
        assert variant.directions is not None  # the nine are response grids
        grid = ResponseGrid(spec, _sonar(), variant.method, variant.directions)
        grid.update_many(
            readings.x, readings.y, readings.theta, readings.r, t=readings.t, sonar=models
        )
        out[variant.label] = (grid.occupancy(), variant.method)
    fmap = forward_map(
        spec, models, readings.x, readings.y, readings.theta, readings.r, t=readings.t
    )
    out["forward"] = (fmap.occupancy(), "forward")
    return out


def corridor_table(numbers: dict[str, Any]) -> list[str]:
    """The corridor's measures as lines of a terminal table."""
    lines = [
        f"{'map':22} {'occupied':>8} {'echo support':>12} {'path occupied':>13} "
        f"{'completeness':>12} {'touched':>7}"
    ]
    for label, m in numbers["maps"].items():
        lines.append(
            f"{label:22} {m['occupied_cells']:>8} {100 * m['echo_support']:>11.1f}% "
            f"{100 * m['path_occupied']:>12.2f}% {m['stretches_held']:>5}/{m['stretches']:<2} "
            f"{100 * m['completeness']:>4.0f}% {100 * m['touched']:>6.0f}%"
        )
    return lines


def corridor_reproduction(
    out_dir: str | Path,
    *,
    log: str | Path,
    resolution: float = CORRIDOR_RESOLUTION,
    overwrite: bool = False,
) -> dict[str, Any]:
    """A corridor log mapped by the paper's nine configurations (and the forward map),
    each measured against the log's own echoes.

    The log is read as ``respgrid build`` reads it (each reading with its sensor's beam and
    ranges, the other sonar constants the defaults), mapped on ``resolution`` cells over
    everything within the longest range of the path, and each map's occupied cells (above
    its export threshold, :meth:`FreeSpaceThresholds.for_method`) measured by
    :func:`respgrid.logquality.corridor_measures`: echo support, share of the path's cells
    occupied, and wall completeness (held and touched stretches). The cells of the
    beam-axis echo points, as a map of their own, are measured too (``echo points``): the
    map any measure should tell apart from a drawing of the walls. Writes
    ``corridor.json`` and ``corridor.png`` (Bayes n = 8, the forward map when present, and
    the echo points, occupied cells black, the walls the measures found in red).
    """
    from respgrid.io.logs import read_log, sonar_models
    from respgrid.logquality import LogEvidence, corridor_measures

    out = Path(out_dir)
    for name in ("corridor.png", "corridor.json"):
        check_writable(out / name, overwrite=overwrite)
    robot_log = read_log(log)
    readings = robot_log.readings
    if robot_log.path is None:
        raise ConfigError(f"{log}: the corridor measures need the robot's path (poses)")
    models = sonar_models(robot_log, _sonar())
    spec = _log_extent(readings, max(m.max_range for m in models), resolution)
    evidence = LogEvidence.from_readings(
        robot_log.path, readings.x, readings.y, readings.theta, readings.r
    )
    maps = _corridor_maps(spec, readings, models)
    occupied = {}
    for label, (values, method) in maps.items():
        occupied[label] = values > FreeSpaceThresholds.for_method(method).occupied
    dots = np.zeros(spec.shape, dtype=bool)
    rows, cols = spec.to_cell(evidence.echoes[:, 0], evidence.echoes[:, 1])
    inside = spec.contains(rows, cols)
    dots[rows[inside], cols[inside]] = True
    occupied["echo points"] = dots
    numbers: dict[str, Any] = {
        "log": Path(log).name,
        "readings": len(readings),
        "resolution": resolution,
        "grid": spec.to_dict(),
        "walls": [
            {
                "start": list(w.start),
                "end": list(w.end),
                "echo_points": w.points,
                "stretches": w.stretches,
            }
            for w in evidence.walls
        ],
        "maps": {},
    }
    for label, occ in occupied.items():
        m = corridor_measures(occ, spec, evidence)
        numbers["maps"][label] = {
            "occupied_cells": m.occupied_cells,
            "echo_support": round(m.echo_support, 4),
            "path_occupied": round(m.path_occupied, 4),
            "completeness": round(m.completeness, 4),
            "touched": round(m.touched, 4),
            "stretches_held": m.stretches.held,
            "stretches_touched": m.stretches.touched,
            "stretches": m.stretches.total,
        }
    out.mkdir(parents=True, exist_ok=True)
    _corridor_figure(out / "corridor.png", spec, occupied, evidence, overwrite)
    _write(out, "corridor", numbers, overwrite)
    return numbers


def _corridor_figure(
    path: Path,
    spec: GridSpec,
    occupied: dict[str, NDArray[np.bool_]],
    evidence: Any,
    overwrite: bool,
) -> None:
    plt = pyplot()
    shown = [k for k in ("bayes n=8", "forward", "echo points") if k in occupied]
    ex, ey = evidence.echoes[:, 0], evidence.echoes[:, 1]
    pad = 0.5
    box = (ex.min() - pad, ex.max() + pad, ey.min() - pad, ey.max() + pad)
    aspect = (box[3] - box[2]) / (box[1] - box[0])
    fig, axes = plt.subplots(
        1, len(shown), figsize=(6.0 * len(shown), 6.0 * aspect + 0.8), squeeze=False
    )
    for ax, label in zip(axes[0], shown, strict=True):
        draw_map(
            ax,
            occupied[label].astype(np.float64),
            spec,
            "dempster-shafer",
            (evidence.path[:, 0], evidence.path[:, 1]),
        )
        for w in evidence.walls:
            ax.plot(
                [w.start[0], w.end[0]],
                [w.start[1], w.end[1]],
                color="tab:red",
                linewidth=0.8,
                alpha=0.7,
            )
        ax.set_xlim(box[0], box[1])
        ax.set_ylim(box[2], box[3])
        ax.set_title(f"{label}: occupied cells", fontsize=9)
        ax.tick_params(labelsize=7)
    fig.suptitle(
        "corridor log: occupied cells (export threshold), the walls fitted to the "
        "echo points (red) and the path (dotted)",
        fontsize=10,
    )
    fig.tight_layout()
    figure_to_png(fig, path, overwrite=overwrite, dpi=110)


def run_figure(
    name: str,
    out_dir: str | Path,
    *,
    seed: int = 0,
    overwrite: bool = False,
    log: str | Path | None = None,
) -> dict[str, Any]:
    """Run one reproduction by name (:data:`FIGURES`, or :data:`LOG_FIGURES` with ``log``)."""
    runners = {
        "diagnostics": diagnostics_reproduction,
        "forgetting": forgetting_reproduction,
        "headline": headline_reproduction,
        "transforms": transform_losses,
    }
    if name in LOG_FIGURES:
        if log is None:
            raise ConfigError(f"figure {name!r} reads a log: give it with --log LOG")
        return corridor_reproduction(out_dir, log=log, overwrite=overwrite)
    if name not in runners:
        raise ConfigError(f"unknown figure {name!r}; valid: {', '.join(FIGURES + LOG_FIGURES)}")
    return runners[name](out_dir, seed=seed, overwrite=overwrite)
