"""The ``respgrid`` command line: one small function per subcommand, no algorithm code.

Errors a user can act on (:class:`respgrid.errors.RespgridError`) print ``error: ...`` and
exit with status 1; anything else is a bug and shows its traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from respgrid._version import __version__
from respgrid.atomic import check_writable
from respgrid.checkpoint import BuildPlan, ReadingBatch, build_in_chunks
from respgrid.errors import ConfigError, RespgridError
from respgrid.fusion import Method
from respgrid.grid import GridSpec
from respgrid.io.readings import Readings, read_readings_csv
from respgrid.io.robotlog import RobotLog
from respgrid.mapper import ResponseGrid
from respgrid.progress import Progress
from respgrid.sonar import SonarModel
from respgrid.tiles import GridRecipe, TiledGrid
from respgrid.viz import pyplot

__all__ = ["main"]

_CHUNK = 50_000


def _alpha(text: str) -> float | str:
    if text in ("per-metre", "per-cell"):
        return text
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a length in metres, 'per-metre' or 'per-cell' (got {text!r})"
        ) from None


def _bounds(text: str) -> tuple[float, float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"expected XMIN,YMIN,XMAX,YMAX in metres (got {text!r})")
    return values[0], values[1], values[2], values[3]


def _add_map_options(parser: argparse.ArgumentParser) -> None:
    """Method, grid and sonar-model options shared by every command that builds a map."""
    methods = ", ".join(m.value for m in Method)
    parser.add_argument(
        "--method", default="bayes", help=f"fusion method: {methods} (default bayes)"
    )
    parser.add_argument(
        "--directions", "-n", type=int, default=8, help="direction bins per cell (default 8)"
    )
    parser.add_argument(
        "--resolution", type=float, default=0.04, help="cell size in metres (default 0.04)"
    )
    parser.add_argument(
        "--bounds",
        type=_bounds,
        help="XMIN,YMIN,XMAX,YMAX in metres (default: unbounded, tiles made as readings arrive)",
    )
    parser.add_argument(
        "--margin",
        type=float,
        default=0.5,
        help="unbounded maps: border in metres around the explored extent (default 0.5)",
    )
    parser.add_argument(
        "--beam-width-deg", type=float, default=20.0, help="full beam width in degrees (default 20)"
    )
    parser.add_argument(
        "--max-range",
        type=float,
        default=10.0,
        help="metres; ranges at or above mean no echo (default 10)",
    )
    parser.add_argument(
        "--min-range",
        type=float,
        default=0.1,
        help="metres; nearer cells are not updated (default 0.1)",
    )
    parser.add_argument(
        "--alpha",
        type=_alpha,
        default="per-metre",
        help="eq. 10's alpha: metres, per-metre or per-cell (default per-metre)",
    )
    parser.add_argument(
        "--tol", type=float, default=None, help="arc half-width in metres (default half a cell)"
    )
    parser.add_argument(
        "--half-life", type=float, default=None, metavar="SECONDS",
        help="forget evidence with this half-life in log seconds (default: never, the paper's)",
    )  # fmt: skip
    parser.add_argument(
        "--no-echo",
        choices=("free", "ignore"),
        default="free",
        help="what a no-echo reading does (default free)",
    )


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1 (got {text!r})")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not (math.isfinite(value) and value > 0.0):
        raise argparse.ArgumentTypeError(f"expected a number > 0 (got {text!r})")
    return value


def _add_scale_options(parser: argparse.ArgumentParser) -> None:
    """Unbounded maps, checkpoints and fleet builds (``build``)."""
    group = parser.add_argument_group("large builds")
    group.add_argument(
        "--tile-cells", type=_positive_int, default=256,
        help="unbounded maps (no --bounds): tile side in cells (default 256)",
    )  # fmt: skip
    group.add_argument(
        "--checkpoint-every", type=_positive_int, metavar="N",
        help="write a checkpoint every N readings",
    )  # fmt: skip
    group.add_argument(
        "--checkpoint-seconds", type=_positive_float, metavar="S",
        help="write a checkpoint every S seconds",
    )  # fmt: skip
    group.add_argument(
        "--checkpoint", metavar="PATH", help="checkpoint file (default PREFIX.checkpoint.npz)"
    )
    group.add_argument(
        "--resume", action="store_true",
        help="continue from the checkpoint of an interrupted build (same input and options)",
    )  # fmt: skip
    group.add_argument(
        "--workers", type=_positive_int, metavar="N",
        help="build on a local Dask cluster of N worker processes (extra [dask])",
    )  # fmt: skip
    group.add_argument(
        "--scheduler", metavar="ADDRESS",
        help="build on an existing Dask cluster, e.g. tcp://host:8786 (extra [dask])",
    )  # fmt: skip
    group.add_argument(
        "--shards", type=_positive_int, metavar="K",
        help="fleet builds: split the readings into K shards by time (default 2 per worker)",
    )  # fmt: skip


def _sonar_from_args(args: argparse.Namespace) -> SonarModel:
    beam = args.beam_width_deg
    if not (math.isfinite(beam) and 0.0 < beam < 180.0):
        raise ConfigError(f"--beam-width-deg must be in (0, 180) degrees (got {beam:g})")
    return SonarModel(
        beam_width=math.radians(beam), max_range=args.max_range, min_range=args.min_range,
        alpha=args.alpha, tol=args.tol, no_echo=args.no_echo,
    )  # fmt: skip


def _load_readings(path: Path, args: argparse.Namespace) -> Readings:
    """Read the input of ``build`` (a readings CSV)."""
    return read_readings_csv(path)


def _add_log_options(parser: argparse.ArgumentParser) -> None:
    """Options for robot logs and bags (``build`` and ``info``)."""
    from respgrid.io.rigs import BUILTIN_RIGS

    rigs = "|".join(sorted(BUILTIN_RIGS))
    group = parser.add_argument_group("robot logs and bags")
    group.add_argument("--rig", help=f"sensor mounts: {rigs} or a rig TOML file")
    group.add_argument(
        "--topic", action="append", default=[], help="bag topic to read (repeatable; default: all)"
    )
    group.add_argument("--poses", help="column logs: the poses file (t x y yaw), ranges in INPUT")
    group.add_argument("--length-unit", default="m", help="column logs: m or mm (default m)")
    group.add_argument("--range-unit", help="column logs: m or mm (default: the length unit)")
    group.add_argument("--angle-unit", default="rad", help="column logs: rad, deg or tenth-deg")
    group.add_argument("--time-unit", default="s", help="column logs: s or ms (default s)")
    group.add_argument(
        "--no-echo-value", type=float, help="column logs: a range at or above it means no echo"
    )
    group.add_argument(
        "--time-tolerance", type=float, default=0.1,
        help="seconds between a reading and its nearest pose (default 0.1)",
    )  # fmt: skip
    group.add_argument(
        "--keep-repeats", action="store_true", help="RosAria: keep stale repeated sonar values"
    )
    group.add_argument("--robot-frame", default="base_link", help="tf frame of the robot")


def _is_log(path: Path, args: argparse.Namespace) -> bool:
    from respgrid.io.logs import log_kind

    return log_kind(path) != "columns" or bool(args.rig or args.poses)


def _read_log(path: Path, args: argparse.Namespace) -> RobotLog:
    from respgrid.io.logs import LogOptions, read_log
    from respgrid.io.logspec import Units
    from respgrid.io.rigs import load_rig
    from respgrid.io.rosbag import BagOptions

    options = LogOptions(
        rig=None if args.rig is None else load_rig(args.rig),
        poses=None if args.poses is None else Path(args.poses),
        units=Units(
            length=args.length_unit, range=args.range_unit, angle=args.angle_unit,
            time=args.time_unit,
        ),
        no_echo=args.no_echo_value, time_tolerance=args.time_tolerance,
        bag=BagOptions(
            topics=tuple(args.topic), robot_frame=args.robot_frame,
            keep_repeats=args.keep_repeats,
        ),
    )  # fmt: skip
    return read_log(path, options)


def _recipe(args: argparse.Namespace, sonar: SonarModel) -> GridRecipe:
    """The grid to build: fixed over ``--bounds``, else tiled and grown to every cone."""
    bounds = None
    if args.bounds is not None:
        bounds = GridSpec.from_bounds(*args.bounds, resolution=args.resolution)
    return GridRecipe(
        resolution=args.resolution, sonar=sonar, method=args.method,
        directions=args.directions, tile_cells=args.tile_cells, bounds=bounds,
        half_life=args.half_life,
    )  # fmt: skip


def _batch(readings: Readings, models: Sequence[SonarModel] | None) -> ReadingBatch:
    return ReadingBatch(
        x=readings.x, y=readings.y, theta=readings.theta, r=readings.r, t=readings.t,
        models=models,
    )  # fmt: skip


def _fingerprint(batch: ReadingBatch, recipe: GridRecipe) -> str:
    from respgrid.checkpoint import input_fingerprint

    codes: dict[SonarModel, int] = {}
    per_reading = None
    if batch.models is not None:
        per_reading = np.array([codes.setdefault(m, len(codes)) for m in batch.models])
    options = {"grid": recipe.describe(), "models": [m.to_dict() for m in codes]}
    return input_fingerprint(
        [batch.x, batch.y, batch.theta, batch.r, batch.t, per_reading], options
    )


def _checkpoint_plan(
    args: argparse.Namespace, batch: ReadingBatch, recipe: GridRecipe
) -> tuple[ResponseGrid | TiledGrid, BuildPlan]:
    """The grid to start from and the plan: resume from a checkpoint when asked and present."""
    from respgrid.checkpoint import CheckpointPolicy, load_checkpoint

    path = Path(args.checkpoint) if args.checkpoint else _with_suffix(args.out, ".checkpoint.npz")
    policy = None
    if args.checkpoint_every is not None or args.checkpoint_seconds is not None:
        policy = CheckpointPolicy(
            path=path, every_readings=args.checkpoint_every, every_seconds=args.checkpoint_seconds
        )
    fingerprint = _fingerprint(batch, recipe) if policy or args.resume else ""
    if args.resume and path.exists():
        saved = load_checkpoint(path, fingerprint=fingerprint)
        print(f"resuming   {path}: {saved.done} of {len(batch)} readings done", file=sys.stderr)
        return saved.grid, BuildPlan(fingerprint=fingerprint, policy=policy, start=saved.done)
    if args.resume:
        print(f"resuming   no checkpoint at {path}; starting from the first reading",
              file=sys.stderr)  # fmt: skip
    return recipe.make(), BuildPlan(fingerprint=fingerprint, policy=policy)


def _with_suffix(prefix: str, suffix: str) -> Path:
    path = Path(prefix)
    return path.with_name(path.name + suffix)


def _as_fixed(grid: ResponseGrid | TiledGrid, margin: float) -> ResponseGrid:
    """A tiled grid as a fixed one over its explored extent plus ``margin`` metres of border."""
    if isinstance(grid, ResponseGrid):
        return grid
    if not (math.isfinite(margin) and margin >= 0.0):
        raise ConfigError(f"--margin must be a finite length >= 0 m (got {margin:g})")
    extent = grid.extent()
    pad = round(margin / extent.resolution)
    ox, oy = extent.origin
    spec = GridSpec(
        resolution=extent.resolution, shape=(extent.rows + 2 * pad, extent.cols + 2 * pad),
        origin=(ox - pad * extent.resolution, oy - pad * extent.resolution),
    )  # fmt: skip
    return grid.to_grid(spec)


def _build_map(
    readings: Readings,
    args: argparse.Namespace,
    sonar: SonarModel,
    models: Sequence[SonarModel] | None = None,
) -> tuple[ResponseGrid, float]:
    """Build the map on this process (with checkpoints) or on a Dask cluster (``--workers``)."""
    recipe = _recipe(args, sonar)
    batch = _batch(readings, models)
    start = time.perf_counter()
    fleet = args.workers is not None or args.scheduler is not None
    if fleet and (args.checkpoint_every or args.checkpoint_seconds or args.resume):
        raise ConfigError(
            "--checkpoint-every/--checkpoint-seconds/--resume apply to one-process builds; "
            "a fleet build (--workers/--scheduler) recomputes lost shards itself"
        )
    if fleet:
        from respgrid.fleet import FleetOptions, build_fleet

        options = FleetOptions(workers=args.workers, scheduler=args.scheduler, shards=args.shards)
        grid, report = build_fleet(batch, recipe, options)
        print(report.text(), file=sys.stderr)
    else:
        grid, plan = _checkpoint_plan(args, batch, recipe)
        bar = Progress("mapping", len(readings))
        bar.advance(plan.start)
        build_in_chunks(grid, batch, BuildPlan(
            fingerprint=plan.fingerprint, policy=plan.policy, start=plan.start, chunk=_CHUNK,
        ), progress=bar.advance)  # fmt: skip
        bar.close()
    return _as_fixed(grid, args.margin), time.perf_counter() - start


def _read_inputs(
    args: argparse.Namespace, sonar: SonarModel
) -> tuple[Readings, list[SonarModel] | None, list[RobotLog]]:
    """Read every input (in order) into one batch of readings and their sonar models."""
    from respgrid.io.logs import sonar_models

    parts: list[tuple[Readings, list[SonarModel] | None]] = []
    logs: list[RobotLog] = []
    for name in args.input:
        path = Path(name)
        if _is_log(path, args):
            log = _read_log(path, args)
            logs.append(log)
            parts.append((log.readings, sonar_models(log, sonar)))
        else:
            parts.append((_load_readings(path, args), None))
        if not len(parts[-1][0]):
            raise ConfigError(f"{name}: no readings to map")
    if len(parts) == 1:
        return parts[0][0], parts[0][1], logs
    rd = [p[0] for p in parts]
    has_t = all(r.t is not None for r in rd)
    readings = Readings(
        x=np.concatenate([r.x for r in rd]), y=np.concatenate([r.y for r in rd]),
        theta=np.concatenate([r.theta for r in rd]), r=np.concatenate([r.r for r in rd]),
        t=np.concatenate([r.t for r in rd if r.t is not None]) if has_t else None,
    )  # fmt: skip
    models = None
    if any(p[1] is not None for p in parts):
        models = [m for r, ms in parts for m in (ms if ms is not None else [sonar] * len(r))]
    return readings, models, logs


def cmd_build(args: argparse.Namespace) -> int:
    """``respgrid build INPUT... --out PREFIX``: build a map and write PREFIX.npz and PREFIX.png.

    Without ``--bounds`` the map is unbounded: tiles are made as the cones reach them and the
    outputs cover every cell any reading touched (plus ``--margin``). Several inputs are
    mapped as one log, in the order given; ``--workers``/``--scheduler`` build on Dask.
    """
    from respgrid.viz.maps import write_map_png

    outputs = {"state": _with_suffix(args.out, ".npz"), "picture": _with_suffix(args.out, ".png")}
    prefix = Path(args.out)
    log_input = any(_is_log(Path(name), args) for name in args.input)
    if log_input:
        outputs["map_server"] = _with_suffix(args.out, ".yaml")
        outputs["map_image"] = _with_suffix(args.out, ".pgm")
    for path in outputs.values():
        check_writable(path, overwrite=args.overwrite)
    pyplot()  # fail before any work when the picture cannot be drawn
    sonar = _sonar_from_args(args)
    readings, models, logs = _read_inputs(args, sonar)
    grid, seconds = _build_map(readings, args, sonar, models)
    grid.save(outputs["state"], overwrite=args.overwrite)
    occupancy = grid.occupancy()
    names = ", ".join(Path(name).name for name in args.input)
    title = f"{grid.method.value}, n = {grid.directions}: {names}"
    paths = [log.path for log in logs if log.path is not None]
    path_xy = (readings.x, readings.y)
    if paths and len(paths) == len(args.input):  # draw the robot, not each sensor
        robot = np.concatenate(paths)
        path_xy = (robot[:, 0], robot[:, 1])
    write_map_png(
        outputs["picture"], occupancy, grid.spec, grid.method.value,
        path_xy=path_xy, title=title, overwrite=args.overwrite,
    )  # fmt: skip
    if log_input:
        from respgrid.io.export import ExportOptions, export_grid

        export_grid(grid, "map-server", prefix, ExportOptions(overwrite=args.overwrite))
        for log in logs:
            print("\n".join(log.summary.lines()))
    checkpoint = (
        Path(args.checkpoint) if args.checkpoint else _with_suffix(args.out, ".checkpoint.npz")
    )
    if checkpoint.exists() and (args.checkpoint_every or args.checkpoint_seconds or args.resume):
        checkpoint.unlink()  # the outputs are written: the build is complete
    _print_summary(" ".join(args.input), readings, grid, seconds, outputs)
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    """``respgrid info LOG``: topics, sensors, duration, readings, no-echo and stale shares."""
    path = Path(args.input)
    if not _is_log(path, args):
        raise ConfigError(
            f"{path}: not a log spec (.toml) or bag; for a column log pass --rig (and --poses)"
        )
    print("\n".join(_read_log(path, args).summary.lines()))
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``respgrid export STATE.npz --format map-server|png|rosbag|diagnostics --out PREFIX``."""
    from respgrid.io.export import ExportOptions, export_state

    if args.format == "diagnostics":
        from respgrid.viz.diagnostics import write_diagnostic_pngs

        grid = ResponseGrid.load(args.state)
        for path in write_diagnostic_pngs(grid, args.out, pool=args.pool, overwrite=args.overwrite):
            print(f"wrote      {path}")
        return 0

    options = ExportOptions(
        occupied=args.occupied_thresh, free=args.free_thresh, coverage=args.coverage,
        mode=args.mode, storage=args.storage, overwrite=args.overwrite,
    )  # fmt: skip
    for path in export_state(args.state, args.format, args.out, options):
        print(f"wrote      {path}")
    return 0


def _transform(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    try:
        values = tuple(float(p) for p in parts)
    except ValueError:
        values = ()
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"expected X,Y,YAW_DEG (metres, degrees), got {text!r}")
    return values[0], values[1], values[2]


def cmd_merge(args: argparse.Namespace) -> int:
    """``respgrid merge A.npz B.npz ... --out M.npz``: one map from maps of the same method, n
    and sensor model (Bayes: log-odds added, minus the prior k - 1 times; Dempster-Shafer:
    weights added; winner-take-all: maximum). ``--transform X,Y,YAW_DEG`` once per input
    places each map's frame in the first's (0,0,0 for none)."""
    from respgrid.merge import Transform2D, is_exact, merge

    out = check_writable(args.out, overwrite=args.overwrite)
    grids = [ResponseGrid.load(path) for path in args.states]
    transforms = None
    if args.transform:
        if len(args.transform) != len(grids):
            raise ConfigError(
                f"--transform: got {len(args.transform)} for {len(grids)} maps "
                "(give one per map, 0,0,0 for a map already in the first's frame)"
            )
        transforms = [Transform2D.from_degrees(*t) for t in args.transform]
    merged = merge(*grids, transforms=transforms)
    merged.save(out, overwrite=args.overwrite)
    spec = merged.spec
    for i, (path, grid) in enumerate(zip(args.states, grids, strict=True)):
        note = ""
        if transforms is not None and not transforms[i].is_identity:
            exact = is_exact(grid.spec, grid.directions, transforms[i], spec)
            note = "  (exact)" if exact else "  (resampled: nearest cell and bin)"
        print(f"input      {path}: {grid.spec.rows} x {grid.spec.cols} cells, {grid.used} readings"
              f"{note}")  # fmt: skip
    print(
        f"merged     {merged.method.value}, n = {merged.directions}, {spec.rows} x {spec.cols} "
        f"cells of {spec.resolution} m, {merged.used} readings"
    )
    print(f"wrote      {out}")
    return 0


def cmd_figures(args: argparse.Namespace) -> int:
    """``respgrid figures NAME --out DIR``: reproduce a figure of docs/beyond-the-paper.md
    (diagnostics, forgetting, headline, transforms or all); writes DIR/NAME.png and .json."""
    import json

    from respgrid.experiments.beyond import FIGURES, run_figure

    names = FIGURES if args.name == "all" else (args.name,)
    pyplot()  # fail before any work when the pictures cannot be drawn
    for name in names:
        numbers = run_figure(name, args.out, seed=args.seed, overwrite=args.overwrite)
        print(f"{name}: {json.dumps(_headline_numbers(name, numbers))}")
    print(f"wrote      {Path(args.out)}/")
    return 0


def _headline_numbers(name: str, numbers: dict[str, object]) -> object:
    """The few numbers of a reproduction worth printing (the JSON file has them all)."""
    if name == "forgetting":
        runs = numbers["runs"]
        assert isinstance(runs, dict)
        keys = ("box_leaves_after_s", "box_cells_at_end", "static_vs_no_forgetting")
        return {
            method: {h: {k: run[k] for k in keys} for h, run in per_method.items()}
            for method, per_method in runs.items()
        }
    if name == "transforms":
        rows = numbers["transforms"]
        assert isinstance(rows, list)
        return [[r["x"], r["y"], r["yaw_deg"], r["mean_abs_dp"], r["occupied_disagree_1cell"]]
                for r in rows]  # fmt: skip
    return {k: v for k, v in numbers.items() if k not in ("cells",)}


def cmd_rig_show(args: argparse.Namespace) -> int:
    """``respgrid rig show RIG --out rig.png``: draw a rig seen from above."""
    from respgrid.io.rigs import load_rig
    from respgrid.viz.rigs import draw_rig

    rig = load_rig(args.rig)
    path = draw_rig(rig, args.out, overwrite=args.overwrite)
    for i, s in enumerate(rig.sensors):
        yaw = math.degrees(s.yaw)
        print(
            f"{i:3d} {s.name:>12}  x {s.x:+.3f} m  y {s.y:+.3f} m  yaw {yaw:+7.1f} deg"
            f"  beam {math.degrees(s.beam_width):g} deg  {s.min_range:g}..{s.max_range:g} m"
            + (f"  rotating, {s.steps} steps" if s.rotating else "")
        )
    print(f"wrote      {path}")
    return 0


def _print_summary(
    source: str, readings: Readings, grid: ResponseGrid, seconds: float, outputs: dict[str, Path]
) -> None:
    spec = grid.spec
    xmin, ymin, xmax, ymax = spec.bounds
    no_echo = int(np.sum(np.isinf(readings.r) | (readings.r >= grid.sonar.max_range)))
    occupancy = grid.occupancy()
    if grid.method == Method.WINNER_TAKE_ALL:
        occupied = int(np.sum(occupancy > 0))
        occ_text = f"{occupied} cells with belief > 0 (max {occupancy.max():.3g} 1/m)"
    else:
        threshold = 0.5 if grid.method == Method.BAYES else 0.3
        occupied = int(np.sum(occupancy > threshold))
        occ_text = f"{occupied} cells above {threshold}"
    rate = grid.used / seconds if seconds > 0 else float("inf")
    lines = [
        f"input      {source}: {len(readings)} readings ({no_echo} no echo)",
        f"applied    {grid.used} used, {grid.skipped} skipped (invalid or ignored), "
        f"{grid.clipped} with cones reaching off the grid",
        f"grid       {spec.rows} x {spec.cols} cells of {spec.resolution} m, "
        f"x {xmin:.2f}..{xmax:.2f} m, y {ymin:.2f}..{ymax:.2f} m",
        f"method     {grid.method.value}, n = {grid.directions}, "
        f"alpha = {grid.sonar.alpha_for(spec.resolution):.4g} m, "
        f"beam {math.degrees(grid.sonar.beam_width):g} deg",
        f"occupancy  {occ_text}",
        f"time       {seconds:.3f} s ({rate:,.0f} readings/s)",
    ]
    lines += [f"wrote      {path}" for path in outputs.values()]
    print("\n".join(lines))


def cmd_demo(args: argparse.Namespace) -> int:
    """``respgrid demo``: simulate the paper's experiment and reproduce its Figure 2."""
    from respgrid.experiments.demo import DemoConfig, run_demo

    config = DemoConfig(
        out_dir=Path(args.out), seeds=args.seeds, worlds=tuple(args.worlds.split(","))
    )
    run_demo(config)
    return 0


def _waypoints(text: str) -> list[tuple[float, float]]:
    try:
        points = [tuple(float(v) for v in pair.split(",")) for pair in text.split()]
    except ValueError:
        points = []
    if not points or any(len(p) != 2 for p in points):
        raise argparse.ArgumentTypeError(f"expected waypoints 'X,Y X,Y ...' (got {text!r})")
    return [(p[0], p[1]) for p in points]


def cmd_simulate(args: argparse.Namespace) -> int:
    """``respgrid simulate WORLD --out DIR``: simulate sonar readings and their ground truth.

    Writes DIR/readings.csv (for ``respgrid build``), DIR/truth.npz, DIR/truth.png and
    DIR/summary.json, and prints the readings per cause.
    """
    from respgrid.sim import EchoModel, OdometryModel, Trajectory, load_world, simulate
    from respgrid.sim.output import format_summary, write_run
    from respgrid.sim.truth import default_spec

    world = load_world(args.world)
    order = 0 if args.no_multipath else args.multipath_order
    echo = EchoModel.paper().replace(multipath_order=order)
    if args.margin_db is not None:
        echo = echo.replace(margin_db=args.margin_db)
    trajectory = None
    if args.path is not None:
        trajectory = Trajectory(waypoints=args.path, sweeps=args.sweeps)
    elif args.sweeps is not None:
        if world.path is None:
            raise ConfigError(f"world {world.name!r} has no [robot] path to sweep along")
        trajectory = Trajectory.from_path(world.path, sweeps=args.sweeps)
    odometry = OdometryModel.perfect() if args.perfect_odometry else OdometryModel()
    bar = Progress("simulating", 1)

    def advance(done: int, total: int) -> None:
        bar.total = max(total, 1)
        bar.advance(done - bar.done)

    run = simulate(
        world,
        args.rig,
        trajectory=trajectory,
        echo=echo,
        odometry=odometry,
        rng=args.seed,
        progress=advance,
    )
    bar.close()
    spec = default_spec(world, args.resolution)
    write_run(run, args.out, spec=spec, picture=not args.no_picture, overwrite=args.overwrite)
    print(format_summary(run))
    print(
        f"wrote      {Path(args.out)}/ (readings.csv, truth.npz, summary.json"
        f"{'' if args.no_picture else ', truth.png'})"
    )
    return 0


def cmd_world_show(args: argparse.Namespace) -> int:
    """``respgrid world show WORLD --out world.png``: draw a world and its robot path."""
    from respgrid.sim import load_world
    from respgrid.viz.worlds import save_world_png

    world = load_world(args.world)
    path = save_world_png(world, args.out, overwrite=args.overwrite)
    g = world.geometry
    print(
        f"world {world.name}: {len(g.seg)} walls, {int((g.pt_kind == 0).sum())} corners, "
        f"{int((g.pt_kind == 1).sum())} edges, {len(world.circles)} poles; wrote {path}"
    )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of the ``respgrid`` command."""
    parser = argparse.ArgumentParser(
        prog="respgrid",
        description="Response-grid sonar mapping for mobile robots (specular rooms).",
    )
    parser.add_argument("--version", action="version", version=f"respgrid {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    build = sub.add_parser("build", help="build a map from readings", description=cmd_build.__doc__)
    build.add_argument(
        "input",
        nargs="+",
        help="readings CSV (t,x,y,theta,range[,sensor]), log spec (.toml), ROS bag "
        "(.bag, ROS 2 bag folder, .db3, .mcap) or column log (with --rig); several are "
        "mapped together, in order",
    )
    build.add_argument(
        "--out", required=True, help="output prefix: writes PREFIX.npz and PREFIX.png"
    )
    build.add_argument("--overwrite", action="store_true", help="replace existing output files")
    _add_map_options(build)
    _add_log_options(build)
    _add_scale_options(build)
    build.set_defaults(func=cmd_build)

    info = sub.add_parser("info", help="describe a robot log or bag", description=cmd_info.__doc__)
    info.add_argument("input", help="log spec (.toml), ROS bag, or column log (with --rig)")
    _add_log_options(info)
    info.set_defaults(func=cmd_info)

    export = sub.add_parser("export", help="export a saved map", description=cmd_export.__doc__)
    export.add_argument("state", help="a state file written by build (PREFIX.npz)")
    export.add_argument(
        "--format", required=True, choices=("map-server", "png", "rosbag", "diagnostics")
    )
    export.add_argument("--out", required=True, help="output prefix (rosbag: the bag folder)")
    export.add_argument(
        "--mode", choices=("trinary", "scale"), default="trinary",
        help="map-server and rosbag: trinary (default) or scale (undecided cells in grey)",
    )  # fmt: skip
    export.add_argument(
        "--storage", choices=("sqlite3", "mcap"), default="sqlite3", help="rosbag storage"
    )
    export.add_argument("--occupied-thresh", type=float, help="occupancy above: occupied")
    export.add_argument("--free-thresh", type=float, help="occupancy below (well measured): free")
    export.add_argument("--coverage", type=float, help="share of direction bins for well measured")
    export.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    export.add_argument(
        "--pool", type=int, default=1, help="diagnostics: specularity over (2k+1)^2 cells (1)"
    )
    export.set_defaults(func=cmd_export)

    merge_cmd = sub.add_parser("merge", help="merge saved maps", description=cmd_merge.__doc__)
    merge_cmd.add_argument("states", nargs="+", help="state files (.npz) to merge")
    merge_cmd.add_argument("--out", required=True, help="the merged state file (.npz)")
    merge_cmd.add_argument(
        "--transform", type=_transform, action="append", default=[],
        help="X,Y,YAW_DEG of a map's frame in the first map's frame, once per map",
    )  # fmt: skip
    merge_cmd.add_argument("--overwrite", action="store_true", help="replace an existing file")
    merge_cmd.set_defaults(func=cmd_merge)

    figures = sub.add_parser(
        "figures", help="reproduce the figures beyond the paper", description=cmd_figures.__doc__
    )
    figures.add_argument(
        "name", choices=("diagnostics", "forgetting", "headline", "transforms", "all")
    )
    figures.add_argument("--out", required=True, help="output folder")
    figures.add_argument("--seed", type=int, default=0, help="simulation seed (default 0)")
    figures.add_argument("--overwrite", action="store_true", help="replace existing outputs")
    figures.set_defaults(func=cmd_figures)

    rig = sub.add_parser("rig", help="inspect rigs")
    rig_sub = rig.add_subparsers(dest="rig_command", required=True, metavar="COMMAND")
    rig_show = rig_sub.add_parser("show", help="draw a rig", description=cmd_rig_show.__doc__)
    rig_show.add_argument("rig", help="p3dx, rotating or a rig TOML file")
    rig_show.add_argument("--out", required=True, help="PNG to write")
    rig_show.add_argument("--overwrite", action="store_true", help="replace an existing file")
    rig_show.set_defaults(func=cmd_rig_show)

    demo = sub.add_parser(
        "demo", help="reproduce the paper's experiment", description=cmd_demo.__doc__
    )
    demo.add_argument(
        "--out", default="respgrid-demo", help="output folder (default ./respgrid-demo)"
    )
    demo.add_argument("--seeds", type=int, default=3, help="simulated runs per world (default 3)")
    demo.add_argument(
        "--worlds", default="paper-lab", help="comma-separated worlds, or 'all' (default paper-lab)"
    )
    demo.set_defaults(func=cmd_demo)

    simulate = sub.add_parser(
        "simulate", help="simulate sonar readings in a world", description=cmd_simulate.__doc__
    )
    simulate.add_argument(
        "world", help="paper-lab, mirror-hallway, office, a .toml or a map_server .yaml"
    )
    simulate.add_argument("--out", required=True, help="output folder")
    simulate.add_argument(
        "--rig", default=None, help="rig name or file (default: the world's, else rotating)"
    )
    simulate.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    simulate.add_argument(
        "--sweeps", type=int, default=None, help="stops along the path (default: the world's)"
    )
    simulate.add_argument(
        "--multipath-order",
        type=int,
        choices=(0, 1, 2),
        default=2,
        help="extra reflections per path (default 2)",
    )
    simulate.add_argument(
        "--path", type=_waypoints, default=None, help="waypoints 'X,Y X,Y ...' in metres"
    )
    simulate.add_argument("--no-multipath", action="store_true", help="direct echoes only")
    simulate.add_argument(
        "--margin-db",
        type=float,
        default=None,
        help="on-axis margin over threshold in dB (default 55, the paper's)",
    )
    simulate.add_argument("--perfect-odometry", action="store_true", help="log the true poses")
    simulate.add_argument(
        "--resolution",
        type=float,
        default=0.04,
        help="truth grid cell size in metres (default 0.04)",
    )
    simulate.add_argument("--no-picture", action="store_true", help="skip truth.png")
    simulate.add_argument("--overwrite", action="store_true", help="replace existing output files")
    simulate.set_defaults(func=cmd_simulate)

    world = sub.add_parser("world", help="inspect simulator worlds")
    world_sub = world.add_subparsers(dest="world_command", required=True, metavar="ACTION")
    show = world_sub.add_parser("show", help="draw a world", description=cmd_world_show.__doc__)
    show.add_argument(
        "world", help="paper-lab, mirror-hallway, office, a .toml or a map_server .yaml"
    )
    show.add_argument("--out", required=True, help="PNG to write")
    show.add_argument("--overwrite", action="store_true", help="replace an existing file")
    show.set_defaults(func=cmd_world_show)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args))
    except RespgridError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except BrokenPipeError:
        # The reader of our output went away (respgrid ... | head): not an error of ours.
        with contextlib.suppress(OSError):
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - let interpreter exit flush quietly
        return 0


if __name__ == "__main__":
    sys.exit(main())
