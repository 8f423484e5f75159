"""The kernels' numpy twin: what a cold start runs instead of compiling (docs/performance.md).

A kernel variant compiles in seconds (numba's typing and inlining, about 8 s of CPU for
one update variant), and a first ``respgrid build`` of a small log would spend most of its
time there. These functions compute what the compiled kernels compute, bit for bit, with
numpy and nothing to compile; :mod:`respgrid.fusion.dispatch` chooses them for the first
readings a variant sees in a process when it is neither compiled nor in numba's cache.
35-80 times slower than the compiled kernels (W1: 60-130 us per reading), so they serve
small batches only.

Why the bits agree (``tests/fusion/test_numpy_path.py`` checks it):

- *The cells.* The kernels' cells are those of :func:`respgrid.core.cone.row_spans` on the
  rows :func:`~respgrid.core.cone.cone_setup` gives (the fast path,
  :func:`~respgrid.core.cone.row_block`, equals it: ``tests/test_cone.py``). Here the same
  steps run on every row of a chunk of cones at once, in the same float64 expressions:
  ``_disc_cols``'s estimate and its four fix-up steps at each end, the wedge's bounds and
  the loops that trim the ends, then the arc, front and unseen spans. Not the cell
  predicate over a box: at a tie ``_disc_cols`` can leave out a cell the predicate holds
  (docs/performance.md, "Cold start").
- *The values.* Each cell of a cone takes one float32 operation per reading, in reading
  order, as in the kernels: the float32 delta added (``np.add.at``, which applies repeated
  indices one after another), or the float32 evidence ``1 / s`` of
  :func:`respgrid.fusion.kernels._evidence` (the same float32 steps) kept when larger.
- *The packing.* The parameter row of :func:`respgrid.fusion.kernels.pack_reading`: the same
  tests, and ``math.cos``/``math.sin`` of each reading's angle (the C library's, which the
  compiled kernels call too; numpy's vectorised ``cos`` may differ in the last bit) and its
  direction bin by :func:`respgrid.core.grid.direction_bin`'s one formula.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import direction_bin
from respgrid.core.params import (
    BIN,
    COS_A,
    COS_B,
    D_ARC,
    D_FRONT,
    FRONT_INCLUSIVE,
    HALF,
    M_COS_HALF,
    M_D_FRONT,
    M_HALF,
    M_IGNORE_NO_ECHO,
    M_RMAX,
    M_RMIN,
    M_SIN_HALF,
    M_TOL,
    R_FRONT,
    R_OUTER,
    RMIN,
    SIN_A,
    SIN_B,
    THETA,
    T,
    X,
    Y,
)
from respgrid.fusion.kernels import (
    BAD_POSE,
    BAD_RANGE,
    BAD_TIME,
    BAYES,
    DEMPSTER_SHAFER,
    IGNORED,
    KEPT,
    Layers,
    Models,
    PackGrid,
    ReadingArrays,
    State,
)

__all__ = ["apply_rows", "count_beyond", "fill_params", "pack_statuses"]


# Readings whose cone rows are computed together, and cells applied together: a few MB.
_CHUNK_READINGS = 256
_CHUNK_CELLS = 1 << 19


def apply_rows(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: State,
    layers: Layers,
) -> None:
    """:func:`respgrid.fusion.kernels.apply_serial` in numpy: the same state, bit for bit.

    Parameters are those of :func:`~respgrid.fusion.kernels.apply_serial`.
    """
    ox, oy, res = (float(v) for v in grid[:3])
    shape = state.a.shape
    flat = _Flat(
        _flat(state.a),
        _flat(state.b),
        _flat(layers.coverage) if layers.use_coverage else None,
        _flat(layers.hits) if layers.use_hits else None,
    )
    for start in range(0, params.shape[0], _CHUNK_READINGS):
        chunk = params[start : start + _CHUNK_READINGS]
        spans = _spans(chunk, (ox, oy, res), shape[1], shape[2])
        for cells in _cells(spans, _CHUNK_CELLS):
            _update(method, chunk, (ox, oy, res), shape, cells, flat)


class _Flat(NamedTuple):
    """The layers, flat views (``None``: not written)."""

    a: NDArray[np.float32]
    b: NDArray[np.float32]
    coverage: NDArray[np.uint8] | None
    hits: NDArray[np.uint32] | None


class _Spans(NamedTuple):
    """Every row of a chunk's cones, in reading order: the reading (its index in the chunk)
    and the row, each ``(R,)``, and the row's spans, ``(R, 4)``: first and last column
    (empty when first > last), front or not (arc), as :func:`respgrid.core.cone.row_spans`
    writes them."""

    reading: NDArray[np.int64]
    row: NDArray[np.int64]
    first: NDArray[np.int64]
    last: NDArray[np.int64]
    front: NDArray[np.bool_]


class _Cells(NamedTuple):
    """Cells in the order the kernels update them: reading, row, column and front, each
    ``(C,)``."""

    reading: NDArray[np.int64]
    row: NDArray[np.int64]
    col: NDArray[np.int64]
    front: NDArray[np.bool_]


def _flat(layer: NDArray[Any]) -> NDArray[Any]:
    view = layer.view()
    view.shape = (layer.size,)  # raises rather than copy: the kernels' layers are contiguous
    return view


_INT64_MIN = -(2.0**63)


def _to_int(v: NDArray[np.float64]) -> NDArray[np.int64]:
    """Whole floats as int64, as the compiled code converts them: out of range or NaN gives
    the x86 conversion's ``INT64_MIN``, and no warning."""
    with np.errstate(invalid="ignore"):
        inside = np.abs(v) < 2.0**63
    return np.where(inside, v, _INT64_MIN).astype(np.int64)


def _disc(
    rho2: NDArray[np.float64],
    inclusive: NDArray[np.bool_],
    dy2: NDArray[np.float64],
    sx: NDArray[np.float64],
    origin_res: tuple[float, float],
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """``respgrid.core.cone._disc_cols`` for every row: its estimate and its four fix-up
    steps at each end, row by row; ``(1, 0)`` where the disc misses the row."""
    ox, res = origin_res
    empty = (dy2 > rho2) | ((dy2 == rho2) & ~inclusive)
    hx = np.sqrt(np.where(empty, 0.0, rho2 - dy2))
    a = _to_int(np.ceil((sx - hx - ox) / res - 0.5))
    b = _to_int(np.floor((sx + hx - ox) / res - 0.5))

    def holds(col: NDArray[np.int64], half: float) -> NDArray[np.bool_]:
        dx = ox + (col + half) * res - sx
        d2 = dx * dx + dy2
        return np.asarray((d2 < rho2) | (inclusive & (d2 == rho2)))

    active = ~empty
    for _ in range(4):
        here, left = holds(a, 0.5), holds(a, -0.5)
        a = a - (active & here & left) + (active & ~here)
        active &= ~here | left
    active = ~empty
    for _ in range(4):
        here, right = holds(b, 0.5), holds(b, 1.5)
        b = b + (active & here & right) - (active & ~here)
        active &= ~here | right
    return np.where(empty, 1, a), np.where(empty, 0, b)


def _row_ranges(
    params: NDArray[np.float64], oy: float, res: float, rows: int
) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Each cone's rows as ``respgrid.core.cone.cone_setup`` finds them."""
    sy, r_outer = params[:, Y], params[:, R_OUTER]
    ca, sa, cb, sb = params[:, COS_A], params[:, SIN_A], params[:, COS_B], params[:, SIN_B]
    ya, yb = sy + r_outer * sa, sy + r_outer * sb
    ymin = np.minimum(np.minimum(sy, ya), yb)
    ymax = np.maximum(np.maximum(sy, ya), yb)
    ymax = np.where((cb >= 0.0) & (ca <= 0.0), sy + r_outer, ymax)
    ymin = np.where((cb <= 0.0) & (ca >= 0.0), sy - r_outer, ymin)
    r0 = np.maximum(_to_int(np.ceil((ymin - oy) / res - 0.5)) - 1, 0)
    r1 = np.minimum(_to_int(np.floor((ymax - oy) / res - 0.5)) + 1, rows - 1)
    return r0, r1


def _spans(
    params: NDArray[np.float64], grid: tuple[float, float, float], rows: int, cols: int
) -> _Spans:
    """``respgrid.core.cone.row_spans`` of every row of every cone in ``params``, the rows
    of a cone those the kernels walk (:func:`_row_ranges`)."""
    ox, oy, res = grid
    r0, r1 = _row_ranges(params, oy, res, rows)
    count = np.maximum(r1 - r0 + 1, 0)
    reading = np.repeat(np.arange(params.shape[0]), count)
    row = r0[reading] + (np.arange(reading.size) - np.repeat(np.cumsum(count) - count, count))
    p = params[reading]
    sx, sy = p[:, X], p[:, Y]
    ca, sa, cb, sb = p[:, COS_A], p[:, SIN_A], p[:, COS_B], p[:, SIN_B]
    rmin, r_front, r_outer = p[:, RMIN], p[:, R_FRONT], p[:, R_OUTER]
    dy = oy + (row + 0.5) * res - sy
    dy2 = dy * dy
    at = (ox, res)
    lo, hi = _disc(r_outer * r_outer, np.ones(row.size, dtype=bool), dy2, sx, at)
    # The wedge's bounds on dx, then the ends fixed against its half-planes.
    with np.errstate(divide="ignore", invalid="ignore"):
        qb = cb * dy / sb
        qa = ca * dy / sa
    none = (lo > hi) | ((sb == 0.0) & (cb * dy < 0.0)) | ((sa == 0.0) & (ca * dy > 0.0))
    dx_lo = np.where(sb < 0.0, qb, -np.inf)
    dx_hi = np.where(sb > 0.0, qb, np.inf)
    dx_lo = np.where(sa > 0.0, np.maximum(dx_lo, qa), dx_lo)
    dx_hi = np.where(sa < 0.0, np.minimum(dx_hi, qa), dx_hi)
    bound_lo = dx_lo > -np.inf
    bound_hi = dx_hi < np.inf
    lo_w = _to_int(np.ceil((sx + np.where(bound_lo, dx_lo, 0.0) - ox) / res - 0.5)) - 1
    hi_w = _to_int(np.floor((sx + np.where(bound_hi, dx_hi, 0.0) - ox) / res - 0.5)) + 1
    lo = np.maximum(np.where(bound_lo, np.maximum(lo, lo_w), lo), 0)
    hi = np.minimum(np.where(bound_hi, np.minimum(hi, hi_w), hi), cols - 1)
    wedge = (ox, res, sx, dy, (ca, sa, cb, sb))
    lo = _trim(lo, hi, ~none, wedge, 1)
    hi = _trim(hi, lo, ~none, wedge, -1)
    none |= lo > hi
    m_lo, m_hi = _disc(rmin * rmin, np.zeros(row.size, dtype=bool), dy2, sx, at)
    rf = np.maximum(r_front, rmin)
    inclusive = (p[:, FRONT_INCLUSIVE] > 0.5) & (rf == r_front)
    f_lo, f_hi = _disc(rf * rf, inclusive, dy2, sx, at)
    f_empty = f_lo > f_hi
    m_empty = m_lo > m_hi
    front_lo, front_hi = np.maximum(lo, f_lo), np.minimum(hi, f_hi)
    first = np.stack(
        [
            lo,
            front_lo,
            np.where(m_empty, 1, np.maximum(front_lo, m_hi + 1)),
            np.maximum(lo, f_hi + 1),
        ],
        axis=1,
    )
    last = np.stack(
        [
            np.where(f_empty, hi, np.minimum(hi, f_lo - 1)),
            np.where(m_empty, front_hi, np.minimum(front_hi, m_lo - 1)),
            np.where(m_empty, 0, front_hi),
            hi,
        ],
        axis=1,
    )
    # Only the arc span lo..hi where the front disc misses the row; nothing where the
    # cone does.
    last[:, 1:] = np.where(f_empty[:, None], -1, last[:, 1:])
    first[:, 1:] = np.where(f_empty[:, None], 0, first[:, 1:])
    last = np.where(none[:, None], -1, last)
    first = np.where(none[:, None], 0, first)
    front = np.broadcast_to(np.array([False, True, True, False]), first.shape)
    return _Spans(reading, row, first, last, front)


def _trim(
    end: NDArray[np.int64],
    other: NDArray[np.int64],
    live: NDArray[np.bool_],
    wedge: tuple[Any, ...],
    step: int,
) -> NDArray[np.int64]:
    """row_spans's loops that move an end of a row (``step`` 1: the first column, -1: the
    last) inward while its cell is outside the wedge."""
    ox, res, sx, dy, (ca, sa, cb, sb) = wedge
    end = end.copy()
    todo = np.flatnonzero(live)
    while todo.size:
        e = end[todo]
        dx = ox + (e + 0.5) * res - sx[todo]
        d = dy[todo]
        inside = (cb[todo] * d - sb[todo] * dx >= 0.0) & (dx * sa[todo] - d * ca[todo] >= 0.0)
        ordered = e <= other[todo] if step > 0 else e >= other[todo]
        move = ordered & ~inside
        todo = todo[move]
        end[todo] += step
    return end


def _cells(spans: _Spans, most: int) -> Iterator[_Cells]:
    """The spans' cells in order (reading, row, span, column), at most about ``most`` at a
    time."""
    length = np.maximum(spans.last - spans.first + 1, 0).reshape(-1)
    first = spans.first.reshape(-1)
    front = spans.front.reshape(-1)
    row_of = np.repeat(np.arange(spans.row.size), 4)
    ends = np.cumsum(length)
    begin = 0
    while begin < length.size:
        stop = int(np.searchsorted(ends, ends[begin - 1] + most if begin else most, "right"))
        stop = max(stop, begin + 1)
        part = slice(begin, stop)
        n = length[part]
        which = np.repeat(np.arange(begin, stop), n)
        offset = np.arange(which.size) - np.repeat(np.cumsum(n) - n, n)
        rows = row_of[which]
        yield _Cells(spans.reading[rows], spans.row[rows], first[which] + offset, front[which])
        begin = stop


def _update(
    method: int,
    params: NDArray[np.float64],
    grid: tuple[float, float, float],
    shape: tuple[int, ...],
    cells: _Cells,
    flat: _Flat,
) -> None:
    """The rule's update of ``cells`` (one per reading, in order; ``np.add.at`` applies
    repeated indices one after another), and the optional layers."""
    _, rows, cols = shape
    b = params[cells.reading, BIN].astype(np.int64)
    where = (b * rows + cells.row) * cols + cells.col
    arc = ~cells.front
    if method == BAYES:
        delta = np.where(
            cells.front,
            params[cells.reading, D_FRONT].astype(np.float32),
            params[cells.reading, D_ARC].astype(np.float32),
        )
        np.add.at(flat.a, where, delta)
    elif method == DEMPSTER_SHAFER:
        np.add.at(flat.a, where[arc], params[cells.reading[arc], D_ARC].astype(np.float32))
        front = cells.front
        np.add.at(flat.b, where[front], params[cells.reading[front], D_FRONT].astype(np.float32))
    else:
        ev = _evidence(params, grid, cells)
        np.maximum.at(flat.a, where[arc], ev[arc])
        np.maximum.at(flat.b, where[cells.front], ev[cells.front])
    if flat.coverage is not None:
        byte = ((b >> 3) * rows + cells.row) * cols + cells.col
        np.bitwise_or.at(flat.coverage, byte, (1 << (b & 7)).astype(np.uint8))
    if flat.hits is not None:
        np.add.at(flat.hits, cells.row * cols + cells.col, np.uint32(1))


def _evidence(
    params: NDArray[np.float64], grid: tuple[float, float, float], cells: _Cells
) -> NDArray[np.float32]:
    """Eq. 24-25 for each cell as :func:`respgrid.fusion.kernels._evidence` computes it:
    in column units and float32, from the sensor's column ``u = ui + fu`` (``ui`` whole)
    and the row's squared offset in columns, rounded to float32."""
    ox, oy, res = grid
    ir = 1.0 / res
    sensor = params[cells.reading]
    u = (sensor[:, X] - ox) * ir - 0.5
    ui = np.floor(u)
    fu = (u - ui).astype(np.float32)
    dxc = (cells.col - ui.astype(np.int64)).astype(np.float32) - fu
    dyc = (oy + (cells.row + 0.5) * res - sensor[:, Y]) * ir
    dyc2 = (dyc * dyc).astype(np.float32)
    return np.asarray(np.float32(ir) / np.sqrt(dxc * dxc + dyc2), dtype=np.float32)


def _beyond(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    radius: NDArray[np.float64],
    edges: tuple[NDArray[np.float64], ...],
    bounds: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Which cones' sector boxes (:func:`respgrid.core.cone.sector_bbox_edges`, vectorised)
    reach beyond ``xmin, ymin, xmax, ymax``."""
    ca, sa, cb, sb = edges
    ex_b, ex_a = x + radius * cb, x + radius * ca
    ey_b, ey_a = y + radius * sb, y + radius * sa
    xmin = np.minimum(np.minimum(x, ex_b), ex_a)
    xmax = np.maximum(np.maximum(x, ex_b), ex_a)
    ymin = np.minimum(np.minimum(y, ey_b), ey_a)
    ymax = np.maximum(np.maximum(y, ey_b), ey_a)
    xmax = np.where((sb <= 0.0) & (sa >= 0.0), x + radius, xmax)
    ymax = np.where((ca <= 0.0) & (cb >= 0.0), y + radius, ymax)
    xmin = np.where((sa <= 0.0) & (sb >= 0.0), x - radius, xmin)
    ymin = np.where((cb <= 0.0) & (ca >= 0.0), y - radius, ymin)
    return np.asarray(
        (xmin < bounds[0]) | (ymin < bounds[1]) | (xmax > bounds[2]) | (ymax > bounds[3])
    )


def count_beyond(params: NDArray[np.float64], bounds: NDArray[np.float64]) -> int:
    """:func:`respgrid.fusion.kernels.count_beyond` in numpy."""
    edges = (params[:, COS_A], params[:, SIN_A], params[:, COS_B], params[:, SIN_B])
    beyond = _beyond(params[:, X], params[:, Y], params[:, R_OUTER], edges, bounds)
    return int(np.count_nonzero(beyond))


def pack_statuses(
    readings: ReadingArrays, models: Models, forget: bool
) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """What :func:`respgrid.fusion.kernels.pack_reading` does with each reading
    (:data:`~respgrid.fusion.kernels.KEPT` or why not, int64 ``(N,)``) and each reading's
    model row, ``(N, len(MODEL_COLUMNS))``; ``forget``: the rows carry times."""
    xs, ys, ths, rs, ts, _ = readings
    count = xs.shape[0]
    of = models.of if models.of.shape[0] else np.zeros(count, dtype=np.int64)
    model = models.rows[of]
    times = ts if ts.shape[0] else np.full(count, math.nan)
    with np.errstate(invalid="ignore"):
        no_echo = rs >= model[:, M_RMAX]
        bad_range = np.isnan(rs) | (rs < 0.0) | (rs < model[:, M_RMIN])
    status = np.full(count, KEPT, dtype=np.int64)
    # In pack_reading's order of tests: the first failing one names the reading's status.
    status[no_echo & (model[:, M_IGNORE_NO_ECHO] > 0.5)] = IGNORED
    if forget:
        status[~np.isfinite(times)] = BAD_TIME
    status[bad_range] = BAD_RANGE
    status[~(np.isfinite(xs) & np.isfinite(ys) & np.isfinite(ths))] = BAD_POSE
    return status, model


def fill_params(
    readings: ReadingArrays, models: Models, grid: PackGrid, out: NDArray[np.float64]
) -> tuple[int, int]:
    """:func:`respgrid.fusion.kernels.fill_params` in numpy: the same rows, bit for bit, and
    the same ``(kept, clipped)``."""
    forget = out.shape[1] > T
    status, model = pack_statuses(readings, models, forget)
    keep = status == KEPT
    kept = int(np.count_nonzero(keep))
    if kept == 0:
        return 0, 0
    xs, ys, ths, rs, ts, arc = (a[keep] if a.shape[0] else a for a in readings)
    model = model[keep]
    rows = out[:kept]
    no_echo = rs >= model[:, M_RMAX]
    rows[:, X], rows[:, Y], rows[:, THETA] = xs, ys, ths
    rows[:, HALF], rows[:, RMIN] = model[:, M_HALF], model[:, M_RMIN]
    tol = model[:, M_TOL]
    rmax = model[:, M_RMAX]
    rows[:, R_FRONT] = np.where(no_echo, rmax, rs - tol)
    rows[:, R_OUTER] = np.where(no_echo, rmax, rs + tol)
    rows[:, FRONT_INCLUSIVE] = np.where(no_echo, 1.0, 0.0)
    rows[:, D_ARC] = np.where(no_echo, 0.0, arc)
    rows[:, BIN] = direction_bin_each(ths, grid.directions)
    rows[:, D_FRONT] = model[:, M_D_FRONT]
    # The C library's cos and sin, one reading at a time, as the compiled kernels call them.
    angles = ths.tolist()
    c = np.array([math.cos(a) for a in angles], dtype=np.float64)
    s = np.array([math.sin(a) for a in angles], dtype=np.float64)
    ch, sh = model[:, M_COS_HALF], model[:, M_SIN_HALF]
    # kernels.edge_directions, elementwise.
    rows[:, COS_A] = c * ch - s * sh
    rows[:, SIN_A] = s * ch + c * sh
    rows[:, COS_B] = c * ch + s * sh
    rows[:, SIN_B] = s * ch - c * sh
    if forget:
        rows[:, T] = ts
    edges = (rows[:, COS_A], rows[:, SIN_A], rows[:, COS_B], rows[:, SIN_B])
    beyond = _beyond(xs, ys, rows[:, R_OUTER], edges, grid.bounds)
    return kept, int(np.count_nonzero(beyond))


def direction_bin_each(theta: NDArray[np.float64], directions: int) -> list[int]:
    """Each angle's direction bin by the formula's Python source (no compiling)."""
    return [direction_bin(a, directions) for a in theta.tolist()]
