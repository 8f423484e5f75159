"""``respgrid build`` and ``respgrid info``: reading inputs, building (with checkpoints or on
a Dask cluster), writing the outputs and the one-screen summary."""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from respgrid.atomic import check_writable
from respgrid.checkpoint import BuildPlan, ReadingBatch, build_in_chunks
from respgrid.cli.forward import FORWARD, build_forward, check_forward_args, forward_summary
from respgrid.cli.options import _sonar_from_args
from respgrid.errors import ConfigError
from respgrid.forward import ForwardMap
from respgrid.fusion import Method
from respgrid.grid import GridSpec
from respgrid.io.readings import Readings, read_readings_csv
from respgrid.io.robotlog import RobotLog
from respgrid.mapper import ResponseGrid
from respgrid.progress import Progress
from respgrid.sonar import SonarModel
from respgrid.tiles import GridRecipe, TiledGrid
from respgrid.viz import pyplot

_CHUNK = 50_000


def _load_readings(path: Path, args: argparse.Namespace) -> Readings:
    """Read the input of ``build`` (a readings CSV)."""
    return read_readings_csv(path)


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
    forward = args.method == FORWARD
    if forward:
        check_forward_args(args)
    pyplot()  # fail before any work when the picture cannot be drawn
    sonar = _sonar_from_args(args)
    readings, models, logs = _read_inputs(args, sonar)
    grid: ResponseGrid | ForwardMap
    if forward:
        grid, seconds = build_forward(readings, args, sonar, models)
        method, label = FORWARD, f"forward map ({grid.iterations} EM iterations)"
    else:
        grid, seconds = _build_map(readings, args, sonar, models)
        method, label = grid.method.value, f"{grid.method.value}, n = {grid.directions}"
    grid.save(outputs["state"], overwrite=args.overwrite)
    occupancy = grid.occupancy()
    names = ", ".join(Path(name).name for name in args.input)
    title = f"{label}: {names}"
    paths = [log.path for log in logs if log.path is not None]
    path_xy = (readings.x, readings.y)
    if paths and len(paths) == len(args.input):  # draw the robot, not each sensor
        robot = np.concatenate(paths)
        path_xy = (robot[:, 0], robot[:, 1])
    write_map_png(
        outputs["picture"], occupancy, grid.spec, method,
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
    if isinstance(grid, ForwardMap):
        no_echo = int(np.sum(np.isinf(readings.r) | (readings.r >= grid.sonar.max_range)))
        lines = forward_summary(" ".join(args.input), readings, grid, seconds, no_echo)
        print("\n".join([*lines, *(f"wrote      {path}" for path in outputs.values())]))
    else:
        _print_summary(" ".join(args.input), readings, grid, seconds, outputs)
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


def cmd_info(args: argparse.Namespace) -> int:
    """``respgrid info LOG``: topics, sensors, duration, readings, no-echo and stale shares."""
    path = Path(args.input)
    if not _is_log(path, args):
        raise ConfigError(
            f"{path}: not a log spec (.toml) or bag; for a column log pass --rig (and --poses)"
        )
    print("\n".join(_read_log(path, args).summary.lines()))
    return 0
