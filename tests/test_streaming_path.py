"""The scalar paths a streaming ``update`` takes give exactly what the batch paths give."""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid import GridSpec, ResponseGrid, SonarModel
from respgrid.core.grid import direction_bin


@pytest.mark.parametrize("n", [1, 2, 7, 8, 16, 48])
def test_scalar_direction_bin_equals_the_array_path(n: int) -> None:
    rng = np.random.default_rng(n)
    edges = np.arange(-3 * n, 3 * n + 1) * (2.0 * math.pi / n)
    steps = np.radians(np.arange(-720.0, 720.0, 7.5))
    angles = np.concatenate(
        [
            edges,
            np.nextafter(edges, np.inf),
            np.nextafter(edges, -np.inf),
            steps,
            rng.uniform(-50.0, 50.0, 500),
            [-1e-300, -1e-12, 0.0, -0.0, 1e-12, 2 * math.pi, 1e6],
        ]
    )
    batch = direction_bin(angles, n)
    scalar = [direction_bin(float(a), n) for a in angles]
    assert all(isinstance(b, int) for b in scalar)
    np.testing.assert_array_equal(np.array(scalar), batch)


def test_a_non_finite_angle_has_bin_zero_on_every_path() -> None:
    angles = np.array([math.nan, math.inf, -math.inf])
    assert direction_bin(angles, 7).tolist() == [0, 0, 0]
    assert [direction_bin(float(a), 7) for a in angles] == [0, 0, 0]


@pytest.mark.parametrize("method", ["bayes", "dempster-shafer", "winner-take-all"])
@pytest.mark.parametrize("half_life", [None, 5.0])
def test_single_updates_pack_as_the_batch_does(method: str, half_life: float | None) -> None:
    # One packing for both paths: echo, no echo, a zero range (min_range 0), clipped cones,
    # a second model, and under forgetting the time column.
    spec = GridSpec.from_bounds(0.0, 0.0, 3.0, 3.0, resolution=0.05)
    wide, narrow = SonarModel(min_range=0.0, max_range=2.0), SonarModel(beam_width=0.2)
    rng = np.random.default_rng(7)
    count = 120
    x, y = rng.uniform(-0.5, 3.5, count), rng.uniform(-0.5, 3.5, count)
    theta = rng.uniform(-7.0, 7.0, count)
    r = rng.uniform(0.2, 2.5, count)
    r[::10] = 0.0
    r[5::10] = np.inf
    t = np.arange(count, dtype=np.float64)
    models = [wide if k % 3 else narrow for k in range(count)]
    batch = ResponseGrid(spec, wide, method, 8, hits=True, half_life=half_life)
    summary = batch.update_many(x, y, theta, r, t=t, sonar=models)
    single = ResponseGrid(spec, wide, method, 8, hits=True, half_life=half_life)
    for k in range(count):
        if r[k] < models[k].min_range:
            continue
        single.update(
            float(x[k]), float(y[k]), float(theta[k]), float(r[k]), float(t[k]), models[k]
        )
    assert summary.clipped > 0
    assert (single.used, single.skipped, single.clipped) == (summary.used, 0, summary.clipped)
    for name, value in batch.state_arrays().items():
        np.testing.assert_array_equal(single.state_arrays()[name], value, err_msg=name)


def test_a_single_ignored_no_echo_reading_is_counted_and_changes_nothing() -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 3.0, 3.0, resolution=0.05)
    grid = ResponseGrid(spec, SonarModel(no_echo="ignore"), "bayes", 8)
    before = grid.layers()["log_odds"].copy()
    grid.update(1.0, 1.0, 0.0, math.inf, t=2.0)
    assert (grid.used, grid.skipped, grid.time) == (0, 1, 2.0)
    np.testing.assert_array_equal(grid.layers()["log_odds"], before)
