"""The inputs of a build as paths and reading ranges: what a fleet client sends its workers.

A fleet build that reads the logs where they lie (:mod:`respgrid.pipeline.remote`) never
opens a log on the client beyond its index. The client

1. lists the inputs (:func:`list_inputs`): files, ROS 2 bag folders, and folders of inputs
   (a folder holding ``metadata.yaml`` is one ROS 2 bag, not a folder of inputs);
2. plans reading ranges (:func:`plan_ranges`): a whole input, or a time window of a large bag
   (:class:`respgrid.io.bagwindow.BagWindow`), each a few hundred bytes;

and each worker reads its range (:func:`read_range`), checks it as a one-process build
checks an input (:mod:`respgrid.io.sanity`) and maps it. Every input is in one map frame.

Examples
--------
>>> import tempfile, pathlib
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> for name in ("b.csv", "a.csv", "notes.md"):
...     _ = (d / name).write_text("t,x,y,theta,range\\n0,1,1,0,2\\n")
>>> [p.name for p in list_inputs([d])]
['a.csv', 'b.csv']
>>> [(r.index, r.path.name, r.window) for r in plan_ranges(list_inputs([d]), LogOptions(), 2)]
[(0, 'a.csv', None), (1, 'b.csv', None)]
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, RespgridError
from respgrid.io.bagwindow import LOOK_BACK, BagWindow, bag_span
from respgrid.io.logs import LogOptions, log_kind, read_log, sonar_models
from respgrid.io.logspec import read_log_spec
from respgrid.io.readings import Readings, read_readings_csv
from respgrid.io.rigs import Rig
from respgrid.io.robotlog import LogSummary
from respgrid.io.sanity import check_readings, plan_for
from respgrid.mapping.tiles import GridRecipe
from respgrid.pipeline.checkpoint import ReadingBatch
from respgrid.pipeline.config import is_log
from respgrid.pipeline.fleet import shard_ranges

__all__ = [
    "RangeDigest",
    "ReadRange",
    "folder_inputs",
    "group_ranges",
    "list_inputs",
    "plan_ranges",
    "read_range",
]

#: Suffixes of the files of a folder taken as column logs when a rig is given.
_COLUMN_SUFFIXES = (".csv", ".txt", ".tsv", ".dat", ".log")


def folder_inputs(folder: Path, log: LogOptions) -> list[Path]:
    """The inputs in ``folder``, sorted by name (not recursive).

    A folder with a ``metadata.yaml`` is one ROS 2 bag. Otherwise its inputs are ROS 2 bag
    folders, ``.bag`` files (and ``.db3`` or ``.mcap`` files, which the bag reader refuses
    without their bag folder's ``metadata.yaml``: data is not skipped silently), log specs
    (``.toml`` files with a ``[poses]`` table; other TOML files, rigs, are left alone), and
    readings CSVs (``.csv``; with a rig, column logs ending in .csv, .txt, .tsv, .dat or
    .log), except the files a log spec there reads.

    Raises
    ------
    ConfigError
        The folder holds no input.
    LogFormatError
        A log spec in it cannot be read.
    """
    if (folder / "metadata.yaml").is_file():
        return [folder]
    entries = sorted(folder.iterdir(), key=lambda p: p.name)
    specs = [
        p
        for p in entries
        if p.suffix == ".toml" and p.is_file() and "[poses" in p.read_text(errors="replace")
    ]
    taken: set[Path] = set()
    for spec in specs:
        parsed = read_log_spec(spec)
        taken.update(t.path.resolve() for t in (parsed.poses, parsed.ranges) if t is not None)
    columns = _COLUMN_SUFFIXES if log.rig is not None else (".csv",)
    found = [
        p
        for p in entries
        if (p.is_dir() and (p / "metadata.yaml").is_file())
        or p in specs
        or (p.is_file() and p.suffix in (".bag", ".db3", ".mcap"))  # loose .db3/.mcap: refused
        or (p.is_file() and p.suffix in columns and p.resolve() not in taken)
    ]
    if not found:
        raise ConfigError(
            f"{folder}: no inputs in this folder (readings .csv, log specs .toml, .bag files, "
            "ROS 2 bag folders)"
        )
    return found


def list_inputs(paths: Sequence[str | Path], log: LogOptions | None = None) -> tuple[Path, ...]:
    """The inputs ``paths`` name, in order: a folder of inputs gives its inputs, by name
    (:func:`folder_inputs`); files and ROS 2 bag folders stay as they are."""
    opts = LogOptions() if log is None else log
    out: list[Path] = []
    for name in paths:
        path = Path(name)
        out += folder_inputs(path, opts) if path.is_dir() else [path]
    return tuple(out)


@dataclass(frozen=True, slots=True, kw_only=True)
class ReadRange:
    """What one worker reads: input ``index`` of the build (``path``), or a part of it.

    A bag's part is a time ``window``; any other input's part ``part`` of ``parts`` is that
    share of its readings by index (``parts`` contiguous runs, sizes within one: the worker
    reads the file and keeps its run). ``parts`` 1 and no window: the whole input.
    """

    index: int
    path: Path
    window: BagWindow | None = None
    part: int = 0
    parts: int = 1


def _size(path: Path) -> int:
    if path.is_dir():
        return sum(p.stat().st_size for p in path.iterdir() if p.is_file())
    return path.stat().st_size if path.is_file() else 0


def _apportion(sizes: Sequence[int], shards: int) -> list[int]:
    """Parts per input: one each, the rest of ``shards`` by size (largest remainders)."""
    parts = [1] * len(sizes)
    extra = shards - len(sizes)
    if extra <= 0:
        return parts
    total = max(sum(sizes), 1)
    quotas = [extra * s / total for s in sizes]
    floors = [math.floor(q) for q in quotas]
    order = sorted(range(len(sizes)), key=lambda i: (floors[i] - quotas[i], i))
    for i in order[: extra - sum(floors)]:
        floors[i] += 1
    return [p + f for p, f in zip(parts, floors, strict=True)]


def plan_ranges(
    inputs: Sequence[Path], log: LogOptions, shards: int, *, look_back: float = LOOK_BACK
) -> list[ReadRange]:
    """Reading ranges for ``inputs``: ``shards`` of them when there are fewer inputs.

    Each input is one range; when ``shards`` exceeds the inputs, the rest go to the inputs
    by size (largest remainders): a bag's parts are windows of equal recording time (the
    first open at its start, the last at its end, so every reading falls in exactly one;
    only the bag's index is opened), another input's parts are runs of its readings by index.

    Raises
    ------
    ConfigError
        ``shards`` < 1.
    BagFormatError
        A bag to cut cannot be opened.
    """
    if shards < 1:
        raise ConfigError(f"shards must be >= 1 (got {shards})")
    counts = _apportion([_size(p) for p in inputs], shards)
    out: list[ReadRange] = []
    for index, (path, parts) in enumerate(zip(inputs, counts, strict=True)):
        if parts > 1 and log_kind(path) == "bag":
            span = bag_span(path)
            if span.end > span.start:
                edges = np.linspace(span.start, span.end, parts + 1).tolist()
                edges[0], edges[-1] = -math.inf, math.inf
                out += [
                    ReadRange(
                        index=index,
                        path=path,
                        window=BagWindow(start=edges[k], end=edges[k + 1], look_back=look_back),
                        part=k,
                        parts=parts,
                    )
                    for k in range(parts)
                ]
                continue
        out += [ReadRange(index=index, path=path, part=k, parts=parts) for k in range(parts)]
    return out


def group_ranges(ranges: Sequence[ReadRange], shards: int) -> list[tuple[ReadRange, ...]]:
    """The ranges as ``shards`` tasks (or one each when there are fewer): contiguous runs,
    in order, so the merge tree still merges neighbours in log order."""
    if len(ranges) <= shards:
        return [(r,) for r in ranges]
    return [tuple(ranges[a:b]) for a, b in shard_ranges(len(ranges), shards)]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RangeDigest:
    """What a worker reports of the range it read (to the client; never the readings).

    ``readings`` and ``no_echo`` (a range of at least the recipe's max range, or ``inf``)
    count the range's readings; ``summary``, ``rig`` and ``path`` are the log's (None for a
    readings CSV); ``points`` the readings' ``(x, y)``, shape (N, 2), when the picture draws
    them (the build has a readings CSV), else None; ``warnings`` the sanity checks'.
    """

    index: int
    part: int
    readings: int
    no_echo: int
    summary: LogSummary | None = None
    rig: Rig | None = None
    path: NDArray[np.float64] | None = None
    points: NDArray[np.float64] | None = None
    warnings: tuple[str, ...] = ()


def _named(path: Path, exc: RespgridError) -> RespgridError:
    """``exc``, its message starting with the input's name when it does not name it."""
    if str(path) in str(exc):
        return exc
    renamed = type(exc)(f"{path}: {exc}")
    return renamed


def read_range(
    rng: ReadRange, log: LogOptions, recipe: GridRecipe, *, margin: float, points: bool
) -> tuple[ReadingBatch, RangeDigest]:
    """Read one range as a one-process build reads its input (runs on a worker).

    ``margin`` is the build's (the extent check's); ``points``: report the readings' ``(x,
    y)`` for the picture. A part by index checks and reports the whole input's log in its
    first part only (the others report their counts).

    Raises
    ------
    RespgridError
        The input cannot be read or mapped (the message names it); a whole input without
        readings.
    """
    path = rng.path
    by_index = rng.window is None and rng.parts > 1
    try:
        models: list[SonarModel] | None = None
        robot = None
        if is_log(path, log):
            robot = read_log(path, log, rng.window)
            readings: Readings = robot.readings
            models = sonar_models(robot, recipe.sonar)
        else:
            readings = read_readings_csv(path)
        if rng.window is None and rng.parts == 1 and not len(readings):
            raise ConfigError(f"{path}: no readings to map")
        warnings: list[str] = []
        if len(readings) and (rng.part == 0 or rng.window is not None):
            warnings = check_readings(readings, str(path), plan_for(recipe, models, margin))
    except RespgridError as exc:
        raise _named(path, exc) from None
    if by_index:
        edges = np.linspace(0, len(readings), rng.parts + 1).round().astype(int)
        run = slice(int(edges[rng.part]), int(edges[rng.part + 1]))
        readings = readings.select(run)
        models = None if models is None else models[run]
    first = robot is not None and (rng.part == 0 or not by_index)
    r = readings.r
    digest = RangeDigest(
        index=rng.index,
        part=rng.part,
        readings=len(readings),
        no_echo=int(np.sum(np.isinf(r) | (r >= recipe.sonar.max_range))),
        summary=robot.summary if first and robot is not None else None,
        rig=None if robot is None else robot.rig,
        path=robot.path if first and robot is not None else None,
        points=np.column_stack([readings.x, readings.y]) if points else None,
        warnings=tuple(warnings),
    )
    rd = readings
    batch = ReadingBatch(x=rd.x, y=rd.y, theta=rd.theta, r=rd.r, t=rd.t, models=models)
    return batch, digest
