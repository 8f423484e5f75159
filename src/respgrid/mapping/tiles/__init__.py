"""Unbounded maps: a response grid made of fixed-size tiles allocated as readings arrive.

The map frame carries one global lattice of cells: cell ``(row, col)`` covers
``[ox + col*res, ox + (col+1)*res) x [oy + row*res, oy + (row+1)*res)`` for *any* integers
``row`` and ``col`` (negative ones too), with ``(ox, oy)`` the lattice origin. Tile
``(ti, tj)`` holds the ``T x T`` cells with ``row // T == ti`` and ``col // T == tj``
(``T = tile_cells``, floor division), and is an ordinary :class:`~respgrid.ResponseGrid`
over those cells, so the kernels are the same.

A reading goes, in order, to every tile its cone's bounding box overlaps; the kernel clips
the cone to the tile, so each tile receives exactly its cells of the cone and each cell sees
the same updates in the same order as in one fixed grid over the same area. Memory is
proportional to the tiles touched (the explored area), not to a bounding box.

Cell centres inside a tile are computed from the tile's own corner, which differs from the
lattice origin by ``tj * T * res``; the two float64 roundings of a centre differ by at most
an ulp (about 1e-15 m), so a cell could change sides only if the cone's edge passed within
1e-15 m of its centre. The tests compare tiled and fixed grids cell for cell, all methods.

Examples
--------
>>> tiled = TiledGrid(0.05, method="bayes", directions=8, tile_cells=32)
>>> tiled.update(0.0, 0.0, 0.0, 2.0)
>>> sorted(tiled.tiles)
[(-1, 0), (-1, 1), (0, 0), (0, 1)]
>>> spec = tiled.extent()
>>> occupancy = tiled.occupancy()
>>> occupancy.shape == spec.shape
True
"""

from respgrid.mapping.tiles.grid import TiledGrid, cone_cell_bounds
from respgrid.mapping.tiles.persistence import STATE_KIND, TileKey, layers_from_state
from respgrid.mapping.tiles.recipe import GridRecipe

__all__ = [
    "STATE_KIND",
    "GridRecipe",
    "TileKey",
    "TiledGrid",
    "cone_cell_bounds",
    "layers_from_state",
]
