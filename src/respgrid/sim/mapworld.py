"""A ROS map_server map (YAML + image) as a simulator world.

The occupied cells' boundaries become walls: every cell side between an occupied cell and
a free or unknown one is a wall piece; the pieces are chained into closed loops, straight
runs merged, and staircases along slanted walls simplified (Douglas-Peucker, tolerance
:data:`SIMPLIFY_CELLS` cells) so that a slanted wall is one smooth wall rather than a row of
corner reflectors. Each loop is a solid polygon (inside and outside decided by even-odd
parity across loops, so rooms enclosed by walls stay free). Walls get the material
``plaster``; a map has no robot path, so pass a trajectory (``--path`` on the command line).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from respgrid.errors import MapFormatError, WorldFormatError
from respgrid.io.mapserver import read_map_server
from respgrid.sim.world import Polyline, World

__all__ = ["SIMPLIFY_CELLS", "boundary_loops", "world_from_map_server"]

SIMPLIFY_CELLS = 1.05  # a staircase of one-cell steps deviates by up to 1 cell from its line


def boundary_loops(occupied: NDArray[np.bool_]) -> list[NDArray[np.int64]]:
    """Closed loops of cell corners ``(k, 2)`` as ``(col, row)`` around occupied regions.

    Each loop keeps occupied cells on its left; collinear corners are dropped.
    """
    occ = np.pad(np.asarray(occupied, dtype=bool), 1)
    nxt: dict[tuple[int, int], list[tuple[int, int]]] = {}

    def add(a: tuple[int, int], b: tuple[int, int]) -> None:
        nxt.setdefault(a, []).append(b)

    rows, cols = np.nonzero(occ)
    for r, c in zip(rows.tolist(), cols.tolist(), strict=True):
        x, y = c - 1, r - 1  # corner coordinates in the unpadded grid
        if not occ[r - 1, c]:
            add((x, y), (x + 1, y))
        if not occ[r, c + 1]:
            add((x + 1, y), (x + 1, y + 1))
        if not occ[r + 1, c]:
            add((x + 1, y + 1), (x, y + 1))
        if not occ[r, c - 1]:
            add((x, y + 1), (x, y))
    loops: list[NDArray[np.int64]] = []
    while nxt:
        start = next(iter(nxt))
        loop = [start]
        current = start
        while True:
            targets = nxt[current]
            step = targets.pop()
            if not targets:
                del nxt[current]
            if step == start:
                break
            loop.append(step)
            current = step
        pts = np.array(loop, dtype=np.int64)
        prev = np.roll(pts, 1, axis=0)
        after = np.roll(pts, -1, axis=0)
        turn = (pts[:, 0] - prev[:, 0]) * (after[:, 1] - pts[:, 1]) - (pts[:, 1] - prev[:, 1]) * (
            after[:, 0] - pts[:, 0]
        )
        kept = pts[turn != 0]
        if len(kept) >= 3:
            loops.append(kept)
    return loops


def _simplify(points: NDArray[np.float64], tol: float) -> NDArray[np.float64]:
    """Douglas-Peucker on a closed loop (split at the vertex farthest from the first)."""
    if len(points) <= 4:
        return points
    far = int(np.argmax(np.hypot(*(points - points[0]).T)))
    keep = np.zeros(len(points) + 1, dtype=bool)
    ring = np.vstack([points, points[:1]])
    keep[[0, far, len(points)]] = True
    stack = [(0, far), (far, len(points))]
    while stack:
        i, j = stack.pop()
        if j - i < 2:
            continue
        a, b = ring[i], ring[j]
        seg = b - a
        inner = ring[i + 1 : j]
        length = math.hypot(*seg)
        if length < 1e-12:
            dist = np.hypot(*(inner - a).T)
        else:
            dist = np.abs(seg[0] * (inner[:, 1] - a[1]) - seg[1] * (inner[:, 0] - a[0])) / length
        k = int(np.argmax(dist))
        if dist[k] > tol:
            keep[i + 1 + k] = True
            stack += [(i, i + 1 + k), (i + 1 + k, j)]
    return ring[:-1][keep[:-1]]


def world_from_map_server(yaml_path: str | Path) -> World:
    """Read a map_server map and turn its occupied boundaries into walls.

    Raises
    ------
    WorldFormatError
        The map cannot be read, or has no occupied cell.
    """
    try:
        m = read_map_server(yaml_path)
    except MapFormatError as exc:
        raise WorldFormatError(f"cannot use {yaml_path} as a world: {exc}") from None
    spec = m.spec
    if not m.occupied.any():
        raise WorldFormatError(f"{yaml_path}: the map has no occupied cells, so no walls")
    res = spec.resolution
    ox, oy = spec.origin
    lines = []
    for i, loop in enumerate(boundary_loops(m.occupied)):
        pts = _simplify(loop.astype(np.float64), SIMPLIFY_CELLS)
        xy = np.column_stack([ox + pts[:, 0] * res, oy + pts[:, 1] * res])
        if len(pts) >= 3:
            lines.append(Polyline(name=f"boundary-{i}", points=xy, closed=True, solid=True))
        elif len(pts) == 2:
            # A chain one cell thick (cells touching at corners) collapses to a thin wall.
            lines.append(Polyline(name=f"boundary-{i}", points=xy))
    return World(name=Path(yaml_path).stem, polylines=tuple(lines), source=str(yaml_path))
