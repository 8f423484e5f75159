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

Two paths give the same cells. :func:`row_spans` checks every end against the predicate.
:func:`row_block` (the kernels' path) computes sixteen rows at a time, each as one interval
of columns with its front and unseen parts, from per-reading constants (:func:`cone_setup`
of a :class:`Cone`): straight-line code with no division and no fix-up loop, which the
compiler turns into vector instructions. It trusts ``ceil``/``floor`` when every end lies
more than :data:`END_MARGIN` of a column from a cell centre: the rounding of the geometry
is below 1e-9 columns, so no centre can change sides. Other rows (an end within the margin,
a nearly tangent disc, a horizontal cone edge) are marked for :func:`row_spans`.

Span records are ``(row, first_col, last_col, kind)`` with ``kind`` :data:`FRONT` or
:data:`ARC`; columns are inclusive and already clipped to the grid.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

__all__ = [
    "ARC",
    "BLOCK_ROWS",
    "END_MARGIN",
    "FRONT",
    "GEOM_SIZE",
    "G_COS_A",
    "G_COS_B",
    "G_FRONT_INCLUSIVE",
    "G_RMIN",
    "G_R_FRONT",
    "G_R_OUTER",
    "G_SIN_A",
    "G_SIN_B",
    "G_SX",
    "G_SY",
    "MAX_SPANS_PER_ROW",
    "ROW_EMPTY",
    "ROW_EXACT",
    "ROW_FIELDS",
    "ROW_INTERVAL",
    "Cone",
    "cone_row_range",
    "cone_setup",
    "exact_geom",
    "row_block",
    "row_spans",
    "sector_bbox_edges",
]

FRONT = 0
ARC = 1
MAX_SPANS_PER_ROW = 4
# A span end (in columns) this close to a cell centre goes to the exact path; the float64
# rounding of the fast path's geometry is below 1e-9 columns for maps within 1e5 m.
END_MARGIN = 1e-6
ROW_EMPTY = 0
ROW_INTERVAL = 1
ROW_EXACT = 2

# The slots of a cone's scratch array ``geom``: first the cone as row_spans reads it (the
# fields of Cone, in order; :func:`exact_geom` writes them), then the fast path's
# per-reading constants (:func:`cone_setup`).
G_SX, G_SY, G_COS_A, G_SIN_A, G_COS_B, G_SIN_B = range(6)
G_RMIN, G_R_FRONT, G_R_OUTER, G_FRONT_INCLUSIVE = range(6, 10)
_G_U, _G_IR, _G_KA, _G_KB, _G_WEDGE, _G_R2, _G_RF2, _G_RM2, _G_TINY, _G_FAST = range(10, 20)
GEOM_SIZE = 20


class Cone(NamedTuple):
    """One reading's cone in the map frame (metres), as the rasteriser takes it.

    ``a = theta + half`` and ``b = theta - half`` are the edge directions (radians);
    cells with ``s < rmin`` are skipped, ``s < r_front`` (``<=`` when ``front_inclusive``
    is 1.0) are in front, the rest up to ``s <= r_outer`` on the arc.
    """

    sx: float
    sy: float
    cos_a: float
    sin_a: float
    cos_b: float
    sin_b: float
    rmin: float
    r_front: float
    r_outer: float
    front_inclusive: float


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


@numba.njit(cache=True, inline="always")
def sector_bbox_edges(
    sx: float, sy: float, radius: float, edges: tuple[float, float, float, float]
) -> tuple[float, float, float, float]:
    """Tight ``(xmin, ymin, xmax, ymax)`` of the circular sector of a cone of ``radius``
    around ``(sx, sy)``, given ``edges = (cos a, sin a, cos b, sin b)`` of its edge directions
    ``a = theta + half`` and ``b = theta - half``."""
    ca, sa, cb, sb = edges
    xmin = min(sx, sx + radius * cb, sx + radius * ca)
    xmax = max(sx, sx + radius * cb, sx + radius * ca)
    ymin = min(sy, sy + radius * sb, sy + radius * sa)
    ymax = max(sy, sy + radius * sb, sy + radius * sa)
    # The arc reaches an axis-aligned extreme where the wedge holds that axis direction d:
    # cross(b, d) >= 0 and cross(d, a) >= 0 (the wedge is narrower than pi).
    if sb <= 0.0 <= sa:  # +x
        xmax = sx + radius
    if ca <= 0.0 <= cb:  # +y
        ymax = sy + radius
    if sa <= 0.0 <= sb:  # -x
        xmin = sx - radius
    if cb <= 0.0 <= ca:  # -y
        ymin = sy - radius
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
    geom : array, shape (GEOM_SIZE,) or at least (10,)
        The cone, in the slots ``G_SX .. G_FRONT_INCLUSIVE`` (:func:`exact_geom`).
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
    sx, sy = geom[G_SX], geom[G_SY]
    ca, sa, cb, sb = geom[G_COS_A], geom[G_SIN_A], geom[G_COS_B], geom[G_SIN_B]
    rmin, r_front, r_outer = geom[G_RMIN], geom[G_R_FRONT], geom[G_R_OUTER]
    front_inclusive = geom[G_FRONT_INCLUSIVE] > 0.5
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


@numba.njit(cache=True, inline="always")
def exact_geom(cone: Cone, geom: NDArray[np.float64]) -> None:
    """Write ``cone`` into the slots of ``geom`` that :func:`row_spans` reads."""
    geom[G_SX], geom[G_SY] = cone.sx, cone.sy
    geom[G_COS_A], geom[G_SIN_A] = cone.cos_a, cone.sin_a
    geom[G_COS_B], geom[G_SIN_B] = cone.cos_b, cone.sin_b
    geom[G_RMIN], geom[G_R_FRONT] = cone.rmin, cone.r_front
    geom[G_R_OUTER], geom[G_FRONT_INCLUSIVE] = cone.r_outer, cone.front_inclusive


@numba.njit(cache=True, inline="always")
def cone_setup(
    cone: Cone, grid: NDArray[np.float64], rows: int, geom: NDArray[np.float64]
) -> tuple[int, int]:
    """Fill ``geom`` (shape ``(GEOM_SIZE,)``) for ``cone``; return its row range.

    Parameters
    ----------
    cone : Cone
        The reading's cone. The kernels take the edges' cos and sin from the reading's
        parameters (computed once per reading, outside the workers).
    grid : array, shape (3,)
        ``ox, oy, resolution``.
    rows : int
        Number of grid rows.
    geom : array, shape (GEOM_SIZE,)
        Output: the cone as :func:`row_spans` takes it (:func:`exact_geom`), then the
        constants of :func:`row_block`.

    Returns
    -------
    (int, int)
        First and last grid row (clipped, inclusive) that may hold cells of the cone.
    """
    sx, sy = cone.sx, cone.sy
    rmin, r_front, r_outer = cone.rmin, cone.r_front, cone.r_outer
    ox, oy, res = grid[0], grid[1], grid[2]
    ca, sa, cb, sb = cone.cos_a, cone.sin_a, cone.cos_b, cone.sin_b
    exact_geom(cone, geom)
    ir = 1.0 / res
    geom[_G_U] = (sx - ox) * ir - 0.5
    geom[_G_IR] = ir
    # Wedge bounds on the column: dx >= dy * ca / sa when sa > 0 (<= when sa < 0), and
    # dx <= dy * cb / sb when sb > 0 (>= when sb < 0); bit 0/1: a gives lower/upper,
    # bit 2/3: b gives lower/upper. A horizontal edge (sa or sb == 0) takes the exact path.
    fast = sa != 0.0 and sb != 0.0 and r_outer > 0.0
    geom[_G_KA] = ca / sa * ir if sa != 0.0 else 0.0
    geom[_G_KB] = cb / sb * ir if sb != 0.0 else 0.0
    geom[_G_WEDGE] = (1.0 if sa > 0.0 else 2.0) + (8.0 if sb > 0.0 else 4.0)
    rf = max(r_front, rmin)
    geom[_G_R2] = r_outer * r_outer
    geom[_G_RF2] = rf * rf
    geom[_G_RM2] = rmin * rmin
    # A disc whose half chord is under 1e-3 columns is nearly tangent: exact path.
    geom[_G_TINY] = 1e-6 * res * res
    geom[_G_FAST] = 1.0 if fast else 0.0
    # The sector's y extent from the edges' sines (no more trigonometry): the arc reaches
    # sy +- r_outer where the wedge holds the +-y direction. Rounding here moves an end by
    # ~1e-15 m, well inside the row of margin cone_row_range adds on each side.
    ymin = min(sy, sy + r_outer * sa, sy + r_outer * sb)
    ymax = max(sy, sy + r_outer * sa, sy + r_outer * sb)
    if cb >= 0.0 and ca <= 0.0:  # +y lies between the edges (a = theta + half is left)
        ymax = sy + r_outer
    if cb <= 0.0 and ca >= 0.0:
        ymin = sy - r_outer
    return cone_row_range(sy, ymin, ymax, oy, res, rows)


BLOCK_ROWS = 16
ROW_FIELDS = 7


@numba.njit(cache=True, inline="always", error_model="numpy")
def _margin_bad(lo_f: float, hi_f: float, lo_c: float, hi_c: float) -> bool:
    da = lo_c - lo_f
    db = hi_f - hi_c
    return (
        (da <= END_MARGIN)
        | (da >= 1.0 - END_MARGIN)
        | (db <= END_MARGIN)
        | (db >= 1.0 - END_MARGIN)
    )


@numba.njit(cache=True, inline="always", error_model="numpy")
def _block(
    geom: NDArray[np.float64],
    grid: NDArray[np.float64],
    cols: int,
    row0: int,
    out: NDArray[np.int32],
    unseen: bool,
) -> None:
    # One straight-line body per row (selects, no branches), so the compiler turns the
    # loop of BLOCK_ROWS rows into vector instructions; ``unseen`` is a constant at each
    # call, and False drops the third disc where it cannot reach the block.
    oy, res = grid[1], grid[2]
    sy, u, ir = geom[G_SY], geom[_G_U], geom[_G_IR]
    ka, kb = geom[_G_KA], geom[_G_KB]
    wedge = int(geom[_G_WEDGE])
    a_lower = (wedge & 1) != 0
    b_lower = (wedge & 4) != 0
    r2, rf2, rm2, tiny = geom[_G_R2], geom[_G_RF2], geom[_G_RM2], geom[_G_TINY]
    slow = geom[_G_FAST] < 0.5
    cmax = float(cols - 1)
    for k in range(BLOCK_ROWS):
        dy = oy + ((row0 + k) + 0.5) * res - sy
        dy2 = dy * dy
        # The outer disc and the wedge: the row's one interval.
        t = r2 - dy2
        h = math.sqrt(max(t, 0.0)) * ir
        lo_f = u - h
        hi_f = u + h
        wa = u + dy * ka
        wb = u + dy * kb
        lo_f = max(lo_f, wa) if a_lower else lo_f
        hi_f = hi_f if a_lower else min(hi_f, wa)
        lo_f = max(lo_f, wb) if b_lower else lo_f
        hi_f = hi_f if b_lower else min(hi_f, wb)
        lo_c = math.ceil(lo_f)
        hi_c = math.floor(hi_f)
        bad = (t <= tiny) | slow | _margin_bad(lo_f, hi_f, lo_c, hi_c)
        empty = t < -tiny
        lo = int(max(lo_c, 0.0))
        hi = int(min(hi_c, cmax))
        # The front disc: a sub-interval.
        tf = rf2 - dy2
        hf = math.sqrt(max(tf, 0.0)) * ir
        flo_c = math.ceil(u - hf)
        fhi_c = math.floor(u + hf)
        f_absent = tf < -tiny
        f_bad = (not f_absent) & ((tf <= tiny) | _margin_bad(u - hf, u + hf, flo_c, fhi_c))
        flo = max(int(max(flo_c, -1.0)), lo)
        fhi = min(int(min(fhi_c, cmax + 1.0)), hi)
        f_empty = f_absent | (flo > fhi)
        # The unseen disc (s < rmin) inside the front.
        m_bad = False
        m_empty = True
        mlo = mhi = 0
        if unseen:
            tm = rm2 - dy2
            hm = math.sqrt(max(tm, 0.0)) * ir
            mlo_c = math.ceil(u - hm)
            mhi_c = math.floor(u + hm)
            m_absent = f_empty | (tm < -tiny)
            m_bad = (not m_absent) & ((tm <= tiny) | _margin_bad(u - hm, u + hm, mlo_c, mhi_c))
            mlo = max(int(max(mlo_c, -1.0)), flo)
            mhi = min(int(min(mhi_c, cmax + 1.0)), fhi)
            m_empty = m_absent | (mlo > mhi)
        exact = (not empty) & (bad | ((lo <= hi) & (f_bad | m_bad)))
        none = empty | ((not bad) & (lo > hi))
        out[0, k] = ROW_EXACT if exact else (ROW_EMPTY if none else ROW_INTERVAL)
        out[1, k] = lo
        out[2, k] = hi
        out[3, k] = hi + 1 if f_empty else flo
        out[4, k] = hi if f_empty else fhi
        out[5, k] = hi + 1 if m_empty else mlo
        out[6, k] = hi if m_empty else mhi


@numba.njit(cache=True, inline="always", error_model="numpy")
def row_block(
    geom: NDArray[np.float64],
    grid: NDArray[np.float64],
    cols: int,
    row0: int,
    out: NDArray[np.int32],
) -> None:
    """The cone's cells of rows ``row0 .. row0 + BLOCK_ROWS - 1``: intervals, by row.

    Parameters
    ----------
    geom : array, shape (GEOM_SIZE,)
        Filled by :func:`cone_setup`.
    grid : array, shape (3,)
        ``ox, oy, resolution``.
    cols : int
        Number of grid columns.
    row0 : int
        First row of the block; rows past the grid are computed and mean nothing.
    out : array of int32, shape (ROW_FIELDS, BLOCK_ROWS)
        Column ``k`` describes row ``row0 + k``: ``status, first, last, front_first,
        front_last, unseen_first, unseen_last``. ``ROW_EMPTY``: no cell of the row is in
        the cone. ``ROW_INTERVAL``: columns ``first..last`` (clipped, inclusive) hold
        exactly the row's cells of the cone; the unseen cells ``unseen_first..unseen_last``
        (``s < rmin``, not updated; empty as ``last + 1..last``) lie inside the front
        cells ``front_first..front_last`` (empty as ``last + 1..last``), the others are on
        the arc. ``ROW_EXACT``: use :func:`row_spans` (an end within :data:`END_MARGIN` of
        a cell centre, a nearly tangent disc, or a horizontal cone edge).
    """
    # The unseen disc reaches rows with |dy| <= rmin; a block wholly beyond that (with a
    # margin far above rounding) skips it.
    dy_first = grid[1] + (row0 + 0.5) * grid[2] - geom[G_SY]
    dy_last = dy_first + (BLOCK_ROWS - 1) * grid[2]
    reach = geom[G_RMIN] + 1e-3 * grid[2]
    if dy_first > reach or dy_last < -reach:
        _block(geom, grid, cols, row0, out, False)
    else:
        _block(geom, grid, cols, row0, out, True)
