"""The live node's map: a grid fed in stamp order, its ``OccupancyGrid`` values, what changed.

The published values are exactly those of ``respgrid export --format map-server`` loaded by
map_server (:func:`respgrid.io.export.free_space_map`, then
:func:`respgrid.io.mapserver.occupancy_grid_values`): trinary from coverage by default, grey
levels with ``mode="scale"``. An unbounded (tiled) map is published over its explored extent
plus ``margin``, as ``respgrid build`` writes it, so the state :meth:`LiveMap.save` writes
after a played bag is the file ``respgrid build`` writes of that bag.

No ROS here: :mod:`respgrid.live.node` turns these arrays into messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from respgrid.core.atomic import check_writable
from respgrid.core.grid import GridSpec
from respgrid.errors import ConfigError
from respgrid.io.export import free_space_from, free_space_map
from respgrid.io.mapserver import occupancy_grid_values
from respgrid.mapping.freespace import FreeSpaceThresholds
from respgrid.mapping.mapper import ResponseGrid, UpdateSummary
from respgrid.mapping.tiles import GridRecipe, TiledGrid
from respgrid.pipeline.checkpoint import ReadingBatch

__all__ = ["LiveMap", "MapOptions", "MapUpdate", "Snapshot", "changed_region"]


@dataclass(frozen=True, slots=True, kw_only=True)
class MapOptions:
    """The grid to build and how it is published.

    Parameters
    ----------
    recipe : GridRecipe
        Method, directions, resolution, bounds or tiles, sonar model, half-life.
    margin : float
        Unbounded maps: metres of border around the explored extent. Default 0.5.
    mode : str
        ``"trinary"`` (default) or ``"scale"``, as ``respgrid export``.
    thresholds : FreeSpaceThresholds or None
        The classification; None: the method's defaults.
    """

    recipe: GridRecipe
    margin: float = 0.5
    mode: str = "trinary"
    thresholds: FreeSpaceThresholds | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.margin) and self.margin >= 0.0):
            raise ConfigError(f"margin must be a finite length >= 0 m (got {self.margin:g})")
        if self.mode not in ("trinary", "scale"):
            raise ConfigError(f"mode must be 'trinary' or 'scale' (got {self.mode!r})")


@dataclass(frozen=True, slots=True)
class MapUpdate:
    """A rectangle of new values (``map_msgs/OccupancyGridUpdate``): cells
    ``[row, row + rows) x [col, col + cols)`` of the map, ``data`` int8 ``(rows, cols)``."""

    row: int
    col: int
    data: NDArray[np.int8]


def changed_region(old: NDArray[np.int8], new: NDArray[np.int8]) -> MapUpdate | None:
    """The bounding rectangle of the cells where ``new`` differs from ``old`` (same shape).

    Examples
    --------
    >>> old = np.full((3, 4), -1, np.int8)
    >>> new = old.copy(); new[1, 2] = 100; new[2, 1] = 0
    >>> u = changed_region(old, new)
    >>> u.row, u.col, u.data.tolist()
    (1, 1, [[-1, 100], [0, -1]])
    >>> changed_region(new, new) is None
    True
    """
    if old.shape != new.shape:
        raise ConfigError(f"changed_region: shapes differ ({old.shape} and {new.shape})")
    diff = old != new
    rows = np.flatnonzero(diff.any(axis=1))
    if not rows.size:
        return None
    cols = np.flatnonzero(diff.any(axis=0))
    r0, r1, c0, c1 = int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1
    return MapUpdate(row=r0, col=c0, data=np.ascontiguousarray(new[r0:r1, c0:c1]))


@dataclass(frozen=True, slots=True, eq=False)
class Snapshot:
    """The map at one instant: its values, or a private copy of the grid to derive them from."""

    ready: tuple[GridSpec, NDArray[np.int8]] | None
    grid: ResponseGrid | None = None
    thresholds: FreeSpaceThresholds | None = None
    mode: str = "trinary"

    def values(self) -> tuple[GridSpec, NDArray[np.int8]] | None:
        """``(spec, int8 values)`` of the ``OccupancyGrid``."""
        if self.grid is None:
            return self.ready
        m = free_space_map(self.grid, self.thresholds, mode=self.mode)
        return self.grid.spec, occupancy_grid_values(m)


class LiveMap:
    """The node's grid (fixed over bounds, or tiled) and its published form.

    Examples
    --------
    >>> live = LiveMap(MapOptions(recipe=GridRecipe(resolution=0.1, tile_cells=16)))
    >>> live.values()[1].shape  # nothing mapped yet: unknown cells around the origin
    (11, 11)
    >>> _ = live.apply(ReadingBatch.of([0.0], [0.0], [0.0], [1.0]))
    >>> spec, values = live.values()
    >>> spec.shape == values.shape, int(values.max())
    (True, 100)
    """

    def __init__(self, options: MapOptions) -> None:
        self.options = options
        self.grid: ResponseGrid | TiledGrid = options.recipe.make()
        self._thresholds = options.thresholds or FreeSpaceThresholds.for_method(
            self.grid.method.value
        )

    def apply(self, batch: ReadingBatch) -> UpdateSummary:
        """Map ``batch`` (in its order) through ``update_many``."""
        return self.grid.update_many(
            batch.x, batch.y, batch.theta, batch.r, t=batch.t, sonar=batch.models
        )

    def fixed(self) -> ResponseGrid | None:
        """The map as a fixed grid (a tiled one over its extent plus margin); None if empty."""
        if isinstance(self.grid, ResponseGrid):
            return self.grid
        if not self.grid.tiles:
            return None
        return self.grid.to_grid(self.grid.padded_extent(self.options.margin))

    def values(self) -> tuple[GridSpec, NDArray[np.int8]] | None:
        """The ``OccupancyGrid`` geometry and data (int8 ``(rows, cols)``, row 0 lowest y)."""
        return self.snapshot().values()

    def snapshot(self) -> Snapshot:
        """What :meth:`values` needs, taken while the grid may not change (the node's lock);
        :meth:`Snapshot.values` then derives the map without holding it up.

        A tiled map is derived here, tile by tile: each tile caches its occupancy, so only
        the tiles the readings reached since the last snapshot are computed again. A fixed
        map is copied here and derived later, in full.
        """
        grid = self.grid
        if isinstance(grid, TiledGrid):
            if not grid.tiles:
                # Nothing mapped yet: an unknown square of margin around the origin, so that a
                # subscriber sees the latched topic alive from the start.
                pad = round(self.options.margin / grid.resolution)
                origin = (-pad * grid.resolution, -pad * grid.resolution)
                empty = GridSpec(
                    resolution=grid.resolution, shape=(2 * pad + 1,) * 2, origin=origin
                )
                return Snapshot((empty, np.full(empty.shape, -1, dtype=np.int8)))
            spec = grid.padded_extent(self.options.margin)
            m = free_space_from(
                spec,
                grid.occupancy(spec),
                grid.coverage(spec),
                self._thresholds,
                mode=self.options.mode,
            )
            return Snapshot((spec, occupancy_grid_values(m)))
        copy = ResponseGrid.from_layers(
            grid.spec,
            grid.sonar,
            grid.method,
            grid.state_arrays(),
            time=grid.time,
            half_life=grid.half_life,
        )
        return Snapshot(None, grid=copy, thresholds=self._thresholds, mode=self.options.mode)

    def check_save(self, prefix: str | Path, *, overwrite: bool) -> Path:
        """The state file :meth:`save` will write, checked before mapping starts.

        Raises
        ------
        OutputExistsError
            It exists and ``overwrite`` is false.
        """
        path = Path(prefix)
        path = path.with_name(path.name + ".npz")
        check_writable(path, overwrite=overwrite)
        return path

    def save(self, prefix: str | Path, *, overwrite: bool) -> Path | None:
        """Write ``PREFIX.npz`` (what ``respgrid build`` writes; ``respgrid export`` reads it).

        Returns None, writing nothing, while an unbounded map is still empty.
        """
        path = self.check_save(prefix, overwrite=overwrite)
        grid = self.fixed()
        if grid is None:
            return None
        return grid.save(path, overwrite=overwrite)
