"""The update kernels: walk each reading's cone spans and apply one fusion rule.

One kernel serves the three methods; the method code selects the rule outside the
innermost loop:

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

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.cone import (
    ARC,
    GEOM_SIZE,
    MAX_SPANS_PER_ROW,
    ROW_EMPTY,
    ROW_EXACT,
    cone_setup,
    row_interval,
    row_spans,
)

__all__ = [
    "BAYES",
    "DEMPSTER_SHAFER",
    "PARAM_COLUMNS",
    "WINNER_TAKE_ALL",
    "apply_parallel",
    "apply_serial",
]

BAYES = 0
DEMPSTER_SHAFER = 1
WINNER_TAKE_ALL = 2

PARAM_COLUMNS = (
    "x", "y", "theta", "half", "rmin", "r_front", "r_outer", "front_inclusive",
    "bin", "d_front", "d_arc",
)  # fmt: skip


@numba.njit(cache=True, inline="always")
def _update_span(
    method: int, b: int, row: int, c0: int, c1: int, arc: bool, d_front: float, d_arc: float,
    dy2: float, xs: tuple[float, float, float], state_a: NDArray[np.float32],
    state_b: NDArray[np.float32],
) -> None:  # fmt: skip
    """One span of one kind: the exact path's update (rows :func:`row_interval` leaves)."""
    ox, res, sx = xs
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
            dx = ox + (c + 0.5) * res - sx
            ev = _evidence(dx * dx + dy2)
            if ev > target[b, row, c]:
                target[b, row, c] = ev


@numba.njit(cache=True, inline="always")
def _evidence(s2: float) -> np.float32:
    # eq. 24-25: 1/s, in float32 (the stored precision; float32 sqrt and division are
    # correctly rounded, so this is within one float32 ulp of 1/s).
    return np.float32(np.float32(1.0) / np.sqrt(np.float32(s2)))


@numba.njit(cache=True)
def _apply_rows(
    worker: int,
    workers: int,
    stripe: int,
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state_a: NDArray[np.float32],
    state_b: NDArray[np.float32],
    coverage: NDArray[np.uint8],
    hits: NDArray[np.uint32],
    use_coverage: bool,
    use_hits: bool,
) -> None:
    rows = state_a.shape[1]
    cols = state_a.shape[2]
    # Arrays handed to calls are this worker's own: passing a shared array costs an atomic
    # reference count update on a cache line every thread writes.
    grid = grid.copy()
    ox, res = grid[0], grid[2]
    spans = np.empty((MAX_SPANS_PER_ROW, 4), dtype=np.int64)
    geom = np.empty(GEOM_SIZE, dtype=np.float64)
    for i in range(params.shape[0]):
        sx = params[i, 0]
        b = int(params[i, 8])
        d_front = params[i, 9]
        d_arc = params[i, 10]
        f_front = np.float32(d_front)
        f_arc = np.float32(d_arc)
        r0, r1 = cone_setup(params, i, grid, rows, geom)
        byte = b >> 3
        bit = np.uint8(1 << (b & 7))
        # The stripes of this worker that meet rows r0..r1 (all of them when workers == 1).
        s0 = r0 // stripe
        first = s0 + (worker - s0) % workers
        for s in range(first, r1 // stripe + 1, workers):
            for row in range(max(r0, s * stripe), min(r1, s * stripe + stripe - 1) + 1):
                status, lo, hi, f_lo, f_hi, m_lo, m_hi, dy2 = row_interval(row, geom, grid, cols)
                if status == ROW_EMPTY:
                    continue
                if status == ROW_EXACT:
                    k = row_spans(row, geom, grid, cols, spans, 0)
                    for m in range(k):
                        c0, c1 = spans[m, 1], spans[m, 2]
                        _update_span(
                            method, b, row, c0, c1, spans[m, 3] == ARC, d_front, d_arc, dy2,
                            (ox, res, sx), state_a, state_b,
                        )  # fmt: skip
                        if use_coverage:
                            for c in range(c0, c1 + 1):
                                coverage[byte, row, c] |= bit
                        if use_hits:
                            for c in range(c0, c1 + 1):
                                hits[row, c] += np.uint32(1)
                    continue
                # Arc, front (split by the unseen cells near the sensor, most rows have
                # none: m_lo = hi + 1, m_hi = hi), arc: each cell updated once.
                arc_end = min(hi, f_lo - 1)
                arc_start = max(lo, f_hi + 1)
                front_end = min(f_hi, m_lo - 1)
                front_start = max(f_lo, m_hi + 1)
                if method == BAYES:
                    for c in range(lo, arc_end + 1):
                        state_a[b, row, c] += f_arc
                    for c in range(f_lo, front_end + 1):
                        state_a[b, row, c] += f_front
                    for c in range(front_start, f_hi + 1):
                        state_a[b, row, c] += f_front
                    for c in range(arc_start, hi + 1):
                        state_a[b, row, c] += f_arc
                elif method == DEMPSTER_SHAFER:
                    for c in range(lo, arc_end + 1):
                        state_a[b, row, c] += f_arc
                    for c in range(f_lo, front_end + 1):
                        state_b[b, row, c] += f_front
                    for c in range(front_start, f_hi + 1):
                        state_b[b, row, c] += f_front
                    for c in range(arc_start, hi + 1):
                        state_a[b, row, c] += f_arc
                else:
                    for c in range(lo, arc_end + 1):
                        dx = ox + (c + 0.5) * res - sx
                        state_a[b, row, c] = max(state_a[b, row, c], _evidence(dx * dx + dy2))
                    for c in range(f_lo, front_end + 1):
                        dx = ox + (c + 0.5) * res - sx
                        state_b[b, row, c] = max(state_b[b, row, c], _evidence(dx * dx + dy2))
                    for c in range(front_start, f_hi + 1):
                        dx = ox + (c + 0.5) * res - sx
                        state_b[b, row, c] = max(state_b[b, row, c], _evidence(dx * dx + dy2))
                    for c in range(arc_start, hi + 1):
                        dx = ox + (c + 0.5) * res - sx
                        state_a[b, row, c] = max(state_a[b, row, c], _evidence(dx * dx + dy2))
                if use_coverage:
                    for c in range(lo, m_lo):
                        coverage[byte, row, c] |= bit
                    for c in range(m_hi + 1, hi + 1):
                        coverage[byte, row, c] |= bit
                if use_hits:
                    for c in range(lo, m_lo):
                        hits[row, c] += np.uint32(1)
                    for c in range(m_hi + 1, hi + 1):
                        hits[row, c] += np.uint32(1)


@numba.njit(cache=True)
def apply_serial(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state_a: NDArray[np.float32],
    state_b: NDArray[np.float32],
    coverage: NDArray[np.uint8],
    hits: NDArray[np.uint32],
    use_coverage: bool,
    use_hits: bool,
) -> None:
    """Apply all readings in ``params`` on the calling thread."""
    stripe = max(state_a.shape[1], 1)
    _apply_rows(
        0, 1, stripe, method, params, grid, state_a, state_b, coverage, hits, use_coverage,
        use_hits,
    )  # fmt: skip


@numba.njit(cache=True, parallel=True)
def apply_parallel(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state_a: NDArray[np.float32],
    state_b: NDArray[np.float32],
    coverage: NDArray[np.uint8],
    hits: NDArray[np.uint32],
    use_coverage: bool,
    use_hits: bool,
    workers: int,
    stripe: int,
) -> None:
    """Apply all readings with ``workers`` threads, each owning interleaved row stripes."""
    for worker in numba.prange(workers):
        _apply_rows(
            worker, workers, stripe, method, params, grid, state_a, state_b,
            coverage, hits, use_coverage, use_hits,
        )  # fmt: skip
