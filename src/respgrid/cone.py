"""Rasterise a sonar cone into row spans of cells (numba kernels).

A reading's cone is the circular sector around the beam axis (half-angle ``beam/2``) up
to the outer radius (``r + tol``, or ``max_range`` for a no-echo reading). A cell belongs
to it when its *centre* lies in the sector. Along one grid row the sector is an interval
(the sector is convex because ``beam < pi``), and the distance to the sensor is convex in
the column, so every row splits into at most four spans::

    arc | front | (nearer than min_range: skipped) | front | arc

Each span is computed from the geometry (a square root and two half-planes), then its
ends are checked against the exact cell predicate, so a span never includes a cell whose
centre is outside the cone and never misses one inside it. The cost of a reading is
proportional to the rows and cells it touches, never to the size of the map.

Span records are ``(row, first_col, last_col, kind)`` with ``kind`` :data:`FRONT` or
:data:`ARC`; columns are inclusive and already clipped to the grid.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ARC",
    "FRONT",
    "MAX_SPANS_PER_ROW",
    "clipped_flags",
    "cone_row_range",
    "row_spans",
    "sector_bbox",
]

FRONT = 0
ARC = 1
MAX_SPANS_PER_ROW = 4


@numba.njit(cache=True, inline="always")
def _in_wedge(dx: float, dy: float, ca: float, sa: float, cb: float, sb: float) -> bool:
    # Counter-clockwise of the right edge (angle theta - half) and clockwise of the left
    # edge (theta + half): the intersection of two half-planes is the wedge since half < pi/2.
    return (cb * dy - sb * dx >= 0.0) and (dx * sa - dy * ca >= 0.0)


@numba.njit(cache=True, inline="always")
def _disc_cols(
    rho2: float, inclusive: bool, dy: float, sx: float, ox: float, res: float
) -> tuple[int, int]:
    """Columns whose centres satisfy ``dx^2 + dy^2 < rho2`` (``<=`` if inclusive), unclipped."""
    dy2 = dy * dy
    if dy2 > rho2 or (dy2 == rho2 and not inclusive):
        return 1, 0
    hx = math.sqrt(rho2 - dy2)
    a = math.ceil((sx - hx - ox) / res - 0.5)
    b = math.floor((sx + hx - ox) / res - 0.5)
    # Fix the ends against the exact predicate (the square root may round either way).
    for _ in range(4):
        dx = ox + (a + 0.5) * res - sx
        d2 = dx * dx + dy2
        if d2 < rho2 or (inclusive and d2 == rho2):
            dx = ox + (a - 0.5) * res - sx
            d2 = dx * dx + dy2
            if d2 < rho2 or (inclusive and d2 == rho2):
                a -= 1
            else:
                break
        else:
            a += 1
    for _ in range(4):
        dx = ox + (b + 0.5) * res - sx
        d2 = dx * dx + dy2
        if d2 < rho2 or (inclusive and d2 == rho2):
            dx = ox + (b + 1.5) * res - sx
            d2 = dx * dx + dy2
            if d2 < rho2 or (inclusive and d2 == rho2):
                b += 1
            else:
                break
        else:
            b -= 1
    return a, b


@numba.njit(cache=True)
def sector_bbox(
    sx: float, sy: float, theta: float, half: float, radius: float
) -> tuple[float, float, float, float]:
    """Tight ``(xmin, ymin, xmax, ymax)`` of the circular sector of a cone."""
    xmin = xmax = sx
    ymin = ymax = sy
    for ang in (theta - half, theta + half):
        px = sx + radius * math.cos(ang)
        py = sy + radius * math.sin(ang)
        xmin = min(xmin, px)
        xmax = max(xmax, px)
        ymin = min(ymin, py)
        ymax = max(ymax, py)
    # The arc reaches an axis-aligned extreme where it contains angle k * pi/2.
    for k in range(4):
        ang = k * 0.5 * math.pi
        diff = (ang - theta + math.pi) % (2.0 * math.pi) - math.pi
        if abs(diff) <= half:
            xmin = min(xmin, sx + radius * math.cos(ang))
            xmax = max(xmax, sx + radius * math.cos(ang))
            ymin = min(ymin, sy + radius * math.sin(ang))
            ymax = max(ymax, sy + radius * math.sin(ang))
    return xmin, ymin, xmax, ymax


@numba.njit(cache=True)
def cone_row_range(
    sy: float, ymin: float, ymax: float, oy: float, res: float, rows: int
) -> tuple[int, int]:
    """Grid rows (clipped, inclusive) whose centres lie within ``[ymin, ymax]``."""
    r0 = max(math.ceil((ymin - oy) / res - 0.5) - 1, 0)
    r1 = min(math.floor((ymax - oy) / res - 0.5) + 1, rows - 1)
    return r0, r1


@numba.njit(cache=True)
def row_spans(
    row: int,
    geom: NDArray[np.float64],
    grid: NDArray[np.float64],
    cols: int,
    out: NDArray[np.int64],
    k: int,
) -> int:
    """Append the spans of one grid row of one cone to ``out`` from index ``k``.

    Parameters
    ----------
    row : int
        Grid row.
    geom : array, shape (10,)
        ``sx, sy, cos(a), sin(a), cos(b), sin(b), rmin, r_front, r_outer, front_inclusive``
        with ``a = theta + half`` and ``b = theta - half`` the cone's edges (radians);
        cells with ``s < rmin`` are skipped, ``s < r_front`` (``<=`` when front_inclusive
        is 1) are in front, the rest up to ``s <= r_outer`` on the arc.
    grid : array, shape (3,)
        ``ox, oy, resolution``.
    cols : int
        Number of grid columns.
    out : array of int64, shape (M, 4)
        Span records ``row, first_col, last_col, kind``.
    k : int
        Index of the first free record.

    Returns
    -------
    int
        Index of the first free record after this row.
    """
    sx, sy = geom[0], geom[1]
    ca, sa, cb, sb = geom[2], geom[3], geom[4], geom[5]
    rmin, r_front, r_outer = geom[6], geom[7], geom[8]
    front_inclusive = geom[9] > 0.5
    ox, oy, res = grid[0], grid[1], grid[2]
    dy = oy + (row + 0.5) * res - sy
    # Outer disc, then the two half-planes as bounds on dx.
    lo, hi = _disc_cols(r_outer * r_outer, True, dy, sx, ox, res)
    if lo > hi:
        return k
    # Bounds on dx from the wedge, in column units, then exact fix-up at both ends.
    dx_lo = -math.inf
    dx_hi = math.inf
    if sb > 0.0:
        dx_hi = min(dx_hi, cb * dy / sb)
    elif sb < 0.0:
        dx_lo = max(dx_lo, cb * dy / sb)
    elif cb * dy < 0.0:
        return k
    if sa > 0.0:
        dx_lo = max(dx_lo, ca * dy / sa)
    elif sa < 0.0:
        dx_hi = min(dx_hi, ca * dy / sa)
    elif ca * dy > 0.0:
        return k
    if dx_lo > -math.inf:
        lo = max(lo, math.ceil((sx + dx_lo - ox) / res - 0.5) - 1)
    if dx_hi < math.inf:
        hi = min(hi, math.floor((sx + dx_hi - ox) / res - 0.5) + 1)
    lo = max(lo, 0)
    hi = min(hi, cols - 1)
    while lo <= hi and not _in_wedge(ox + (lo + 0.5) * res - sx, dy, ca, sa, cb, sb):
        lo += 1
    while hi >= lo and not _in_wedge(ox + (hi + 0.5) * res - sx, dy, ca, sa, cb, sb):
        hi -= 1
    if lo > hi:
        return k
    # Nested distance intervals: skipped (s < rmin) inside front (s < r_front).
    m_lo, m_hi = _disc_cols(rmin * rmin, False, dy, sx, ox, res)
    rf = max(r_front, rmin)
    f_lo, f_hi = _disc_cols(rf * rf, front_inclusive and rf == r_front, dy, sx, ox, res)
    if f_lo > f_hi:
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = row, lo, hi, ARC
        return k + 1
    # Arc left of the front interval.
    a_end = min(hi, f_lo - 1)
    if lo <= a_end:
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = row, lo, a_end, ARC
        k += 1
    front_lo = max(lo, f_lo)
    front_hi = min(hi, f_hi)
    if front_lo <= front_hi:
        if m_lo > m_hi:
            out[k, 0], out[k, 1], out[k, 2], out[k, 3] = row, front_lo, front_hi, FRONT
            k += 1
        else:
            left_end = min(front_hi, m_lo - 1)
            if front_lo <= left_end:
                out[k, 0], out[k, 1], out[k, 2], out[k, 3] = row, front_lo, left_end, FRONT
                k += 1
            right_start = max(front_lo, m_hi + 1)
            if right_start <= front_hi:
                out[k, 0], out[k, 1], out[k, 2], out[k, 3] = row, right_start, front_hi, FRONT
                k += 1
    a_start = max(lo, f_hi + 1)
    if a_start <= hi:
        out[k, 0], out[k, 1], out[k, 2], out[k, 3] = row, a_start, hi, ARC
        k += 1
    return k


@numba.njit(cache=True)
def clipped_flags(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    theta: NDArray[np.float64],
    half: NDArray[np.float64],
    radius: NDArray[np.float64],
    bounds: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Whether each reading's sector reaches beyond ``bounds = (xmin, ymin, xmax, ymax)``."""
    out = np.zeros(x.shape[0], dtype=np.bool_)
    for i in range(x.shape[0]):
        xmin, ymin, xmax, ymax = sector_bbox(x[i], y[i], theta[i], half[i], radius[i])
        out[i] = xmin < bounds[0] or ymin < bounds[1] or xmax > bounds[2] or ymax > bounds[3]
    return out
