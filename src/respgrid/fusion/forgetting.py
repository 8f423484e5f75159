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

Lazy: the kernel decays a bin only when a reading touches it (one ``exp2`` per touched cell),
so forgetting costs nothing where nothing is updated; :func:`decayed` gives every bin's value at
one time when results are read. A reading *older* than a bin's reference time (readings out
of time order) adds its evidence discounted to that reference time instead, so the state is
the same function of the readings' times whatever order they are applied in, and two maps
decayed to a common time combine exactly (see ``docs/beyond-the-paper.md``).

Per-reading parameters are the rows of :data:`FORGETTING_COLUMNS`: the columns of
:data:`respgrid.core.params.PARAM_COLUMNS` and the reading's time in seconds (column
:data:`respgrid.core.params.T`), read by name.
The kernel walks the cone with :func:`respgrid.core.cone.row_spans` (the exact path); the parallel
variant splits the rows among threads as the update kernels do, with the same result.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.core.cone import (
    ARC,
    GEOM_SIZE,
    MAX_SPANS_PER_ROW,
    Cone,
    cone_row_range,
    exact_geom,
    row_spans,
    sector_bbox_edges,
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
from respgrid.fusion.kernels import Job, Layers, Threads

__all__ = [
    "FORGETTING_COLUMNS",
    "Decay",
    "ForgettingState",
    "apply_forgetting",
    "apply_forgetting_parallel",
    "decay_factor",
    "decayed",
]


class ForgettingState(NamedTuple):
    """The float32 layers ``(n, rows, cols)`` (``b`` is ``(1, 1, 1)`` for Bayes) and the
    float64 reference time of each bin, ``-inf`` for a bin never touched."""

    a: NDArray[np.float32]
    b: NDArray[np.float32]
    t_last: NDArray[np.float64]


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


@numba.njit(cache=True, inline="always")
def _decay_cell(
    a: NDArray[np.float32],
    b: NDArray[np.float32],
    two: bool,
    j: tuple[int, int],
    decay: Decay,
    f: float,
) -> None:
    # ``j``: the bin's index in ``a`` and in ``b``.
    prior = decay.prior
    a[j[0]] = np.float32(prior + (np.float64(a[j[0]]) - prior) * f)
    if two:
        b[j[1]] = np.float32(np.float64(b[j[1]]) * f)


# The compiled entries take plain tuples, which numba types in C when called from Python
# (a named tuple in Python, a cost on every streaming update: docs/performance.md); the
# named groups are made inside.
_Arrays3 = tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.float64]]
_Layers4 = tuple[NDArray[np.uint8], NDArray[np.uint32], bool, bool]


@numba.njit(cache=True)
def _serial(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: _Arrays3,
    layers: _Layers4,
    decay: tuple[float, float],
) -> None:
    rows = max(state[0].shape[1], 1)
    _forget_rows(
        Job(0, 1, rows),
        method,
        params,
        grid,
        ForgettingState(state[0], state[1], state[2]),
        Layers(layers[0], layers[1], layers[2], layers[3]),
        Decay(decay[0], decay[1]),
    )


@numba.njit(cache=True, parallel=True)
def _parallel(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: _Arrays3,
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
            ForgettingState(state[0], state[1], state[2]),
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
    arrays = (state.a, state.b, state.t_last)
    _serial(method, params, grid, arrays, _plain(layers), (decay.prior, decay.half_life))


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
    arrays = (state.a, state.b, state.t_last)
    decay_values = (decay.prior, decay.half_life)
    workers = (threads.workers, threads.stripe)
    _parallel(method, params, grid, arrays, _plain(layers), decay_values, workers)


def _plain(layers: Layers) -> _Layers4:
    return (layers.coverage, layers.hits, layers.use_coverage, layers.use_hits)


@numba.njit(cache=True)
def _forget_rows(
    job: Job,
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state: ForgettingState,
    layers: Layers,
    decay: Decay,
) -> None:
    worker, workers, stripe = job
    coverage, hits, use_coverage, use_hits = layers
    state_a, state_b, t_last = state
    half_life = decay.half_life
    two = method != kernels.BAYES
    rows = state_a.shape[1]
    cols = state_a.shape[2]
    ox, oy, res = grid[0], grid[1], grid[2]
    # Flat views made once: a row view per row costs atomic reference-count updates on a
    # cache line both threads write (as in kernels._worker).
    fa = state_a.reshape(state_a.size)
    fb = state_b.reshape(state_b.size)
    ft = t_last.reshape(t_last.size)
    fcov = coverage.reshape(coverage.size)
    fhits = hits.reshape(hits.size)
    spans = np.empty((MAX_SPANS_PER_ROW, 4), dtype=np.int64)
    geom = np.empty(GEOM_SIZE, dtype=np.float64)
    # Stripes of 1 << shift rows (stripe rounded up to a power of two), found by shifts
    # rather than a division per row. Ownership only decides who computes a row, so the
    # result is the same for any stripe.
    shift = 0
    while (1 << shift) < stripe:
        shift += 1
    for i in range(params.shape[0]):
        sx, sy = params[i, X], params[i, Y]
        r_outer = params[i, R_OUTER]
        b = int(params[i, BIN])
        d_front = params[i, D_FRONT]
        d_arc = params[i, D_ARC]
        t = params[i, T]
        # The edges' cos and sin as the batch computed them (kernels.pack_reading).
        edges = (params[i, COS_A], params[i, SIN_A], params[i, COS_B], params[i, SIN_B])
        ca, sa, cb, sb = edges
        rmin, r_front, incl = params[i, RMIN], params[i, R_FRONT], params[i, FRONT_INCLUSIVE]
        exact_geom(Cone(sx, sy, ca, sa, cb, sb, rmin, r_front, r_outer, incl), geom)
        _, ymin, _, ymax = sector_bbox_edges(sx, sy, r_outer, edges)
        r0, r1 = cone_row_range(sy, ymin, ymax, oy, res, rows)
        bit = np.uint8(1 << (b & 7))
        s0 = r0 >> shift
        first = s0 + (worker - s0) % workers
        for st in range(first, (r1 >> shift) + 1, workers):
            for row in range(max(r0, st << shift), min(r1, ((st + 1) << shift) - 1) + 1):
                k = row_spans(row, geom, grid, cols, spans, 0)
                dy = oy + (row + 0.5) * res - sy
                base = (b * rows + row) * cols  # the row's column 0 in state_a and t_last
                base_b = base if two else 0
                for m in range(k):
                    arc = spans[m, 3] == ARC
                    for c in range(spans[m, 1], spans[m, 2] + 1):
                        j = base + c
                        tl = ft[j]
                        scale = 1.0
                        if t >= tl:
                            if t > tl:
                                f = 0.0 if tl == -math.inf else 2.0 ** (-(t - tl) / half_life)
                                _decay_cell(fa, fb, two, (j, base_b + c), decay, f)
                                ft[j] = t
                        else:
                            # An older reading: its evidence, discounted to the bin's time.
                            scale = 2.0 ** (-(tl - t) / half_life)
                        if method == kernels.BAYES:
                            fa[j] += np.float32(scale * (d_arc if arc else d_front))
                        elif method == kernels.DEMPSTER_SHAFER:
                            if arc:
                                fa[j] += np.float32(scale * d_arc)
                            else:
                                fb[base_b + c] += np.float32(scale * d_front)
                        else:
                            dx = ox + (c + 0.5) * res - sx
                            ev = np.float32(scale / math.sqrt(dx * dx + dy * dy))
                            if arc:
                                fa[j] = max(fa[j], ev)
                            else:
                                fb[base_b + c] = max(fb[base_b + c], ev)
                    if use_coverage:
                        cbase = ((b >> 3) * rows + row) * cols
                        for c in range(spans[m, 1], spans[m, 2] + 1):
                            fcov[cbase + c] |= bit
                    if use_hits:
                        for c in range(spans[m, 1], spans[m, 2] + 1):
                            fhits[row * cols + c] += np.uint32(1)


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
