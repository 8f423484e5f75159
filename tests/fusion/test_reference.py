"""The fast kernels against the slow reference, on random scenes."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from respgrid import GridSpec, ResponseGrid, SonarModel
from respgrid.fusion.reference import ReferenceGrid

METHODS = ("bayes", "dempster-shafer", "winner-take-all")
SPEC = GridSpec(resolution=0.05, shape=(20, 26), origin=(-0.3, -0.2))


def _scene(rng: np.random.Generator, count: int) -> tuple[np.ndarray, ...]:
    x = rng.uniform(-0.6, 1.3, count)
    y = rng.uniform(-0.5, 1.0, count)
    theta = rng.uniform(-4.0, 8.0, count)
    r = rng.uniform(0.05, 1.8, count)
    r[rng.random(count) < 0.15] = math.inf
    r[rng.random(count) < 0.05] = math.nan
    r[rng.random(count) < 0.05] = -1.0
    return x, y, theta, r


def _both(
    method: str, n: int, sonar: SonarModel, readings: tuple[np.ndarray, ...]
) -> tuple[ResponseGrid, ReferenceGrid]:
    fast = ResponseGrid(SPEC, sonar, method=method, directions=n)
    slow = ReferenceGrid(SPEC, sonar, method, n)
    fast.update_many(*readings)
    for x, y, theta, r in zip(*readings, strict=True):
        slow.update(float(x), float(y), float(theta), float(r))
    return fast, slow


def _check(method: str, fast: ResponseGrid, slow: ReferenceGrid) -> None:
    if method == "winner-take-all":
        np.testing.assert_allclose(fast.responses(), slow.responses(), rtol=1e-5, atol=0)
        np.testing.assert_allclose(fast.occupancy(), slow.occupancy(), rtol=1e-5, atol=0)
    else:
        np.testing.assert_allclose(fast.responses(), slow.responses(), rtol=0, atol=1e-5)
        np.testing.assert_allclose(fast.occupancy(), slow.occupancy(), rtol=0, atol=1e-5)


@pytest.mark.parametrize("method", METHODS)
@pytest.mark.parametrize("n", [1, 2, 8, 16])
def test_fast_equals_reference_on_random_scenes(method: str, n: int) -> None:
    rng = np.random.default_rng(1000 * n + len(method))
    readings = _scene(rng, 25)
    sonar = SonarModel(max_range=1.5, min_range=0.1, beam_width=math.radians(25.0))
    fast, slow = _both(method, n, sonar, readings)
    _check(method, fast, slow)
    touched = np.zeros((n, *SPEC.shape), dtype=bool)
    for key in slow.touched:
        touched[key] = True
    assert np.array_equal(fast.coverage_bits(), touched), "the cones differ"


@pytest.mark.parametrize("method", METHODS)
def test_fast_equals_reference_with_other_settings(method: str) -> None:
    rng = np.random.default_rng(7)
    readings = _scene(rng, 20)
    sonar = SonarModel(
        max_range=1.2,
        min_range=0.3,
        beam_width=math.radians(40.0),
        alpha="per-cell",
        tol=0.08,
        no_echo="ignore",
    )
    fast, slow = _both(method, 8, sonar, readings)
    _check(method, fast, slow)


@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.sampled_from([1, 2, 8, 16]),
    method=st.sampled_from(METHODS),
)
def test_fast_equals_reference_property(seed: int, n: int, method: str) -> None:
    rng = np.random.default_rng(seed)
    readings = _scene(rng, 6)
    fast, slow = _both(method, n, SonarModel(max_range=1.5), readings)
    _check(method, fast, slow)


def test_single_updates_equal_batch() -> None:
    rng = np.random.default_rng(3)
    x, y, theta, r = _scene(rng, 40)
    valid = np.isfinite(r) | np.isinf(r)
    valid &= ~(r < 0.1)
    for method in METHODS:
        batch = ResponseGrid(SPEC, SonarModel(max_range=1.5), method=method, directions=8)
        batch.update_many(x[valid], y[valid], theta[valid], r[valid])
        single = ResponseGrid(SPEC, SonarModel(max_range=1.5), method=method, directions=8)
        for args in zip(x[valid], y[valid], theta[valid], r[valid], strict=True):
            single.update(*map(float, args))
        for name, layer in batch.layers().items():
            np.testing.assert_array_equal(layer, single.layers()[name])
        assert (batch.used, batch.clipped) == (single.used, single.clipped)
