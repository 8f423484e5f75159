"""The float32 <-> uint32 bitcasts of winner-take-all's row loops, and the full-width store
they serve: a cell keeps its bits exactly (signed zeros, NaN payloads, signalling NaNs) where
the update does not replace its value, as the numpy twin leaves it."""

from __future__ import annotations

import math

import numba
import numpy as np
import pytest
from numpy.typing import NDArray

from respgrid import GridSpec, ResponseGrid, SonarModel
from respgrid.fusion import dispatch
from respgrid.fusion.bits import as_bits, from_bits

# +0, -0, 1, the largest float32, +inf, -inf, a quiet NaN with a payload, a signalling NaN,
# a negative NaN, the smallest subnormal.
SPECIAL = np.array(
    [
        *(0x00000000, 0x80000000, 0x3F800000, 0x7F7FFFFF, 0x7F800000),
        *(0xFF800000, 0x7FC01234, 0x7F800001, 0xFFC00001, 0x00000001),
    ],
    dtype=np.uint32,
)


@numba.njit(cache=True)
def _round_trip(words: NDArray[np.uint32], out: NDArray[np.uint32]) -> None:
    for i in range(words.size):
        out[i] = as_bits(from_bits(words[i]))


@numba.njit(cache=True)
def _floats(words: NDArray[np.uint32], out: NDArray[np.float32]) -> None:
    for i in range(words.size):
        out[i] = from_bits(words[i])


def test_bits_round_trip_every_special_value() -> None:
    out = np.empty_like(SPECIAL)
    _round_trip(SPECIAL, out)
    np.testing.assert_array_equal(out, SPECIAL)
    values = np.empty(SPECIAL.size, dtype=np.float32)
    _floats(SPECIAL, values)
    np.testing.assert_array_equal(values.view(np.uint32), SPECIAL)
    assert values[2] == 1.0
    assert math.isinf(values[4])
    assert math.isnan(values[6])


@numba.njit
def _bits_of_a_double(x: float) -> int:
    return as_bits(x)  # type: ignore[no-any-return]


def test_as_bits_takes_a_float32_only() -> None:
    with pytest.raises(numba.TypingError):
        _bits_of_a_double(1.0)


@pytest.mark.parametrize("mode", ["never", "always"])
def test_winner_take_all_keeps_the_bits_it_does_not_replace(mode: str) -> None:
    # Every cell's two layers hold the special words in turn; readings of every kind (echo,
    # no echo) in both layers' rows. The bins no reading touched keep their words (the row
    # loops' padded lanes store them back), and the kernel (never) gives the numpy twin's
    # (always) words wherever a bin did not start as a NaN (np.maximum, the twin's max,
    # gives a NaN where the kernels keep the NaN they hold).
    spec = GridSpec.from_bounds(0.0, 0.0, 2.0, 2.0, resolution=0.04)
    sonar = SonarModel()
    words = np.resize(SPECIAL, 8 * spec.rows * spec.cols).reshape(8, spec.rows, spec.cols)
    start = {"ev_response": words.view(np.float32), "ev_no_response": words[::-1].view(np.float32)}
    rng = np.random.default_rng(3)
    count = 40
    readings = (
        rng.uniform(0.2, 1.8, count),
        rng.uniform(0.2, 1.8, count),
        rng.uniform(-math.pi, math.pi, count),
        np.where(np.arange(count) % 5 == 0, sonar.max_range, rng.uniform(0.3, 1.5, count)),
    )
    grids = {}
    for kind in (mode, "always"):
        grid = ResponseGrid.from_layers(spec, sonar, "winner-take-all", start)
        with dispatch.numpy_kernels(kind), np.errstate(invalid="ignore"):
            grid.update_many(*readings)
        grids[kind] = grid
    for name in ("ev_response", "ev_no_response"):
        number = ~np.isnan(start[name])
        got = grids[mode].layers()[name].view(np.uint32)[number]
        want = grids["always"].layers()[name].view(np.uint32)[number]
        np.testing.assert_array_equal(got, want)
    # The bins no reading touched: those a grid starting from zeros leaves at zero.
    fresh = ResponseGrid(spec, sonar, "winner-take-all", 8)
    with dispatch.numpy_kernels(mode):
        fresh.update_many(*readings)
    for name in ("ev_response", "ev_no_response"):
        untouched = fresh.layers()[name] == 0.0
        assert 0 < untouched.sum() < untouched.size
        kept = grids[mode].layers()[name].view(np.uint32)[untouched]
        np.testing.assert_array_equal(kept, start[name].view(np.uint32)[untouched])
