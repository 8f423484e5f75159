"""Fleet builds whose workers read the logs where they lie (a file system every worker mounts).

What ``respgrid build --workers/--scheduler`` runs. The client lists the inputs and plans
reading ranges (:mod:`respgrid.pipeline.sources`: whole inputs, time windows of large bags)
and sends each worker a :class:`RangeTask`, a few hundred bytes of paths, options and the
grid recipe. Each worker reads its range, checks it as a one-process build checks an input,
and builds its partial state (:func:`build_range`); the states are merged on the workers in
the fixed tree of :func:`respgrid.pipeline.fleet.merge_tree`, and the merged map comes back
to the client, which writes the outputs as a one-process build does
(:func:`respgrid.pipeline.build.write_outputs`). The readings never cross the network;
the workers report counts, warnings and the robot's path (:class:`RangeDigest`).

The map equals the one-process build of the same inputs: bit for bit for winner-take-all,
coverage, hits and the counts; Bayes and Dempster-Shafer up to float32 rounding of the order
of additions (as :mod:`respgrid.pipeline.fleet`). A task whose worker dies is rerun by Dask
from its task (nothing lives only on a worker), and the fixed tree merges the same states in
the same pairs, so the map is the same bit for bit. A worker that cannot read its input
raises an error naming it, which stops the build before anything is written.
"""

from __future__ import annotations

import pickle
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from respgrid.core.text import printable
from respgrid.errors import ConfigError
from respgrid.io.bagwindow import LOOK_BACK
from respgrid.io.logs import LogOptions
from respgrid.io.readings import Readings
from respgrid.io.robotlog import LogSummary, RobotLog
from respgrid.mapping.tiles import GridRecipe
from respgrid.pipeline.checkpoint import ReadingBatch, grid_from_state
from respgrid.pipeline.config import BuildConfig, BuildResult, Inputs, as_fixed, is_log
from respgrid.pipeline.fleet import (
    FleetReport,
    PartialState,
    Shard,
    build_shard,
    connect,
    default_threads,
    merge_tree,
)
from respgrid.pipeline.sources import (
    RangeDigest,
    ReadRange,
    group_ranges,
    list_inputs,
    plan_ranges,
    read_range,
)

__all__ = ["RangeTask", "build_from_paths", "build_range"]

#: ``say(text)``: a line for the user (stderr in the CLI).
Say = Callable[[str], None]


@dataclass(frozen=True, slots=True, kw_only=True)
class RangeTask:
    """Everything a worker needs to map a run of reading ranges: what crosses the network.

    ``ranges`` are mapped in order into one partial state; ``margin`` is the build's (the
    sanity checks'); ``points``: report the readings' ``(x, y)`` (the picture draws them
    when the build has a readings CSV).
    """

    ranges: tuple[ReadRange, ...]
    log: LogOptions
    recipe: GridRecipe
    margin: float
    points: bool
    kernel_threads: int | None = None


def build_range(task: RangeTask) -> tuple[PartialState, list[RangeDigest]]:
    """Read ``task``'s ranges and build their partial state (runs on a worker)."""
    batches, digests = [], []
    for rng in task.ranges:
        batch, digest = read_range(
            rng, task.log, task.recipe, margin=task.margin, points=task.points
        )
        batches.append(batch)
        digests.append(digest)
    batch = _joined(batches, task.recipe)
    return build_shard(Shard(batch=batch), task.recipe, task.kernel_threads), digests


def _joined(batches: list[ReadingBatch], recipe: GridRecipe) -> ReadingBatch:
    """The batches as one, in order (as :func:`respgrid.pipeline.build.read_inputs` joins
    its inputs: per-reading models when any has them, times when all have them)."""
    if len(batches) == 1:
        return batches[0]
    models = None
    if any(b.models is not None for b in batches):
        models = [m for b in batches for m in (b.models or [recipe.sonar] * len(b))]
    times = [b.t for b in batches if b.t is not None]
    return ReadingBatch(
        x=np.concatenate([b.x for b in batches]),
        y=np.concatenate([b.y for b in batches]),
        theta=np.concatenate([b.theta for b in batches]),
        r=np.concatenate([b.r for b in batches]),
        t=np.concatenate(times) if len(times) == len(batches) else None,
        models=models,
    )


def _state(built: tuple[PartialState, list[RangeDigest]]) -> PartialState:
    return built[0]


def _digest(built: tuple[PartialState, list[RangeDigest]]) -> list[RangeDigest]:
    return built[1]


def _merged_log(parts: list[RangeDigest]) -> RobotLog | None:
    """One input's log from its windows' digests: counts added, paths joined in order."""
    reported = [p for p in parts if p.summary is not None]
    if not reported:
        return None
    first = reported[0]
    assert first.summary is not None
    summaries = [p.summary for p in reported if p.summary is not None]
    full = [p.summary for p in reported if p.summary is not None and p.readings] or summaries[:1]
    skipped: dict[str, int] = {}
    for s in summaries:
        for reason, count in s.skipped:
            skipped[reason] = skipped.get(reason, 0) + count
    sensors = list(dict.fromkeys(name for s in summaries for name in s.sensors))

    def total(name: str) -> int:
        return sum(int(getattr(s, name)) for s in summaries)

    summary = LogSummary(
        source=first.summary.source,
        kind=first.summary.kind,
        sensors=tuple(sensors),
        start=min(s.start for s in full),
        end=max(s.end for s in full),
        readings=total("readings"),
        no_echo=total("no_echo"),
        too_close=total("too_close"),
        invalid=total("invalid"),
        stale_repeats=total("stale_repeats"),
        no_pose=total("no_pose"),
        topics=first.summary.topics,
        skipped=tuple(sorted(skipped.items())),
    )
    paths = [p.path for p in parts if p.path is not None]
    path = np.concatenate(paths) if paths else None
    empty = np.zeros(0)
    readings = Readings(x=empty, y=empty, theta=empty, r=empty)
    assert first.rig is not None
    return RobotLog(readings=readings, summary=summary, rig=first.rig, path=path)


def _same_paths(inputs: tuple[Path, ...]) -> list[str]:
    """Inputs named twice (by path; contents are not read on the client)."""
    seen: dict[Path, Path] = {}
    warnings = []
    for path in inputs:
        key = path.resolve()
        if key in seen:
            warnings.append(
                f"{printable(str(path))} is the same input as {printable(str(seen[key]))}: its "
                "readings are mapped twice (their evidence counted twice)"
            )
        else:
            seen[key] = path
    return warnings


def build_from_paths(
    config: BuildConfig,
    *,
    say: Say | None = None,
    client: Any = None,
    look_back: float = LOOK_BACK,
) -> BuildResult:
    """Build ``config`` on its fleet with workers reading the inputs (see the module).

    Parameters
    ----------
    config : BuildConfig
        The build; ``config.fleet`` says where (its inputs may name folders of inputs).
    say : callable, optional
        ``say(line)``: warnings and the fleet's report.
    client : dask.distributed.Client, optional
        Use this client instead of the cluster ``config.fleet`` describes.
    look_back : float
        Seconds a bag window reads before its start at first (:mod:`respgrid.io.bagwindow`).

    Returns
    -------
    BuildResult
        As :func:`respgrid.pipeline.build.build`; ``inputs.readings`` holds only the points
        the picture draws, ``fleet`` the counts (``readings``, ``no_echo``) and bytes sent.

    Raises
    ------
    ConfigError
        No fleet options, no inputs, an input without readings.
    RespgridError
        A worker could not read or map its input (the message names it).
    """
    fleet = config.fleet
    if fleet is None:
        raise ConfigError("a build on workers needs fleet options (--workers or --scheduler)")
    tell = say or (lambda text: None)
    inputs = list_inputs(config.inputs, config.log)
    if not inputs:
        raise ConfigError("a build needs at least one input")
    config = replace(config, inputs=inputs)
    for text in _same_paths(inputs):
        tell(f"warning: {text}")
    start = time.perf_counter()
    client, close, workers = connect(fleet, client)
    try:
        shards = fleet.shards or 2 * workers
        ranges = plan_ranges(inputs, config.log, shards, look_back=look_back)
        points = not all(is_log(path, config.log) for path in inputs)
        threads = default_threads(fleet, workers)
        tasks = [
            RangeTask(
                ranges=r,
                log=config.log,
                recipe=config.grid,
                margin=config.margin,
                points=points,
                kernel_threads=threads,
            )
            for r in group_ranges(ranges, shards)
        ]
        sent = sum(len(pickle.dumps((build_range, task))) for task in tasks)
        built = [client.submit(build_range, task, pure=False) for task in tasks]
        digests = [client.submit(_digest, b, pure=False) for b in built]
        root = merge_tree(client, [client.submit(_state, b, pure=False) for b in built])
        del built  # held by the tasks that need them only: each state is freed once merged
        meta, arrays = root.result()
        reports = [d for run in client.gather(digests) for d in run]
    finally:
        close()
    by_input: dict[int, list[RangeDigest]] = {}
    for digest in reports:
        by_input.setdefault(digest.index, []).append(digest)
    for index, path in enumerate(inputs):
        if not sum(d.readings for d in by_input[index]):
            raise ConfigError(f"{path}: no readings to map")
    for text in dict.fromkeys(w for d in reports for w in d.warnings):
        tell(f"warning: {printable(text)}")
    grid = grid_from_state(meta, arrays, "fleet result")
    fixed = as_fixed(grid, config.margin)
    logs = tuple(log for i in range(len(inputs)) if (log := _merged_log(by_input[i])) is not None)
    xy = [d.points for d in reports if d.points is not None]
    drawn = np.concatenate(xy) if xy else np.zeros((0, 2))
    shown = Readings(
        x=drawn[:, 0], y=drawn[:, 1], theta=np.zeros(len(drawn)), r=np.zeros(len(drawn))
    )
    report = FleetReport(
        shards=len(tasks),
        workers=workers,
        readings=sum(d.readings for d in reports),
        build_seconds=tuple(meta.get("fleet_builds", [meta.get("fleet_seconds", 0.0)])),
        merge_seconds=tuple(meta.get("fleet_merges", [])),
        wall_seconds=time.perf_counter() - start,
        state_bytes=tuple(meta.get("fleet_bytes", [])),
        inputs=len(inputs),
        sent_bytes=sent,
        no_echo=sum(d.no_echo for d in reports),
    )
    tell(report.text())
    return BuildResult(
        config=config,
        grid=fixed,
        inputs=Inputs(readings=shown, models=None, logs=logs),
        seconds=report.wall_seconds,
        fleet=report,
    )
