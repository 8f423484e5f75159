"""The kernels' per-reading parameters: one pass in numba, serial or by chunks in parallel,
equal to what the column formulas give."""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid import ConfigError, GridSpec, ResponseGrid, SonarModel, direction_bin
from respgrid.core.cone import sector_bbox_edges
from respgrid.core.params import PARAM_COLUMNS
from respgrid.fusion import get_rule, kernels
from respgrid.mapping import batching

SPEC = GridSpec.from_bounds(0.0, 0.0, 6.0, 5.0, resolution=0.05)


def _hostile_batch(count: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    x = rng.uniform(-1.0, 7.0, count)
    y = rng.uniform(-1.0, 6.0, count)
    theta = rng.uniform(-10.0, 10.0, count)
    r = rng.uniform(0.0, 12.0, count)
    pick = rng.random(count)
    r[pick < 0.03] = np.nan
    r[(pick >= 0.03) & (pick < 0.05)] = -1.0
    r[(pick >= 0.05) & (pick < 0.08)] = np.inf
    x[(pick >= 0.08) & (pick < 0.09)] = np.nan
    theta[(pick >= 0.09) & (pick < 0.10)] = np.inf
    return x, y, theta, r


def _reaches_beyond(
    x: float, y: float, theta: float, half: float, radius: float, bounds: tuple[float, ...]
) -> bool:
    # The sector's box from the edge directions computed directly (the packing computes
    # them from cos and sin of theta and of half).
    a, b = theta + half, theta - half
    edges = (math.cos(a), math.sin(a), math.cos(b), math.sin(b))
    xmin, ymin, xmax, ymax = sector_bbox_edges(x, y, radius, edges)
    return xmin < bounds[0] or ymin < bounds[1] or xmax > bounds[2] or ymax > bounds[3]


@pytest.mark.parametrize("no_echo", ["free", "ignore"])
@pytest.mark.parametrize("method", ["bayes", "dempster-shafer", "winner-take-all"])
def test_parallel_fill_equals_serial_fill_across_chunks(method: str, no_echo: str) -> None:
    count = 3 * 4096 + 77  # chunks with skipped readings in each, and a short last one
    x, y, theta, r = _hostile_batch(count, seed=5)
    sonar = SonarModel(no_echo=no_echo)
    packing = batching.Packing.for_grid(SPEC, get_rule(method), 8, sonar)
    models = kernels.Models(batching.resolve(packing, sonar).model, np.empty(0, dtype=np.int64))
    readings = kernels.ReadingArrays(x, y, theta, r, np.empty(0), np.linspace(0.1, 0.9, count))
    grid = kernels.PackGrid(8, np.array(SPEC.bounds))
    out = []
    for fill in (kernels.fill_params, kernels.fill_params_parallel):
        params = np.full((count, len(PARAM_COLUMNS)), np.nan)
        kept, clipped = fill(readings, models, grid, params)
        out.append((kept, clipped, params[:kept].copy()))
    (k1, c1, p1), (k2, c2, p2) = out
    assert (k1, c1) == (k2, c2)
    assert 0 < k1 < count
    np.testing.assert_array_equal(p1, p2)


def test_batch_parameters_match_their_definitions() -> None:
    count = 5000
    x, y, theta, r = _hostile_batch(count, seed=8)
    sonar = SonarModel()
    packing = batching.Packing.for_grid(SPEC, get_rule("bayes"), 16, sonar)
    params, clipped = batching.pack_batch(packing, batching.BatchReadings(x, y, theta, r))
    keep = (
        np.isfinite(x)
        & np.isfinite(y)
        & np.isfinite(theta)
        & ~np.isnan(r)
        & (r >= 0.0)
        & (r >= sonar.min_range)
    )
    assert params.shape == (int(keep.sum()), len(PARAM_COLUMNS))
    kx, ky, kt, kr = x[keep], y[keep], theta[keep], r[keep]
    half = 0.5 * sonar.beam_width
    col = {name: params[:, k] for k, name in enumerate(PARAM_COLUMNS)}
    np.testing.assert_array_equal(col["x"], kx)
    np.testing.assert_array_equal(col["theta"], kt)
    np.testing.assert_array_equal(col["bin"], direction_bin(kt, 16))
    no_echo = kr >= sonar.max_range
    np.testing.assert_array_equal(col["front_inclusive"], no_echo.astype(float))
    np.testing.assert_allclose(col["cos_a"], np.cos(kt + half), rtol=0, atol=1e-15)
    np.testing.assert_allclose(col["sin_a"], np.sin(kt + half), rtol=0, atol=1e-15)
    np.testing.assert_allclose(col["cos_b"], np.cos(kt - half), rtol=0, atol=1e-15)
    np.testing.assert_allclose(col["sin_b"], np.sin(kt - half), rtol=0, atol=1e-15)
    radius, bounds = col["r_outer"], SPEC.bounds
    flags = [
        _reaches_beyond(float(kx[k]), float(ky[k]), float(kt[k]), half, float(radius[k]), bounds)
        for k in range(kx.size)
    ]
    assert clipped == sum(flags)
    assert 0 < clipped < kx.size


@pytest.mark.parametrize("method", ["bayes", "winner-take-all"])
def test_a_batch_in_pieces_equals_the_same_readings_in_small_batches(method: str) -> None:
    # update_many works in pieces of BATCH_READINGS through a reused buffer: one call
    # over several pieces, with per-reading models, equals many small calls bit for bit.
    count = 2 * batching.BATCH_READINGS + 999
    x, y, theta, r = _hostile_batch(count, seed=3)
    narrow, wide = SonarModel(beam_width=math.radians(15)), SonarModel()
    models = [narrow if k % 3 else wide for k in range(count)]
    whole = ResponseGrid(SPEC, wide, method, 8, hits=True)
    summary = whole.update_many(x, y, theta, r, sonar=models)
    parts = ResponseGrid(SPEC, wide, method, 8, hits=True)
    used = skipped = clipped = 0
    for start in range(0, count, 5000):
        part = slice(start, start + 5000)
        s = parts.update_many(x[part], y[part], theta[part], r[part], sonar=models[part])
        used, skipped, clipped = used + s.used, skipped + s.skipped, clipped + s.clipped
    assert (summary.used, summary.skipped, summary.clipped) == (used, skipped, clipped)
    for name, layer in whole.layers().items():
        np.testing.assert_array_equal(layer, parts.layers()[name], err_msg=name)
    np.testing.assert_array_equal(whole.hits(), parts.hits())


def test_a_wrong_number_of_sonar_models_is_refused_before_anything_changes() -> None:
    grid = ResponseGrid(SPEC, SonarModel(), "bayes", 8)
    x, y, theta, r = _hostile_batch(batching.BATCH_READINGS + 10, seed=4)
    with pytest.raises(ConfigError, match="got 3 sonar models for 16394 readings"):
        grid.update_many(x, y, theta, r, sonar=[SonarModel()] * 3)
    assert grid.used == 0
    fresh = ResponseGrid(SPEC, SonarModel(), "bayes", 8)
    np.testing.assert_array_equal(grid.layers()["log_odds"], fresh.layers()["log_odds"])
