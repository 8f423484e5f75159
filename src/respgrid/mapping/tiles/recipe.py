"""A grid's recipe: everything needed to make the same empty grid, fixed or tiled, anywhere
(a fleet worker, a resumed build)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError
from respgrid.fusion import Method
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles.grid import TiledGrid

__all__ = ["GridRecipe"]


@dataclass(frozen=True, slots=True, kw_only=True)
class GridRecipe:
    """Everything needed to make an empty grid, fixed or tiled, anywhere (a worker, a resume).

    Parameters
    ----------
    resolution : float
        Cell side in metres.
    sonar : SonarModel
        The default sensor model.
    method : str
        The fusion method's name.
    directions : int
        Direction bins per cell.
    tile_cells : int
        Tile side in cells (tiled grids).
    origin : tuple of float
        The lattice origin of tiled grids, metres.
    bounds : GridSpec or None
        A fixed grid over these cells when given (its resolution must be ``resolution``);
        a tiled, unbounded grid when None.
    coverage, hits : bool
        The optional layers.
    half_life : float or None
        Forgetting half-life in seconds, or None.

    Examples
    --------
    >>> GridRecipe(resolution=0.05, tile_cells=64).make()
    TiledGrid(0 tiles of 64 x 64 cells of 0.05 m, method='bayes', directions=8, used=0)
    """

    resolution: float
    sonar: SonarModel = field(default_factory=SonarModel)
    method: str = "bayes"
    directions: int = 8
    tile_cells: int = 256
    origin: tuple[float, float] = (0.0, 0.0)
    bounds: GridSpec | None = None
    coverage: bool = True
    hits: bool = False
    half_life: float | None = None

    def __post_init__(self) -> None:
        self._tiled()  # validates every parameter with the grid's own messages (no tile made)
        if self.bounds is not None and self.bounds.resolution != self.resolution:
            raise ConfigError(
                f"recipe bounds have {self.bounds.resolution} m cells, "
                f"resolution is {self.resolution} m"
            )

    def _tiled(self) -> TiledGrid:
        return TiledGrid(
            self.resolution,
            self.sonar,
            method=self.method,
            directions=self.directions,
            tile_cells=self.tile_cells,
            origin=self.origin,
            coverage=self.coverage,
            hits=self.hits,
            half_life=self.half_life,
        )

    def make(self) -> ResponseGrid | TiledGrid:
        """An empty grid: fixed over ``bounds`` if given, else tiled."""
        if self.bounds is None:
            return self._tiled()
        return ResponseGrid(
            self.bounds,
            self.sonar,
            method=self.method,
            directions=self.directions,
            coverage=self.coverage,
            hits=self.hits,
            half_life=self.half_life,
        )

    def describe(self) -> dict[str, Any]:
        """A JSON-ready description (part of a build's fingerprint)."""
        return {
            "resolution": self.resolution,
            "sonar": self.sonar.to_dict(),
            "method": Method(self.method).value,
            "directions": self.directions,
            "tile_cells": self.tile_cells,
            "origin": list(self.origin),
            "bounds": None if self.bounds is None else self.bounds.to_dict(),
            "coverage": self.coverage,
            "hits": self.hits,
            "half_life": self.half_life,
        }
