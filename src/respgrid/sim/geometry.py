"""A world compiled to flat arrays: wall segments, point targets and a spatial hash.

Point targets are found from the walls' vertices. Around each vertex the incident walls cut
the plane into wedges; a wedge that is free space (not inside a solid polygon or circle) and
narrower than 180 degrees is a *concave corner*, one wider than 180 degrees a *convex edge*.

- A concave corner within :data:`RIGHT_ANGLE_TOLERANCE` of 90 degrees is a retro-reflector:
  a point target of strength ``R_a R_b`` visible from inside its wedge.
- Any other concave corner is left to the image geometry: its two walls form a two-wall path
  (labelled ``corner``, not ``ghost``).
- A convex edge (and the free end of a wall) diffracts: a point target visible from outside
  the solid part of its wedge.
- A circle is a pole: a point target with a radius.

Wedge directions are stored as unit vectors ``(u1, u2)``, the wedge running
counter-clockwise from ``u1`` to ``u2`` (less than 180 degrees): the free wedge for a corner,
the blocked wedge for an edge (degenerate, ``u1 = u2``, for a wall's free end).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

from respgrid.sim.world import World, check_crossings, wall_segments

__all__ = [
    "CORNER",
    "EDGE",
    "POLE",
    "RIGHT_ANGLE_TOLERANCE",
    "Geometry",
    "HashIndex",
    "Points",
    "SpatialHash",
    "Walls",
    "check_crossings",
    "compile_world",
    "point_in_polygon",
]

CORNER, EDGE, POLE = 0, 1, 2
RIGHT_ANGLE_TOLERANCE = math.radians(3.0)
# Free wedges within 1 degree of 180 are straight continuations: no corner and no edge.
_STRAIGHT = math.radians(1.0)
_SNAP = 1e-6  # vertices closer than this are the same vertex (metres)
PAIR_RIGHT, PAIR_CORNER = 1, 2
# The columns of the point table compile_world builds: position, kind, amplitude, wedge
# (u1x, u1y, u2x, u2y) and the segment (vertices) or shape (poles) the point belongs to.
_T_XY, _T_KIND, _T_REFLECT, _T_WEDGE, _T_OWNER = slice(0, 2), 2, 3, slice(4, 8), 8


# The groups the numba kernels take (one argument each). Flat: numba's parallel loops cannot
# take a named tuple nested in another.


class Walls(NamedTuple):
    """Wall segments: ``seg (S, 4)`` rows ``(ax, ay, bx, by)``, amplitude ``reflect``, rms
    ``rough`` (m), and the concave neighbours ``pair (S, 4)`` with their ``pair_kind``."""

    seg: NDArray[np.float64]
    reflect: NDArray[np.float64]
    rough: NDArray[np.float64]
    pair: NDArray[np.int64]
    pair_kind: NDArray[np.int64]


class Points(NamedTuple):
    """Point targets: ``xy (P, 2)``, ``kind`` (:data:`CORNER`, :data:`EDGE`, :data:`POLE`),
    ``radius`` (m, poles), amplitude ``reflect`` and ``wedge (P, 4)`` (``u1``, ``u2``)."""

    xy: NDArray[np.float64]
    kind: NDArray[np.int64]
    radius: NDArray[np.float64]
    reflect: NDArray[np.float64]
    wedge: NDArray[np.float64]


class SpatialHash(NamedTuple):
    """The lattice (``origin``, square cells of ``cell`` metres, ``ny`` by ``nx``) and the CSR
    lists of the walls and the points that touch each cell (see :class:`HashIndex`)."""

    origin: NDArray[np.float64]
    cell: float
    ny: int
    nx: int
    seg_start: NDArray[np.int64]
    seg_items: NDArray[np.int64]
    seg_cells: NDArray[np.int64]
    pt_start: NDArray[np.int64]
    pt_items: NDArray[np.int64]
    pt_cells: NDArray[np.int64]


class HashIndex(NamedTuple):
    """One CSR list of a :class:`SpatialHash`: the items of cell ``c`` are ``items[start[c]:
    start[c + 1]]``; ``cells (N, 4)`` is each item's cell box ``(r0, c0, r1, c1)``."""

    start: NDArray[np.int64]
    items: NDArray[np.int64]
    cells: NDArray[np.int64]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Geometry:
    """Flat arrays of a world (read-only); see the module docstring.

    ``seg`` is ``(S, 4)`` rows ``(ax, ay, bx, by)``; ``seg_pair`` is ``(S, 4)`` neighbour
    segment indices sharing a concave vertex (-1 padded) and ``seg_pair_kind`` whether that
    vertex is a right angle (1, its two-wall path is the corner target instead) or another
    concave corner (2). Points: ``pt_xy (P, 2)``, ``pt_kind`` (corner 0, edge 1, pole 2),
    ``pt_radius``, ``pt_reflect`` (corner ``R_a R_b``, edge mean ``R``, pole ``R``) and
    ``pt_wedge (P, 4)``. The hash has cells of ``cell`` metres from ``hash_origin``,
    ``hash_shape = (ny, nx)``, and CSR lists of segments and points per cell.
    """

    seg: NDArray[np.float64]
    seg_reflect: NDArray[np.float64]
    seg_rough: NDArray[np.float64]
    seg_shape: NDArray[np.int64]
    seg_pair: NDArray[np.int64]
    seg_pair_kind: NDArray[np.int64]
    pt_xy: NDArray[np.float64]
    pt_kind: NDArray[np.int64]
    pt_radius: NDArray[np.float64]
    pt_reflect: NDArray[np.float64]
    pt_wedge: NDArray[np.float64]
    pt_shape: NDArray[np.int64]
    shape_names: tuple[str, ...]
    cell: float
    hash_origin: NDArray[np.float64]
    hash_shape: tuple[int, int]
    seg_start: NDArray[np.int64]
    seg_items: NDArray[np.int64]
    pt_start: NDArray[np.int64]
    pt_items: NDArray[np.int64]
    seg_cells: NDArray[np.int64]
    pt_cells: NDArray[np.int64]

    def walls(self) -> Walls:
        """The walls, as the kernels take them."""
        return Walls(self.seg, self.seg_reflect, self.seg_rough, self.seg_pair, self.seg_pair_kind)

    def points(self) -> Points:
        """The point targets, as the kernels take them."""
        return Points(self.pt_xy, self.pt_kind, self.pt_radius, self.pt_reflect, self.pt_wedge)

    def hashed(self) -> SpatialHash:
        """The spatial hash, as the kernels take it."""
        ny, nx = self.hash_shape
        return SpatialHash(
            self.hash_origin,
            float(self.cell),
            int(ny),
            int(nx),
            self.seg_start,
            self.seg_items,
            self.seg_cells,
            self.pt_start,
            self.pt_items,
            self.pt_cells,
        )


def point_in_polygon(
    x: NDArray[np.float64], y: NDArray[np.float64], poly: NDArray[np.float64]
) -> NDArray[np.bool_]:
    """Even-odd test of points ``(x, y)`` (any shape) against a closed polygon ``(n, 2)``."""
    inside = np.zeros(np.shape(x), dtype=bool)
    px, py = poly[:, 0], poly[:, 1]
    qx, qy = np.roll(px, -1), np.roll(py, -1)
    for ax, ay, bx, by in zip(px, py, qx, qy, strict=True):
        crosses = (ay > y) != (by > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xi = ax + (y - ay) * (bx - ax) / (by - ay)
        inside ^= crosses & (x < xi)
    return inside


def _split_t_junctions(
    seg: NDArray[np.float64], owner: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Split segments at other segments' end points that lie on their interior."""
    ends = np.vstack([seg[:, :2], seg[:, 2:]])
    out_seg: list[NDArray[np.float64]] = []
    out_owner: list[int] = []
    for i in range(seg.shape[0]):
        ax, ay, bx, by = seg[i]
        dx, dy = bx - ax, by - ay
        length2 = dx * dx + dy * dy
        t = ((ends[:, 0] - ax) * dx + (ends[:, 1] - ay) * dy) / length2
        dist = np.abs((ends[:, 0] - ax) * dy - (ends[:, 1] - ay) * dx) / math.sqrt(length2)
        inner = (
            (dist < _SNAP)
            & (t * math.sqrt(length2) > _SNAP)
            & ((1 - t) * math.sqrt(length2) > _SNAP)
        )
        cuts = np.unique(np.round(t[inner], 12))
        knots = np.concatenate([[0.0], cuts, [1.0]])
        for t0, t1 in itertools.pairwise(knots):
            out_seg.append(np.array([ax + t0 * dx, ay + t0 * dy, ax + t1 * dx, ay + t1 * dy]))
            out_owner.append(int(owner[i]))
    return np.array(out_seg).reshape(-1, 4), np.array(out_owner, dtype=np.int64)


def _solids(world: World) -> list[tuple[NDArray[np.float64], float, float, float, float]]:
    out = []
    for line in world.polylines:
        if line.solid:
            p = line.points
            out.append((p, p[:, 0].min(), p[:, 1].min(), p[:, 0].max(), p[:, 1].max()))
    return out


def _is_free(
    world: World,
    solids: list[tuple[NDArray[np.float64], float, float, float, float]],
    x: float,
    y: float,
) -> bool:
    # Even-odd parity across solids: a loop inside a solid loop (a room inside the walls of
    # a map_server map) is free again.
    inside = False
    for poly, x0, y0, x1, y1 in solids:
        if x0 <= x <= x1 and y0 <= y <= y1 and point_in_polygon(np.array(x), np.array(y), poly):
            inside = not inside
    if inside:
        return False
    return all(math.hypot(x - c.centre[0], y - c.centre[1]) > c.radius for c in world.circles)


def _unit(angle: float) -> tuple[float, float]:
    return (math.cos(angle), math.sin(angle))


def _classify_vertices(
    world: World, seg: NDArray[np.float64], reflect: NDArray[np.float64]
) -> tuple[list[tuple[float, ...]], list[tuple[int, int, int]]]:
    """Point targets ``(x, y, kind, reflect, u1x, u1y, u2x, u2y, segment)`` and concave pairs."""
    incident: dict[tuple[int, int], list[tuple[int, int]]] = {}
    for i in range(seg.shape[0]):
        for end in (0, 1):
            x, y = seg[i, 2 * end], seg[i, 2 * end + 1]
            incident.setdefault((round(x / _SNAP), round(y / _SNAP)), []).append((i, end))
    points: list[tuple[float, ...]] = []
    pairs: list[tuple[int, int, int]] = []
    solids = _solids(world)
    for members in incident.values():
        i0, e0 = members[0]
        vx, vy = seg[i0, 2 * e0], seg[i0, 2 * e0 + 1]
        rays = []
        for i, end in members:
            ox, oy = seg[i, 2 * (1 - end)], seg[i, 2 * (1 - end) + 1]
            rays.append((math.atan2(oy - vy, ox - vx), i))
        rays.sort()
        for k, (alpha, i) in enumerate(rays):
            beta_next, j = rays[(k + 1) % len(rays)]
            beta = (beta_next - alpha) % (2 * math.pi) if len(rays) > 1 else 2 * math.pi
            mid = alpha + 0.5 * beta
            probe = 1e-4
            if not _is_free(world, solids, vx + probe * math.cos(mid), vy + probe * math.sin(mid)):
                continue
            if beta < math.pi - _STRAIGHT:
                if abs(beta - 0.5 * math.pi) <= RIGHT_ANGLE_TOLERANCE:
                    u1, u2 = _unit(alpha), _unit(beta_next)
                    points.append((vx, vy, CORNER, reflect[i] * reflect[j], *u1, *u2, i))
                    pairs.append((i, j, PAIR_RIGHT))
                else:
                    pairs.append((i, j, PAIR_CORNER))
            elif beta > math.pi + _STRAIGHT:
                # The blocked wedge runs from the wedge's end round to its start.
                u1, u2 = _unit(beta_next), _unit(alpha)
                mean_r = 0.5 * (reflect[i] + reflect[j])
                points.append((vx, vy, EDGE, mean_r, *u1, *u2, i))
    return points, pairs


def _hash(
    boxes: NDArray[np.float64], origin: NDArray[np.float64], cell: float, shape: tuple[int, int]
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """CSR lists of the items whose bounding boxes ``(N, 4)`` touch each cell, and each
    item's cell box ``(r0, c0, r1, c1)`` (a query takes an item only at the first cell of
    the overlap, so that it sees each item once)."""
    ny, nx = shape
    buckets: list[list[int]] = [[] for _ in range(nx * ny)]
    cells = np.zeros((boxes.shape[0], 4), dtype=np.int64)
    for k, (x0, y0, x1, y1) in enumerate(boxes):
        c0 = max(0, int((x0 - origin[0]) // cell))
        c1 = min(nx - 1, int((x1 - origin[0]) // cell))
        r0 = max(0, int((y0 - origin[1]) // cell))
        r1 = min(ny - 1, int((y1 - origin[1]) // cell))
        cells[k] = (r0, c0, r1, c1)
        for r in range(r0, r1 + 1):
            for c in range(c0, c1 + 1):
                buckets[r * nx + c].append(k)
    start = np.zeros(nx * ny + 1, dtype=np.int64)
    start[1:] = np.cumsum([len(b) for b in buckets])
    items = np.array([k for b in buckets for k in b], dtype=np.int64)
    return start, items, cells


def compile_world(world: World) -> Geometry:
    """Compile a world's surfaces to the arrays the echo and truth kernels use."""
    seg, owner = wall_segments(world)
    seg, owner = _split_t_junctions(seg, owner) if seg.shape[0] else (seg, owner)
    materials = [world.materials[line.material] for line in world.polylines]
    reflect = np.array([materials[o].reflection for o in owner], dtype=np.float64)
    rough = np.array([materials[o].roughness for o in owner], dtype=np.float64)
    points, pairs = _classify_vertices(world, seg, reflect)
    n_lines = len(world.polylines)
    for k, c in enumerate(world.circles):
        r = world.materials[c.material].reflection
        points.append((c.centre[0], c.centre[1], POLE, r, 0.0, 0.0, 0.0, 0.0, n_lines + k))
    table = np.array(points, dtype=np.float64).reshape(-1, 9)
    radius = np.zeros(table.shape[0])
    poles = table[:, _T_KIND] == POLE
    radius[poles] = [c.radius for c in world.circles]
    pt_shape = table[:, _T_OWNER].astype(np.int64)  # poles: their shape; vertices: a segment
    pt_shape[~poles] = owner[pt_shape[~poles]]
    seg_pair = np.full((seg.shape[0], 4), -1, dtype=np.int64)
    seg_pair_kind = np.zeros((seg.shape[0], 4), dtype=np.int64)
    fill = np.zeros(seg.shape[0], dtype=np.int64)
    for i, j, kind in pairs:
        for a, b in ((i, j), (j, i)):
            if fill[a] < 4:
                seg_pair[a, fill[a]] = b
                seg_pair_kind[a, fill[a]] = kind
                fill[a] += 1
    xmin, ymin, xmax, ymax = world.bounds
    extent = max(xmax - xmin, ymax - ymin, 1e-3)
    cell = max(0.5, extent / 96.0)
    origin = np.array([xmin - cell, ymin - cell])
    shape = (int((ymax - origin[1]) // cell) + 2, int((xmax - origin[0]) // cell) + 2)
    # Bounding boxes (x0, y0, x1, y1) of the walls and of the point targets.
    seg_boxes = np.column_stack(
        [np.minimum(seg[:, :2], seg[:, 2:]), np.maximum(seg[:, :2], seg[:, 2:])]
    )
    xy = table[:, _T_XY]
    pt_boxes = np.column_stack([xy - radius[:, None], xy + radius[:, None]])
    seg_start, seg_items, seg_cells = _hash(seg_boxes, origin, cell, shape)
    pt_start, pt_items, pt_cells = _hash(pt_boxes, origin, cell, shape)
    names = tuple(line.name for line in world.polylines) + tuple(c.name for c in world.circles)
    arrays = {
        "seg": np.ascontiguousarray(seg, dtype=np.float64),
        "seg_reflect": reflect,
        "seg_rough": rough,
        "seg_shape": owner,
        "seg_pair": seg_pair,
        "seg_pair_kind": seg_pair_kind,
        "pt_xy": np.ascontiguousarray(xy),
        "pt_kind": table[:, _T_KIND].astype(np.int64),
        "pt_radius": radius,
        "pt_reflect": np.ascontiguousarray(table[:, _T_REFLECT]),
        "pt_wedge": np.ascontiguousarray(table[:, _T_WEDGE]),
        "pt_shape": pt_shape,
        "hash_origin": origin,
        "seg_start": seg_start,
        "seg_items": seg_items,
        "pt_start": pt_start,
        "pt_items": pt_items,
        "seg_cells": seg_cells,
        "pt_cells": pt_cells,
    }
    for value in arrays.values():
        value.setflags(write=False)
    return Geometry(shape_names=names, cell=cell, hash_shape=shape, **arrays)
