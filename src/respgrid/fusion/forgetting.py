"""Forgetting: evidence that decays toward the prior with a half-life, applied lazily.

The paper closes (section 6) with "dynamic extensions which will make the response grid
approach suitable for use in changing environments". This is one: every direction bin of
every cell forgets its evidence exponentially in *log time*, with a half-life ``h`` seconds.
A bin's value ``v`` stands for its evidence at a reference time ``t_last`` (its last update);
at a later time ``t`` it is worth::

    v(t) = prior + (v - prior) * 2 ** (-(t - t_last) / h)

with ``prior`` the value of a bin that has seen nothing: the eq. 9 prior log-odds for Bayes,
0 for the Dempster-Shafer weights (the vacuous mass (0, 0, 1)) and 0 for winner-take-all
evidence. For the additive methods this is exactly "each reading's contribution is weighted
by ``2 ** (-age / h)``": the log-odds (or weight) distance to the prior halves per half-life.
For winner-take-all, whose evidence combines by ``max`` (eq. 31), both ``Ev(R)`` and
``Ev(not R)`` decay toward 0, so the stored value is ``max_i Ev_i * 2 ** (-age_i / h)``: the best
piece of evidence, discounted by its age.

Lazy: the kernel decays a bin only when a reading touches it (a multiply by the bin's time
scale, see :mod:`respgrid.fusion.decay_rows`), so forgetting costs nothing where nothing is
updated; :func:`decayed` gives every bin's value at one time when results are read. A
reading *older* than a bin's reference time (readings out of time order) adds its evidence
discounted to that reference time instead, so the state is the same function of the
readings' times whatever order they are applied in, and two maps decayed to a common time
combine exactly (see ``docs/beyond-the-paper.md``).

Per-reading parameters are the rows of :data:`FORGETTING_COLUMNS`: the columns of
:data:`respgrid.core.params.PARAM_COLUMNS` and the reading's time in seconds (column
:data:`respgrid.core.params.T`), read by name.
The kernel walks the cone as the update kernels do, sixteen rows at a time
(:func:`respgrid.core.cone.row_block`), each fast row in one vectorised loop that decays, adds
and moves ``t_last`` and the time scale (a block's fast rows in one call), the others cell by
cell on :func:`respgrid.core.cone.row_spans`'s spans, with the same operations, so both give
the same bits (:mod:`respgrid.fusion.decay_rows`); the parallel variant splits the rows among
threads as the update kernels do, with the same result. On a state larger than
:data:`PREFETCH_MIN_BYTES` the walk prefetches a row block's bins before its row loops
(:func:`respgrid.fusion.decay_rows.prefetch_block`), so that the cache misses of a cone's rows
overlap.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from typing import NamedTuple

import llvmlite.binding as llvm
import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.core.cone import (
    ARC,
    BLOCK_ROWS,
    GEOM_SIZE,
    MAX_SPANS_PER_ROW,
    ROW_EMPTY,
    ROW_EXACT,
    ROW_FIELDS,
    Cone,
    cone_setup,
    row_block,
    row_spans,
)
from respgrid.core.params import (
    BIN,
    COS_A,
    COS_B,
    D_ARC,
    D_FRONT,
    FORGETTING_COLUMNS,
    FRONT_INCLUSIVE,
    R_FRONT,
    R_OUTER,
    RMIN,
    SIN_A,
    SIN_B,
    T,
    X,
    Y,
)
from respgrid.fusion import kernels
from respgrid.fusion.decay_rows import (
    Block,
    Flat,
    Offsets,
    bayes_exact_row,
    bayes_rows,
    cell,
    ds_exact_row,
    ds_rows,
    far_cells,
    padded_end,
    prefetch_block,
    reading_now,
    time_scales,
    wta_exact_row,
    wta_rows,
)
from respgrid.fusion.kernels import Cells, Job, Layers, Threads

__all__ = [
    "FORGETTING_COLUMNS",
    "Decay",
    "ForgettingState",
    "apply_forgetting",
    "apply_forgetting_parallel",
    "decay_factor",
    "decayed",
    "time_scales",
]


class ForgettingState(NamedTuple):
    """The float32 layers ``(n, rows, cols)`` (``b`` is ``(1, 1, 1)`` for Bayes), the
    float64 reference time of each bin, ``-inf`` for a bin never touched, and each bin's time
    scale, :func:`time_scales` of ``t_last`` (what the kernel keeps in step with it; see
    :mod:`respgrid.fusion.decay_rows`)."""

    a: NDArray[np.float32]
    b: NDArray[np.float32]
    t_last: NDArray[np.float64]
    scale: NDArray[np.float64]


class Decay(NamedTuple):
    """What a bin of ``a`` decays toward (pass the float32 value the layer is initialised
    with, so that a bin holding the prior keeps it exactly; ``b`` decays toward 0) and the
    half-life in seconds."""

    prior: float
    half_life: float


def decay_factor(age: float | NDArray[np.float64], half_life: float) -> NDArray[np.float64]:
    """``2 ** (-age / half_life)``: the share of its evidence a bin keeps after ``age`` seconds.

    Examples
    --------
    >>> float(decay_factor(10.0, 10.0)), float(decay_factor(np.inf, 10.0))
    (0.5, 0.0)
    """
    return np.asarray(np.exp2(-np.asarray(age, dtype=np.float64) / half_life))


@numba.njit(cache=True, error_model="numpy")
def _cover_cells(bits: NDArray[np.uint8], cbase: np.uint64, bit: np.uint8, cells: Cells) -> None:
    """``bits[cbase + c] |= bit`` on a fast row's cells but the unseen ones (a call of its
    own, as in the plain kernels: inlined, the byte loop became one store per lane)."""
    lo, hi, _, _, m_lo, m_hi, cols = cells
    for c in range(lo, padded_end(lo, hi, cols) + 1):
        skip = (c >= m_lo and c <= m_hi) or c > hi
        j = cbase + np.uint64(c)
        v = bits[j]
        bits[j] = v if skip else v | bit


@numba.njit(cache=True, error_model="numpy")
def _count_cells(counts: NDArray[np.uint32], hbase: np.uint64, cells: Cells) -> None:
    """``counts[hbase + c] += 1`` on a fast row's cells but the unseen ones."""
    lo, hi, _, _, m_lo, m_hi, cols = cells
    for c in range(lo, padded_end(lo, hi, cols) + 1):
        skip = (c >= m_lo and c <= m_hi) or c > hi
        counts[hbase + np.uint64(c)] += np.uint32(0) if skip else np.uint32(1)


# The compiled entries take plain tuples, which numba types in C when called from Python
# (a named tuple in Python, a cost on every streaming update: docs/performance.md); the
# named groups are made inside.
_Arrays4 = tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float64], NDArray[np.float64]]
_Layers4 = tuple[NDArray[np.uint8], NDArray[np.uint32], bool, bool]


@numba.njit(cache=True)
def _serial(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: _Arrays4,
    layers: _Layers4,
    decay: tuple[float, float],
) -> None:
    rows = max(state[0].shape[1], 1)
    _forget_rows(
        Job(0, 1, rows),
        method,
        params,
        grid,
        ForgettingState(state[0], state[1], state[2], state[3]),
        Layers(layers[0], layers[1], layers[2], layers[3]),
        Decay(decay[0], decay[1]),
    )


@numba.njit(cache=True, parallel=True)
def _parallel(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: _Arrays4,
    layers: _Layers4,
    decay: tuple[float, float],
    threads: tuple[int, int],
) -> None:
    workers, stripe = threads
    for worker in numba.prange(workers):
        _forget_rows(
            Job(worker, workers, stripe),
            method,
            params,
            grid,
            ForgettingState(state[0], state[1], state[2], state[3]),
            Layers(layers[0], layers[1], layers[2], layers[3]),
            Decay(decay[0], decay[1]),
        )


def apply_forgetting(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: ForgettingState,
    layers: Layers,
    decay: Decay,
) -> None:
    """Apply the readings of ``params`` in order on the calling thread, decaying every
    touched bin first (parameters as for :func:`apply_forgetting_parallel`)."""
    arrays = (state.a, state.b, state.t_last, state.scale)
    _run(_serial, method, params, grid, arrays, _plain(layers), (decay.prior, decay.half_life))


def apply_forgetting_parallel(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: ForgettingState,
    layers: Layers,
    decay: Decay,
    threads: Threads,
) -> None:
    """Apply the readings of ``params`` in order, decaying every touched bin first.

    Worker ``j`` of ``workers`` owns the rows whose stripe ``row // stripe`` is ``j mod
    workers`` and walks every reading, so each cell sees the readings in order and the
    result equals :func:`apply_forgetting`'s bit for bit (as in ``kernels.apply_parallel``).

    Parameters
    ----------
    method : int
        :data:`respgrid.fusion.kernels.BAYES`, ``DEMPSTER_SHAFER`` or ``WINNER_TAKE_ALL``.
    params : array, shape (N, len(FORGETTING_COLUMNS))
        One row per reading, columns :data:`FORGETTING_COLUMNS`.
    grid : array, shape (3,)
        ``ox, oy, resolution``.
    state : ForgettingState
        The layers and each bin's reference time.
    layers : kernels.Layers
        The mapper's optional layers (bit per bin; uint32 counts) and whether to write them.
    decay : Decay
        The prior the layers decay toward, and the half-life.
    threads : kernels.Threads
        Threads, and rows per stripe.
    """
    arrays = (state.a, state.b, state.t_last, state.scale)
    decay_values = (decay.prior, decay.half_life)
    workers = (threads.workers, threads.stripe)
    _run(_parallel, method, params, grid, arrays, _plain(layers), decay_values, workers)


@contextlib.contextmanager
def _eight_wide() -> Iterator[None]:
    """Compile the row loops in here: :func:`respgrid.fusion.kernels.compiling_rows` (no
    interleaving) and vector loops of 8 cells (``-force-vector-width=8``). LLVM's cost model
    picks 4 for the row loops' float64 lanes (the decay, ``t_last`` and the scales), half the
    plain kernels' 8 float32 lanes; with 8 the loop body is one 8-cell step (one AVX-512
    register of float64 on the development host, two AVX2 ones elsewhere). Set only while
    the row loops compile, under numba's compiler lock, and put back to the default (0: the
    cost model decides). Forced, LLVM prints a remark for every loop it cannot vectorise, so
    only the row loops compile under it (:func:`_run`). The lanes are independent: the bits
    do not depend on the width."""
    with kernels.compiling_rows():
        llvm.set_option("respgrid", "-force-vector-width=8")
        try:
            yield
        finally:
            llvm.set_option("respgrid", "-force-vector-width=0")


def _compile_rows() -> None:
    """The row loops, compiled (or loaded from numba's cache) for the walk's argument types by
    a call on an empty row: the walk's calls then find them compiled."""
    one32, one64 = np.zeros(1, dtype=np.float32), np.zeros(1, dtype=np.float64)
    flat = Flat(one32, one32.copy(), one64, one64.copy())
    lo, hi = np.int32(0), np.int32(-1)  # the walk's cells are the row block's int32
    cells = Cells(lo, hi, lo, hi, lo, hi, 1)  # type: ignore[arg-type]
    now = reading_now(0.0, 1.0, 0.0, (0.0, 0.0))
    base = np.uint64(0)
    where = Offsets(0.0, 1.0, 0.0, 0.0)
    for row in (bayes_exact_row, ds_exact_row):
        row(flat, base, cells, now)
    wta_exact_row(flat, base, cells, now, where)
    # A block of empty rows, typed as the walk's (int32 rows, int64 counts and offsets).
    rows = np.zeros((ROW_FIELDS, BLOCK_ROWS), dtype=np.int32)
    block = Block(rows, 0, 0, 0, 1, np.zeros(BLOCK_ROWS, dtype=np.int64))
    bayes_rows(flat, block, now)
    ds_rows(flat, block, now)
    wta_rows(flat, block, now, (0.0, 1.0, 0.0, 0.0, 0.0))


def _run(entry: Callable[..., None], *args: object) -> None:
    # An entry is compiled (or loaded from numba's cache) for its arguments' types before
    # its first call: its row loops 8 wide first, then the rest without interleaving.
    if not entry.signatures:  # type: ignore[attr-defined]
        with _eight_wide():
            _compile_rows()
        with kernels.compiling_rows():
            types = tuple(numba.typeof(a) for a in args)  # type: ignore[no-untyped-call]
            entry.compile(types)  # type: ignore[attr-defined]
    entry(*args)


def _plain(layers: Layers) -> _Layers4:
    return (layers.coverage, layers.hits, layers.use_coverage, layers.use_hits)


@numba.njit(cache=True, error_model="numpy")
def _forget_rows(
    job: Job,
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: ForgettingState,
    layers: Layers,
    decay: Decay,
) -> None:
    # The flat views, made once, reach the walk as arguments of a call: made in the same
    # function, they kept the compiler from vectorising the row loops (it could not tell
    # the views apart; arguments it checks at run time).
    coverage, hits, use_coverage, use_hits = layers
    state_a, state_b, t_last, scale = state
    flat = Flat(
        state_a.reshape(state_a.size),
        state_b.reshape(state_b.size),
        t_last.reshape(t_last.size),
        scale.reshape(scale.size),
    )
    flat_layers = Layers(
        coverage.reshape(coverage.size), hits.reshape(hits.size), use_coverage, use_hits
    )
    task = (state_a.shape[1], state_a.shape[2])
    # This worker's own copy of the grid: a shared array costs atomic reference-count
    # updates on a cache line both threads write (as in kernels._worker).
    mine = grid.copy()
    if method == kernels.BAYES:
        _WALK_BAYES(job, task, params, mine, flat, flat_layers, decay)
    elif method == kernels.DEMPSTER_SHAFER:
        _WALK_DEMPSTER_SHAFER(job, task, params, mine, flat, flat_layers, decay)
    else:
        _WALK_WINNER_TAKE_ALL(job, task, params, mine, flat, flat_layers, decay)


# Bytes per bin with forgetting (the float32 layers, the float64 t_last and time scale),
# and the state size from which the walk prefetches a row block's bins: twice a core's L2
# on the development host (1 MiB).
BIN_BYTES = 4 + 8 + 8
BIN_BYTES_TWO = 4 + 4 + 8 + 8
PREFETCH_MIN_BYTES = 2 << 20


def _walker(method: int) -> Callable[..., None]:
    """The walk of one rule, compiled with ``method`` a constant (a closure variable, which
    numba freezes; its cache keys each walk by it). With the three rules' row loops in one
    machine code the walk ran about 2.5 times slower (W2, Bayes, one thread): the loops'
    bookkeeping no longer fit in registers, as in the plain kernels (``kernels._entry``)."""

    @numba.njit(cache=True, error_model="numpy")
    def walk(
        job: Job,
        task: tuple[int, int],
        params: NDArray[np.float64],
        grid: NDArray[np.float64],
        flat: Flat,
        layers: Layers,
        decay: Decay,
    ) -> None:
        """Worker ``job.worker``'s rows of every reading in ``params``, on the flat views;
        ``task``: the layers' rows and columns."""
        worker, workers, stripe = job
        rows, cols = task
        fcov, fhits, use_coverage, use_hits = layers
        two = method != kernels.BAYES
        ox, oy, res = grid[0], grid[1], grid[2]
        spans = np.empty((MAX_SPANS_PER_ROW, 4), dtype=np.int64)
        geom = np.empty(GEOM_SIZE, dtype=np.float64)
        blk = np.empty((ROW_FIELDS, BLOCK_ROWS), dtype=np.int32)
        lefts = np.zeros(BLOCK_ROWS, dtype=np.int64)
        plain_rest = use_coverage or use_hits  # a fast row's work after its first loop
        # Stripes of 1 << shift rows (stripe rounded up to a power of two), found by shifts
        # rather than a division per row. Ownership only decides who computes a row, so the
        # result is the same for any stripe.
        shift = 0
        while (1 << shift) < stripe:
            shift += 1
        step = 1 << shift
        # A state about the size of a core's L2 or smaller stays in cache: prefetching its
        # lines would only cost instructions (a quarter more time on a 3 x 3 m map).
        far = flat.t.size * (BIN_BYTES_TWO if two else BIN_BYTES) > PREFETCH_MIN_BYTES
        for i in range(params.shape[0]):
            sx, sy = params[i, X], params[i, Y]
            b = int(params[i, BIN])
            now = reading_now(
                params[i, T], decay.half_life, decay.prior, (params[i, D_FRONT], params[i, D_ARC])
            )
            cone = Cone(
                sx,
                sy,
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
            s0 = r0 >> shift
            first = s0 + (worker - s0) % workers
            for st in range(first, (r1 >> shift) + 1, workers):
                ra = max(r0, st << shift)
                rb = min(r1, (st << shift) + step - 1)
                for q in range(ra, rb + 1, BLOCK_ROWS):
                    row_block(geom, grid, cols, q, blk)
                    count = min(BLOCK_ROWS, rb - q + 1)
                    block = Block(blk, count, q, (b * rows + q) * cols, cols, lefts)
                    # The block's bins prefetched before its rows' loops: in a large map
                    # the rows miss L2 one after another otherwise (docs/performance.md).
                    if far:
                        prefetch_block(flat, block, two)
                    # The fast rows' first loops, the block's in one call.
                    if method == kernels.BAYES:
                        bayes_rows(flat, block, now)
                    elif method == kernels.DEMPSTER_SHAFER:
                        ds_rows(flat, block, now)
                    else:
                        wta_rows(flat, block, now, (ox, res, sx, oy, sy))
                    for k in range(count):
                        status = blk[0, k]
                        if status == ROW_EMPTY:
                            continue
                        if status != ROW_EXACT and lefts[k] == 0 and not plain_rest:
                            continue
                        row = q + k
                        base = (b * rows + row) * cols  # the row's column 0 in a and t_last
                        where = Offsets(ox, res, sx, oy + (row + 0.5) * res - sy)
                        if status == ROW_EXACT:
                            n_spans = row_spans(row, geom, grid, cols, spans, 0)
                            for m in range(n_spans):
                                c0, c1 = spans[m, 1], spans[m, 2]
                                arc = spans[m, 3] == ARC
                                for c in range(c0, c1 + 1):
                                    dx = ox + (c + 0.5) * res - sx
                                    s = math.sqrt(dx * dx + where.dy * where.dy)
                                    cell(
                                        method,
                                        flat,
                                        (base + c, base + c if two else 0),
                                        arc,
                                        now,
                                        s,
                                    )
                                if use_coverage:
                                    cbase = (byte * rows + row) * cols
                                    for c in range(c0, c1 + 1):
                                        fcov[cbase + c] |= bit
                                if use_hits:
                                    for c in range(c0, c1 + 1):
                                        fhits[row * cols + c] += np.uint32(1)
                            continue
                        cells = Cells(
                            int(blk[1, k]),
                            int(blk[2, k]),
                            int(blk[3, k]),
                            int(blk[4, k]),
                            int(blk[5, k]),
                            int(blk[6, k]),
                            cols,
                        )
                        ubase = np.uint64(base)
                        left = lefts[k]
                        if left and method == kernels.BAYES:
                            left = bayes_exact_row(flat, ubase, cells, now)
                        elif left and method == kernels.DEMPSTER_SHAFER:
                            left = ds_exact_row(flat, ubase, cells, now)
                        elif left:
                            left = wta_exact_row(flat, ubase, cells, now, where)
                        if left:
                            far_cells(method, flat, base, cells, now, where)
                        if use_coverage:
                            _cover_cells(fcov, np.uint64((byte * rows + row) * cols), bit, cells)
                        if use_hits:
                            _count_cells(fhits, np.uint64(row * cols), cells)

    return walk


_WALKS = (
    _walker(kernels.BAYES),
    _walker(kernels.DEMPSTER_SHAFER),
    _walker(kernels.WINNER_TAKE_ALL),
)
_WALK_BAYES, _WALK_DEMPSTER_SHAFER, _WALK_WINNER_TAKE_ALL = _WALKS


def decayed(
    state_a: NDArray[np.float32],
    state_b: NDArray[np.float32] | None,
    t_last: NDArray[np.float64],
    time: float,
    decay: Decay | tuple[float, float],
) -> tuple[NDArray[np.float32], NDArray[np.float32] | None]:
    """The layers as of ``time`` (seconds): new float32 arrays, the inputs unchanged.

    ``decay`` is ``(prior, half_life)`` as for :func:`apply_forgetting`; ``state_b`` (the
    second layer of the two-layer methods, ``None`` for Bayes) decays toward 0. A bin whose
    reference time is ``time`` or later keeps its value.

    Examples
    --------
    >>> a = np.full((1, 1, 1), 3.0, dtype=np.float32)
    >>> now, _ = decayed(a, None, np.zeros((1, 1, 1)), 10.0, (1.0, 10.0))
    >>> float(now[0, 0, 0]), float(a[0, 0, 0])
    (2.0, 3.0)
    """
    prior, half_life = decay
    f = decay_factor(np.maximum(time - t_last, 0.0), half_life)
    a = (prior + (state_a.astype(np.float64) - prior) * f).astype(np.float32)
    # A bin holding exactly the prior keeps it (Bayes occupancy tests for untouched bins).
    a[state_a == np.float32(prior)] = np.float32(prior)
    b = None if state_b is None else (state_b.astype(np.float64) * f).astype(np.float32)
    return a, b
