"""Checkpoints: a long build writes its state as it goes and resumes after a crash.

A build walks its readings in order, in chunks. With a :class:`CheckpointPolicy` it writes
the grid's full state (fixed or tiled) and the number of readings consumed every
``every_readings`` readings and/or every ``every_seconds`` seconds, to one state file
(:mod:`respgrid.store.state`: versioned, checksummed), atomically (a temporary file beside it,
then a rename), so a build killed at any instant, even while writing, leaves either the
previous checkpoint or the new one, never half of one.

Resuming loads the checkpoint and continues at the first reading not yet applied. Every
cell sees the same updates in the same order as in an uninterrupted build, and the state
is stored exactly (float32 layers, integer counts), so the resumed map is bit-identical.

A checkpoint records a *fingerprint* of the build's input and options (SHA-256 over the
reading arrays and a JSON description of the options); resuming with other input or options
is refused rather than silently mixing two builds.

Examples
--------
>>> import tempfile, pathlib
>>> from respgrid.mapping.tiles import TiledGrid
>>> path = pathlib.Path(tempfile.mkdtemp()) / "run.checkpoint.npz"
>>> batch = ReadingBatch.of([0.0] * 4, [0.0] * 4, [0.0, 1.0, 2.0, 3.0], [1.0] * 4)
>>> grid = TiledGrid(0.05, tile_cells=32)
>>> policy = CheckpointPolicy(path=path, every_readings=2)
>>> build_in_chunks(grid, batch, BuildPlan(fingerprint="f", policy=policy))
4
>>> load_checkpoint(path, fingerprint="f").done
4
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid._version import __version__
from respgrid.core.grid import GridSpec
from respgrid.core.outputs import outside_set
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, StateFormatError
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import STATE_KIND, TiledGrid, layers_from_state
from respgrid.store.state import read_state, write_state
from respgrid.store.tiled import tiled_state

__all__ = [
    "BuildPlan",
    "Checkpoint",
    "CheckpointPolicy",
    "ReadingBatch",
    "build_in_chunks",
    "grid_from_state",
    "grid_to_state",
    "input_fingerprint",
    "load_checkpoint",
    "save_checkpoint",
]

CHECKPOINT_KIND = "checkpoint"
DEFAULT_CHUNK = 50_000
AnyGrid = ResponseGrid | TiledGrid


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class ReadingBatch:
    """Readings in the map frame, equal-length float64 arrays ``(k,)``, and their models.

    ``t`` is the log time in seconds or None; ``models`` is one sonar model per reading or
    None (the grid's default). Build with :meth:`of`, which checks the lengths.
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    theta: NDArray[np.float64]
    r: NDArray[np.float64]
    t: NDArray[np.float64] | None = None
    models: Sequence[SonarModel] | None = None

    def __post_init__(self) -> None:
        count = self.x.shape[0]
        for name in ("y", "theta", "r", "t"):
            arr = getattr(self, name)
            if arr is not None and arr.shape != (count,):
                raise ConfigError(f"ReadingBatch: {name} has shape {arr.shape}, x has ({count},)")
        if self.models is not None and len(self.models) != count:
            raise ConfigError(f"ReadingBatch: {len(self.models)} sonar models for {count} readings")

    @classmethod
    def of(
        cls,
        x: ArrayLike,
        y: ArrayLike,
        theta: ArrayLike,
        r: ArrayLike,
        t: ArrayLike | None = None,
        models: Sequence[SonarModel] | None = None,
    ) -> ReadingBatch:
        """A batch from array-likes (converted to 1-D float64)."""

        def arr(v: ArrayLike) -> NDArray[np.float64]:
            return np.atleast_1d(np.asarray(v, dtype=np.float64))

        return cls(
            x=arr(x),
            y=arr(y),
            theta=arr(theta),
            r=arr(r),
            t=None if t is None else arr(t),
            models=models,
        )

    def __len__(self) -> int:
        return int(self.x.shape[0])

    def part(self, begin: int, end: int) -> ReadingBatch:
        """Readings ``begin..end-1`` (views)."""
        s = slice(begin, end)
        return ReadingBatch(
            x=self.x[s],
            y=self.y[s],
            theta=self.theta[s],
            r=self.r[s],
            t=None if self.t is None else self.t[s],
            models=None if self.models is None else self.models[s],
        )

    def apply_to(self, grid: AnyGrid) -> None:
        """``grid.update_many`` with these readings."""
        grid.update_many(self.x, self.y, self.theta, self.r, t=self.t, sonar=self.models)


@dataclass(frozen=True, slots=True, kw_only=True)
class CheckpointPolicy:
    """Where and how often a build writes its checkpoint.

    Parameters
    ----------
    path : Path
        The checkpoint file (rewritten atomically each time).
    every_readings : int or None
        Write after at least this many readings since the last checkpoint, >= 1.
    every_seconds : float or None
        Write when at least this many seconds passed since the last checkpoint, > 0.
        At least one of the two must be given.
    """

    path: Path
    every_readings: int | None = None
    every_seconds: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "path", Path(self.path))
        n = self.every_readings
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or n < 1):
            raise ConfigError(f"checkpoint every_readings must be an integer >= 1 (got {n!r})")
        s = self.every_seconds
        if s is not None and not (math.isfinite(s) and s > 0.0):
            raise ConfigError(f"checkpoint every_seconds must be a finite time > 0 s (got {s})")
        if n is None and s is None:
            raise ConfigError("a checkpoint policy needs every_readings or every_seconds")


@dataclass(frozen=True, slots=True, kw_only=True)
class BuildPlan:
    """How :func:`build_in_chunks` walks the readings.

    Parameters
    ----------
    fingerprint : str
        Identity of the input and options (:func:`input_fingerprint`), stored in checkpoints.
    policy : CheckpointPolicy or None
        When to write checkpoints; None: never.
    start : int
        Index of the first reading to apply (the ``done`` of a checkpoint), >= 0.
    chunk : int
        Readings per ``update_many`` call, >= 1 (lowered to ``every_readings`` if needed).
    """

    fingerprint: str = ""
    policy: CheckpointPolicy | None = None
    start: int = 0
    chunk: int = DEFAULT_CHUNK

    def __post_init__(self) -> None:
        if self.start < 0:
            raise ConfigError(f"build start must be >= 0 (got {self.start})")
        if self.chunk < 1:
            raise ConfigError(f"build chunk must be >= 1 (got {self.chunk})")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Checkpoint:
    """A loaded checkpoint: the grid, readings consumed, and the input fingerprint."""

    grid: AnyGrid
    done: int
    fingerprint: str


def input_fingerprint(arrays: Sequence[NDArray[Any] | None], options: Mapping[str, Any]) -> str:
    """``sha256:<hex>`` over the reading arrays (dtype, shape, bytes) and ``options`` as JSON.

    Examples
    --------
    >>> a = input_fingerprint([np.zeros(3)], {"method": "bayes"})
    >>> a == input_fingerprint([np.zeros(3)], {"method": "bayes"})
    True
    >>> a == input_fingerprint([np.ones(3)], {"method": "bayes"})
    False
    """
    digest = hashlib.sha256()
    for arr in arrays:
        if arr is None:
            digest.update(b"none|")
            continue
        a = np.ascontiguousarray(arr)
        digest.update(f"{a.dtype.str}|{a.shape}|".encode())
        digest.update(a.tobytes())
    digest.update(json.dumps(options, sort_keys=True, default=str).encode("utf-8"))
    return "sha256:" + digest.hexdigest()


def _fixed_meta(grid: ResponseGrid) -> dict[str, Any]:
    return {
        "kind": "fixed",
        "method": grid.method.value,
        "directions": grid.directions,
        "grid": grid.spec.to_dict(),
        "sonar": grid.sonar.to_dict(),
        "counts": {"used": grid.used, "skipped": grid.skipped, "clipped": grid.clipped},
        "time": grid.time,
        "coverage": grid.has_coverage,
        "hits": grid.has_hits,
        "half_life": grid.half_life,
    }


def grid_to_state(grid: AnyGrid) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """A grid's ``(meta, arrays)`` in the state-file layout (fixed or tiled; no copies)."""
    if isinstance(grid, TiledGrid):
        return tiled_state(grid.parts())
    return _fixed_meta(grid), grid.state_arrays()


def grid_from_state(meta: dict[str, Any], arrays: dict[str, NDArray[Any]], source: str) -> AnyGrid:
    """Rebuild the grid of :func:`grid_to_state` (``source`` names it in error messages).

    Raises
    ------
    StateFormatError
        Unknown grid kind, incomplete metadata or arrays that do not match it.
    """
    try:
        if isinstance(meta, dict) and meta.get("kind") == STATE_KIND:
            return TiledGrid.from_state(meta, arrays, source)
        if isinstance(meta, dict) and meta.get("kind") == "fixed":
            return _fixed_from_state(meta, arrays, source)
        kind = meta.get("kind") if isinstance(meta, dict) else type(meta).__name__
        raise StateFormatError(
            f"{source}: unknown grid kind {kind!r} (expected 'fixed' or 'tiled')"
        )
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise StateFormatError(f"{source}: incomplete or invalid grid metadata: {exc}") from None
    except ConfigError as exc:
        raise StateFormatError(f"{source}: invalid grid metadata: {exc}") from None


def save_checkpoint(path: str | Path, grid: AnyGrid, *, done: int, fingerprint: str) -> Path:
    """Write ``grid`` and the progress ``done`` (readings consumed) atomically to ``path``.

    Replaces an earlier checkpoint at ``path``; a crash mid-write leaves the earlier one.
    """
    grid_meta, arrays = grid_to_state(grid)
    meta = {
        "kind": CHECKPOINT_KIND,
        "respgrid_version": __version__,
        "done": int(done),
        "fingerprint": fingerprint,
        "grid_meta": grid_meta,
    }
    with outside_set():  # a checkpoint is no output: written at once, kept on failure
        return write_state(path, meta, arrays, overwrite=True)


def _fixed_from_state(
    meta: dict[str, Any], arrays: dict[str, NDArray[Any]], source: str
) -> ResponseGrid:
    spec = GridSpec.from_dict(meta["grid"])
    sonar = SonarModel.from_dict(meta["sonar"])
    half_life = None if meta.get("half_life") is None else float(meta["half_life"])
    template = ResponseGrid(
        GridSpec(resolution=spec.resolution, shape=(1, 1), origin=spec.origin),
        sonar,
        method=meta["method"],
        directions=int(meta["directions"]),
        coverage=bool(meta["coverage"]),
        hits=bool(meta["hits"]),
        half_life=half_life,
    )
    layers = layers_from_state(template, spec.shape, arrays, (source, ""))
    extra = sorted(set(arrays) - set(layers))
    if extra:
        raise StateFormatError(f"{source}: unexpected arrays {extra[:3]} in a checkpoint")
    time = None if meta.get("time") is None else float(meta["time"])
    grid = ResponseGrid.from_layers(
        spec, sonar, template.method, layers, time=time, half_life=half_life
    )
    counts = meta["counts"]
    grid.used, grid.skipped, grid.clipped = (int(counts[k]) for k in ("used", "skipped", "clipped"))
    return grid


def load_checkpoint(path: str | Path, *, fingerprint: str | None = None) -> Checkpoint:
    """Read a checkpoint written by :func:`save_checkpoint`.

    Parameters
    ----------
    fingerprint : str or None
        When given, the checkpoint must have been written for this input and options.

    Raises
    ------
    StateFormatError
        Not a checkpoint (a foreign, corrupt, truncated or newer file, or a map state), or
        written for another input or options.
    """
    source = str(path)
    meta, arrays = read_state(path)
    if meta.get("kind") != CHECKPOINT_KIND:
        raise StateFormatError(
            f"{source}: not a checkpoint (kind {meta.get('kind')!r}, expected "
            f"{CHECKPOINT_KIND!r}); a map state cannot be resumed from"
        )
    try:
        done = int(meta["done"])
        stored = str(meta["fingerprint"])
        grid_meta = meta["grid_meta"]
        if done < 0:
            raise ValueError(f"done must be >= 0 (got {done})")
        if fingerprint is not None and stored != fingerprint:
            raise StateFormatError(
                f"{source}: checkpoint was written for other input or options "
                f"(fingerprint {stored[:19]}..., this build {fingerprint[:19]}...); "
                "rerun with the same input and options, or delete the checkpoint"
            )
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise StateFormatError(f"{source}: incomplete or invalid checkpoint: {exc}") from None
    except ConfigError as exc:
        raise StateFormatError(f"{source}: invalid checkpoint metadata: {exc}") from None
    grid = grid_from_state(grid_meta, arrays, source)
    return Checkpoint(grid=grid, done=done, fingerprint=stored)


def _remove_stale_temporaries(path: Path) -> None:
    """Delete the temporary files a build killed mid-write left beside its checkpoint."""
    # atomic_output names them ".<name>.<random>.tmp"; a SIGKILL gives no chance to clean up.
    for stale in path.parent.glob(f".{path.name}.*.tmp"):
        stale.unlink(missing_ok=True)


def build_in_chunks(
    grid: AnyGrid,
    batch: ReadingBatch,
    plan: BuildPlan | None = None,
    progress: Callable[[int], None] | None = None,
) -> int:
    """Apply ``batch[plan.start:]`` to ``grid`` in order, in chunks, writing checkpoints.

    A final checkpoint is written when the last reading is applied, so resuming a finished
    build is a no-op. ``progress(k)`` is called with the readings of each chunk.

    Returns
    -------
    int
        The number of readings consumed in total (``len(batch)``).

    Raises
    ------
    ConfigError
        ``plan.start`` is beyond the batch (a checkpoint of a longer input).
    """
    plan = BuildPlan() if plan is None else plan
    total = len(batch)
    if plan.start > total:
        raise ConfigError(
            f"cannot resume at reading {plan.start}: the input holds only {total} readings"
        )
    policy = plan.policy
    if policy is not None:
        _remove_stale_temporaries(policy.path)
    chunk = plan.chunk
    if policy is not None and policy.every_readings is not None:
        chunk = min(chunk, policy.every_readings)
    last_count, last_time = plan.start, time.monotonic()
    done = plan.start
    while done < total:
        end = min(done + chunk, total)
        batch.part(done, end).apply_to(grid)
        if progress is not None:
            progress(end - done)
        done = end
        if policy is None:
            continue
        by_count = policy.every_readings is not None and done - last_count >= policy.every_readings
        by_time = (
            policy.every_seconds is not None
            and time.monotonic() - last_time >= policy.every_seconds
        )
        if by_count or by_time or done == total:
            save_checkpoint(policy.path, grid, done=done, fingerprint=plan.fingerprint)
            last_count, last_time = done, time.monotonic()
    return done
