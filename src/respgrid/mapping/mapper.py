"""The response grid: a grid, a sonar model and a fusion method, updated reading by reading.

A reading is the sensor's position ``(x, y)``, its beam axis ``theta`` and a range ``r``,
all in the map frame (section 4). For every cell of the cone only the response of the
direction bin of ``theta`` is updated; occupancy is derived from the responses when asked
for (eq. 7, 13 or 21) and cached until the next update.

Cone classes, with ``s`` the distance from the sensor to a cell's centre and ``tol`` the
arc half-width (half a cell by default):

- ``s < min_range``: not seen, no update;
- ``s < r - tol``: in front (evidence of no response);
- ``|s - r| <= tol``: on the arc (``s = r`` in the paper's notation, evidence of a response);
- ``s > r + tol``: beyond, no update.

A no-echo reading (``r = inf`` or ``r >= max_range``) is in front over the whole cone up to
``max_range`` and has no arc, unless the sonar model's ``no_echo`` is ``"ignore"``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple, Self

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.core.arrays import reading_array
from respgrid.core.cone import BLOCK_ROWS
from respgrid.core.grid import GridSpec, direction_bin
from respgrid.core.params import D_ARC, D_FRONT, FORGETTING_COLUMNS, FRONT_INCLUSIVE
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, ReadingError
from respgrid.fusion import (
    FusionRule,
    Layers,
    Method,
    dispatch,
    forgetting,
    kernels,
    rule_for,
)
from respgrid.mapping import batching
from respgrid.mapping.batching import BATCH_READINGS, BatchReadings, Packing, scratch_buffer
from respgrid.store.persistence import (
    GridParts,
    check_layers,
    invalid_metadata,
    read_grid_state,
    write_grid_state,
)

__all__ = ["ResponseGrid", "UpdateSummary", "readings_bounds"]

# Smaller batches run on the calling thread: two threads would save them under a millisecond,
# and the parallel entry of a variant costs about 1.1 s to compile on first use, which the
# paper's run (1,440 readings) and the demo's builds then never pay (docs/performance.md,
# "Cold start").
_PARALLEL_MIN_READINGS = 2048
# Update kernel stripes, forgetting's too (it walks the same row blocks): a cone spans
# ~25-125 rows of 4 cm; 16-row stripes walk fewer stripe loops than 4 and still split a
# robot's clustered readings evenly (benchmarks/run.py: W2 and W1 both faster than with 4;
# 64 starves one thread on W1). One stripe is one block of cone.row_block, so a worker
# computes no rows it does not own.
_UPDATE_STRIPE_ROWS = BLOCK_ROWS
_MAX_DIRECTIONS = 1024


class UpdateSummary(NamedTuple):
    """What :meth:`ResponseGrid.update_many` did with a batch of readings."""

    used: int  # readings applied to the grid
    # invalid readings (NaN, negative or below min_range; non-finite pose), ignored no-echo ones
    skipped: int
    clipped: int  # applied readings whose cone reaches beyond the grid (partly or wholly off it)


def _available_memory() -> int | None:
    try:
        with open("/proc/meminfo", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    return None


class ResponseGrid:
    """A response grid (section 2.2) with one of the paper's three fusion methods.

    Parameters
    ----------
    spec : GridSpec
        Cells and their place in the map frame.
    sonar : SonarModel, optional
        The default sensor model (a reading may bring its own). Default ``SonarModel()``.
    method : str
        ``"bayes"``, ``"dempster-shafer"`` or ``"winner-take-all"``.
    directions : int
        Number ``n`` of direction bins per cell, >= 1.
    coverage : bool
        Keep a bit per cell and bin recording that some reading measured it (front or arc);
        needed by :meth:`coverage`. ``ceil(n / 8)`` bytes per cell. Default on.
    hits : bool
        Count the readings that touched each cell (uint32, 4 bytes per cell). Default off.
    half_life : float or None
        Forgetting (``docs/beyond-the-paper.md``): each direction bin's evidence decays toward
        the prior with this half-life in seconds of log time, lazily
        (:mod:`respgrid.fusion.forgetting`); readings then need times. Keeps a float64
        reference time per bin and its float64 time scale, computed from the time (``16 n``
        bytes per cell). Default ``None``: no forgetting,
        the paper's maps.

    Examples
    --------
    >>> spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.04)
    >>> grid = ResponseGrid(spec, SonarModel(), method="bayes", directions=8)
    >>> grid.update(0.5, 2.0, 0.0, 2.0)
    >>> row, col = spec.to_cell(2.5, 2.0)
    >>> bool(grid.occupancy()[row, col] > 0.5)
    True
    """

    def __init__(
        self,
        spec: GridSpec,
        sonar: SonarModel | None = None,
        method: str | Method = "bayes",
        directions: int = 8,
        *,
        coverage: bool = True,
        hits: bool = False,
        half_life: float | None = None,
    ) -> None:
        if half_life is not None and not (
            isinstance(half_life, int | float) and math.isfinite(half_life) and half_life > 0
        ):
            raise ConfigError(
                f"half_life must be a finite time > 0 s, or None for no forgetting "
                f"(got {half_life!r})"
            )
        if not isinstance(spec, GridSpec):
            raise ConfigError(f"spec must be a GridSpec (got {type(spec).__name__})")
        sonar = SonarModel() if sonar is None else sonar
        if not isinstance(sonar, SonarModel):
            raise ConfigError(f"sonar must be a SonarModel (got {type(sonar).__name__})")
        if isinstance(directions, bool) or not isinstance(directions, int | np.integer):
            raise ConfigError(f"directions must be an integer >= 1 (got {directions!r})")
        if not 1 <= directions <= _MAX_DIRECTIONS:
            raise ConfigError(f"directions must be in 1..{_MAX_DIRECTIONS} (got {directions})")
        if str(getattr(method, "value", method)) == "forward":
            raise ConfigError(
                "'forward' is not a fusion method of a response grid: the forward map is a "
                "batch map of a whole log; build it with respgrid.forward_map(spec, sonar, x, y, "
                "theta, r)"
            )
        self._rule: FusionRule = rule_for(method)
        self._spec = spec
        self._sonar = sonar
        self._n = int(directions)
        rows, cols = spec.shape
        needed = self._bytes_needed(spec, self._rule, self._n, coverage, hits)
        needed += spec.size * 16 * self._n if half_life is not None else 0
        available = _available_memory()
        if available is not None and needed > available:
            raise ConfigError(
                f"a {rows} x {cols} grid ({spec.resolution} m cells) with "
                f"{self._rule.method.value}, "
                f"n = {self._n} needs {needed / 1e9:.2f} GB, more than the "
                f"{available / 1e9:.2f} GB of memory available; use coarser cells or smaller bounds"
            )
        self._a = np.full((self._n, rows, cols), self._prior32(), dtype=np.float32)
        self._b = (
            np.zeros((self._n, rows, cols), dtype=np.float32)
            if len(self._rule.stored) == 2
            else np.zeros((1, 1, 1), dtype=np.float32)
        )
        self._occupancy = np.empty((rows, cols), dtype=np.float32)
        self._dirty = True
        self._has_coverage = bool(coverage)
        # Dempster-Shafer and winner-take-all tell the measured bins from their values
        # (FusionRule.measured): the kernels then write no coverage bits, which would cost
        # them a quarter of their speed, and the bits are made when read. Bayes, forgetting
        # and a batch whose update would leave no mark keep the bits (_keep_bits).
        self._bits_from_values = (
            self._has_coverage and half_life is None and self._rule.measured_from_values
        )
        self._coverage = np.zeros(
            ((self._n + 7) // 8, rows, cols)
            if coverage and not self._bits_from_values
            else (1, 1, 1),
            np.uint8,
        )
        self._hits = np.zeros((rows, cols) if hits else (1, 1), dtype=np.uint32)
        self._has_hits = bool(hits)
        self._half_life = None if half_life is None else float(half_life)
        self._t_last = np.full(
            (self._n, rows, cols) if half_life is not None else (1, 1, 1), -np.inf
        )
        # Each bin's time scale (forgetting.time_scales of t_last; 0 where never touched),
        # kept in step with t_last by the kernel and never saved.
        self._t_scale = np.full(self._t_last.shape, 0.0)
        # With forgetting: the layers decayed to ``time``, computed when read, kept until the
        # next update or clock change.
        self._decayed: tuple[float, NDArray[np.float32], NDArray[np.float32]] | None = None
        self._grid_params = np.array([spec.origin[0], spec.origin[1], spec.resolution])
        self._packing = Packing.for_grid(
            spec, self._rule, self._n, sonar, forgetting=half_life is not None
        )
        self._default_resolved = batching.resolve(self._packing, sonar)
        # A single update's parameter row (with the time column under forgetting).
        self._one = np.zeros((1, self._packing.width), dtype=np.float64)
        self.used = 0
        self.skipped = 0
        self.clipped = 0
        self.time: float | None = None

    # -- description ---------------------------------------------------------------------

    @staticmethod
    def _bytes_needed(spec: GridSpec, rule: FusionRule, n: int, coverage: bool, hits: bool) -> int:
        per_cell = (
            4 * rule.values_per_cell(n) + (((n + 7) // 8) if coverage else 0) + (4 if hits else 0)
        )
        return spec.size * per_cell

    @property
    def spec(self) -> GridSpec:
        """The grid's cells and their place in the map frame."""
        return self._spec

    @property
    def sonar(self) -> SonarModel:
        """The default sensor model."""
        return self._sonar

    @property
    def method(self) -> Method:
        """The fusion method."""
        return self._rule.method

    @property
    def directions(self) -> int:
        """Number of direction bins ``n``."""
        return self._n

    @property
    def has_coverage(self) -> bool:
        """Whether the coverage layer is kept."""
        return self._has_coverage

    @property
    def has_hits(self) -> bool:
        """Whether per-cell reading counts are kept."""
        return self._has_hits

    @property
    def half_life(self) -> float | None:
        """Forgetting half-life in seconds, or ``None`` (no forgetting, the paper's maps)."""
        return self._half_life

    @property
    def rule(self) -> FusionRule:
        """The fusion method's rule object (:mod:`respgrid.fusion.rule`)."""
        return self._rule

    @property
    def state_bytes_per_cell(self) -> int:
        """Bytes per cell of the fusion state as allocated: the stored layers and the cached
        occupancy over the cells (section 5: ``4 (n + 1)`` for Bayes, ``4 (2n + 1)`` otherwise).
        """
        stored = (self._a, self._b)[: len(self._rule.stored)]
        return (sum(a.nbytes for a in stored) + self._occupancy.nbytes) // self._spec.size

    @property
    def extra_bytes_per_cell(self) -> int:
        """Bytes per cell of the optional layers (coverage bits, hit counts, forgetting times
        and their scales)."""
        return (
            (self._coverage.nbytes // self._spec.size if self._has_coverage else 0)
            + (4 if self._has_hits else 0)
            + (16 * self._n if self._half_life is not None else 0)
        )

    def __repr__(self) -> str:
        rows, cols = self._spec.shape
        return (
            f"ResponseGrid({rows} x {cols} cells of {self._spec.resolution} m, "
            f"method={self._rule.method.value!r}, directions={self._n}, used={self.used})"
        )

    def direction_bin(self, theta: float) -> int:
        """The direction bin of a beam direction; see :func:`~respgrid.core.grid.direction_bin`."""
        return direction_bin(float(theta), self._n)

    # -- state in and out (free functions of respgrid.store.persistence) -----------------

    def parts(self) -> GridParts:
        """The grid's full state as a value: settings, counts and the stored layers (views).

        The layers are the grid's own arrays, not decayed; :meth:`state_arrays` copies them.
        """
        layers: dict[str, NDArray[Any]] = {self._rule.stored[0]: self._a}
        if len(self._rule.stored) == 2:
            layers[self._rule.stored[1]] = self._b
        if self._has_coverage:
            layers["coverage_bits"] = self._packed_coverage()
        if self._has_hits:
            layers["hits"] = self._hits
        if self._half_life is not None:
            layers["t_last"] = self._t_last  # the lazy state as it is: values and their times
        return GridParts(
            spec=self._spec,
            sonar=self._sonar,
            method=self._rule.method,
            directions=self._n,
            layers=layers,
            used=self.used,
            skipped=self.skipped,
            clipped=self.clipped,
            time=self.time,
            half_life=self._half_life,
        )

    @classmethod
    def from_parts(cls, parts: GridParts) -> Self:
        """A grid holding ``parts`` (its layers copied): the inverse of :meth:`parts`.

        Raises
        ------
        ConfigError
            The layers do not fit the settings (see :meth:`from_layers`), or the settings
            are invalid.
        """
        n = check_layers(parts.method, parts.spec, parts.layers, parts.half_life)
        if n != parts.directions:
            raise ConfigError(f"the layers hold {n} direction bins, not {parts.directions}")
        grid = cls(
            parts.spec,
            parts.sonar,
            parts.method,
            n,
            coverage="coverage_bits" in parts.layers,
            hits="hits" in parts.layers,
            half_life=parts.half_life,
        )
        grid._a[...] = parts.layers[grid._rule.stored[0]]
        if len(grid._rule.stored) == 2:
            grid._b[...] = parts.layers[grid._rule.stored[1]]
        if grid._has_coverage:
            bits = parts.layers["coverage_bits"]
            if not grid._bits_from_values:
                grid._coverage[...] = bits
            elif not np.array_equal(bits, grid._packed_coverage()):
                grid._keep_bits(np.array(bits, dtype=np.uint8))
        if grid._has_hits:
            grid._hits[...] = parts.layers["hits"]
        if grid._half_life is not None:
            grid._t_last[...] = parts.layers["t_last"]
            grid._t_scale[...] = forgetting.time_scales(grid._t_last, grid._half_life)
        grid.used, grid.skipped, grid.clipped = parts.used, parts.skipped, parts.clipped
        grid.time = None if parts.time is None else float(parts.time)
        return grid

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write the full state and its metadata to a versioned, checksummed ``.npz``."""
        return write_grid_state(path, self.parts(), self.occupancy(), overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> Self:
        """Read a state written by :meth:`save` (respgrid 0.1 on).

        Raises
        ------
        StateFormatError
            Not a state file, corrupt, of another version, or inconsistent.
        """
        with invalid_metadata(path):
            return cls.from_parts(read_grid_state(path))

    @classmethod
    def from_layers(
        cls,
        spec: GridSpec,
        sonar: SonarModel,
        method: str | Method,
        layers: Mapping[str, NDArray[Any]],
        *,
        time: float | None = None,
        half_life: float | None = None,
    ) -> Self:
        """A grid holding given state arrays (copied), such as a merge of maps.

        Parameters
        ----------
        spec, sonar, method
            As for the constructor.
        layers : dict of arrays
            The method's stored layers by name (``log_odds``; ``w_response`` and
            ``w_no_response``; ``ev_response`` and ``ev_no_response``), each float32-castable
            ``(n, rows, cols)``; ``n`` is taken from them. Optional: ``coverage_bits`` (uint8
            ``(ceil(n / 8), rows, cols)``, bit ``b & 7`` of byte ``b >> 3`` for bin ``b``) and
            ``hits`` (uint32 ``(rows, cols)``); the grid keeps the layers it is given. With
            ``half_life``: ``t_last``, the float64 reference time of each bin.
        time : float or None
            The grid's log time (:attr:`time`).
        half_life : float or None
            Forgetting half-life in seconds.

        Raises
        ------
        ConfigError
            A layer is missing, unknown or has the wrong shape.

        Examples
        --------
        >>> spec = GridSpec(resolution=0.1, shape=(2, 3))
        >>> w = np.zeros((4, 2, 3), dtype=np.float32)
        >>> w[1, 0, 2] = 3.0
        >>> grid = ResponseGrid.from_layers(
        ...     spec, SonarModel(), "dempster-shafer", {"w_response": w, "w_no_response": 0 * w}
        ... )
        >>> grid.directions, round(float(grid.occupancy()[0, 2]), 4)
        (4, 0.9502)
        """
        n = check_layers(method, spec, layers, half_life)
        return cls.from_parts(
            GridParts(
                spec=spec,
                sonar=sonar,
                method=rule_for(method).method,
                directions=n,
                layers=layers,
                time=time,
                half_life=half_life,
            )
        )

    def state_arrays(self) -> dict[str, NDArray[Any]]:
        """The stored state as :meth:`from_layers` takes it: copies, not decayed.

        The method's stored layers (float32 ``(n, rows, cols)``), then ``coverage_bits`` and
        ``hits`` when kept and, with forgetting, ``t_last`` (each bin's reference time: its
        value is as of that time, see :mod:`respgrid.fusion.forgetting`).
        """
        return {name: layer.copy() for name, layer in self.parts().layers.items()}

    # -- updates -------------------------------------------------------------------------

    def update(
        self,
        x: float,
        y: float,
        theta: float,
        r: float,
        t: float | None = None,
        sonar: SonarModel | None = None,
    ) -> None:
        """Apply one reading: sensor at ``(x, y)`` looking along ``theta``, range ``r``.

        All in the map frame (metres, radians). ``r = inf`` (or ``r >= max_range``) means no
        echo. ``t`` is the log time in seconds; ``sonar`` this reading's own model.

        Raises
        ------
        ReadingError
            Non-finite pose or time, or a range that is NaN, negative or below min_range.
        """
        # The default model skips resolve's dict lookup: hashing a SonarModel costs more
        # than the rest of a short update.
        p = self._default_resolved if sonar is None else batching.resolve(self._packing, sonar)
        d_arc = batching.arc_delta_one(self._packing, p, r)
        # Floats, so that one compiled signature serves every caller.
        reading = (float(x), float(y), float(theta), float(r), math.nan if t is None else float(t))
        packed, clipped = dispatch.pack_one(
            *reading, d_arc, p.model, self._n, self._packing.bounds, self._one
        )
        if packed == kernels.BAD_POSE:
            raise ReadingError(f"reading pose must be finite (got x={x}, y={y}, theta={theta})")
        if packed == kernels.BAD_RANGE:
            raise ReadingError(
                f"invalid range {r} m: must be >= min_range ({p.rmin} m), or inf for no echo"
            )
        if t is not None:
            if not math.isfinite(t):
                raise ReadingError(f"reading time must be finite (got t={t})")
            self.time = t if self.time is None else max(self.time, t)
        elif self._half_life is not None:
            raise ReadingError("a grid with forgetting (half_life) needs each reading's time t")
        if packed == kernels.IGNORED:
            self.skipped += 1
            return
        if self._half_life is not None:
            self._forget(self._one)
        else:
            self._check_marks(self._one)
            dispatch.apply_serial(
                self._rule.code, self._one, self._grid_params, *self._kernel_layers()
            )
        self._dirty = True
        self._decayed = None
        self.used += 1
        self.clipped += int(clipped)

    def update_many(
        self,
        x: ArrayLike,
        y: ArrayLike,
        theta: ArrayLike,
        r: ArrayLike,
        t: ArrayLike | None = None,
        sonar: SonarModel | Sequence[SonarModel] | None = None,
    ) -> UpdateSummary:
        """Apply a batch of readings, in order; equal-length arrays.

        Invalid readings (range NaN, negative or below min_range; non-finite pose) are
        skipped and counted, as are no-echo readings under ``no_echo="ignore"``.
        ``sonar`` is one model for all readings or one per reading. A grid with forgetting
        needs ``t``, and skips readings whose time is not finite.

        Returns
        -------
        UpdateSummary
            ``(used, skipped, clipped)`` for this batch.
        """
        xs = reading_array(x, "x")
        ys = reading_array(y, "y", xs.shape[0])
        ths = reading_array(theta, "theta", xs.shape[0])
        rs = reading_array(r, "r", xs.shape[0])
        count = xs.shape[0]
        for name, arr in (("y", ys), ("theta", ths), ("r", rs)):
            if arr.shape != (count,):
                raise ConfigError(f"update_many: {name} has shape {arr.shape}, x has ({count},)")
        ts = None
        if t is not None:
            ts = reading_array(t, "t", xs.shape[0])
            if ts.shape != (count,):
                raise ConfigError(f"update_many: t has shape {ts.shape}, x has ({count},)")
            self.time = latest_time(self.time, ts)
        elif self._half_life is not None:
            raise ConfigError("update_many: a grid with forgetting (half_life) needs times t")
        if sonar is not None and not isinstance(sonar, SonarModel):
            sonar = list(sonar)
            if len(sonar) != count:
                raise ConfigError(
                    f"update_many: got {len(sonar)} sonar models for {count} readings"
                )
        # In pieces of BATCH_READINGS, in order (the same result as one piece): the
        # parameters of a piece fit in a reused per-thread buffer that stays in cache, so
        # a batch allocates nothing in proportion to its size.
        used = clipped = 0
        scratch = scratch_buffer(len(FORGETTING_COLUMNS))
        for start in range(0, count, BATCH_READINGS):
            part = slice(start, start + BATCH_READINGS)
            piece = BatchReadings(
                xs[part], ys[part], ths[part], rs[part], None if ts is None else ts[part]
            )
            models = sonar[part] if isinstance(sonar, list) else sonar
            params, clip = batching.pack_batch(self._packing, piece, models, scratch)
            if params.shape[0]:
                self._apply(params)
            used += int(params.shape[0])
            clipped += clip
        summary = UpdateSummary(used=used, skipped=count - used, clipped=clipped)
        self.used += summary.used
        self.skipped += summary.skipped
        self.clipped += summary.clipped
        return summary

    @property
    def packing(self) -> Packing:
        """How this grid packs readings into parameter rows (:mod:`respgrid.mapping.batching`)."""
        return self._packing

    def apply_rows(
        self, params: NDArray[np.float64], times: NDArray[np.float64] | None = None
    ) -> None:
        """Apply parameter rows packed by :func:`respgrid.mapping.batching.pack_batch` with a
        packing of the same rule, directions and sensor models (another grid's, as a tiled
        grid's tiles share one), in order: the state and counts :meth:`update_many` of those
        readings would give, ``times`` their times (or None). Not for grids that forget."""
        if self._half_life is not None:
            raise ConfigError("apply_rows: a grid with forgetting needs update_many (times)")
        rows = np.ascontiguousarray(params)
        if rows.shape[0]:
            self._apply(rows)
            self.clipped += dispatch.count_beyond(rows, self._packing.bounds)
        if times is not None:
            self.time = latest_time(self.time, times)
        self.used += int(rows.shape[0])

    def _kernel_layers(self) -> tuple[kernels.State, kernels.Layers]:
        """The fusion layers and the optional ones, as the kernels take them."""
        write_bits = self._has_coverage and not self._bits_from_values
        return (
            kernels.State(self._a, self._b),
            kernels.Layers(self._coverage, self._hits, write_bits, self._has_hits),
        )

    def _raw_layers(self) -> Layers:
        """The stored layers by name, as the kernels left them."""
        return dict(
            zip(self._rule.stored, (self._a, self._b)[: len(self._rule.stored)], strict=True)
        )

    def _packed_coverage(self) -> NDArray[np.uint8]:
        """The coverage bits, uint8 ``(ceil(n / 8), rows, cols)``, bin ``b`` in bit
        ``b % 8`` of byte ``b // 8`` (a new array when made from the values)."""
        if not self._bits_from_values:
            return self._coverage
        measured = self._rule.measured(self._raw_layers())
        return np.packbits(measured, axis=0, bitorder="little")

    def _keep_bits(self, bits: NDArray[np.uint8] | None = None) -> None:
        """From now on keep the coverage bits in the kernels (``bits``, or those the values
        tell so far)."""
        self._coverage = self._packed_coverage() if bits is None else bits
        self._bits_from_values = False

    def _check_marks(self, params: NDArray[np.float64]) -> None:
        """Keep the coverage bits before applying ``params`` if one of its updates would
        leave no mark the values show (a Dempster-Shafer weight that rounds to 0)."""
        if not self._bits_from_values or self._rule.marks(0.0, 0.0):  # any delta marks
            return
        echo = params[:, FRONT_INCLUSIVE] < 0.5  # no-echo readings have no arc
        arc = float(params[echo, D_ARC].min()) if echo.any() else math.inf
        if not self._rule.marks(float(params[:, D_FRONT].min()), arc):
            self._keep_bits()

    def _forget(self, params: NDArray[np.float64]) -> None:
        assert self._half_life is not None
        state = forgetting.ForgettingState(self._a, self._b, self._t_last, self._t_scale)
        layers = self._kernel_layers()[1]
        decay = forgetting.Decay(self._prior32(), self._half_life)
        workers = numba.get_num_threads()
        if (
            workers > 1
            and params.shape[0] >= _PARALLEL_MIN_READINGS
            and self._spec.rows > _UPDATE_STRIPE_ROWS
        ):
            threads = kernels.Threads(workers, _UPDATE_STRIPE_ROWS)
            forgetting.apply_forgetting_parallel(
                self._rule.code, params, self._grid_params, state, layers, decay, threads
            )
        else:
            forgetting.apply_forgetting(
                self._rule.code, params, self._grid_params, state, layers, decay
            )

    def _prior32(self) -> float:
        """The value ``state_a`` is initialised with (float32), that forgetting decays toward."""
        return self._rule.initial(self._n)[0]

    def _current(self) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
        """The stored layers as of :attr:`time`: decayed copies with forgetting, else themselves."""
        if self._half_life is None or self.time is None:
            return self._a, self._b
        if self._decayed is None or self._decayed[0] != self.time:
            two = len(self._rule.stored) == 2
            a, b = forgetting.decayed(
                self._a,
                self._b if two else None,
                self._t_last,
                self.time,
                (self._prior32(), self._half_life),
            )
            self._decayed = (self.time, a, self._b if b is None else b)
            self._dirty = True
        return self._decayed[1], self._decayed[2]

    def advance_time(self, t: float) -> None:
        """Move the grid's clock to log time ``t`` (seconds) without a reading.

        With forgetting, the evidence read next (:meth:`occupancy`, :meth:`layers`, ...) has
        decayed to ``t``: a robot that has stopped sensing still forgets. A ``t`` earlier
        than :attr:`time` changes nothing.

        Raises
        ------
        ConfigError
            ``t`` is not finite.
        """
        if not math.isfinite(t):
            raise ConfigError(f"advance_time: t must be finite (got {t})")
        self.time = t if self.time is None else max(self.time, t)

    def _apply(self, params: NDArray[np.float64]) -> None:
        if self._half_life is not None:
            self._forget(params)
            self._dirty = True
            self._decayed = None
            return
        self._check_marks(params)
        workers = numba.get_num_threads()
        if (
            workers > 1
            and params.shape[0] >= _PARALLEL_MIN_READINGS
            and self._spec.rows > _UPDATE_STRIPE_ROWS
        ):
            threads = kernels.Threads(workers, _UPDATE_STRIPE_ROWS)
            dispatch.apply_parallel(
                self._rule.code, params, self._grid_params, *self._kernel_layers(), threads
            )
        else:
            dispatch.apply_serial(
                self._rule.code, params, self._grid_params, *self._kernel_layers()
            )
        self._dirty = True

    # -- results -------------------------------------------------------------------------

    def _stored(self) -> Layers:
        """The stored layers by name, as of :attr:`time` (see ``_current``)."""
        return dict(zip(self._rule.stored, self._current(), strict=False))

    def occupancy(self) -> NDArray[np.float64]:
        """Cell occupancy, ``(rows, cols)`` float64: ``p(O)`` (eq. 7), ``Sup(O)`` (eq. 13) or
        ``Bel(O)`` in 1/m (eq. 21), by method. Cached in float32 between updates."""
        self._current()
        if self._dirty:
            self._occupancy[...] = self._rule.occupancy(self._stored())
            self._dirty = False
        return self._occupancy.astype(np.float64)

    def responses(self) -> NDArray[np.float64]:
        """Per-direction responses ``(directions, rows, cols)``: p(R), m(R) or Bel(R)."""
        return self._rule.responses(self._stored())

    def layers(self) -> dict[str, NDArray[Any]]:
        """Named per-direction arrays ``(directions, rows, cols)`` (read-only views or new arrays).

        Bayes: ``log_odds``; Dempster-Shafer: ``w_response``, ``w_no_response``,
        ``m_response``, ``m_no_response``; winner-take-all: ``ev_response``, ``ev_no_response``.
        With forgetting, the values have decayed to :attr:`time`.
        """
        stored = self._stored()
        out: dict[str, NDArray[Any]] = {}
        for name, arr in stored.items():
            view = arr.view()
            view.flags.writeable = False
            out[name] = view
        out.update(self._rule.derived_layers(stored))
        return out

    def coverage(self) -> NDArray[np.float64]:
        """Share of each cell's ``n`` direction bins measured by any reading, ``(rows, cols)``
        in [0, 1] (the paper's "well measured" value, section 6).

        With forgetting, a measured bin counts with the share of its evidence it keeps,
        ``2 ** (-age / half_life)``: a bin not measured for a long time is unknown again.
        """
        if not self._has_coverage:
            raise ConfigError("this grid was built with coverage=False; coverage() needs the layer")
        if self._half_life is not None:
            return self._forgotten_coverage()
        if self._bits_from_values:
            count = self._rule.measured(self._raw_layers()).sum(axis=0, dtype=np.int64)
            return np.asarray(count, dtype=np.float64) / self._n
        bits = np.unpackbits(self._coverage[..., None], axis=-1).sum(axis=(0, 3), dtype=np.int64)
        return np.asarray(bits, dtype=np.float64) / self._n

    def _forgotten_coverage(self) -> NDArray[np.float64]:
        assert self._half_life is not None
        if self.time is None:
            return np.zeros(self._spec.shape)
        bits = self.coverage_bits()
        keep = np.zeros(self._spec.shape)
        for b in range(self._n):
            age = self.time - self._t_last[b]
            keep += np.where(bits[b], forgetting.decay_factor(age, self._half_life), 0.0)
        return np.asarray(keep / self._n, dtype=np.float64)

    def coverage_bits(self) -> NDArray[np.bool_]:
        """Which bins of each cell were measured, ``(directions, rows, cols)`` bool."""
        if not self._has_coverage:
            raise ConfigError(
                "this grid was built with coverage=False; coverage_bits() needs the layer"
            )
        if self._bits_from_values:
            return self._rule.measured(self._raw_layers())
        bins = np.arange(self._n)
        return np.asarray(
            (self._coverage[bins >> 3] >> (bins & 7)[:, None, None].astype(np.uint8)) & 1
        ).astype(bool)

    def hits(self) -> NDArray[np.uint32]:
        """Number of readings whose cone touched each cell (front or arc), ``(rows, cols)``."""
        if not self._has_hits:
            raise ConfigError("this grid was built with hits=False; hits() needs the layer")
        return self._hits.copy()


def latest_time(clock: float | None, times: NDArray[np.float64]) -> float | None:
    """A grid's clock after readings at ``times``: the latest finite one, if later.

    >>> latest_time(None, np.array([1.0, np.nan, 3.0])), latest_time(5.0, np.array([3.0]))
    (3.0, 5.0)
    """
    finite = times[np.isfinite(times)]
    if not finite.size:
        return clock
    latest = float(finite.max())
    return latest if clock is None else max(clock, latest)


def readings_bounds(
    x: ArrayLike,
    y: ArrayLike,
    theta: ArrayLike,
    r: ArrayLike,
    *,
    max_range: float,
    margin: float = 0.5,
) -> tuple[float, float, float, float]:
    """``(xmin, ymin, xmax, ymax)`` holding every sensor position and echo point, plus ``margin``.

    Echo points are ``(x + r cos theta, y + r sin theta)`` for the finite ranges below
    ``max_range``; no-echo and invalid readings contribute only their sensor position. The
    extent of a batch method's map (the forward map) when no bounds are given.

    Raises
    ------
    ConfigError
        No reading has a finite pose.

    Examples
    --------
    >>> readings_bounds([0.0], [0.0], [0.0], [2.0], max_range=10.0, margin=0.5)
    (-0.5, -0.5, 2.5, 0.5)
    """
    xs = np.atleast_1d(np.asarray(x, dtype=np.float64))
    ys = np.atleast_1d(np.asarray(y, dtype=np.float64))
    th = np.atleast_1d(np.asarray(theta, dtype=np.float64))
    rs = np.atleast_1d(np.asarray(r, dtype=np.float64))
    pose_ok = np.isfinite(xs) & np.isfinite(ys) & np.isfinite(th)
    if not pose_ok.any():
        raise ConfigError("cannot derive bounds: no reading has a finite pose")
    echo = pose_ok & np.isfinite(rs) & (rs >= 0) & (rs < max_range)
    px = np.concatenate([xs[pose_ok], xs[echo] + rs[echo] * np.cos(th[echo])])
    py = np.concatenate([ys[pose_ok], ys[echo] + rs[echo] * np.sin(th[echo])])
    return (
        float(px.min() - margin),
        float(py.min() - margin),
        float(px.max() + margin),
        float(py.max() + margin),
    )
