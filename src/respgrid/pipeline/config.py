"""What a build is: its configuration, its inputs once read, and its result.

The types the build pipeline (:mod:`respgrid.pipeline.build`) and the fleet builds that read
their own inputs (:mod:`respgrid.pipeline.remote`, :mod:`respgrid.pipeline.sources`) share,
in a module below both, so that :func:`respgrid.pipeline.build.build` can hand a fleet build
to the workers without an import cycle. :mod:`respgrid.pipeline.build` re-exports every name.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError
from respgrid.forward import ForwardMap
from respgrid.io.logs import LogOptions, log_kind
from respgrid.io.readings import Readings
from respgrid.io.robotlog import RobotLog
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import GridRecipe, TiledGrid
from respgrid.pipeline.checkpoint import DEFAULT_CHUNK, CheckpointPolicy, ReadingBatch
from respgrid.pipeline.fleet import FleetOptions, FleetReport

__all__ = [
    "FORWARD",
    "BuildConfig",
    "BuildResult",
    "Checkpoints",
    "Inputs",
    "ProgressFn",
    "Say",
    "as_fixed",
    "is_log",
    "with_suffix",
]

#: The method name of the forward-model map (respgrid.forward, docs/forward-map.md): a batch
#: method, built by its own step (:func:`respgrid.pipeline.build.grid_step`), not a fusion
#: method of a grid.
FORWARD = "forward"
#: ``say(text)``: a line for the user (stderr in the CLI).
Say = Callable[[str], None]
#: ``progress(done, total)``: readings applied so far, of ``total``.
ProgressFn = Callable[[int, int], None]


@dataclass(frozen=True, slots=True, kw_only=True)
class Checkpoints:
    """Checkpoints of a one-process build (see :mod:`respgrid.pipeline.checkpoint`).

    Parameters
    ----------
    path : Path
        The checkpoint file.
    every_readings, every_seconds : int, float or None
        How often to write it; neither: never (only ``resume`` reads it).
    resume : bool
        Continue from ``path`` when it exists.
    """

    path: Path
    every_readings: int | None = None
    every_seconds: float | None = None
    resume: bool = False

    @property
    def policy(self) -> CheckpointPolicy | None:
        """When to write checkpoints, or None."""
        if self.every_readings is None and self.every_seconds is None:
            return None
        return CheckpointPolicy(
            path=self.path, every_readings=self.every_readings, every_seconds=self.every_seconds
        )

    @property
    def active(self) -> bool:
        """Whether the build writes or reads a checkpoint at all."""
        return self.resume or self.policy is not None


@dataclass(frozen=True, slots=True, kw_only=True)
class BuildConfig:
    """Everything a build needs: its inputs, how to read them, the grid and how to build it.

    Parameters
    ----------
    inputs : tuple of Path
        Readings CSVs, log specs (``.toml``), ROS bags or column logs; mapped as one log, in
        this order. Empty for a grid fed by other means (a live node: :func:`make_grid`).
    grid : GridRecipe
        The grid: fixed over ``grid.bounds``, else tiled and grown to every cone.
    log : LogOptions
        How robot logs and bags are read (a rig or poses make every input a robot log).
    margin : float
        Unbounded maps: border in metres kept around the explored extent, >= 0.
    checkpoints : Checkpoints or None
        One-process builds: write and resume checkpoints.
    fleet : FleetOptions or None
        Build on a Dask cluster instead of this process (no checkpoints then).
    chunk : int
        Readings per ``update_many`` call of a one-process build.
    method : str or None
        A batch method that is no fusion method (``"forward"``: the forward-model map of the
        whole input over ``grid``'s bounds or the readings' extent, at ``grid``'s resolution,
        with ``grid``'s sonar); None: ``grid.method``.
    """

    inputs: tuple[Path, ...]
    grid: GridRecipe
    log: LogOptions = field(default_factory=LogOptions)
    margin: float = 0.5
    checkpoints: Checkpoints | None = None
    fleet: FleetOptions | None = None
    chunk: int = DEFAULT_CHUNK
    method: str | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "inputs", tuple(Path(p) for p in self.inputs))
        if not (math.isfinite(self.margin) and self.margin >= 0.0):
            raise ConfigError(f"--margin must be a finite length >= 0 m (got {self.margin:g})")
        if self.method is not None and self.method != FORWARD:
            raise ConfigError(
                f"a build's batch method must be {FORWARD!r} or None (got {self.method!r}); "
                "fusion methods are the grid recipe's"
            )
        if self.method == FORWARD:
            self._check_forward()
        if self.fleet is not None and self.checkpoints is not None and self.checkpoints.active:
            raise ConfigError(
                "--checkpoint-every/--checkpoint-seconds/--resume apply to one-process builds; "
                "a fleet build (--workers/--scheduler) recomputes lost shards itself"
            )

    def _check_forward(self) -> None:
        """Refuse what a forward map cannot do: it is a batch map of one whole log."""
        why = None
        if self.grid.half_life is not None:
            why = "--half-life: a forward map is a batch map of a whole log; it does not forget"
        elif self.fleet is not None:
            why = (
                "--workers/--scheduler: a forward map is built on one process (every reading "
                "explains every other: it cannot be split into shards)"
            )
        elif self.checkpoints is not None and self.checkpoints.active:
            why = "--checkpoint-every/--checkpoint-seconds/--resume: it has no partial state"
        if why is not None:
            raise ConfigError(f"{why} (does not apply to --method forward)")

    @property
    def name(self) -> str:
        """The build's method: the batch method, else the grid's fusion method."""
        return self.method if self.method is not None else self.grid.method

    @property
    def has_log(self) -> bool:
        """Whether some input is a robot log (then the outputs include map_server files)."""
        return any(is_log(path, self.log) for path in self.inputs)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Inputs:
    """The readings of every input, in order, with their sensor models and the logs read."""

    readings: Readings
    models: Sequence[SonarModel] | None
    logs: tuple[RobotLog, ...]

    def batch(self) -> ReadingBatch:
        """The readings as the grid steps take them."""
        rd = self.readings
        return ReadingBatch(x=rd.x, y=rd.y, theta=rd.theta, r=rd.r, t=rd.t, models=self.models)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class BuildResult:
    """A finished build: the fixed grid, the inputs and what the build did."""

    config: BuildConfig
    grid: ResponseGrid | ForwardMap
    inputs: Inputs
    seconds: float
    fleet: FleetReport | None = None


def with_suffix(prefix: str | Path, suffix: str) -> Path:
    """``prefix`` with ``suffix`` appended to its name (``maps/lab`` -> ``maps/lab.npz``)."""
    path = Path(prefix)
    return path.with_name(path.name + suffix)


def is_log(path: Path, log: LogOptions) -> bool:
    """Whether ``path`` is read as a robot log (a spec, a bag, or columns with a rig/poses)."""
    return log_kind(path) != "columns" or log.rig is not None or log.poses is not None


def as_fixed(
    grid: ResponseGrid | TiledGrid | ForwardMap, margin: float
) -> ResponseGrid | ForwardMap:
    """A tiled grid as a fixed one over its explored extent plus ``margin`` metres of border."""
    if isinstance(grid, (ResponseGrid, ForwardMap)):
        return grid
    return grid.to_grid(grid.padded_extent(margin))
