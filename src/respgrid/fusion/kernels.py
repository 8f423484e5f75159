"""The update kernels: walk each reading's cone spans and apply one fusion rule.

One kernel body serves the three methods, compiled once per method and set of optional
layers (:func:`apply_serial`, :func:`apply_parallel`; each variant on first use), so a
compiled kernel holds one rule:

- :data:`BAYES`: ``log_odds[bin] += delta`` (eq. 27 in log-odds form: the odds are
  multiplied by ``v / (1 - v)``);
- :data:`DEMPSTER_SHAFER`: ``w_no_response[bin] += w`` in front, ``w_response[bin] += w``
  on the arc (eq. 18 for simple support functions: weights of evidence add);
- :data:`WINNER_TAKE_ALL`: ``ev = max(ev, 1 / s)`` (eq. 31 with eq. 24-25).

Parallelism: worker ``j`` of ``W`` owns the rows whose stripe ``row // stripe`` is
``j mod W`` and walks *every* reading in order, touching only its rows. Each cell
therefore sees exactly the sequence of updates a single thread would apply, so the
result does not depend on the number of threads, bit for bit.

Per-reading parameters are rows of a float64 array (see :data:`PARAM_COLUMNS`).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
from numba.misc.special import literally
from numpy.typing import NDArray

from respgrid.core.cone import (
    ARC,
    BLOCK_ROWS,
    GEOM_SIZE,
    MAX_SPANS_PER_ROW,
    ROW_EMPTY,
    ROW_EXACT,
    ROW_FIELDS,
    cone_setup_edges,
    row_block,
    row_spans,
    sector_bbox_edges,
)
from respgrid.core.grid import BIN_EPSILON, TWO_PI

__all__ = [
    "BAYES",
    "DEMPSTER_SHAFER",
    "MODEL_COLUMNS",
    "PARAM_COLUMNS",
    "WINNER_TAKE_ALL",
    "apply_parallel",
    "apply_serial",
    "bayes_row",
    "clipped_count",
    "edge_directions",
    "fill_params",
    "fill_params_parallel",
]

_NEG_ZERO = np.float32(-0.0)

BAYES = 0
DEMPSTER_SHAFER = 1
WINNER_TAKE_ALL = 2

PARAM_COLUMNS = (
    "x", "y", "theta", "half", "rmin", "r_front", "r_outer", "front_inclusive",
    "bin", "d_front", "d_arc", "cos_a", "sin_a", "cos_b", "sin_b",
)  # fmt: skip
_EDGES = 11  # cos and sin of the edge directions a = theta + half, b = theta - half
MODEL_COLUMNS = (
    "half", "rmin", "rmax", "tol", "d_front", "ignore_no_echo", "cos_half", "sin_half",
)  # fmt: skip


@numba.njit(cache=True, inline="always", error_model="numpy")
def _update_span(
    method: int, span: tuple[int, int, int, int, bool], deltas: tuple[float, float],
    ev: tuple[tuple[int, np.float32, np.float32], np.float32],
    state: tuple[NDArray[np.float32], NDArray[np.float32]],
) -> None:  # fmt: skip
    """One span ``span = (bin, row, c0, c1, arc)`` of one kind: the exact path's update (the
    rows :func:`respgrid.core.cone.row_block` leaves to it); ``deltas = (front, arc)``, ``ev =
    (ev_col, dyc2)`` as for :func:`_evidence`."""
    b, row, c0, c1, arc = span
    d_front, d_arc = deltas
    ev_col, dyc2 = ev
    state_a, state_b = state
    if method == BAYES:
        delta = np.float32(d_arc if arc else d_front)
        for c in range(c0, c1 + 1):
            state_a[b, row, c] += delta
    elif method == DEMPSTER_SHAFER:
        if arc:
            for c in range(c0, c1 + 1):
                state_a[b, row, c] += np.float32(d_arc)
        else:
            for c in range(c0, c1 + 1):
                state_b[b, row, c] += np.float32(d_front)
    else:
        target = state_a if arc else state_b
        for c in range(c0, c1 + 1):
            e = _evidence(c, ev_col, dyc2)
            if e > target[b, row, c]:
                target[b, row, c] = e


@numba.njit(cache=True, inline="always", error_model="numpy")
def _evidence(c: int, ev_col: tuple[int, np.float32, np.float32], dyc2: np.float32) -> np.float32:
    """Eq. 24-25: ``1 / s`` (1/m) for the cell of column ``c``, in float32.

    Computed in column units, all in float32 so that eight cells go through one vector
    instruction: ``ev_col = (ui, fu, 1/res)`` with ``u = ui + fu`` the sensor's column
    coordinate (``ui`` an integer, ``0 <= fu < 1``), so ``c - u = (c - ui) - fu`` loses
    nothing to cancellation however large the map; ``dyc2`` is the row's squared offset in
    columns. Every operation is correctly rounded: within about 3e-7 of ``1 / s``, relative.
    Both paths call this, so a cell's evidence does not depend on the path.
    """
    ui, fu, ir = ev_col
    dxc = np.float32(c - ui) - fu
    return np.float32(ir / np.sqrt(dxc * dxc + dyc2))


# The fast path's row updates. ``fa``/``fb`` are the flat layers, ``base`` the index of the
# row's column 0 in them, ``cells = (lo, hi, f_lo, f_hi, m_lo, m_hi, cols)``: ``lo..hi``
# the row's cells, ``f_lo..f_hi`` the front cells and ``m_lo..m_hi`` the unseen ones (see
# respgrid.core.cone.row_block), ``cols`` the row's length. ``cov = (bits, cbase, bit)``: the
# coverage layer's row, ``bits[cbase + c] |= bit`` on every cell updated.
#
# The compiler vectorises each loop: a body of 32 cells, then 4 at a time, then one at a
# time. A loop exit costs more than a few cells (it is mispredicted: rows differ in
# length), so the main loops run to a multiple of 8 cells past their start, where the row
# allows, and the cells past the end are masked: they get -0.0 added or keep their value
# (x + -0.0 == x bit for bit, signed zeros and NaNs included). Those cells belong to the
# same row, which one worker owns, so no other thread can write them meanwhile. Unseen cells
# are masked the same way. Selects, not branches; unsigned indices, so that the compiler
# knows they never wrap around; scalar arguments, which stay in registers.
#
# The coverage bits are written in a call: inlined into the worker, or after other loops
# in one function, the compiler turned the byte loop into one store per lane. Measured on
# W2 with coverage, two threads, n = 8: Bayes 97 ms with the loop inlined, 69 ms with it
# in a call of its own, 54 ms in the rule's loop, in a call (``_bayes_cov_row``); for
# Dempster-Shafer and winner-take-all, whose rows are three loops, a call of its own
# (``_cover_row``: 71 and 74 ms, against 89 and 85 ms in their loops).


@numba.njit(cache=True, inline="always", error_model="numpy")
def _padded_end(first: int, last: int, cols: int) -> int:
    """The last column a loop over ``first..last`` runs to: a multiple of 8 cells in all."""
    top = first + ((last - first) | 7)
    return top if top < cols else last


@numba.njit(cache=True, inline="always", error_model="numpy")
def _mark(cov: tuple[NDArray[np.uint8], np.uint64, np.uint8], c: int, skip: bool) -> None:
    bits, cbase, bit = cov
    j = cbase + np.uint64(c)
    v = bits[j]
    bits[j] = v if skip else v | bit


@numba.njit(cache=True, inline="always", error_model="numpy")
def bayes_row(
    fa: NDArray[np.float32], base: np.uint64, cells: tuple[int, int, int, int, int, int, int],
    deltas: tuple[np.float32, np.float32], cov: tuple[NDArray[np.uint8], np.uint64, np.uint8],
    use_cov: bool,
) -> None:  # fmt: skip
    """Bayes: ``log_odds += delta`` of the cell's kind; ``deltas = (front, arc)``."""
    lo, hi, f_lo, f_hi, m_lo, m_hi, cols = cells
    f_front, f_arc = deltas
    for c in range(lo, _padded_end(lo, hi, cols) + 1):
        d = f_front if (c >= f_lo and c <= f_hi) else f_arc
        skip = (c >= m_lo and c <= m_hi) or c > hi
        fa[base + np.uint64(c)] += _NEG_ZERO if skip else d
        if use_cov:
            _mark(cov, c, skip)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _ds_row(
    flat: tuple[NDArray[np.float32], NDArray[np.float32]], base: np.uint64,
    cells: tuple[int, int, int, int, int, int, int], deltas: tuple[np.float32, np.float32],
) -> None:  # fmt: skip
    fa, fb = flat
    lo, hi, f_lo, f_hi, m_lo, m_hi, cols = cells
    f_front, f_arc = deltas
    for c in range(lo, min(hi, f_lo - 1) + 1):
        fa[base + np.uint64(c)] += f_arc
    for c in range(max(lo, f_hi + 1), hi + 1):
        fa[base + np.uint64(c)] += f_arc
    for c in range(f_lo, _padded_end(f_lo, f_hi, cols) + 1):
        masked = (c >= m_lo and c <= m_hi) or c > f_hi
        fb[base + np.uint64(c)] += _NEG_ZERO if masked else f_front


@numba.njit(cache=True, inline="always", error_model="numpy")
def _wta_row(
    flat: tuple[NDArray[np.float32], NDArray[np.float32]], base: np.uint64,
    cells: tuple[int, int, int, int, int, int, int],
    ev: tuple[tuple[int, np.float32, np.float32], np.float32],
) -> None:  # fmt: skip
    """``ev = (ev_col, dyc2)``: see :func:`_evidence`."""
    fa, fb = flat
    lo, hi, f_lo, f_hi, m_lo, m_hi, cols = cells
    ev_col, dyc2 = ev
    for c in range(lo, min(hi, f_lo - 1) + 1):
        e = _evidence(c, ev_col, dyc2)
        j = base + np.uint64(c)
        v = fa[j]
        fa[j] = e if e > v else v
    for c in range(max(lo, f_hi + 1), hi + 1):
        e = _evidence(c, ev_col, dyc2)
        j = base + np.uint64(c)
        v = fa[j]
        fa[j] = e if e > v else v
    for c in range(f_lo, _padded_end(f_lo, f_hi, cols) + 1):
        e = _evidence(c, ev_col, dyc2)
        j = base + np.uint64(c)
        v = fb[j]
        masked = (c >= m_lo and c <= m_hi) or c > f_hi
        fb[j] = e if (not masked and e > v) else v


@numba.njit(cache=True, error_model="numpy")
def _bayes_cov_row(
    fa: NDArray[np.float32], base: np.uint64, cells: tuple[int, int, int, int, int, int, int],
    deltas: tuple[np.float32, np.float32], cov: tuple[NDArray[np.uint8], np.uint64, np.uint8],
) -> None:  # fmt: skip
    bayes_row(fa, base, cells, deltas, cov, True)


@numba.njit(cache=True, error_model="numpy")
def _cover_row(
    cells: tuple[int, int, int, int, int, int, int],
    cov: tuple[NDArray[np.uint8], np.uint64, np.uint8],
) -> None:  # fmt: skip
    """The coverage bits of a row's cells but the unseen ones, in a loop of its own."""
    lo, hi, _, _, m_lo, m_hi, cols = cells
    for c in range(lo, _padded_end(lo, hi, cols) + 1):
        _mark(cov, c, (c >= m_lo and c <= m_hi) or c > hi)


@numba.njit(cache=True, error_model="numpy")
def _hits_row(
    f: NDArray[np.uint32], base: np.uint64, cells: tuple[int, int, int, int, int, int, int]
) -> None:
    """``f[base + c] += 1`` on the row's cells but the unseen ones (a call, as the
    coverage rows are)."""
    lo, hi, _, _, m_lo, m_hi, cols = cells
    for c in range(lo, _padded_end(lo, hi, cols) + 1):
        skip = (c >= m_lo and c <= m_hi) or c > hi
        f[base + np.uint64(c)] += np.uint32(0) if skip else np.uint32(1)


@numba.njit(cache=True, error_model="numpy")
def _worker(
    variant: int, job: tuple[int, int, int], params: NDArray[np.float64],
    grid: NDArray[np.float64], state: tuple[NDArray[np.float32], NDArray[np.float32]],
    layers: tuple[NDArray[np.uint8], NDArray[np.uint32]],
) -> None:  # fmt: skip
    """Worker ``job = (worker, workers, stripe)``'s rows of every reading in ``params``.

    ``variant`` (:func:`_variant`) names the method and the optional layers written. It is
    compiled as a constant, one machine code per value: the compiler keeps one rule's row
    loop and no dead branches (see :func:`_entry`).
    """
    literally(variant)
    method = variant >> 2
    use_coverage = (variant & 2) != 0
    use_hits = (variant & 1) != 0
    worker, workers, stripe = job
    state_a, state_b = state
    coverage, hits = layers
    rows = state_a.shape[1]
    cols = state_a.shape[2]
    # Arrays handed to calls are this worker's own: passing a shared array costs an atomic
    # reference count update on a cache line every thread writes. The flat views are made
    # once per call.
    grid = grid.copy()
    fa = state_a.reshape(state_a.size)
    fb = state_b.reshape(state_b.size)
    fcov = coverage.reshape(coverage.size)
    fhits = hits.reshape(hits.size)
    ox, oy, res = grid[0], grid[1], grid[2]
    ir = 1.0 / res
    ir32 = np.float32(ir)
    spans = np.empty((MAX_SPANS_PER_ROW, 4), dtype=np.int64)
    geom = np.empty(GEOM_SIZE, dtype=np.float64)
    blk = np.empty((ROW_FIELDS, BLOCK_ROWS), dtype=np.int32)
    shift = 0  # stripes of 1 << shift rows: stripe rounded up to a power of two
    while (1 << shift) < stripe:
        shift += 1
    step = 1 << shift
    wmask = workers - 1 if workers & (workers - 1) == 0 else -1
    for i in range(params.shape[0]):
        sx = params[i, 0]
        b = int(params[i, 8])
        d_front = params[i, 9]
        d_arc = params[i, 10]
        deltas = (np.float32(d_front), np.float32(d_arc))
        u = (sx - ox) * ir - 0.5  # the sensor's column coordinate (cell c's centre at c)
        ui = math.floor(u)
        ev_col = (ui, np.float32(u - ui), ir32)
        e = _EDGES
        edges = (params[i, e], params[i, e + 1], params[i, e + 2], params[i, e + 3])
        r0, r1 = cone_setup_edges(params, i, grid, rows, geom, edges)
        byte = b >> 3
        bit = np.uint8(1 << (b & 7))
        # The stripes of this worker that meet rows r0..r1 (all of them when workers == 1);
        # shifts and masks, not divisions, which would cost more than a row.
        s0 = r0 >> shift
        lag = worker - s0
        first = s0 + (lag & wmask if wmask >= 0 else lag % workers)
        for s in range(first, (r1 >> shift) + 1, workers):
            ra = max(r0, s << shift)
            rb = min(r1, (s << shift) + step - 1)
            for q in range(ra, rb + 1, BLOCK_ROWS):
                row_block(geom, grid, cols, q, blk)
                for k in range(min(BLOCK_ROWS, rb - q + 1)):
                    status = blk[0, k]
                    if status == ROW_EMPTY:
                        continue
                    row = q + k
                    dyc = (oy + (row + 0.5) * res - geom[1]) * ir
                    dyc2 = np.float32(dyc * dyc)
                    if status == ROW_EXACT:
                        n_spans = row_spans(row, geom, grid, cols, spans, 0)
                        for m in range(n_spans):
                            c0, c1 = spans[m, 1], spans[m, 2]
                            _update_span(
                                method, (b, row, c0, c1, spans[m, 3] == ARC), (d_front, d_arc),
                                (ev_col, dyc2), (state_a, state_b),
                            )  # fmt: skip
                            if use_coverage:
                                for c in range(c0, c1 + 1):
                                    coverage[byte, row, c] |= bit
                            if use_hits:
                                for c in range(c0, c1 + 1):
                                    hits[row, c] += np.uint32(1)
                        continue
                    lo, hi = int(blk[1, k]), int(blk[2, k])
                    f_lo, f_hi = int(blk[3, k]), int(blk[4, k])
                    m_lo, m_hi = int(blk[5, k]), int(blk[6, k])
                    base = np.uint64((b * rows + row) * cols)
                    cells = (lo, hi, f_lo, f_hi, m_lo, m_hi, cols)
                    cov = (fcov, np.uint64((byte * rows + row) * cols), bit)
                    if method == BAYES and use_coverage:
                        _bayes_cov_row(fa, base, cells, deltas, cov)
                    elif method == BAYES:
                        bayes_row(fa, base, cells, deltas, cov, False)
                    elif method == DEMPSTER_SHAFER:
                        _ds_row((fa, fb), base, cells, deltas)
                    else:
                        _wta_row((fa, fb), base, cells, (ev_col, dyc2))
                    if use_coverage and method != BAYES:
                        _cover_row(cells, cov)
                    if use_hits:
                        _hits_row(fhits, np.uint64(row * cols), cells)


# One compiled worker per (method, layers), made on first use and shared by the serial and
# the parallel entry. Measured on W2 (Bayes n = 8, two threads): one kernel for every
# variant took 57 ms, the specialised one 47 ms; the other rules' code and the flag tests
# cost registers in the row loop (bookkeeping spilled to the stack), not just branches.
_ENTRIES: dict[tuple[int, bool], Callable[..., None]] = {}


def _variant(method: int, use_coverage: bool, use_hits: bool) -> int:
    if method not in (BAYES, DEMPSTER_SHAFER, WINNER_TAKE_ALL):
        raise ValueError(f"unknown method code {method}")
    return (method << 2) | (int(use_coverage) << 1) | int(use_hits)


def _entry(variant: int, parallel: bool) -> Callable[..., None]:
    found = _ENTRIES.get((variant, parallel))
    if found is not None:
        return found
    # Called from Python, a function compiled per constant would be typed anew at every
    # call (milliseconds); these entries hold the constant in their closure instead, which
    # numba freezes at compile time (and its cache keys each entry by it).
    compiled: Callable[..., None]
    if parallel:

        def run_parallel(
            params: NDArray[np.float64], grid: NDArray[np.float64],
            state: tuple[NDArray[np.float32], NDArray[np.float32]],
            layers: tuple[NDArray[np.uint8], NDArray[np.uint32]], workers: int, stripe: int,
        ) -> None:  # fmt: skip
            for worker in numba.prange(workers):
                # int64, as the serial entry's job: one machine code for both.
                job = (int(np.int64(worker)), workers, stripe)
                _worker(variant, job, params, grid, state, layers)

        compiled = numba.njit(cache=True, parallel=True, error_model="numpy")(run_parallel)
    else:

        def run_serial(
            job: tuple[int, int, int], params: NDArray[np.float64], grid: NDArray[np.float64],
            state: tuple[NDArray[np.float32], NDArray[np.float32]],
            layers: tuple[NDArray[np.uint8], NDArray[np.uint32]],
        ) -> None:  # fmt: skip
            _worker(variant, job, params, grid, state, layers)

        compiled = numba.njit(cache=True, error_model="numpy")(run_serial)
    _ENTRIES[variant, parallel] = compiled
    return compiled


def apply_serial(
    method: int, params: NDArray[np.float64], grid: NDArray[np.float64],
    state: tuple[NDArray[np.float32], NDArray[np.float32]],
    layers: tuple[NDArray[np.uint8], NDArray[np.uint32]], use: tuple[bool, bool],
) -> None:  # fmt: skip
    """Apply all readings in ``params`` on the calling thread.

    Parameters
    ----------
    method : int
        :data:`BAYES`, :data:`DEMPSTER_SHAFER` or :data:`WINNER_TAKE_ALL`.
    params : array, shape (N, len(PARAM_COLUMNS))
        The readings (:func:`fill_params`).
    grid : array, shape (3,)
        ``ox, oy, resolution``.
    state : (array, array)
        The fusion layers, float32 ``(directions, rows, cols)`` each (the second is unused
        by Bayes).
    layers : (array, array)
        The coverage bits, uint8 ``(ceil(directions / 8), rows, cols)``, and the hit
        counts, uint32 ``(rows, cols)``.
    use : (bool, bool)
        Whether to write the coverage bits and the hit counts.
    """
    # One worker owning every stripe, with the job's numbers as arguments (not constants),
    # so the machine code is the parallel workers'.
    _entry(_variant(method, *use), False)((0, 1, BLOCK_ROWS), params, grid, state, layers)


def apply_parallel(
    method: int, params: NDArray[np.float64], grid: NDArray[np.float64],
    state: tuple[NDArray[np.float32], NDArray[np.float32]],
    layers: tuple[NDArray[np.uint8], NDArray[np.uint32]], use: tuple[bool, bool],
    threads: tuple[int, int],
) -> None:  # fmt: skip
    """:func:`apply_serial` with ``threads = (workers, stripe)``: ``workers`` threads, each
    owning interleaved row stripes of ``stripe`` rows (rounded up to a power of two)."""
    _entry(_variant(method, *use), True)(params, grid, state, layers, *threads)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _fill_range(
    readings: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                    NDArray[np.float64], NDArray[np.float64]],
    arc: NDArray[np.float64], sonar: tuple[NDArray[np.float64], NDArray[np.int64]],
    grid: tuple[int, NDArray[np.float64]], out: NDArray[np.float64],
    span: tuple[int, int],
) -> tuple[int, int]:  # fmt: skip
    # Readings span[0]..span[1] - 1 into out's rows from span[0] on; (kept, clipped).
    xs, ys, ths, rs, ts = readings
    models, model_of = sonar
    directions, bounds = grid
    forget = ts.shape[0] > 0
    one_model = model_of.shape[0] == 0
    start, stop = span
    k = start
    clipped = 0
    for i in range(start, stop):
        x, y, th, r = xs[i], ys[i], ths[i], rs[i]
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
            continue
        if forget and not math.isfinite(ts[i]):
            continue
        m = 0 if one_model else model_of[i]
        half, rmin, rmax, tol = models[m, 0], models[m, 1], models[m, 2], models[m, 3]
        if math.isnan(r) or r < 0.0 or r < rmin:
            continue
        no_echo = r >= rmax
        if no_echo and models[m, 5] > 0.5:
            continue
        out[k, 0], out[k, 1], out[k, 2], out[k, 3], out[k, 4] = x, y, th, half, rmin
        if no_echo:
            out[k, 5], out[k, 6], out[k, 7], out[k, 10] = rmax, rmax, 1.0, 0.0
        else:
            out[k, 5], out[k, 6], out[k, 7], out[k, 10] = r - tol, r + tol, 0.0, arc[i]
        # grid.direction_bin's float64 operations (Python's % is np.mod's floor modulo).
        w = th % TWO_PI
        w = 0.0 if w >= TWO_PI else w
        out[k, 8] = math.floor(w * (directions / TWO_PI) + BIN_EPSILON) % directions
        out[k, 9] = models[m, 4]
        edges = edge_directions(math.cos(th), math.sin(th), models[m, 6], models[m, 7])
        out[k, _EDGES], out[k, _EDGES + 1] = edges[0], edges[1]
        out[k, _EDGES + 2], out[k, _EDGES + 3] = edges[2], edges[3]
        if forget:
            out[k, len(PARAM_COLUMNS)] = ts[i]
        xmin, ymin, xmax, ymax = sector_bbox_edges(x, y, out[k, 6], edges)
        if xmin < bounds[0] or ymin < bounds[1] or xmax > bounds[2] or ymax > bounds[3]:
            clipped += 1
        k += 1
    return k - start, clipped


_FILL_CHUNK = 4096


@numba.njit(cache=True, inline="always")
def edge_directions(c: float, s: float, ch: float, sh: float) -> tuple[float, float, float, float]:
    """``(cos a, sin a, cos b, sin b)`` of the edges ``a = theta + half``, ``b = theta - half``
    from ``cos``/``sin`` of ``theta`` and of ``half``: two trigonometric calls per reading
    instead of four. Within a few ulp of the direct values; every path (fast, exact,
    forgetting, the single update) uses these, so they agree on every cell."""
    return c * ch - s * sh, s * ch + c * sh, c * ch + s * sh, s * ch - c * sh


@numba.njit(cache=True, error_model="numpy")
def fill_params(
    readings: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                    NDArray[np.float64], NDArray[np.float64]],
    arc: NDArray[np.float64], sonar: tuple[NDArray[np.float64], NDArray[np.int64]],
    grid: tuple[int, NDArray[np.float64]], out: NDArray[np.float64],
) -> tuple[int, int]:  # fmt: skip
    """:func:`fill_params_parallel` on the calling thread (for small batches)."""
    span = (0, readings[0].shape[0])
    return _fill_range(readings, arc, sonar, grid, out, span)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def fill_params_parallel(
    readings: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                    NDArray[np.float64], NDArray[np.float64]],
    arc: NDArray[np.float64], sonar: tuple[NDArray[np.float64], NDArray[np.int64]],
    grid: tuple[int, NDArray[np.float64]], out: NDArray[np.float64],
) -> tuple[int, int]:  # fmt: skip
    """Fill ``out`` with the parameters of the readings to apply, in order.

    Parameters
    ----------
    readings : tuple of arrays
        ``x, y, theta, r, t`` (``t`` empty without forgetting).
    arc : array
        Each reading's arc delta (the rule's value of the echo probability; ignored for
        no-echo and skipped readings).
    sonar : (models, model_of)
        ``models``, shape (M, len(MODEL_COLUMNS)): the sonar models' resolved constants;
        ``model_of[i]`` picks reading ``i``'s (``model_of`` empty: model 0 for all).
    grid : (directions, bounds)
        The number of direction bins and the grid's ``xmin, ymin, xmax, ymax``.
    out : array, shape (N, len(PARAM_COLUMNS)) or one more column for ``t``
        Output rows.

    Returns
    -------
    (int, int)
        Readings kept (the first rows of ``out``), and how many of them reach beyond
        ``bounds``. Skipped: a non-finite pose, a range that is NaN, negative or below
        min_range, a no-echo reading under ``no_echo="ignore"`` and, with ``t``, a
        non-finite time.

    Chunks of readings are filled in parallel, each into its own rows, then moved down
    over the rows of skipped readings (nothing moves when every reading is kept).
    """
    count = readings[0].shape[0]
    chunks = (count + _FILL_CHUNK - 1) // _FILL_CHUNK
    kept = np.zeros(chunks, dtype=np.int64)
    clipped = np.zeros(chunks, dtype=np.int64)
    for j in numba.prange(chunks):
        span = (j * _FILL_CHUNK, min(count, (j + 1) * _FILL_CHUNK))
        kept[j], clipped[j] = _fill_range(readings, arc, sonar, grid, out, span)
    at = 0
    for j in range(chunks):
        src = j * _FILL_CHUNK
        if at != src:
            # at < src: moving rows down in order is safe. Element by element: a slice
            # assignment here would become a parallel loop of its own, launched per row.
            for k in range(kept[j]):
                for c in range(out.shape[1]):
                    out[at + k, c] = out[src + k, c]
        at += kept[j]
    total = 0
    for j in range(chunks):
        total += clipped[j]
    return at, total


@numba.njit(cache=True)
def clipped_count(params: NDArray[np.float64], bounds: NDArray[np.float64]) -> int:
    """How many readings of ``params`` have a sector reaching beyond ``bounds``, from the
    edge directions the kernels use (as :func:`fill_params` counts them)."""
    count = 0
    for i in range(params.shape[0]):
        e = _EDGES
        edges = (params[i, e], params[i, e + 1], params[i, e + 2], params[i, e + 3])
        xmin, ymin, xmax, ymax = sector_bbox_edges(params[i, 0], params[i, 1], params[i, 6], edges)
        if xmin < bounds[0] or ymin < bounds[1] or xmax > bounds[2] or ymax > bounds[3]:
            count += 1
    return count
