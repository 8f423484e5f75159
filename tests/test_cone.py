"""The kernels' fast row path (blocks of rows, each one interval with its front and unseen
parts) gives exactly the cells and kinds of the exact span path, wherever a row sits in its
block."""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid.core.cone import (
    ARC,
    BLOCK_ROWS,
    FRONT,
    GEOM_SIZE,
    MAX_SPANS_PER_ROW,
    ROW_EMPTY,
    ROW_EXACT,
    ROW_FIELDS,
    ROW_INTERVAL,
    Cone,
    cone_setup,
    row_block,
    row_spans,
)


def _exact_cells(row: int, geom: np.ndarray, grid: np.ndarray, cols: int) -> dict[int, int]:
    out = np.zeros((MAX_SPANS_PER_ROW, 4), dtype=np.int64)
    k = row_spans(row, geom, grid, cols, out, 0)
    return {c: int(kind) for _, c0, c1, kind in out[:k] for c in range(c0, c1 + 1)}


def _block_row(
    row: int, offset: int, geom: np.ndarray, grid: np.ndarray, cols: int
) -> tuple[int, ...]:
    blk = np.empty((ROW_FIELDS, BLOCK_ROWS), dtype=np.int32)
    row_block(geom, grid, cols, row - offset, blk)
    return tuple(int(v) for v in blk[:, offset])


def _fast_cells(row: int, geom: np.ndarray, grid: np.ndarray, cols: int) -> dict[int, int] | None:
    # The row first, middle and last in its block: the block decides whether to look at the
    # unseen disc, so every position must give the same row.
    results = {_block_row(row, off, geom, grid, cols) for off in (0, 3, BLOCK_ROWS - 1)}
    assert len(results) == 1, results
    status, lo, hi, f_lo, f_hi, m_lo, m_hi = results.pop()
    if status == ROW_EXACT:
        return None
    if status == ROW_EMPTY:
        return {}
    assert status == ROW_INTERVAL
    assert (f_lo, f_hi) == (hi + 1, hi) or lo <= f_lo <= f_hi <= hi
    assert (m_lo, m_hi) == (hi + 1, hi) or f_lo <= m_lo <= m_hi <= f_hi
    return {
        c: FRONT if f_lo <= c <= f_hi else ARC for c in range(lo, hi + 1) if not m_lo <= c <= m_hi
    }


def _compare(params: np.ndarray, grid: np.ndarray, rows: int, cols: int) -> tuple[int, int]:
    """(rows on the fast path, rows sent to the exact path); asserts equal cells and kinds."""
    geom = np.zeros(GEOM_SIZE)
    fast_rows = exact_rows = 0
    for p in params:
        x, y, theta, half, rmin, r_front, r_outer, inclusive = (float(v) for v in p)
        a, b = theta + half, theta - half
        edges = (math.cos(a), math.sin(a), math.cos(b), math.sin(b))
        cone = Cone(x, y, *edges, rmin, r_front, r_outer, inclusive)
        r0, r1 = cone_setup(cone, grid, rows, geom)
        assert r0 >= 0
        assert r1 <= rows - 1
        for row in range(rows):
            exact = _exact_cells(row, geom, grid, cols)
            if not r0 <= row <= r1:
                assert exact == {}, (p.tolist(), row)
                continue
            fast = _fast_cells(row, geom, grid, cols)
            if fast is None:
                exact_rows += 1
                continue
            fast_rows += 1
            assert fast == exact, (p.tolist(), row)
    return fast_rows, exact_rows


def _params(x, y, theta, half, rmin, r_front, r_outer, inclusive):  # type: ignore[no-untyped-def]
    return np.column_stack(
        np.broadcast_arrays(x, y, theta, half, rmin, r_front, r_outer, inclusive)
    )


@pytest.mark.parametrize("seed", range(4))
def test_fast_spans_equal_exact_spans_on_random_cones(seed: int) -> None:
    rng = np.random.default_rng(seed)
    count = 400
    r = rng.uniform(0.05, 3.0, count)
    tol = 0.025
    inclusive = (rng.random(count) < 0.2).astype(float)
    params = _params(
        rng.uniform(-1.0, 5.0, count),
        rng.uniform(-1.0, 5.0, count),
        rng.uniform(-7.0, 7.0, count),
        rng.uniform(0.05, 1.2, count),
        rng.uniform(0.0, 0.4, count),
        np.where(inclusive > 0, 3.0, r - tol),
        np.where(inclusive > 0, 3.0, r + tol),
        inclusive,
    )
    grid = np.array([-0.3, -0.2, 0.05])
    fast_rows, exact_rows = _compare(params, grid, 90, 110)
    assert fast_rows > 20 * exact_rows


def test_fast_spans_equal_exact_spans_at_ties() -> None:
    # Sensors on cell centres and corners, axis-aligned and diagonal beams, ranges that put
    # the arc exactly through cell centres: the cases the margin sends to the exact path.
    res = 0.04
    grid = np.array([0.0, 0.0, res])
    rows = []
    for sx in (1.0, 1.02, 1.04):
        for sy in (1.0, 1.02):
            for theta in np.arange(16) * (math.pi / 8):
                for r in (0.4, 0.42, 0.5, 0.98):
                    for half in (math.radians(10), math.pi / 4, math.radians(30)):
                        rows.append((sx, sy, theta, half, 0.1, r - res / 2, r + res / 2, 0.0))
                rows.append((sx, sy, theta, math.radians(10), 0.1, 1.0, 1.0, 1.0))
    fast_rows, exact_rows = _compare(np.array(rows), grid, 60, 60)
    assert fast_rows > 0
    assert exact_rows > 0
