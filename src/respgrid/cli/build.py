"""``respgrid build`` and ``respgrid info``: arguments into a build configuration, the
pipeline (:mod:`respgrid.pipeline.build`) run, its summary printed."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from respgrid.cli.forward import check_forward_args, forward_summary
from respgrid.cli.options import _sonar_from_args, check_prefix
from respgrid.core.grid import GridSpec
from respgrid.core.progress import Progress
from respgrid.errors import ConfigError
from respgrid.forward import ForwardMap
from respgrid.io.logs import LogOptions
from respgrid.mapping.freespace import occupied_summary
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import GridRecipe
from respgrid.pipeline.build import (
    FORWARD,
    BuildConfig,
    Checkpoints,
    build,
    check_outputs,
    is_log,
    planned_outputs,
    with_suffix,
    write_outputs,
)
from respgrid.pipeline.sources import list_inputs
from respgrid.viz import pyplot


def _log_options(args: argparse.Namespace) -> LogOptions:
    from respgrid.io.logspec import Units
    from respgrid.io.rigs import load_rig
    from respgrid.io.rosbag import BagOptions

    return LogOptions(
        rig=None if args.rig is None else load_rig(args.rig),
        poses=None if args.poses is None else Path(args.poses),
        units=Units(
            length=args.length_unit,
            range=args.range_unit,
            angle=args.angle_unit,
            time=args.time_unit,
        ),
        no_echo=args.no_echo_value,
        time_tolerance=args.time_tolerance,
        bag=BagOptions(
            topics=tuple(args.topic),
            robot_frame=args.robot_frame,
            keep_repeats=args.keep_repeats,
            map_frame=args.map_frame,
        ),
    )


def recipe_from_args(args: argparse.Namespace) -> GridRecipe:
    """The grid the map options describe (``--bounds``: fixed, else tiled and unbounded)."""
    bounds = None
    if args.bounds is not None:
        bounds = GridSpec.from_bounds(*args.bounds, resolution=args.resolution)
    return GridRecipe(
        resolution=args.resolution,
        sonar=_sonar_from_args(args),
        method=args.method,
        directions=args.directions,
        tile_cells=getattr(args, "tile_cells", 256),
        bounds=bounds,
        half_life=args.half_life,
    )


def _config(args: argparse.Namespace) -> BuildConfig:
    """The build the arguments describe (``--method forward``: the forward map's batch step,
    over a recipe giving its bounds, resolution and sonar)."""
    method = None
    if args.method == FORWARD:
        check_forward_args(args)
        method, args = FORWARD, argparse.Namespace(**{**vars(args), "method": "bayes"})
    recipe = recipe_from_args(args)
    fleet = None
    if args.workers is not None or args.scheduler is not None:
        from respgrid.pipeline.fleet import FleetOptions

        fleet = FleetOptions(workers=args.workers, scheduler=args.scheduler, shards=args.shards)
    checkpoints = Checkpoints(
        path=Path(args.checkpoint) if args.checkpoint else with_suffix(args.out, ".checkpoint.npz"),
        every_readings=args.checkpoint_every,
        every_seconds=args.checkpoint_seconds,
        resume=args.resume,
    )
    log = _log_options(args)
    return BuildConfig(
        inputs=list_inputs(args.input, log),  # a folder of inputs gives its inputs, by name
        grid=recipe,
        log=log,
        margin=args.margin,
        checkpoints=checkpoints,
        fleet=fleet,
        method=method,
    )


def cmd_build(args: argparse.Namespace) -> int:
    """``respgrid build INPUT... --out PREFIX``: build a map and write PREFIX.npz and PREFIX.png.

    Without ``--bounds`` the map is unbounded: tiles are made as the cones reach them and the
    outputs cover every cell any reading touched (plus ``--margin``). Several inputs are
    mapped as one log, in the order given; ``--workers``/``--scheduler`` build on Dask.
    Robot logs and bags also give PREFIX.yaml and PREFIX.pgm (map_server).
    """
    check_prefix(args.out)
    config = _config(args)
    outputs = planned_outputs(config, args.out)
    check_outputs(outputs, overwrite=args.overwrite)
    pyplot()  # fail before any work when the picture cannot be drawn
    label = "forward map: EM iterations" if config.method == FORWARD else "mapping"
    bar: Progress | None = None

    def progress(done: int, total: int) -> None:
        nonlocal bar
        if bar is None:
            bar = Progress(label, total)
        bar.advance(done - bar.done)

    def say(text: str) -> None:
        print(text, file=sys.stderr)

    try:
        result = build(config, progress=progress, say=say)  # a fleet's workers read the inputs
        if bar is not None:
            bar.close()
        write_outputs(result, args.out, overwrite=args.overwrite)
    except KeyboardInterrupt:
        if bar is not None:
            bar.close()
        cp = config.checkpoints
        if cp is not None and cp.policy is not None and cp.path.exists():
            print("interrupted; rerun with --resume", file=sys.stderr)
            return 130
        raise
    for log in result.inputs.logs:
        print("\n".join(log.summary.lines()))
    source, readings, grid = " ".join(args.input), result.inputs.readings, result.grid
    if isinstance(grid, ForwardMap):
        no_echo = int(np.sum(np.isinf(readings.r) | (readings.r >= grid.sonar.max_range)))
        lines = forward_summary(source, readings, grid, result.seconds, no_echo)
        print("\n".join([*lines, *(f"wrote      {path}" for path in outputs.values())]))
    else:
        count, no_echo = len(readings), None
        if result.fleet is not None and result.fleet.no_echo is not None:
            count, no_echo = result.fleet.readings, result.fleet.no_echo  # read by the workers
        if no_echo is None:
            no_echo = int(np.sum(np.isinf(readings.r) | (readings.r >= grid.sonar.max_range)))
        _print_summary(
            f"{source}: {count} readings ({no_echo} no echo)", grid, result.seconds, outputs
        )
    return 0


def _print_summary(
    source: str, grid: ResponseGrid, seconds: float, outputs: dict[str, Path]
) -> None:
    spec = grid.spec
    xmin, ymin, xmax, ymax = spec.bounds
    occ_text = occupied_summary(grid.method.value, grid.occupancy())
    rate = grid.used / seconds if seconds > 0 else float("inf")
    lines = [
        f"input      {source}",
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
    from respgrid.io.logs import read_log

    path, options = Path(args.input), _log_options(args)
    if not is_log(path, options):
        raise ConfigError(
            f"{path}: not a log spec (.toml) or bag; for a column log pass --rig (and --poses)"
        )
    print("\n".join(read_log(path, options).summary.lines()))
    return 0
