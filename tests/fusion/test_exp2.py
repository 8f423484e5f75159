"""The vectorised exp2 (forgetting's exact factor on fast rows) against hand values and the
C library."""

from __future__ import annotations

import math
import platform

import numba
import numpy as np
import pytest
from numpy.typing import NDArray

from respgrid.fusion import forgetting
from respgrid.fusion.exp2 import EXP2_MIN, exp2, exp2_table


def _glibc() -> bool:
    name, version = platform.libc_ver()
    if name != "glibc":
        return False
    major, minor = (int(part) for part in version.split(".")[:2])
    return (major, minor) >= (2, 28)


GLIBC = _glibc()


@numba.njit(cache=True, error_model="numpy")
def _exp2_all(x: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    for i in range(x.shape[0]):  # the loop the kernels run: vectorised
        out[i] = exp2(x[i])


def _exp2(x: NDArray[np.float64]) -> NDArray[np.float64]:
    out = np.empty_like(x)
    _exp2_all(np.ascontiguousarray(x, dtype=np.float64), out)
    return out


def test_hand_values() -> None:
    x = np.array([0.0, -0.0, -1.0, -3.0, -0.5, -10.25, -928.0, 5.0, -1e-20, -(2.0**-54)])
    got = _exp2(x)
    want = [1.0, 1.0, 0.5, 0.125, 0.7071067811865476, 2.0**-10 * 2.0**-0.25, 2.0**-928]
    assert got[:5].tolist() == want[:5]
    assert got[5] == pytest.approx(want[5], rel=1e-16)
    assert got[6] == want[6]
    assert got[7] == 32.0
    # |x| < 2 ** -54 is 1.0 + x (1.0); 2 ** -54 itself takes the table path and rounds to 1.
    assert got[8] == 1.0
    assert got[9] == 1.0


def test_table_is_two_to_the_i_over_128() -> None:
    tail, top = exp2_table()
    assert tail.shape == top.shape == (128,)
    assert tail[0] == 0.0
    assert int(top[0]) == int(np.float64(1.0).view(np.uint64))
    # entry 64 is sqrt(2): its bits less 64 << 45, its tail below half an ulp
    assert int(top[64]) + (64 << 45) == int(np.float64(math.sqrt(2.0)).view(np.uint64))
    assert abs(tail[64]) < 2.0**-53
    assert np.all(np.abs(tail) < 2.0**-53)


@pytest.mark.parametrize(
    ("lo", "hi"),
    [(-1.0, 0.0), (-40.0, 0.0), (EXP2_MIN, -EXP2_MIN), (-1e-12, 1e-12), (-1.0 / 256, 1.0 / 256)],
)
def test_matches_the_c_library(lo: float, hi: float) -> None:
    x = np.random.default_rng(17).uniform(lo, hi, 200_000)
    x[:3] = lo, hi, (lo + hi) / 2
    got = _exp2(x)
    lib = np.array([math.exp2(v) for v in x])  # the C library's exp2
    if GLIBC:
        np.testing.assert_array_equal(got.view(np.uint64), lib.view(np.uint64))
    else:  # glibc's algorithm within 0.52 ulp, the platform's within about 1
        assert np.all(np.abs(got - lib) <= 2 * np.spacing(lib))


def test_matches_numba_power_of_two() -> None:
    # What the forgetting kernel computed before, and still computes where it cannot vectorise.
    @numba.njit
    def power(x: NDArray[np.float64], out: NDArray[np.float64]) -> None:
        for i in range(x.shape[0]):
            out[i] = 2.0 ** x[i]

    x = -np.random.default_rng(5).exponential(8.0, 300_000)
    lib = np.empty_like(x)
    power(x, lib)
    got = _exp2(x)
    if GLIBC:
        np.testing.assert_array_equal(got.view(np.uint64), lib.view(np.uint64))
    else:
        assert np.all(np.abs(got - lib) <= 2 * np.spacing(lib))


def test_decay_within_one_float32_ulp_of_the_reference() -> None:
    # The decayed float32 bin with this exp2 against the same formula with numpy's exp2 (the
    # reference factor, decay_factor): at most 1 float32 ulp apart (equal on glibc).
    rng = np.random.default_rng(9)
    count = 200_000
    a = rng.uniform(-40.0, 40.0, count).astype(np.float32)
    prior = np.float64(np.float32(-2.4663034))
    x = -rng.exponential(4.0, count)
    ref = (prior + (a.astype(np.float64) - prior) * forgetting.decay_factor(-x, 1.0)).astype(
        np.float32
    )
    got = (prior + (a.astype(np.float64) - prior) * _exp2(x)).astype(np.float32)
    ulps = np.abs(got.view(np.int32).astype(np.int64) - ref.view(np.int32).astype(np.int64))
    assert int(ulps.max()) <= 1
