"""The build pipeline: inputs -> readings -> grid -> outputs.

What ``respgrid build`` does, as a library: :func:`read_inputs` reads every input (readings
CSVs, log specs, column logs, ROS bags) into one batch of map-frame readings;
:func:`build` makes the configured grid (:func:`make_grid`) and applies the readings with
the method's grid step (:func:`grid_step`: in chunks with checkpoints), or hands the build to
a Dask fleet whose workers read the inputs themselves (:mod:`respgrid.pipeline.remote`).
:func:`write_outputs` writes the state file, the picture and, for robot logs, the
map_server pair, as one output set (:mod:`respgrid.core.outputs`). The CLI parses arguments
into a :class:`BuildConfig` and prints; a live node makes its grid with :func:`make_grid`
and feeds it itself. The configuration and result types live in
:mod:`respgrid.pipeline.config` and are importable from here.

Examples
--------
>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> _ = (d / "run.csv").write_text("t,x,y,theta,range\\n0,1,1,0,2\\n1,1,1,1.5,1\\n")
>>> config = BuildConfig(inputs=(d / "run.csv",), grid=GridRecipe(resolution=0.1))
>>> result = build(config)
>>> result.grid.used, result.grid.spec.shape
(2, (25, 32))
>>> sorted(p.name for p in write_outputs(result, d / "map").values())
['map.npz', 'map.png']
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from respgrid.core.atomic import check_place, check_writable
from respgrid.core.grid import GridSpec
from respgrid.core.outputs import OutputSet
from respgrid.core.sonar import SonarModel
from respgrid.core.text import printable
from respgrid.errors import ConfigError
from respgrid.forward import ForwardMap, ForwardOptions, forward_map
from respgrid.io.export import ExportOptions, export_grid
from respgrid.io.logs import read_log, sonar_models
from respgrid.io.readings import Readings, read_readings_csv
from respgrid.io.robotlog import RobotLog
from respgrid.io.sanity import check_readings, duplicate_inputs, plan_for
from respgrid.mapping.mapper import ResponseGrid, readings_bounds
from respgrid.mapping.tiles import GridRecipe, TiledGrid
from respgrid.pipeline.checkpoint import (
    BuildPlan,
    ReadingBatch,
    build_in_chunks,
    input_fingerprint,
    load_checkpoint,
)
from respgrid.pipeline.config import (
    FORWARD,
    BuildConfig,
    BuildResult,
    Checkpoints,
    Inputs,
    ProgressFn,
    Say,
    as_fixed,
    is_log,
    with_suffix,
)
from respgrid.pipeline.remote import build_from_paths

__all__ = [
    "FORWARD",
    "BuildConfig",
    "BuildResult",
    "Checkpoints",
    "Inputs",
    "build",
    "grid_step",
    "is_log",
    "make_grid",
    "planned_outputs",
    "read_inputs",
    "with_suffix",
    "write_outputs",
]

AnyGrid = ResponseGrid | TiledGrid


def read_inputs(config: BuildConfig, *, say: Say | None = None) -> Inputs:
    """Read every input (in order) into one batch of readings and their sonar models.

    Each input's readings pass the sanity checks of :mod:`respgrid.io.sanity` (degrees for
    radians, ranges in mm, an extent no grid holds, ...): ``say("warning: ...")`` for what
    may still map, an error for what cannot; an input given twice is a warning.

    Raises
    ------
    ConfigError
        An input holds no readings.
    LogFormatError
        An input cannot be read (the message names file and line).
    """
    if not config.inputs:
        raise ConfigError("a build needs at least one input")
    sonar = config.grid.sonar
    warn = _warner(say)
    warn(duplicate_inputs([str(path) for path in config.inputs]))
    parts: list[tuple[Readings, list[SonarModel] | None]] = []
    logs: list[RobotLog] = []
    for path in config.inputs:
        if is_log(path, config.log):
            log = read_log(path, config.log)
            logs.append(log)
            parts.append((log.readings, sonar_models(log, sonar)))
        else:
            parts.append((read_readings_csv(path), None))
        if not len(parts[-1][0]):
            raise ConfigError(f"{path}: no readings to map")
        plan = plan_for(config.grid, parts[-1][1], config.margin)
        warn(check_readings(parts[-1][0], str(path), plan))
    if len(parts) == 1:
        return Inputs(readings=parts[0][0], models=parts[0][1], logs=tuple(logs))
    rd = [p[0] for p in parts]
    has_t = all(r.t is not None for r in rd)
    readings = Readings(
        x=np.concatenate([r.x for r in rd]),
        y=np.concatenate([r.y for r in rd]),
        theta=np.concatenate([r.theta for r in rd]),
        r=np.concatenate([r.r for r in rd]),
        t=np.concatenate([r.t for r in rd if r.t is not None]) if has_t else None,
    )
    models = None
    if any(p[1] is not None for p in parts):
        models = [m for r, ms in parts for m in (ms if ms is not None else [sonar] * len(r))]
    return Inputs(readings=readings, models=models, logs=tuple(logs))


def _warner(say: Say | None) -> Callable[[list[str]], None]:
    def warn(warnings: list[str]) -> None:
        for text in warnings:
            if say is not None:
                say(f"warning: {printable(text)}")

    return warn


def make_grid(config: BuildConfig) -> AnyGrid:
    """The empty grid a build starts from: fixed over the bounds, else tiled (unbounded).

    What a live node calls to make the grid the build options describe, then feeds it.

    Examples
    --------
    >>> make_grid(BuildConfig(inputs=(), grid=GridRecipe(resolution=0.05, tile_cells=64)))
    TiledGrid(0 tiles of 64 x 64 cells of 0.05 m, method='bayes', directions=8, used=0)
    """
    return config.grid.make()


def _fingerprint(batch: ReadingBatch, recipe: GridRecipe) -> str:
    codes: dict[SonarModel, int] = {}
    per_reading = None
    if batch.models is not None:
        per_reading = np.array([codes.setdefault(m, len(codes)) for m in batch.models])
    options = {"grid": recipe.describe(), "models": [m.to_dict() for m in codes]}
    return input_fingerprint(
        [batch.x, batch.y, batch.theta, batch.r, batch.t, per_reading], options
    )


@dataclass(frozen=True, slots=True, kw_only=True)
class _Reporters:
    say: Say
    progress: ProgressFn | None


#: A grid step of a one-process build: the readings, the build's settings and its
#: reporters -> the grid built (fixed or tiled).
GridStep = Callable[[ReadingBatch, BuildConfig, _Reporters], AnyGrid | ForwardMap]


def fuse(batch: ReadingBatch, config: BuildConfig, report: _Reporters) -> AnyGrid:
    """The fusion methods' step: the readings one after the other into :func:`make_grid`'s
    grid, in chunks with checkpoints (resuming one when asked)."""
    plan = BuildPlan(chunk=config.chunk)
    grid: AnyGrid | None = None
    cp = config.checkpoints
    if cp is not None and cp.active:
        fingerprint = _fingerprint(batch, config.grid)
        plan = BuildPlan(fingerprint=fingerprint, policy=cp.policy, chunk=config.chunk)
        if cp.resume and cp.path.exists():
            saved = load_checkpoint(cp.path, fingerprint=fingerprint)
            report.say(f"resuming   {cp.path}: {saved.done} of {len(batch)} readings done")
            grid = saved.grid
            plan = BuildPlan(
                fingerprint=fingerprint, policy=cp.policy, start=saved.done, chunk=config.chunk
            )
        elif cp.resume:
            report.say(f"resuming   no checkpoint at {cp.path}; starting from the first reading")
    if grid is None:
        grid = make_grid(config)
    total, done = len(batch), plan.start
    progress = report.progress
    if progress is not None:
        progress(done, total)

    def advance(count: int) -> None:
        nonlocal done
        done += count
        if progress is not None:
            progress(done, total)

    build_in_chunks(grid, batch, plan, progress=advance)
    return grid


def _forward_spec(batch: ReadingBatch, config: BuildConfig) -> GridSpec:
    """The recipe's bounds, else the extent of every sensor position and echo plus the margin."""
    recipe = config.grid
    if recipe.bounds is not None:
        return recipe.bounds
    models = batch.models if batch.models is not None else [recipe.sonar]
    reach = max(m.max_range for m in models)
    bounds = readings_bounds(
        batch.x, batch.y, batch.theta, batch.r, max_range=reach, margin=config.margin
    )
    return GridSpec.from_bounds(*bounds, resolution=recipe.resolution)


def forward(batch: ReadingBatch, config: BuildConfig, report: _Reporters) -> ForwardMap:
    """The forward map's step: every reading at once (EM, respgrid.forward); ``progress``
    counts EM iterations."""
    models = list(batch.models) if batch.models is not None else None
    sonar = models if models is not None else config.grid.sonar
    return forward_map(
        _forward_spec(batch, config),
        sonar,
        batch.x,
        batch.y,
        batch.theta,
        batch.r,
        t=batch.t,
        options=ForwardOptions(),
        progress=report.progress,
    )


def grid_step(method: str) -> GridStep:
    """The step that builds the grid for ``method``.

    The three fusion methods update the grid reading by reading (:func:`fuse`). A batch
    method, one that needs every reading at once, returns its own step here, keyed by its
    name (``"forward"``: :func:`forward`); the rest of the pipeline (inputs, the margin,
    outputs) stays as it is.
    """
    if method == FORWARD:
        return forward
    return fuse


def build(
    config: BuildConfig, *, progress: ProgressFn | None = None, say: Say | None = None
) -> BuildResult:
    """Read the inputs and build the map (see the module); nothing is written but checkpoints.

    A build with fleet options (``config.fleet``) runs on its workers, each reading its own
    share of the inputs where they lie (:func:`respgrid.pipeline.remote.build_from_paths`):
    the readings never pass through this process, ``progress`` is not called and the
    result's ``inputs.readings`` holds only the points its picture draws.

    Parameters
    ----------
    config : BuildConfig
        What to build.
    progress : callable, optional
        ``progress(done, total)`` after each chunk of readings (one-process builds).
    say : callable, optional
        ``say(line)`` for what the user should know: resuming, the fleet's report.

    Raises
    ------
    RespgridError
        Unreadable inputs, invalid settings, a checkpoint of another build, ...
    """
    if config.fleet is not None:
        return build_from_paths(config, say=say)
    reporters = _Reporters(say=say or (lambda text: None), progress=progress)
    inputs = read_inputs(config, say=reporters.say)
    start = time.perf_counter()
    grid = grid_step(config.name)(inputs.batch(), config, reporters)
    return BuildResult(
        config=config,
        grid=as_fixed(grid, config.margin),
        inputs=inputs,
        seconds=time.perf_counter() - start,
    )


def planned_outputs(config: BuildConfig, prefix: str | Path) -> dict[str, Path]:
    """The files a build with ``prefix`` writes, by role: ``state``, ``picture`` and, for
    robot logs, ``map_server`` and ``map_image``."""
    outputs = {"state": with_suffix(prefix, ".npz"), "picture": with_suffix(prefix, ".png")}
    if config.has_log:
        outputs["map_server"] = with_suffix(prefix, ".yaml")
        outputs["map_image"] = with_suffix(prefix, ".pgm")
    return outputs


def check_outputs(outputs: dict[str, Path], *, overwrite: bool) -> None:
    """Refuse, before any work, outputs that exist (unless ``overwrite``) or cannot be made."""
    for path in outputs.values():
        check_writable(path, overwrite=overwrite)
        check_place(path)


def write_outputs(
    result: BuildResult, prefix: str | Path, *, overwrite: bool = False
) -> dict[str, Path]:
    """Write the build's outputs as one set (:func:`planned_outputs`); return them by role.

    All or none: on any error (or Ctrl-C) while writing, none of them is left. A finished
    build's checkpoint is removed once the outputs are in place.
    """
    from respgrid.viz.maps import write_map_png  # matplotlib, imported when drawing

    config, grid = result.config, result.grid
    outputs = planned_outputs(config, prefix)
    if isinstance(grid, ForwardMap):
        method, label = FORWARD, f"forward map ({grid.iterations} EM iterations)"
    else:
        method, label = grid.method.value, f"{grid.method.value}, n = {grid.directions}"
    with OutputSet():
        grid.save(outputs["state"], overwrite=overwrite)
        names = ", ".join(path.name for path in config.inputs)
        paths = [log.path for log in result.inputs.logs if log.path is not None]
        path_xy = (result.inputs.readings.x, result.inputs.readings.y)
        if paths and len(paths) == len(config.inputs):  # draw the robot, not each sensor
            robot = np.concatenate(paths)
            path_xy = (robot[:, 0], robot[:, 1])
        write_map_png(
            outputs["picture"],
            grid.occupancy(),
            grid.spec,
            method,
            path_xy=path_xy,
            title=f"{label}: {names}",
            overwrite=overwrite,
        )
        if "map_server" in outputs:
            export_grid(grid, "map-server", Path(prefix), ExportOptions(overwrite=overwrite))
    cp = config.checkpoints
    if cp is not None and cp.active and cp.path.exists():
        cp.path.unlink()  # the outputs are written: the build is complete
    return outputs
