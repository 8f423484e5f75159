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

import math

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.cone import ARC, MAX_SPANS_PER_ROW, cone_row_range, row_spans, sector_bbox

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
    ox, oy, res = grid[0], grid[1], grid[2]
    spans = np.empty((MAX_SPANS_PER_ROW, 4), dtype=np.int64)
    geom = np.empty(10, dtype=np.float64)
    for i in range(params.shape[0]):
        sx = params[i, 0]
        sy = params[i, 1]
        theta = params[i, 2]
        half = params[i, 3]
        r_outer = params[i, 6]
        b = int(params[i, 8])
        d_front = params[i, 9]
        d_arc = params[i, 10]
        geom[0] = sx
        geom[1] = sy
        geom[2] = math.cos(theta + half)
        geom[3] = math.sin(theta + half)
        geom[4] = math.cos(theta - half)
        geom[5] = math.sin(theta - half)
        geom[6] = params[i, 4]
        geom[7] = params[i, 5]
        geom[8] = r_outer
        geom[9] = params[i, 7]
        _, ymin, _, ymax = sector_bbox(sx, sy, theta, half, r_outer)
        r0, r1 = cone_row_range(sy, ymin, ymax, oy, res, rows)
        for row in range(r0, r1 + 1):
            if workers > 1 and (row // stripe) % workers != worker:
                continue
            k = row_spans(row, geom, grid, cols, spans, 0)
            dy = oy + (row + 0.5) * res - sy
            for m in range(k):
                c0 = spans[m, 1]
                c1 = spans[m, 2]
                arc = spans[m, 3] == ARC
                if method == BAYES:
                    delta = d_arc if arc else d_front
                    for c in range(c0, c1 + 1):
                        state_a[b, row, c] += delta
                elif method == DEMPSTER_SHAFER:
                    if arc:
                        for c in range(c0, c1 + 1):
                            state_a[b, row, c] += d_arc
                    else:
                        for c in range(c0, c1 + 1):
                            state_b[b, row, c] += d_front
                else:
                    target = state_a if arc else state_b
                    for c in range(c0, c1 + 1):
                        dx = ox + (c + 0.5) * res - sx
                        ev = 1.0 / math.sqrt(dx * dx + dy * dy)
                        if ev > target[b, row, c]:
                            target[b, row, c] = ev
                if use_coverage:
                    byte = b >> 3
                    bit = np.uint8(1 << (b & 7))
                    for c in range(c0, c1 + 1):
                        coverage[byte, row, c] |= bit
                if use_hits:
                    for c in range(c0, c1 + 1):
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
    _apply_rows(
        0, 1, 1, method, params, grid, state_a, state_b, coverage, hits, use_coverage, use_hits
    )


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
