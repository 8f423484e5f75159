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

Per-reading parameters are rows of a float64 array, columns
:data:`respgrid.core.params.PARAM_COLUMNS`, indexed by their names; :func:`pack_reading`
writes one row, for a batch (:func:`fill_params`) and for a single update (:func:`pack_one`).
Groups of arrays and values cross into the kernels as named tuples (:class:`State`,
:class:`Layers`, ...).
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import tempfile
from collections.abc import Callable, Iterator
from typing import NamedTuple

import llvmlite.binding as llvm
import numba
import numpy as np
from numba.core.compiler_lock import global_compiler_lock
from numba.misc.special import literally
from numpy.typing import NDArray

from respgrid.core.cone import (
    ARC,
    BLOCK_ROWS,
    G_SY,
    GEOM_SIZE,
    MAX_SPANS_PER_ROW,
    ROW_EMPTY,
    ROW_EXACT,
    ROW_FIELDS,
    Cone,
    cone_setup,
    row_block,
    row_spans,
    sector_bbox_edges,
)
from respgrid.core.grid import bin_of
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
    MODEL_COLUMNS,
    PARAM_COLUMNS,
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
from respgrid.fusion.bits import as_bits, from_bits

__all__ = [
    "BAD_POSE",
    "BAD_RANGE",
    "BAD_TIME",
    "BAYES",
    "DEMPSTER_SHAFER",
    "IGNORED",
    "KEPT",
    "MODEL_COLUMNS",
    "PARAM_COLUMNS",
    "WINNER_TAKE_ALL",
    "Call",
    "Cells",
    "Cover",
    "Deltas",
    "Layers",
    "Models",
    "PackGrid",
    "Reading",
    "ReadingArrays",
    "State",
    "Threads",
    "apply_parallel",
    "apply_serial",
    "bayes_row",
    "compiling_rows",
    "compiling_worker",
    "count_beyond",
    "edge_directions",
    "fill_params",
    "fill_params_parallel",
    "pack_one",
    "pack_reading",
    "parallel_call",
    "run",
    "serial_call",
    "sibling",
]

_NEG_ZERO = np.float32(-0.0)

BAYES = 0
DEMPSTER_SHAFER = 1
WINNER_TAKE_ALL = 2

# What pack_reading did with a reading: kept (a row written), or why not.
KEPT, BAD_POSE, BAD_RANGE, BAD_TIME, IGNORED = range(5)


class State(NamedTuple):
    """The fusion layers, float32 ``(directions, rows, cols)`` each (``b`` is unused by Bayes,
    ``(1, 1, 1)``); inside the kernels, also their flat views."""

    a: NDArray[np.float32]
    b: NDArray[np.float32]


class Layers(NamedTuple):
    """The optional layers and whether to write them: the coverage bits, uint8
    ``(ceil(directions / 8), rows, cols)``, and the hit counts, uint32 ``(rows, cols)``."""

    coverage: NDArray[np.uint8]
    hits: NDArray[np.uint32]
    use_coverage: bool
    use_hits: bool


class Threads(NamedTuple):
    """``workers`` threads, each owning interleaved row stripes of ``stripe`` rows."""

    workers: int
    stripe: int


class Job(NamedTuple):
    """One worker's share: worker ``worker`` of ``workers``, stripes of ``stripe`` rows."""

    worker: int
    workers: int
    stripe: int


class Cells(NamedTuple):
    """A row's cells on the fast path (see :func:`respgrid.core.cone.row_block`): ``lo..hi``
    the cone's, ``f_lo..f_hi`` the front ones, ``m_lo..m_hi`` the unseen ones; ``cols``
    the row's length."""

    lo: int
    hi: int
    f_lo: int
    f_hi: int
    m_lo: int
    m_hi: int
    cols: int


class Cover(NamedTuple):
    """The coverage layer's row: ``bits[base + c] |= bit`` on every cell updated."""

    bits: NDArray[np.uint8]
    base: np.uint64
    bit: np.uint8


class Deltas(NamedTuple):
    """A reading's fusion deltas for front and arc cells (float32 on the fast path)."""

    front: float | np.float32
    arc: float | np.float32


class EvColumn(NamedTuple):
    """The sensor's column ``u = ui + fu`` (``ui`` whole, ``0 <= fu < 1``) and ``1 / res``,
    float32, for :func:`_evidence`."""

    ui: int
    fu: np.float32
    ir: np.float32


class Span(NamedTuple):
    """One span of the exact path: bin, row, columns ``c0..c1``, on the arc or in front."""

    bin: int
    row: int
    c0: int
    c1: int
    arc: bool


class Reading(NamedTuple):
    """One reading as :func:`pack_reading` takes it: pose, range, time (seconds; read only
    with forgetting) and the fusion rule's arc delta for its range."""

    x: float
    y: float
    theta: float
    r: float
    t: float
    d_arc: float


class ReadingArrays(NamedTuple):
    """A batch's readings, float64 ``(N,)`` each (``t`` empty without forgetting) and each
    reading's arc delta (ignored for no-echo and skipped readings)."""

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    theta: NDArray[np.float64]
    r: NDArray[np.float64]
    t: NDArray[np.float64]
    d_arc: NDArray[np.float64]


class Models(NamedTuple):
    """The sonar models' resolved constants, ``(M, len(MODEL_COLUMNS))``, and ``of[i]``
    reading ``i``'s model (``of`` empty: model 0 for all)."""

    rows: NDArray[np.float64]
    of: NDArray[np.int64]


class PackGrid(NamedTuple):
    """What packing needs of the grid: the number of direction bins and the grid's
    ``xmin, ymin, xmax, ymax`` (to count the cones that reach beyond it)."""

    directions: int
    bounds: NDArray[np.float64]


@numba.njit(cache=True, inline="always", error_model="numpy")
def _update_span(
    method: int,
    span: Span,
    deltas: Deltas,
    ev_col: EvColumn,
    dyc2: np.float32,
    state: State,
) -> None:
    """One span of one kind: the exact path's update (the rows
    :func:`respgrid.core.cone.row_block` leaves to it); ``ev_col`` and ``dyc2`` as for
    :func:`_evidence`."""
    b, row, c0, c1, arc = span
    d_front, d_arc = deltas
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
def _evidence(c: int, ev_col: EvColumn, dyc2: np.float32) -> np.float32:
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
# row's column 0 in them, ``cells`` the row's cells (Cells), ``cov`` the coverage layer's
# row (Cover).
#
# The compiler vectorises each loop 8 cells at a time (compiling_worker), then one at a
# time. A loop exit costs more than a few cells (it is mispredicted: rows differ in
# length), so the main loops run to a multiple of 8 cells past their start, where the row
# allows, and the cells past the end are masked: they get -0.0 added or keep their value
# (x + -0.0 == x bit for bit, signed zeros and NaNs included). Those cells belong to the
# same row, which one worker owns, so no other thread can write them meanwhile. Unseen cells
# are masked the same way. Selects, not branches; unsigned indices, so that the compiler
# knows they never wrap around; scalar arguments, which stay in registers.
#
# The coverage bits are written in a call: inlined into the worker, or after other loops
# in one function, the compiler turned the byte loop into one store per lane. Bayes marks
# them in its own row loop, in a call (``_bayes_cov_row``); Dempster-Shafer and
# winner-take-all, whose rows are three loops, in a call of their own (``_cover_row``).
# The timings behind this are in docs/performance.md ("Where the coverage bits are written").


@numba.njit(cache=True, inline="always", error_model="numpy")
def _padded_end(first: int, last: int, cols: int) -> int:
    """The last column a loop over ``first..last`` runs to: a multiple of 8 cells in all."""
    top = first + ((last - first) | 7)
    return top if top < cols else last


@numba.njit(cache=True, inline="always", error_model="numpy")
def _mark(cov: Cover, c: int, skip: bool) -> None:
    bits, cbase, bit = cov
    j = cbase + np.uint64(c)
    v = bits[j]
    bits[j] = v if skip else v | bit


@numba.njit(cache=True, inline="always", error_model="numpy")
def bayes_row(
    fa: NDArray[np.float32],
    base: np.uint64,
    cells: Cells,
    deltas: Deltas,
    cov: Cover,
    use_cov: bool,
) -> None:
    """Bayes: ``log_odds += delta`` of the cell's kind."""
    lo, hi, f_lo, f_hi, m_lo, m_hi, cols = cells
    f_front, f_arc = deltas
    for c in range(lo, _padded_end(lo, hi, cols) + 1):
        d = f_front if (c >= f_lo and c <= f_hi) else f_arc
        skip = (c >= m_lo and c <= m_hi) or c > hi
        fa[base + np.uint64(c)] += _NEG_ZERO if skip else d
        if use_cov:
            _mark(cov, c, skip)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _ds_row(flat: State, base: np.uint64, cells: Cells, deltas: Deltas) -> None:
    fa, fb = flat
    lo, hi, f_lo, f_hi, m_lo, m_hi, cols = cells
    f_front, f_arc = deltas
    left = min(hi, f_lo - 1)
    for c in range(lo, _padded_end(lo, left, cols) + 1):
        fa[base + np.uint64(c)] += _NEG_ZERO if c > left else f_arc
    right = max(lo, f_hi + 1)
    for c in range(right, _padded_end(right, hi, cols) + 1):
        fa[base + np.uint64(c)] += _NEG_ZERO if c > hi else f_arc
    for c in range(f_lo, _padded_end(f_lo, f_hi, cols) + 1):
        masked = (c >= m_lo and c <= m_hi) or c > f_hi
        fb[base + np.uint64(c)] += _NEG_ZERO if masked else f_front


@numba.njit(cache=True, inline="always", error_model="numpy")
def _kept(value: np.float32, blank: np.uint32) -> np.float32:
    """``value``, bit for bit, stored so that the store stays a full-width one: ``blank`` is
    0 at run time, and the compiler cannot tell (see :mod:`respgrid.fusion.bits`)."""
    kept: np.float32 = from_bits(np.uint32(as_bits(value) | blank))
    return kept


@numba.njit(cache=True, inline="always", error_model="numpy")
def _wta_row(
    flat: State,
    base: np.uint64,
    cells: Cells,
    ev_col: EvColumn,
    dyc2: np.float32,
    blank: np.uint32,
) -> None:
    """``ev_col`` and ``dyc2``: see :func:`_evidence`; ``blank``: see :func:`_kept`."""
    fa, fb = flat
    lo, hi, f_lo, f_hi, m_lo, m_hi, cols = cells
    left = min(hi, f_lo - 1)
    for c in range(lo, _padded_end(lo, left, cols) + 1):
        e = _evidence(c, ev_col, dyc2)
        j = base + np.uint64(c)
        v = fa[j]
        fa[j] = _kept(e if (c <= left and e > v) else v, blank)
    right = max(lo, f_hi + 1)
    for c in range(right, _padded_end(right, hi, cols) + 1):
        e = _evidence(c, ev_col, dyc2)
        j = base + np.uint64(c)
        v = fa[j]
        fa[j] = _kept(e if (c <= hi and e > v) else v, blank)
    for c in range(f_lo, _padded_end(f_lo, f_hi, cols) + 1):
        e = _evidence(c, ev_col, dyc2)
        j = base + np.uint64(c)
        v = fb[j]
        masked = (c >= m_lo and c <= m_hi) or c > f_hi
        fb[j] = _kept(e if (not masked and e > v) else v, blank)


@numba.njit(cache=True, error_model="numpy")
def _bayes_cov_row(
    fa: NDArray[np.float32], base: np.uint64, cells: Cells, deltas: Deltas, cov: Cover
) -> None:
    bayes_row(fa, base, cells, deltas, cov, True)


@numba.njit(cache=True, error_model="numpy")
def _cover_row(cells: Cells, cov: Cover) -> None:
    """The coverage bits of a row's cells but the unseen ones, in a loop of its own."""
    lo, hi, _, _, m_lo, m_hi, cols = cells
    for c in range(lo, _padded_end(lo, hi, cols) + 1):
        _mark(cov, c, (c >= m_lo and c <= m_hi) or c > hi)


@numba.njit(cache=True, error_model="numpy")
def _hits_row(f: NDArray[np.uint32], base: np.uint64, cells: Cells) -> None:
    """``f[base + c] += 1`` on the row's cells but the unseen ones (a call, as the
    coverage rows are)."""
    lo, hi, _, _, m_lo, m_hi, cols = cells
    for c in range(lo, _padded_end(lo, hi, cols) + 1):
        skip = (c >= m_lo and c <= m_hi) or c > hi
        f[base + np.uint64(c)] += np.uint32(0) if skip else np.uint32(1)


@numba.njit(cache=True, error_model="numpy")
def _worker(
    variant: int,
    job: Job,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: State,
    layers: tuple[NDArray[np.uint8], NDArray[np.uint32]],
) -> None:
    """Worker ``job.worker``'s rows of every reading in ``params``; ``layers`` the coverage
    bits and the hit counts.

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
    # 0 (a thread's index is far below 2**62), a value the compiler cannot know: _kept.
    blank = np.uint32(worker >> 62)
    flat = State(state_a.reshape(state_a.size), state_b.reshape(state_b.size))
    fa = flat.a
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
        sx = params[i, X]
        b = int(params[i, BIN])
        exact_deltas = Deltas(params[i, D_FRONT], params[i, D_ARC])
        deltas = Deltas(np.float32(exact_deltas.front), np.float32(exact_deltas.arc))
        u = (sx - ox) * ir - 0.5  # the sensor's column coordinate (cell c's centre at c)
        ui = math.floor(u)
        ev_col = EvColumn(ui, np.float32(u - ui), ir32)
        cone = Cone(
            sx,
            params[i, Y],
            params[i, COS_A],
            params[i, SIN_A],
            params[i, COS_B],
            params[i, SIN_B],
            params[i, RMIN],
            params[i, R_FRONT],
            params[i, R_OUTER],
            params[i, FRONT_INCLUSIVE],
        )
        r0, r1 = cone_setup(cone, grid, rows, geom)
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
                    dyc = (oy + (row + 0.5) * res - geom[G_SY]) * ir
                    dyc2 = np.float32(dyc * dyc)
                    if status == ROW_EXACT:
                        n_spans = row_spans(row, geom, grid, cols, spans, 0)
                        for m in range(n_spans):
                            c0, c1 = spans[m, 1], spans[m, 2]
                            span = Span(b, row, c0, c1, spans[m, 3] == ARC)
                            _update_span(method, span, exact_deltas, ev_col, dyc2, state)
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
                    cells = Cells(lo, hi, f_lo, f_hi, m_lo, m_hi, cols)
                    cov = Cover(fcov, np.uint64((byte * rows + row) * cols), bit)
                    if method == BAYES and use_coverage:
                        _bayes_cov_row(fa, base, cells, deltas, cov)
                    elif method == BAYES:
                        bayes_row(fa, base, cells, deltas, cov, False)
                    elif method == DEMPSTER_SHAFER:
                        _ds_row(flat, base, cells, deltas)
                    else:
                        _wta_row(flat, base, cells, ev_col, dyc2, blank)
                    if use_coverage and method != BAYES:
                        _cover_row(cells, cov)
                    if use_hits:
                        _hits_row(fhits, np.uint64(row * cols), cells)


@contextlib.contextmanager
def compiling_rows() -> Iterator[None]:
    """Compile the row loops in here: LLVM's vectoriser without interleaving.

    A cone's rows are short (about 18 cells on W2), and LLVM's cost model interleaves the
    vector loop four times, so most rows never reach the vector body and run in the narrow
    remainder loop. With one vector body (``-force-vector-interleave=1``) every row's cells
    go through it (W2, Bayes n = 8, one thread: +17 % on the adds, docs/performance.md).
    The option is global to LLVM, so it is set only while one of these kernels compiles,
    holding numba's compiler lock (no other thread compiles meanwhile), and put back to
    LLVM's default (0: the cost model decides) afterwards: code compiled later is not
    affected. The machine code does the same adds in the same order: the values are the
    same bit for bit.
    """
    with global_compiler_lock:
        llvm.set_option("respgrid", "-force-vector-interleave=1")
        try:
            yield
        finally:
            llvm.set_option("respgrid", "-force-vector-interleave=0")


@contextlib.contextmanager
def _without_vectoriser_remarks() -> Iterator[None]:
    """Hold back LLVM's remarks on the loops it cannot vectorise at a forced width.

    LLVM writes them to the process's standard error (file descriptor 2) for every such
    loop of the linked module (about 30 lines for a first parallel entry). While the code
    in here runs, descriptor 2 goes to a temporary file; afterwards everything else written
    there is passed on to ``sys.stderr``. Where descriptor 2 cannot be duplicated (a
    process without one), nothing is caught.
    """
    sys.stderr.flush()
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    with tempfile.TemporaryFile() as caught:
        os.dup2(caught.fileno(), 2)
        try:
            yield
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            caught.seek(0)
            text = caught.read().decode(errors="replace")
            kept = [
                line
                for line in text.splitlines(keepends=True)
                if not (line.startswith("remark: ") and "loop not vectorized" in line)
            ]
            if kept:
                sys.stderr.write("".join(kept))
                sys.stderr.flush()


@contextlib.contextmanager
def compiling_worker() -> Iterator[None]:
    """Compile an update entry in here: :func:`compiling_rows`, and vector loops of 8 lanes
    (``-force-vector-width=8``).

    LLVM's cost model makes the row loops 16 float32 lanes wide (with a 4-lane epilogue);
    a row is about 18 cells on W2, padded to a multiple of 8. At 8 lanes, measured in one
    process against the code before (W2, n = 8, one thread, pairs taking turns): Bayes
    0.87-0.90 of the time, winner-take-all 0.88-0.90, Dempster-Shafer 0.84; an 8-lane
    epilogue alone (``-epilogue-vectorization-force-VF=8``) gained nothing
    (docs/performance.md, "Eight lanes"). Forced, LLVM prints a remark for every loop it
    cannot vectorise, held back here (:func:`_without_vectoriser_remarks`). The option is
    global to LLVM and set under numba's compiler lock, as in :func:`compiling_rows`; the
    lanes are independent, so the values are the same bit for bit.
    """
    with compiling_rows(), _without_vectoriser_remarks():
        llvm.set_option("respgrid", "-force-vector-width=8")
        try:
            yield
        finally:
            llvm.set_option("respgrid", "-force-vector-width=0")


def _run(entry: Callable[..., None], *args: object) -> None:
    # An entry is compiled (or loaded from numba's cache) for its arguments' types before
    # its first call, under compiling_worker().
    if not entry.signatures:  # type: ignore[attr-defined]
        with compiling_worker():
            types = tuple(numba.typeof(a) for a in args)  # type: ignore[no-untyped-call]
            entry.compile(types)  # type: ignore[attr-defined]
    entry(*args)


# One compiled worker per (method, layers), made on first use and shared by the serial and
# the parallel entry: the other rules' code and the flag tests cost registers in the row
# loop (bookkeeping spilled to the stack), not just branches (docs/performance.md, "One
# kernel per variant").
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
    # numba freezes at compile time (and its cache keys each entry by it). They take plain
    # tuples: numba types a plain tuple argument in C but a named tuple in Python, a cost
    # every streaming update would pay (docs/performance.md), so the named groups are
    # made inside.
    compiled: Callable[..., None]
    if parallel:

        def run_parallel(
            params: NDArray[np.float64],
            grid: NDArray[np.float64],
            state: tuple[NDArray[np.float32], NDArray[np.float32]],
            layers: tuple[NDArray[np.uint8], NDArray[np.uint32]],
            threads: tuple[int, int],
        ) -> None:
            workers, stripe = threads
            for worker in numba.prange(workers):
                # int64, as the serial entry's job: one machine code for both.
                job = Job(int(np.int64(worker)), workers, stripe)
                _worker(variant, job, params, grid, State(state[0], state[1]), layers)

        compiled = numba.njit(cache=True, parallel=True, error_model="numpy")(run_parallel)
    else:

        def run_serial(
            job: tuple[int, int, int],
            params: NDArray[np.float64],
            grid: NDArray[np.float64],
            state: tuple[NDArray[np.float32], NDArray[np.float32]],
            layers: tuple[NDArray[np.uint8], NDArray[np.uint32]],
        ) -> None:
            one = Job(job[0], job[1], job[2])
            _worker(variant, one, params, grid, State(state[0], state[1]), layers)

        compiled = numba.njit(cache=True, error_model="numpy")(run_serial)
    _ENTRIES[variant, parallel] = compiled
    return compiled


# A call of an entry: the compiled entry and its arguments, ``(entry, args)`` (a plain
# tuple: a named one costs 0.5 us to make, a twentieth of a streaming update).
Call = tuple[Callable[..., None], tuple[object, ...]]


def run(call: Call) -> None:
    """Call ``entry`` on ``args`` (``call = (entry, args)``), compiling it first (or loading
    it from numba's cache) under :func:`compiling_rows` if this process has not yet."""
    _run(call[0], *call[1])


def serial_call(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: State,
    layers: Layers,
) -> Call:
    """The call :func:`apply_serial` makes (its entry, not yet compiled perhaps)."""
    # One worker owning every stripe, with the job's numbers as arguments (not constants),
    # so the machine code is the parallel workers'.
    entry = _entry(_variant(method, layers.use_coverage, layers.use_hits), False)
    job = (0, 1, BLOCK_ROWS)
    return entry, (job, params, grid, (state.a, state.b), (layers.coverage, layers.hits))


def parallel_call(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: State,
    layers: Layers,
    threads: Threads,
) -> Call:
    """The call :func:`apply_parallel` makes."""
    entry = _entry(_variant(method, layers.use_coverage, layers.use_hits), True)
    args = (
        params,
        grid,
        (state.a, state.b),
        (layers.coverage, layers.hits),
        (threads.workers, threads.stripe),
    )
    return entry, args


def sibling(entry: Callable[..., object]) -> Callable[..., None] | None:
    """The same variant's other entry (parallel for a serial one and back), if made."""
    for (variant, parallel), made in _ENTRIES.items():
        if made is entry:
            return _ENTRIES.get((variant, not parallel))
    return None


def apply_serial(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: State,
    layers: Layers,
) -> None:
    """Apply all readings in ``params`` on the calling thread.

    Parameters
    ----------
    method : int
        :data:`BAYES`, :data:`DEMPSTER_SHAFER` or :data:`WINNER_TAKE_ALL`.
    params : array, shape (N, len(PARAM_COLUMNS))
        The readings (:func:`fill_params`).
    grid : array, shape (3,)
        ``ox, oy, resolution``.
    state : State
        The fusion layers.
    layers : Layers
        The optional layers and whether to write them.
    """
    run(serial_call(method, params, grid, state, layers))


def apply_parallel(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: State,
    layers: Layers,
    threads: Threads,
) -> None:
    """:func:`apply_serial` on ``threads.workers`` threads, each owning interleaved row
    stripes of ``threads.stripe`` rows (rounded up to a power of two)."""
    run(parallel_call(method, params, grid, state, layers, threads))


@numba.njit(cache=True, inline="always")
def edge_directions(c: float, s: float, ch: float, sh: float) -> tuple[float, float, float, float]:
    """``(cos a, sin a, cos b, sin b)`` of the edges ``a = theta + half``, ``b = theta - half``
    from ``cos``/``sin`` of ``theta`` and of ``half``: two trigonometric calls per reading
    instead of four. Within a few ulp of the direct values; every path (fast, exact,
    forgetting, the single update) uses these, so they agree on every cell."""
    return c * ch - s * sh, s * ch + c * sh, c * ch + s * sh, s * ch - c * sh


@numba.njit(cache=True, inline="always", error_model="numpy")
def pack_reading(
    reading: Reading,
    models: NDArray[np.float64],
    m: int,
    grid: PackGrid,
    out: NDArray[np.float64],
    k: int,
) -> tuple[int, bool]:
    """Write the parameter row ``out[k]`` of ``reading`` under sonar model ``models[m]``.

    The one packing of a reading, for a batch (:func:`fill_params`) and a single update
    (:func:`pack_one`). ``out`` has the columns ``PARAM_COLUMNS``, or one more for the
    reading's time (``respgrid.core.params.T``): then the reading needs a finite ``t``.

    Returns
    -------
    (int, bool)
        :data:`KEPT` (the row is written) or why not (:data:`BAD_POSE`: a non-finite pose;
        :data:`BAD_RANGE`: a range NaN, negative or below min_range; :data:`BAD_TIME`; or
        :data:`IGNORED`: a no-echo reading under ``no_echo="ignore"``), and whether a kept
        reading's cone reaches beyond ``grid.bounds``.
    """
    x, y, th, r, t, d_arc = reading
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(th)):
        return BAD_POSE, False
    half, rmin, rmax = models[m, M_HALF], models[m, M_RMIN], models[m, M_RMAX]
    tol = models[m, M_TOL]
    if math.isnan(r) or r < 0.0 or r < rmin:
        return BAD_RANGE, False
    forget = out.shape[1] > T
    if forget and not math.isfinite(t):
        return BAD_TIME, False
    no_echo = r >= rmax
    if no_echo and models[m, M_IGNORE_NO_ECHO] > 0.5:
        return IGNORED, False
    out[k, X], out[k, Y], out[k, THETA], out[k, HALF], out[k, RMIN] = x, y, th, half, rmin
    if no_echo:  # in front over the whole cone up to max_range, no arc
        out[k, R_FRONT], out[k, R_OUTER], out[k, FRONT_INCLUSIVE] = rmax, rmax, 1.0
        out[k, D_ARC] = 0.0
    else:
        out[k, R_FRONT], out[k, R_OUTER], out[k, FRONT_INCLUSIVE] = r - tol, r + tol, 0.0
        out[k, D_ARC] = d_arc
    out[k, BIN] = bin_of(th, grid.directions)
    out[k, D_FRONT] = models[m, M_D_FRONT]
    ch, sh = models[m, M_COS_HALF], models[m, M_SIN_HALF]
    edges = edge_directions(math.cos(th), math.sin(th), ch, sh)
    out[k, COS_A], out[k, SIN_A], out[k, COS_B], out[k, SIN_B] = edges
    if forget:
        out[k, T] = t
    bounds = grid.bounds
    xmin, ymin, xmax, ymax = sector_bbox_edges(x, y, out[k, R_OUTER], edges)
    clipped = xmin < bounds[0] or ymin < bounds[1] or xmax > bounds[2] or ymax > bounds[3]
    return KEPT, clipped


@numba.njit(cache=True, error_model="numpy")
def count_beyond(params: NDArray[np.float64], bounds: NDArray[np.float64]) -> int:
    """How many of the packed readings' cones reach beyond ``xmin, ymin, xmax, ymax``: the
    count :func:`pack_reading` makes, from the rows it wrote (for rows packed for another
    grid)."""
    count = 0
    for k in range(params.shape[0]):
        edges = (params[k, COS_A], params[k, SIN_A], params[k, COS_B], params[k, SIN_B])
        box = sector_bbox_edges(params[k, X], params[k, Y], params[k, R_OUTER], edges)
        xmin, ymin, xmax, ymax = box
        if xmin < bounds[0] or ymin < bounds[1] or xmax > bounds[2] or ymax > bounds[3]:
            count += 1
    return count


@numba.njit(cache=True, error_model="numpy")
def pack_one(
    x: float,
    y: float,
    theta: float,
    r: float,
    t: float,
    d_arc: float,
    models: NDArray[np.float64],
    directions: int,
    bounds: NDArray[np.float64],
    out: NDArray[np.float64],
) -> tuple[int, bool]:
    """:func:`pack_reading` of one reading into ``out[0]`` under model ``models[0]``.

    The streaming update's entry, so it takes scalars and arrays one by one: numba types
    those in C when called from Python but a named tuple in Python, a quarter of a short
    update (docs/performance.md).
    """
    reading = Reading(x, y, theta, r, t, d_arc)
    return pack_reading(reading, models, 0, PackGrid(directions, bounds), out, 0)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _fill_range(
    readings: ReadingArrays,
    models: Models,
    grid: PackGrid,
    out: NDArray[np.float64],
    span: tuple[int, int],
) -> tuple[int, int]:
    # Readings span[0]..span[1] - 1 into out's rows from span[0] on; (kept, clipped).
    xs, ys, ths, rs, ts, arc = readings
    has_t = ts.shape[0] > 0
    one_model = models.of.shape[0] == 0
    start, stop = span
    k = start
    clipped = 0
    for i in range(start, stop):
        t = ts[i] if has_t else math.nan
        reading = Reading(xs[i], ys[i], ths[i], rs[i], t, arc[i])
        m = 0 if one_model else models.of[i]
        status, clip = pack_reading(reading, models.rows, m, grid, out, k)
        if status == KEPT:
            clipped += clip
            k += 1
    return k - start, clipped


_FILL_CHUNK = 4096


@numba.njit(cache=True, error_model="numpy")
def fill_params(
    readings: ReadingArrays, models: Models, grid: PackGrid, out: NDArray[np.float64]
) -> tuple[int, int]:
    """:func:`fill_params_parallel` on the calling thread (for small batches)."""
    span = (0, readings.x.shape[0])
    return _fill_range(readings, models, grid, out, span)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def fill_params_parallel(
    readings: ReadingArrays, models: Models, grid: PackGrid, out: NDArray[np.float64]
) -> tuple[int, int]:
    """Fill ``out`` with the parameters of the readings to apply, in order.

    Parameters
    ----------
    readings : ReadingArrays
        ``x, y, theta, r, t`` (``t`` empty without forgetting) and each reading's arc delta
        (the rule's value of the echo probability; ignored for no-echo and skipped readings).
    models : Models
        The sonar models' resolved constants and which model each reading takes.
    grid : PackGrid
        The number of direction bins and the grid's ``xmin, ymin, xmax, ymax``.
    out : array, shape (N, len(PARAM_COLUMNS)) or one more column for ``t``
        Output rows (:func:`pack_reading`).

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
    count = readings.x.shape[0]
    chunks = (count + _FILL_CHUNK - 1) // _FILL_CHUNK
    kept = np.zeros(chunks, dtype=np.int64)
    clipped = np.zeros(chunks, dtype=np.int64)
    for j in numba.prange(chunks):
        span = (j * _FILL_CHUNK, min(count, (j + 1) * _FILL_CHUNK))
        kept[j], clipped[j] = _fill_range(readings, models, grid, out, span)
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
