"""The software prefetch that forgetting's walk issues before a row block's loops: it
compiles for every array the walk prefetches, changes no value, and refuses other types."""

from __future__ import annotations

import numba
import numpy as np
import pytest
from numpy.typing import NDArray

from respgrid.fusion.decay_rows import Block, Flat, prefetch_bins, prefetch_block
from respgrid.fusion.prefetch import prefetch


@numba.njit(cache=True)
def _prefetch_every(a: NDArray[np.float32], t: NDArray[np.float64]) -> float:
    for i in range(a.size):
        prefetch(a, i)
        prefetch(t, np.uint64(i))  # the row loops' unsigned indices too
    return float(a.sum()) + float(t.sum())


def test_prefetch_changes_nothing() -> None:
    a = np.arange(100, dtype=np.float32)
    t = np.linspace(-1.0, 1.0, 100)
    a0, t0 = a.copy(), t.copy()
    assert _prefetch_every(a, t) == float(a0.sum()) + float(t0.sum())
    np.testing.assert_array_equal(a, a0)
    np.testing.assert_array_equal(t, t0)


@pytest.mark.parametrize("two", [False, True])
def test_prefetch_bins_stays_in_the_row_and_changes_nothing(two: bool) -> None:
    # A row of 37 bins from column 3 (the last line partly filled), at base 50 of 100.
    a = np.arange(100, dtype=np.float32)
    flat = Flat(a, -a, np.arange(100, dtype=np.float64), np.ones(100))
    before = [x.copy() for x in flat]
    prefetch_bins(flat, 50, 3, 39, two)
    prefetch_bins(flat, 0, 5, 4, two)  # an empty row: no line
    for x, x0 in zip(flat, before, strict=True):
        np.testing.assert_array_equal(x, x0)


@numba.njit
def _prefetch_a_float(x: float) -> None:
    prefetch(x, 0)


def test_prefetch_takes_an_array_and_an_integer_only() -> None:
    with pytest.raises(numba.TypingError, match="prefetch"):
        _prefetch_a_float(1.0)


@pytest.mark.parametrize("two", [False, True])
def test_prefetch_block_changes_nothing(two: bool) -> None:
    # Two fast rows of 10 columns (one reaching the last column), one empty, one exact.
    a = np.arange(40, dtype=np.float32)
    flat = Flat(a, -a, np.arange(40, dtype=np.float64), np.ones(40))
    before = [x.copy() for x in flat]
    rows = np.zeros((7, 16), dtype=np.int32)
    rows[:3, 0] = (1, 2, 9)
    rows[:3, 2] = (2, 0, 9)
    rows[:3, 3] = (1, 0, 4)
    prefetch_block(flat, Block(rows, 4, 0, 0, 10, np.zeros(16, dtype=np.int64)), two)
    for x, x0 in zip(flat, before, strict=True):
        np.testing.assert_array_equal(x, x0)
