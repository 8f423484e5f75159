"""The tiled grid: tiles on one global lattice, made as cones reach them (see
:mod:`respgrid.mapping.tiles` for the lattice and why a tiled map equals a fixed one)."""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import MappingProxyType
from typing import Any, Self

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.core.arrays import reading_array
from respgrid.core.grid import GridSpec
from respgrid.core.memory import require_memory
from respgrid.core.sonar import NoEchoPolicy, SonarModel
from respgrid.errors import ConfigError, ReadingError
from respgrid.fusion import FusionRule, Method
from respgrid.mapping import batching
from respgrid.mapping.batching import BatchReadings
from respgrid.mapping.mapper import ResponseGrid, UpdateSummary, _available_memory, latest_time
from respgrid.store.persistence import invalid_metadata
from respgrid.store.tiled import (
    TiledParts,
    TileKey,
    read_tiled_state,
    tiled_parts_of,
    write_tiled_state,
)

__all__ = ["TileKey", "TiledGrid", "cone_cell_bounds"]

_MAX_TILE_CELLS = 4096
_DISPATCH_READINGS = 65536  # readings packed and sorted into tiles at a time
# Widen each cone's bounding box by this many cells: more than the float64 rounding of the
# box (1e-12 cells for maps within 1e5 m), so no cell of the cone is ever left out; a tile
# included by the widening only receives the kernel's (empty) clip of the cone.
_BBOX_SLACK = 1e-6


def cone_cell_bounds(
    params: tuple[NDArray[np.float64], ...], origin: tuple[float, float], resolution: float
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Lattice cells whose centres may lie in each cone: ``(row0, row1, col0, col1)`` inclusive.

    Parameters
    ----------
    params : tuple of arrays
        ``(x, y, theta, half, radius)``, each ``(k,)``: sensor position (m, map frame), beam
        axis (rad), half-angle (rad, < pi/2) and outer radius (m) of ``k`` cones.
    origin, resolution
        The lattice: origin ``(ox, oy)`` in metres and cell size in metres.

    Returns
    -------
    tuple of int64 arrays
        Each ``(k,)``; a cone's centre-holding cells lie in rows ``row0..row1`` and columns
        ``col0..col1`` (the box of its circular sector, widened by 1e-6 cells).

    Examples
    --------
    >>> one = lambda v: np.array([v])
    >>> r0, r1, c0, c1 = cone_cell_bounds(
    ...     (one(0.0), one(0.0), one(0.0), one(0.1), one(1.0)), (0.0, 0.0), 0.1)
    >>> int(c0[0]), int(c1[0])
    (0, 9)
    """
    x, y, theta, half, radius = params
    px = [x, x + radius * np.cos(theta - half), x + radius * np.cos(theta + half)]
    py = [y, y + radius * np.sin(theta - half), y + radius * np.sin(theta + half)]
    # The arc reaches an axis-aligned extreme where it contains the angle k pi/2.
    for k in range(4):
        ang = k * 0.5 * math.pi
        inside = np.abs((ang - theta + math.pi) % (2.0 * math.pi) - math.pi) <= half
        px.append(np.where(inside, x + radius * math.cos(ang), x))
        py.append(np.where(inside, y + radius * math.sin(ang), y))
    xmin, xmax = np.minimum.reduce(px), np.maximum.reduce(px)
    ymin, ymax = np.minimum.reduce(py), np.maximum.reduce(py)
    ox, oy = origin
    # A centre ox + (c + 0.5) res lies in [xmin, xmax] for c in this range.
    col0 = np.ceil((xmin - ox) / resolution - 0.5 - _BBOX_SLACK).astype(np.int64)
    col1 = np.floor((xmax - ox) / resolution - 0.5 + _BBOX_SLACK).astype(np.int64)
    row0 = np.ceil((ymin - oy) / resolution - 0.5 - _BBOX_SLACK).astype(np.int64)
    row1 = np.floor((ymax - oy) / resolution - 0.5 + _BBOX_SLACK).astype(np.int64)
    return row0, row1, col0, col1


# Cell indices are int64 computed from float64: past 2^53 they are no longer exact.
_MAX_CELL_INDEX = float(2**53)


class TiledGrid:
    """An unbounded response grid: tiles of ``tile_cells x tile_cells`` cells made on demand.

    Parameters
    ----------
    resolution : float
        Cell side in metres, > 0.
    sonar : SonarModel, optional
        The default sensor model. Default ``SonarModel()``.
    method : str
        ``"bayes"``, ``"dempster-shafer"`` or ``"winner-take-all"``.
    directions : int
        Direction bins per cell, >= 1.
    tile_cells : int
        Cells along a tile's side, 1..4096. Default 256 (a 10 x 10 m tile at 4 cm).
    origin : tuple of float
        The lattice origin ``(ox, oy)`` in metres; every grid of a fleet build shares it.
    coverage, hits : bool
        The optional layers, as in :class:`~respgrid.mapping.mapper.ResponseGrid`.
    half_life : float or None
        Forgetting, as in :class:`~respgrid.mapping.mapper.ResponseGrid` (every tile is read as of
        the map's latest time, so the tiles forget together).

    Examples
    --------
    >>> tiled = TiledGrid(0.04, directions=8, tile_cells=64)
    >>> summary = tiled.update_many([0.5, 0.5], [0.5, 0.5], [0.0, 1.5], [2.0, 3.0])
    >>> summary.used, len(tiled.tiles) > 0
    (2, True)
    """

    def __init__(
        self,
        resolution: float,
        sonar: SonarModel | None = None,
        method: str | Method = "bayes",
        directions: int = 8,
        *,
        tile_cells: int = 256,
        origin: tuple[float, float] = (0.0, 0.0),
        coverage: bool = True,
        hits: bool = False,
        half_life: float | None = None,
    ) -> None:
        if isinstance(tile_cells, bool) or not isinstance(tile_cells, int | np.integer):
            raise ConfigError(
                f"tile_cells must be an integer in 1..{_MAX_TILE_CELLS} (got {tile_cells!r})"
            )
        if not 1 <= tile_cells <= _MAX_TILE_CELLS:
            raise ConfigError(f"tile_cells must be in 1..{_MAX_TILE_CELLS} (got {tile_cells})")
        # One tile's spec validates resolution and origin with GridSpec's own messages.
        GridSpec(resolution=resolution, shape=(int(tile_cells),) * 2, origin=origin)
        self._template = ResponseGrid(
            GridSpec(resolution=resolution, shape=(1, 1), origin=origin),
            sonar,
            method=method,
            directions=directions,
            coverage=coverage,
            hits=hits,
            half_life=half_life,
        )
        self._res = float(resolution)
        self._origin = (float(origin[0]), float(origin[1]))
        self._t = int(tile_cells)
        self._tiles: dict[TileKey, ResponseGrid] = {}
        self._extent: list[int] | None = None  # row0, row1, col0, col1 of every cone applied
        self.used = 0
        self.skipped = 0
        self.clipped = 0  # nothing is off an unbounded map; kept for ResponseGrid's interface
        self.time: float | None = None

    # -- description ---------------------------------------------------------------------

    @property
    def resolution(self) -> float:
        """Cell side in metres."""
        return self._res

    @property
    def origin(self) -> tuple[float, float]:
        """The lattice origin ``(ox, oy)`` in metres."""
        return self._origin

    @property
    def tile_cells(self) -> int:
        """Cells along a tile's side."""
        return self._t

    @property
    def sonar(self) -> SonarModel:
        """The default sensor model."""
        return self._template.sonar

    @property
    def method(self) -> Method:
        """The fusion method."""
        return self._template.method

    @property
    def rule(self) -> FusionRule:
        """The fusion method's rule object (:mod:`respgrid.fusion.rule`)."""
        return self._template.rule

    @property
    def directions(self) -> int:
        """Number of direction bins ``n``."""
        return self._template.directions

    @property
    def has_coverage(self) -> bool:
        """Whether the coverage layer is kept."""
        return self._template.has_coverage

    @property
    def has_hits(self) -> bool:
        """Whether per-cell reading counts are kept."""
        return self._template.has_hits

    @property
    def half_life(self) -> float | None:
        """The forgetting half-life in seconds, or None."""
        return self._template.half_life

    @property
    def tiles(self) -> Mapping[TileKey, ResponseGrid]:
        """The allocated tiles by ``(ti, tj)``, a read-only mapping."""
        return MappingProxyType(self._tiles)

    @property
    def nbytes(self) -> int:
        """Bytes of state held by the allocated tiles (fusion state plus optional layers)."""
        per_cell = self._template.state_bytes_per_cell + self._template.extra_bytes_per_cell
        return len(self._tiles) * self._t * self._t * per_cell

    def __repr__(self) -> str:
        return (
            f"TiledGrid({len(self._tiles)} tiles of {self._t} x {self._t} cells of {self._res} m, "
            f"method={self.method.value!r}, directions={self.directions}, used={self.used})"
        )

    def tile_spec(self, key: TileKey) -> GridSpec:
        """The cells of tile ``key = (ti, tj)`` and their place in the map frame."""
        ti, tj = key
        ox, oy = self._origin
        step = self._t * self._res
        return GridSpec(
            resolution=self._res, shape=(self._t, self._t), origin=(ox + tj * step, oy + ti * step)
        )

    def _tile(self, key: TileKey) -> ResponseGrid:
        tile = self._tiles.get(key)
        if tile is None:
            t = self._template
            tile = ResponseGrid(
                self.tile_spec(key),
                t.sonar,
                method=t.method,
                directions=t.directions,
                coverage=t.has_coverage,
                hits=t.has_hits,
                half_life=t.half_life,
            )
            self._tiles[key] = tile
        return tile

    def compatible_with(self, other: TiledGrid) -> bool:
        """Whether ``other`` has the same lattice, tiles, method, directions, sensor model,
        forgetting and layers (what merging needs)."""
        return (
            self._res == other._res
            and self._origin == other._origin
            and self._t == other._t
            and self.method == other.method
            and self.directions == other.directions
            and self.has_coverage == other.has_coverage
            and self.has_hits == other.has_hits
            and self.sonar == other.sonar
            and self.half_life == other.half_life
        )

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
        """Apply one reading (as :meth:`ResponseGrid.update`); the map grows to hold its cone.

        Raises
        ------
        ReadingError
            Non-finite pose or time, or a range that is NaN, negative or below min_range.
        """
        model = self.sonar if sonar is None else sonar
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(theta)):
            raise ReadingError(f"reading pose must be finite (got x={x}, y={y}, theta={theta})")
        if math.isnan(r) or r < 0.0 or r < model.min_range:
            raise ReadingError(
                f"invalid range {r} m: must be >= min_range ({model.min_range} m), "
                "or inf for no echo"
            )
        if t is not None and not math.isfinite(t):
            raise ReadingError(f"reading time must be finite (got t={t})")
        self.update_many([x], [y], [theta], [r], t=None if t is None else [t], sonar=model)

    def update_many(
        self,
        x: ArrayLike,
        y: ArrayLike,
        theta: ArrayLike,
        r: ArrayLike,
        t: ArrayLike | None = None,
        sonar: SonarModel | Sequence[SonarModel] | None = None,
    ) -> UpdateSummary:
        """Apply a batch of readings in order (as :meth:`ResponseGrid.update_many`).

        Every valid reading's cone goes to the tiles it overlaps, which are allocated on
        first use. ``clipped`` is always 0: no cone reaches off an unbounded map.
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
        models, codes = self._model_codes(sonar, count)
        keep, half, radius = self._cones(xs, ys, ths, rs, (models, codes))
        idx = np.flatnonzero(keep)
        # In pieces, in order (each tile sees its readings in order): the packed rows of a
        # piece stay a few MB however long the log.
        for begin in range(0, idx.size, _DISPATCH_READINGS):
            part = idx[begin : begin + _DISPATCH_READINGS]
            cones = (half[part], radius[part])
            self._dispatch(part, (xs, ys, ths, rs), ts, cones, (models, codes))
        if ts is not None:
            self.time = latest_time(self.time, ts)
        used = int(idx.size)
        self.used += used
        self.skipped += count - used
        return UpdateSummary(used=used, skipped=count - used, clipped=0)

    def _model_codes(
        self, sonar: SonarModel | Sequence[SonarModel] | None, count: int
    ) -> tuple[list[SonarModel], NDArray[np.intp]]:
        if sonar is None or isinstance(sonar, SonarModel):
            return [self.sonar if sonar is None else sonar], np.zeros(count, dtype=np.intp)
        listed = list(sonar)
        if len(listed) != count:
            raise ConfigError(f"update_many: got {len(listed)} sonar models for {count} readings")
        index: dict[SonarModel, int] = {}
        codes = np.empty(count, dtype=np.intp)
        for i, model in enumerate(listed):
            if not isinstance(model, SonarModel):
                raise ConfigError(
                    f"update_many: sonar[{i}] is not a SonarModel ({type(model).__name__})"
                )
            codes[i] = index.setdefault(model, len(index))
        return list(index), codes

    def _cones(
        self,
        xs: NDArray[np.float64],
        ys: NDArray[np.float64],
        ths: NDArray[np.float64],
        rs: NDArray[np.float64],
        models: tuple[list[SonarModel], NDArray[np.intp]],
    ) -> tuple[NDArray[np.bool_], NDArray[np.float64], NDArray[np.float64]]:
        """Which readings the grid applies (the rules of ResponseGrid), their half-angles and
        outer radii."""
        keep = np.isfinite(xs) & np.isfinite(ys) & np.isfinite(ths)
        half = np.zeros_like(xs)
        radius = np.zeros_like(xs)
        for code, model in enumerate(models[0]):
            sel = models[1] == code
            rr = rs[sel]
            valid = ~np.isnan(rr) & (rr >= 0.0) & (rr >= model.min_range)
            no_echo = rr >= model.max_range
            if model.no_echo == NoEchoPolicy.IGNORE.value:
                valid &= ~no_echo
            keep[sel] &= valid
            half[sel] = 0.5 * model.beam_width
            tol = model.tol_for(self._res)
            radius[sel] = np.where(no_echo | ~valid, model.max_range, rr + tol)
        return keep, half, radius

    def _dispatch(
        self,
        idx: NDArray[np.intp],
        readings: tuple[NDArray[np.float64], ...],
        ts: NDArray[np.float64] | None,
        cones: tuple[NDArray[np.float64], NDArray[np.float64]],
        models: tuple[list[SonarModel], NDArray[np.intp]],
    ) -> None:
        xs, ys, ths, rs = readings
        with np.errstate(over="ignore", invalid="ignore"):
            reach = (
                np.maximum(abs(xs[idx] - self._origin[0]), abs(ys[idx] - self._origin[1]))
                + cones[1]
            ) / self._res
        if idx.size and not bool(reach.max() < _MAX_CELL_INDEX):
            i = int(idx[int(np.argmax(reach))])
            raise ReadingError(
                f"reading {i}: sensor at ({xs[i]:g}, {ys[i]:g}) m is {reach.max():.3g} cells of "
                f"{self._res} m from the grid's origin {self._origin}, beyond any grid "
                f"({_MAX_CELL_INDEX:.3g} cells); check the coordinates' units"
            )
        row0, row1, col0, col1 = cone_cell_bounds(
            (xs[idx], ys[idx], ths[idx], cones[0], cones[1]), self._origin, self._res
        )
        touches = (row0 <= row1) & (col0 <= col1)  # a thin cone may hold no cell centre
        if not touches.any():
            return
        idx, row0, row1, col0, col1 = (a[touches] for a in (idx, row0, row1, col0, col1))
        self._grow_extent(row0, row1, col0, col1)
        t = self._t
        ti0, ti1, tj0, tj1 = row0 // t, row1 // t, col0 // t, col1 // t
        ncols = tj1 - tj0 + 1
        per = (ti1 - ti0 + 1) * ncols
        self._check_memory(int(per.max()), int(per.sum()))
        which = np.repeat(np.arange(idx.size), per)
        within = np.arange(which.size) - np.repeat(np.cumsum(per) - per, per)
        ti = ti0[which] + within // ncols[which]
        tj = tj0[which] + within % ncols[which]
        order = np.lexsort((which, tj, ti))  # by tile, readings in their order within a tile
        ti, tj, which = ti[order], tj[order], which[order]
        starts = np.flatnonzero(np.r_[True, (ti[1:] != ti[:-1]) | (tj[1:] != tj[:-1])])
        ends = np.r_[starts[1:], which.size]
        model_list, codes = models
        fresh = sum(
            (int(a), int(b)) not in self._tiles for a, b in zip(ti[starts], tj[starts], strict=True)
        )
        self._check_memory(fresh, 0)
        if self._template.half_life is None and self._apply_packed(
            (idx, which, starts, ends), (ti, tj), (readings, ts), models
        ):
            return
        for begin, end in zip(starts.tolist(), ends.tolist(), strict=True):
            sel = idx[which[begin:end]]
            sel_codes = codes[sel]
            sonar: SonarModel | list[SonarModel]
            if len(model_list) == 1 or bool((sel_codes == sel_codes[0]).all()):
                sonar = model_list[int(sel_codes[0])]
            else:
                sonar = [model_list[c] for c in sel_codes.tolist()]
            tile = self._tile((int(ti[begin]), int(tj[begin])))
            tile.update_many(
                xs[sel], ys[sel], ths[sel], rs[sel], t=None if ts is None else ts[sel], sonar=sonar
            )

    def _apply_packed(
        self,
        groups: tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp], NDArray[np.intp]],
        keys: tuple[NDArray[np.int64], NDArray[np.int64]],
        readings: tuple[tuple[NDArray[np.float64], ...], NDArray[np.float64] | None],
        models: tuple[list[SonarModel], NDArray[np.intp]],
    ) -> bool:
        """Pack the readings once and hand each tile its rows; False (nothing applied) if
        packing kept other readings than ``_cones`` did.

        A reading's parameter row does not depend on the grid it is applied to (positions
        stay in the map frame; the kernels take each tile's origin), so the rows a tile's own
        ``update_many`` would pack are these: the same state, bit for bit, without packing
        each reading once per tile it touches.
        """
        idx, which, starts, ends = groups
        (xs, ys, ths, rs), ts = readings
        model_list, codes = models
        sonar: SonarModel | list[SonarModel] = (
            model_list[0] if len(model_list) == 1 else [model_list[c] for c in codes[idx]]
        )
        packed = BatchReadings(xs[idx], ys[idx], ths[idx], rs[idx], None)
        params, _ = batching.pack_batch(self._template.packing, packed, sonar)
        if params.shape[0] != idx.size:
            return False
        ti, tj = keys
        for begin, end in zip(starts.tolist(), ends.tolist(), strict=True):
            tile = self._tile((int(ti[begin]), int(tj[begin])))
            rows = which[begin:end]
            tile.apply_rows(params[rows], None if ts is None else ts[idx[rows]])
        return True

    def _check_memory(self, new_tiles: int, pairs: int) -> None:
        """Refuse, before allocating, a batch whose new tiles (or tile lists) would not fit."""
        t = self._template
        per_tile = self._t * self._t * (t.state_bytes_per_cell + t.extra_bytes_per_cell)
        needed = new_tiles * per_tile + 40 * pairs  # the (reading, tile) lists: 5 int64 each
        available = _available_memory()
        if available is not None and needed > available:
            raise ConfigError(
                f"the map would grow by {new_tiles} tiles of {self._t} x {self._t} cells "
                f"({self._res} m) with {t.method.value}, n = {t.directions}: it needs "
                f"{needed / 1e9:.2f} GB, more than the {available / 1e9:.2f} GB of memory "
                "available; use coarser cells or smaller bounds"
            )

    def _grow_extent(self, *bounds: NDArray[np.int64]) -> None:
        row0, row1, col0, col1 = bounds
        box = [int(row0.min()), int(row1.max()), int(col0.min()), int(col1.max())]
        if self._extent is None:
            self._extent = box
        else:
            e = self._extent
            self._extent = [
                min(e[0], box[0]),
                max(e[1], box[1]),
                min(e[2], box[2]),
                max(e[3], box[3]),
            ]

    # -- results -------------------------------------------------------------------------

    def extent(self) -> GridSpec:
        """The explored extent: the lattice cells of the bounding box of every cone applied.

        Raises
        ------
        ConfigError
            No reading has been applied yet.
        """
        if self._extent is None:
            why = (
                f"; no cone of the {self.used} applied holds the centre of a {self._res:g} m "
                "cell: use smaller cells"
                if self.used
                else f" ({self.skipped} skipped as invalid or ignored)"
            )
            raise ConfigError(f"the tiled grid is empty: no reading has touched a cell yet{why}")
        row0, row1, col0, col1 = self._extent
        ox, oy = self._origin
        return GridSpec(
            resolution=self._res,
            shape=(row1 - row0 + 1, col1 - col0 + 1),
            origin=(ox + col0 * self._res, oy + row0 * self._res),
        )

    def padded_extent(self, margin: float) -> GridSpec:
        """:meth:`extent` grown by ``margin`` metres (rounded to whole cells) on every side.

        The map ``respgrid build`` writes of an unbounded grid, and ``respgrid live`` publishes.

        Raises
        ------
        ConfigError
            ``margin`` is not a finite length >= 0, or the grid is empty.
        """
        if not (math.isfinite(margin) and margin >= 0.0):
            raise ConfigError(f"margin must be a finite length >= 0 m (got {margin:g})")
        extent = self.extent()
        pad = round(margin / extent.resolution)
        ox, oy = extent.origin
        return GridSpec(
            resolution=extent.resolution,
            shape=(extent.rows + 2 * pad, extent.cols + 2 * pad),
            origin=(ox - pad * extent.resolution, oy - pad * extent.resolution),
        )

    def _cell_offset(self, spec: GridSpec) -> tuple[int, int]:
        """Lattice ``(row, col)`` of ``spec``'s cell (0, 0); ``spec`` must lie on the lattice."""
        if spec.resolution != self._res:
            raise ConfigError(
                f"spec resolution {spec.resolution} m differs from the tiled grid's {self._res} m"
            )
        col = (spec.origin[0] - self._origin[0]) / self._res
        row = (spec.origin[1] - self._origin[1]) / self._res
        if abs(col - round(col)) > 1e-6 or abs(row - round(row)) > 1e-6:
            raise ConfigError(
                f"spec origin {spec.origin} is not on the lattice of origin {self._origin} "
                f"and {self._res} m cells"
            )
        return round(row), round(col)

    def _overlaps(
        self, spec: GridSpec
    ) -> Iterator[tuple[ResponseGrid, tuple[slice, slice], tuple[slice, slice]]]:
        """Each tile overlapping ``spec`` with the slices ``(in tile, in spec)`` they share."""
        r0, c0 = self._cell_offset(spec)
        r1, c1 = r0 + spec.rows, c0 + spec.cols
        t = self._t
        for (ti, tj), tile in sorted(self._tiles.items()):
            a0, a1 = max(r0, ti * t), min(r1, (ti + 1) * t)
            b0, b1 = max(c0, tj * t), min(c1, (tj + 1) * t)
            if a0 < a1 and b0 < b1:
                in_tile = (slice(a0 - ti * t, a1 - ti * t), slice(b0 - tj * t, b1 - tj * t))
                in_spec = (slice(a0 - r0, a1 - r0), slice(b0 - c0, b1 - c0))
                yield tile, in_tile, in_spec

    def _synced(self) -> None:
        """Every tile's clock at the map's time, so that forgetting decays all tiles alike."""
        if self.time is not None:
            for tile in self._tiles.values():
                tile.advance_time(self.time)

    def occupancy(self, spec: GridSpec | None = None) -> NDArray[np.float64]:
        """Occupancy over ``spec`` (default :meth:`extent`), ``(rows, cols)`` float64.

        Cells of tiles never allocated hold the value of a cell no reading touched.
        ``spec`` must lie on the lattice (same resolution, origin a whole number of cells away).
        """
        spec = self.extent() if spec is None else spec
        self._synced()
        out = np.full(spec.shape, self._template.occupancy()[0, 0], dtype=np.float64)
        for tile, in_tile, in_spec in self._overlaps(spec):
            out[in_spec] = tile.occupancy()[in_tile]
        return out

    def coverage(self, spec: GridSpec | None = None) -> NDArray[np.float64]:
        """Share of each cell's bins measured, over ``spec`` (default :meth:`extent`)."""
        spec = self.extent() if spec is None else spec
        out = np.zeros(spec.shape, dtype=np.float64)
        if not self.has_coverage:
            self._template.coverage()  # raises the ConfigError of a grid without the layer
        self._synced()
        for tile, in_tile, in_spec in self._overlaps(spec):
            out[in_spec] = tile.coverage()[in_tile]
        return out

    def to_grid(self, spec: GridSpec | None = None) -> ResponseGrid:
        """A fixed :class:`ResponseGrid` over ``spec`` (default :meth:`extent`) holding the state.

        Counts (``used``, ``skipped``) and time are copied; ``clipped`` is 0. The result
        saves, exports and derives free space like any grid built with bounds.
        """
        spec = self.extent() if spec is None else spec
        t = self._template
        # the layers, then their copy in from_layers, then the occupancy raster
        per_cell = 2 * (t.state_bytes_per_cell + t.extra_bytes_per_cell) + 4
        require_memory(
            float(spec.rows) * float(spec.cols) * per_cell,
            f"the {spec.rows} x {spec.cols} raster of the tiled map ({spec.resolution} m cells, "
            f"{t.method.value}, n = {t.directions})",
            "use coarser cells (--resolution), a smaller --margin, or map a part (--bounds)",
            elements=float(t.directions) * spec.rows * spec.cols,
        )
        full = {
            name: np.broadcast_to(arr, (*arr.shape[:-2], *spec.shape)).copy()
            for name, arr in t.state_arrays().items()  # a 1 x 1 grid: the initial values
        }
        for tile, in_tile, in_spec in self._overlaps(spec):
            for name, arr in tile.state_arrays().items():
                full[name][(..., *in_spec)] = arr[(..., *in_tile)]
        grid = ResponseGrid.from_layers(
            spec, t.sonar, t.method, full, time=self.time, half_life=t.half_life
        )
        grid.used, grid.skipped, grid.clipped = self.used, self.skipped, 0
        return grid

    # -- state in and out (free functions of respgrid.store.tiled) ------------------------

    def parts(self) -> TiledParts:
        """The grid's full state as a value: lattice, settings, counts and each tile's layers
        (views; :meth:`state_arrays` names copies)."""
        t = self._template.parts()
        return TiledParts(
            resolution=self._res,
            sonar=t.sonar,
            method=t.method,
            directions=t.directions,
            tile_cells=self._t,
            origin=self._origin,
            optional=t.optional,
            half_life=t.half_life,
            extent=None if self._extent is None else list(self._extent),
            tiles={key: tile.parts().layers for key, tile in self._tiles.items()},
            used=self.used,
            skipped=self.skipped,
            time=self.time,
        )

    @classmethod
    def from_parts(cls, parts: TiledParts) -> Self:
        """A grid holding ``parts`` (the tiles' layers copied): the inverse of :meth:`parts`.

        Raises
        ------
        ConfigError
            Invalid settings, or tile layers that do not fit them.
        """
        grid = cls(
            parts.resolution,
            parts.sonar,
            method=parts.method,
            directions=parts.directions,
            tile_cells=parts.tile_cells,
            origin=parts.origin,
            coverage="coverage_bits" in parts.optional,
            hits="hits" in parts.optional,
            half_life=parts.half_life,
        )
        grid.used, grid.skipped, grid.time = parts.used, parts.skipped, parts.time
        grid._extent = None if parts.extent is None else list(parts.extent)
        t = grid._template
        for key, layers in parts.tiles.items():
            tile = ResponseGrid.from_layers(
                grid.tile_spec(key),
                t.sonar,
                t.method,
                layers,
                time=grid.time,
                half_life=t.half_life,
            )
            grid._adopt(key, tile)
        return grid

    def state_arrays(self) -> dict[str, NDArray[Any]]:
        """The tiles' arrays, named ``tile_<ti>_<tj>/<layer>`` (the members of :meth:`save`)."""
        return {
            f"tile_{ti}_{tj}/{name}": arr
            for (ti, tj), tile in sorted(self._tiles.items())
            for name, arr in tile.state_arrays().items()
        }

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write every tile and the metadata to one versioned, checksummed state file."""
        return write_tiled_state(path, self.parts(), overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> Self:
        """Read a tiled state written by :meth:`save`.

        Raises
        ------
        StateFormatError
            Not a tiled state, corrupt, or with arrays that do not match the metadata.
        """
        with invalid_metadata(path):
            return cls.from_parts(read_tiled_state(path))

    @classmethod
    def from_state(cls, meta: dict[str, Any], arrays: dict[str, NDArray[Any]], source: str) -> Self:
        """Rebuild from the ``(meta, arrays)`` of :func:`respgrid.store.state.read_state`."""
        with invalid_metadata(source):
            return cls.from_parts(tiled_parts_of(meta, arrays, source))

    # -- merging support -----------------------------------------------------------------

    def _adopt(self, key: TileKey, tile: ResponseGrid) -> None:
        """Take ``tile`` as tile ``key`` (used by merges and loading); checks its spec."""
        if tile.spec != self.tile_spec(key):
            raise ConfigError(f"tile {key}: spec {tile.spec} is not {self.tile_spec(key)}")
        self._tiles[key] = tile

    def _absorb_counts(self, other: TiledGrid) -> None:
        self.used += other.used
        self.skipped += other.skipped
        if other.time is not None:
            self.time = other.time if self.time is None else max(self.time, other.time)
        if other._extent is not None:
            e = other._extent
            self._grow_extent(*(np.array([v]) for v in e))
