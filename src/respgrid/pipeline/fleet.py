"""Fleet builds on Dask: shards of readings mapped on workers, partial states merged in a tree.

The readings (one log, or several mapped as one in the order given) are split into
``K`` contiguous shards in log order (so by time for a time-ordered log). Each shard goes
to a worker (``client.scatter``), which builds a partial state with the same grid recipe
(:class:`~respgrid.mapping.tiles.GridRecipe`: a fixed grid over given bounds, or tiles on the shared
global lattice, so partial tiled states line up tile for tile). Partial states are merged
pairwise, on the workers, in a balanced tree of depth ``ceil(log2 K)``; only the final state
comes back to the client.

The merge is the exact combination of evidence of each method:

- Bayes: log-odds add, minus the prior counted ``k - 1`` times (eq. 27 in log-odds form);
- Dempster-Shafer: weights of evidence add (both layers);
- winner-take-all: the maximum of the evidences (eq. 31);
- coverage bits are OR-ed, hit counts and reading counts add, the time is the latest.

These are the rules of :func:`respgrid.mapping.merge.merge`, which does the work: fixed grids merge
with it directly, tiled grids tile by tile.

Winner-take-all, coverage and hits are bit-identical to a sequential build; Bayes and
Dempster-Shafer sums are equal up to float32 rounding of the order of addition (the tests
allow 1e-4 in log-odds and weights).

What crosses the network: each shard's readings once (5 float64 per reading plus one
int32 sonar-model code when readings carry their own models), and each partial state once
per tree level (``4 (n + 1)`` or ``4 (2n + 1)`` bytes per cell of the tiles the shard
touched, plus the optional layers). See ``docs/fleet.md``.

``respgrid build --workers/--scheduler`` does not scatter readings: its workers read their
own inputs (:mod:`respgrid.pipeline.remote`) and build with :func:`build_shard`, merged by
:func:`merge_tree`; :func:`build_fleet` is for readings already in memory.

``dask.distributed`` is imported only here, inside the functions (extra ``[dask]``).
"""

from __future__ import annotations

import itertools
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, MissingDependencyError
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.merge import merge
from respgrid.mapping.tiles import GridRecipe, TiledGrid
from respgrid.pipeline.checkpoint import (
    ReadingBatch,
    build_in_chunks,
    grid_from_state,
    grid_to_state,
)

__all__ = [
    "FleetOptions",
    "FleetReport",
    "Shard",
    "build_fleet",
    "build_shard",
    "connect",
    "default_threads",
    "merge_grids",
    "merge_states",
    "merge_tree",
    "sequential_equivalent",
    "shard_ranges",
    "tree_depth",
]

PartialState = tuple[dict[str, Any], dict[str, NDArray[Any]]]
AnyGrid = ResponseGrid | TiledGrid


@dataclass(frozen=True, slots=True, kw_only=True)
class FleetOptions:
    """Where and how a fleet build runs.

    Parameters
    ----------
    workers : int or None
        Start a local cluster of this many worker processes (one thread each), >= 1.
    scheduler : str or None
        Address of an existing Dask scheduler (``tcp://host:8786``); exactly one of
        ``workers`` and ``scheduler`` is given.
    shards : int or None
        Number of shards, >= 1; default two per worker.
    kernel_threads : int or None
        Numba threads per task; default: the cores divided among local workers (at least 1),
        unchanged on an existing cluster.
    """

    workers: int | None = None
    scheduler: str | None = None
    shards: int | None = None
    kernel_threads: int | None = None

    def __post_init__(self) -> None:
        if (self.workers is None) == (self.scheduler is None):
            raise ConfigError(
                "a fleet build needs exactly one of workers (a local cluster) or scheduler "
                f"(an existing one) (got workers={self.workers!r}, scheduler={self.scheduler!r})"
            )
        for name in ("workers", "shards", "kernel_threads"):
            value = getattr(self, name)
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int) or value < 1
            ):
                raise ConfigError(f"fleet {name} must be an integer >= 1 (got {value!r})")


@dataclass(frozen=True, slots=True, kw_only=True)
class FleetReport:
    """What a fleet build did: shards, workers, times (s) and bytes moved."""

    shards: int
    workers: int
    readings: int
    build_seconds: tuple[float, ...]  # per shard, on its worker
    merge_seconds: tuple[float, ...]  # per merge task, on its worker
    wall_seconds: float
    state_bytes: tuple[int, ...] = field(default=())  # per partial state sent to a merge
    # Workers that read their own inputs (respgrid.pipeline.remote): the inputs, the bytes
    # the client sent for them (pickled tasks) and the no-echo readings; else None.
    inputs: int | None = None
    sent_bytes: int | None = None
    no_echo: int | None = None

    def text(self) -> str:
        """A few lines for the terminal."""
        moved = sum(self.state_bytes) / 1e6
        sent = []
        if self.inputs is not None and self.sent_bytes is not None:
            sent = [
                f"client     sent {self.sent_bytes / 1e3:.1f} kB to the workers: paths and "
                f"ranges of {self.inputs} inputs ({self.sent_bytes / max(self.inputs, 1) / 1e3:.2f}"
                " kB each); the workers read the inputs"
            ]
        return "\n".join(
            [
                f"fleet      {self.readings} readings in {self.shards} shards on "
                f"{self.workers} workers, {self.wall_seconds:.2f} s wall",
                f"shards     build {sum(self.build_seconds):.2f} s in all "
                f"(longest {max(self.build_seconds, default=0.0):.2f} s)",
                f"merges     {len(self.merge_seconds)} in a tree, "
                f"{sum(self.merge_seconds):.3f} s in all, {moved:.1f} MB of partial states",
                *sent,
            ]
        )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Shard:
    """A contiguous run of readings, compact for the network: arrays and model codes.

    ``models`` holds each distinct sonar model once and ``codes[i]`` the index of reading
    ``i``'s model (or ``codes`` is None: the recipe's model for all).
    """

    batch: ReadingBatch
    models: tuple[SonarModel, ...] = ()
    codes: NDArray[np.int32] | None = None

    @classmethod
    def of(cls, batch: ReadingBatch) -> Shard:
        """Pack a batch: its per-reading model list becomes distinct models and codes."""
        if batch.models is None:
            return cls(batch=batch)
        index: dict[SonarModel, int] = {}
        codes = np.fromiter(
            (index.setdefault(m, len(index)) for m in batch.models), np.int32, len(batch)
        )
        bare = ReadingBatch(x=batch.x, y=batch.y, theta=batch.theta, r=batch.r, t=batch.t)
        return cls(batch=bare, models=tuple(index), codes=codes)

    def unpack(self) -> ReadingBatch:
        """The batch with its per-reading models restored."""
        if self.codes is None:
            return self.batch
        models = [self.models[c] for c in self.codes.tolist()]
        b = self.batch
        return ReadingBatch(x=b.x, y=b.y, theta=b.theta, r=b.r, t=b.t, models=models)


def shard_ranges(count: int, shards: int) -> list[tuple[int, int]]:
    """``shards`` contiguous ``(begin, end)`` ranges of ``count`` readings, sizes within one.

    Examples
    --------
    >>> shard_ranges(10, 3)
    [(0, 3), (3, 7), (7, 10)]
    """
    if shards < 1:
        raise ConfigError(f"shards must be >= 1 (got {shards})")
    edges = np.linspace(0, count, min(shards, max(count, 1)) + 1).round().astype(int)
    return [(int(a), int(b)) for a, b in itertools.pairwise(edges)]


def build_shard(
    shard: Shard, recipe: GridRecipe, kernel_threads: int | None = None
) -> PartialState:
    """Build one shard's partial state (runs on a worker).

    Returns
    -------
    tuple
        ``(meta, arrays)`` of the partial grid (the state-file layout), plus the build time
        in ``meta["fleet_seconds"]``.
    """
    if kernel_threads is not None:
        import numba

        numba.set_num_threads(
            min(kernel_threads, int(getattr(numba.config, "NUMBA_NUM_THREADS", 1)))
        )
    start = time.perf_counter()
    grid = recipe.make()
    build_in_chunks(grid, shard.unpack())
    meta, arrays = grid_to_state(grid)
    meta["fleet_seconds"] = time.perf_counter() - start
    return meta, arrays


def _check_compatible(a: AnyGrid, b: AnyGrid) -> None:
    same = (
        type(a) is type(b)
        and a.method == b.method
        and a.directions == b.directions
        and a.has_coverage == b.has_coverage
        and a.has_hits == b.has_hits
        and a.sonar == b.sonar
        and a.half_life == b.half_life
    )
    if same and isinstance(a, TiledGrid) and isinstance(b, TiledGrid):
        same = a.compatible_with(b)
    if same and isinstance(a, ResponseGrid) and isinstance(b, ResponseGrid):
        same = a.spec == b.spec
    if not same:
        raise ConfigError(
            f"cannot merge {a!r} with {b!r}: grids, methods, sensor models or layers differ"
        )


def merge_grids(a: AnyGrid, b: AnyGrid) -> AnyGrid:
    """The merge of two partial builds of the same recipe: the evidence of both, exactly.

    Fixed grids merge with :func:`respgrid.mapping.merge.merge`; tiled grids tile by tile with it
    (a tile only one side has is taken as it is). ``a`` may be reused for the result.

    Raises
    ------
    ConfigError
        The grids have different lattices or specs, methods, directions, sensor models,
        forgetting or layers.

    Examples
    --------
    >>> a, b = TiledGrid(0.05, tile_cells=32), TiledGrid(0.05, tile_cells=32)
    >>> a.update(0.0, 0.0, 0.0, 2.0); b.update(0.0, 0.0, 3.0, 2.0)
    >>> merge_grids(a, b).used
    2
    """
    _check_compatible(a, b)
    if isinstance(a, TiledGrid) and isinstance(b, TiledGrid):
        for key, tile in b.tiles.items():
            mine = a.tiles.get(key)
            a._adopt(key, tile if mine is None else merge(mine, tile))
        a._absorb_counts(b)
        return a
    assert isinstance(a, ResponseGrid)
    assert isinstance(b, ResponseGrid)
    return merge(a, b)


def merge_states(a: PartialState, b: PartialState) -> PartialState:
    """Merge two partial states (runs on a worker); records the merge time in the meta."""
    start = time.perf_counter()
    spent = [*a[0].get("fleet_merges", []), *b[0].get("fleet_merges", [])]
    builds = [
        *a[0].get("fleet_builds", [a[0].get("fleet_seconds", 0.0)]),
        *b[0].get("fleet_builds", [b[0].get("fleet_seconds", 0.0)]),
    ]
    sizes = [*a[0].get("fleet_bytes", [_nbytes(a)]), *b[0].get("fleet_bytes", [_nbytes(b)])]
    meta, arrays = _merge_partial(a, b)
    meta["fleet_merges"] = [*spent, time.perf_counter() - start]
    meta["fleet_builds"] = builds
    meta["fleet_bytes"] = sizes
    return meta, arrays


def _merge_partial(a: PartialState, b: PartialState) -> PartialState:
    """The merged state; tiles only one side holds pass through without being copied."""
    if a[0].get("kind") != "tiled" or b[0].get("kind") != "tiled":
        return grid_to_state(
            merge_grids(grid_from_state(*a, "partial state"), grid_from_state(*b, "partial state"))
        )
    keys_a = {tuple(k) for k in a[0].get("tiles", [])}
    keys_b = {tuple(k) for k in b[0].get("tiles", [])}
    shared = keys_a & keys_b
    merged_meta, merged = grid_to_state(
        merge_grids(
            grid_from_state(*_restrict(a, shared), "partial state"),
            grid_from_state(*_restrict(b, shared), "partial state"),
        )
    )
    arrays = {**_restrict(a, keys_a - shared)[1], **_restrict(b, keys_b - shared)[1], **merged}
    merged_meta["tiles"] = [list(k) for k in sorted(keys_a | keys_b)]
    return merged_meta, arrays


def _restrict(state: PartialState, keys: set[tuple[Any, ...]]) -> PartialState:
    """A tiled state holding only the tiles ``keys`` (the counts and extent of the whole)."""
    prefixes = tuple(f"tile_{k[0]}_{k[1]}/" for k in keys)
    meta = {**state[0], "tiles": [list(k) for k in sorted(keys)]}
    arrays = {n: v for n, v in state[1].items() if prefixes and n.startswith(prefixes)}
    return meta, arrays


def _nbytes(state: PartialState) -> int:
    return int(sum(a.nbytes for a in state[1].values()))


def _client(options: FleetOptions) -> tuple[Any, Callable[[], None], int]:
    """A Dask client, a function closing what was opened, and the number of workers."""
    try:
        import dask.distributed
    except ImportError:
        raise MissingDependencyError(
            "fleet builds need dask.distributed: pip install 'respgrid[dask]'"
        ) from None
    dd: Any = dask.distributed  # untyped library
    if options.scheduler is not None:
        try:
            client = dd.Client(options.scheduler, timeout="5s")
        except (OSError, TimeoutError) as exc:
            raise ConfigError(
                f"cannot reach the Dask scheduler at {options.scheduler!r}: {exc}"
            ) from None
        workers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
        return client, client.close, workers
    workers = int(options.workers or 1)
    cluster = dd.LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=50,
    )
    client = dd.Client(cluster)

    def close() -> None:
        client.close()
        cluster.close()

    return client, close, workers


def build_fleet(
    batch: ReadingBatch, recipe: GridRecipe, options: FleetOptions, client: Any = None
) -> tuple[AnyGrid, FleetReport]:
    """Build ``batch`` on a Dask cluster; equal to the sequential build (see the module).

    Parameters
    ----------
    batch : ReadingBatch
        All readings, in log order.
    recipe : GridRecipe
        The grid every shard builds (tiled on the shared lattice, or fixed over bounds).
    options : FleetOptions
        The cluster (local or existing) and the number of shards.
    client : dask.distributed.Client, optional
        Use this client instead of the one ``options`` describe (tests, notebooks).

    Returns
    -------
    grid, report
        The merged grid (the recipe's kind) and what the build did.

    Raises
    ------
    MissingDependencyError
        dask.distributed is not installed.
    ConfigError
        The scheduler cannot be reached; an empty batch.
    """
    if not len(batch):
        raise ConfigError("a fleet build needs at least one reading")
    start = time.perf_counter()
    client, close, workers = connect(options, client)
    try:
        shards = options.shards or 2 * workers
        threads = default_threads(options, workers)
        futures = []
        for begin, end in shard_ranges(len(batch), shards):
            data = client.scatter(Shard.of(batch.part(begin, end)))
            futures.append(client.submit(build_shard, data, recipe, threads, pure=False))
        meta, arrays = merge_tree(client, futures).result()
    finally:
        close()
    grid = grid_from_state(meta, arrays, "fleet result")
    report = FleetReport(
        shards=len(shard_ranges(len(batch), shards)),
        workers=workers,
        readings=len(batch),
        build_seconds=tuple(meta.get("fleet_builds", [meta.get("fleet_seconds", 0.0)])),
        merge_seconds=tuple(meta.get("fleet_merges", [])),
        wall_seconds=time.perf_counter() - start,
        state_bytes=tuple(meta.get("fleet_bytes", [])),
    )
    return grid, report


def merge_tree(client: Any, futures: list[Any]) -> Any:
    """The future of the merge of ``futures`` (partial states, in log order) on ``client``.

    A balanced tree, neighbours first, fixed by the order alone: the same states merge in the
    same pairs whichever worker runs a task, or reruns it after a lost worker, so the result
    is the same bit for bit.
    """
    if not futures:
        raise ConfigError("a merge tree needs at least one partial state")
    while len(futures) > 1:
        level = [
            client.submit(merge_states, futures[i], futures[i + 1], pure=False)
            for i in range(0, len(futures) - 1, 2)
        ]
        if len(futures) % 2:
            level.append(futures[-1])
        futures = level
    return futures[0]


def default_threads(options: FleetOptions, workers: int) -> int | None:
    """Numba threads per task: the option, else the cores divided among local workers."""
    if options.kernel_threads is None and options.workers is not None:
        return max(1, (os.cpu_count() or 1) // workers)
    return options.kernel_threads


def connect(options: FleetOptions, client: Any = None) -> tuple[Any, Callable[[], None], int]:
    """A client (``client``, or the cluster ``options`` describe), a function closing what was
    opened, and the number of workers.

    Raises
    ------
    MissingDependencyError
        dask.distributed is not installed.
    ConfigError
        The scheduler cannot be reached.
    """
    if client is None:
        return _client(options)
    workers = max(1, len(client.scheduler_info(n_workers=-1).get("workers", {})))
    return client, lambda: None, workers


def sequential_equivalent(batch: ReadingBatch, recipe: GridRecipe) -> AnyGrid:
    """The sequential build a fleet build equals (for tests and benchmarks)."""
    grid = recipe.make()
    build_in_chunks(grid, batch)
    return grid


def tree_depth(shards: int) -> int:
    """Levels of the merge tree for ``shards`` partial states: ``ceil(log2 shards)``."""
    return math.ceil(math.log2(shards)) if shards > 1 else 0
