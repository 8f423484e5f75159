"""Coverage read from the values (Dempster-Shafer, winner-take-all) equals the kernels' bits.

Which bins a reading measures is geometry, not method: a Bayes grid's coverage bits, written by
the kernels, are the oracle for the other two rules, whose grids derive the bits from the values
(FusionRule.measured) unless an update would leave no mark.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from respgrid import ConfigError, GridSpec, ResponseGrid, SonarModel
from respgrid.fusion import get_rule
from respgrid.mapping import batching

SPEC = GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.04)


def _readings(count: int, seed: int) -> tuple[np.ndarray, ...]:
    rng = np.random.default_rng(seed)
    r = rng.uniform(0.3, 3.0, count)
    r[::7] = math.inf  # no-echo readings: front cells only
    return (
        rng.uniform(0.2, 3.8, count),
        rng.uniform(0.2, 3.8, count),
        rng.uniform(-math.pi, math.pi, count),
        r,
    )


def _oracle(readings: tuple[np.ndarray, ...], n: int, sonar: SonarModel) -> ResponseGrid:
    grid = ResponseGrid(SPEC, sonar, "bayes", n)
    grid.update_many(*readings)
    return grid


@pytest.mark.parametrize("method", ["dempster-shafer", "winner-take-all"])
@pytest.mark.parametrize("n", [1, 8, 12])
def test_bits_from_values_equal_the_kernels_bits(method: str, n: int) -> None:
    readings = _readings(450, n)
    want = _oracle(readings, n, SonarModel())
    grid = ResponseGrid(SPEC, SonarModel(), method, n)
    grid.update_many(*(a[:0] for a in readings))  # an empty batch changes nothing
    for i in range(0, 450, 150):  # several batches, and single updates
        grid.update_many(*(a[i : i + 149] for a in readings))
        grid.update(*(float(a[i + 149]) for a in readings))
    assert grid.extra_bytes_per_cell == 0  # no bits held
    assert np.array_equal(grid.coverage_bits(), want.coverage_bits())
    assert np.array_equal(grid.coverage(), want.coverage())
    assert np.array_equal(
        grid.parts().layers["coverage_bits"], want.parts().layers["coverage_bits"]
    )


@pytest.mark.parametrize("method", ["dempster-shafer", "winner-take-all"])
def test_saved_state_holds_the_bits_and_loads_back(method: str, tmp_path: Path) -> None:
    readings = _readings(300, 5)
    grid = ResponseGrid(SPEC, SonarModel(), method, 8)
    grid.update_many(*readings)
    path = grid.save(tmp_path / "g.npz")
    with np.load(path) as saved:
        bits = saved["coverage_bits"]
    assert np.array_equal(bits, _oracle(readings, 8, SonarModel()).parts().layers["coverage_bits"])
    loaded = ResponseGrid.load(path)
    assert np.array_equal(loaded.coverage_bits(), grid.coverage_bits())
    loaded.update_many(*_readings(50, 6))
    grid.update_many(*_readings(50, 6))
    assert np.array_equal(loaded.coverage_bits(), grid.coverage_bits())


def test_a_weight_that_rounds_to_zero_keeps_the_bits() -> None:
    # alpha so small that the arc's weight of evidence is 0 in float32: the values no longer
    # show the arc cells as measured, so the grid keeps the bits from that batch on.
    faint = SonarModel(alpha=1e-60)
    assert not get_rule("dempster-shafer").marks(0.1, 1e-60)
    first, second = _readings(100, 1), _readings(100, 2)
    grid = ResponseGrid(SPEC, SonarModel(), "dempster-shafer", 8)
    grid.update_many(*first)
    assert grid.extra_bytes_per_cell == 0
    grid.update_many(*second, sonar=faint)
    assert grid.extra_bytes_per_cell == 1
    want = ResponseGrid(SPEC, SonarModel(), "bayes", 8)
    want.update_many(*first)
    want.update_many(*second, sonar=faint)
    assert np.array_equal(grid.coverage_bits(), want.coverage_bits())
    single = ResponseGrid(SPEC, faint, "dempster-shafer", 8)
    single.update(1.0, 1.0, 0.3, 2.0)
    other = ResponseGrid(SPEC, faint, "bayes", 8)
    other.update(1.0, 1.0, 0.3, 2.0)
    assert np.array_equal(single.coverage_bits(), other.coverage_bits())


def test_bits_that_the_values_do_not_show_are_kept_on_load() -> None:
    grid = ResponseGrid(SPEC, SonarModel(), "winner-take-all", 8)
    grid.update_many(*_readings(100, 3))
    parts = grid.parts()
    bits = parts.layers["coverage_bits"].copy()
    bits[:, 0, 0] = 0xFF  # a cell marked measured though its values are 0
    layers = dict(parts.layers, coverage_bits=bits)
    loaded = ResponseGrid.from_parts(dataclasses.replace(parts, layers=layers))
    assert loaded.coverage_bits()[:, 0, 0].all()
    assert np.array_equal(loaded.parts().layers["coverage_bits"], bits)


def test_bayes_and_forgetting_keep_the_bits() -> None:
    assert not get_rule("bayes").measured_from_values
    with pytest.raises(NotImplementedError, match="do not tell what was measured"):
        get_rule("bayes").measured({})
    assert ResponseGrid(SPEC, SonarModel(), "bayes", 8).extra_bytes_per_cell == 1
    forgetting = ResponseGrid(SPEC, SonarModel(), "winner-take-all", 8, half_life=10.0)
    assert forgetting.extra_bytes_per_cell == 1 + 16 * 8  # bits, t_last and time scales


def test_the_oracle_is_method_independent() -> None:
    readings = _readings(200, 9)
    bayes = _oracle(readings, 8, SonarModel())
    for method in ("dempster-shafer", "winner-take-all"):
        grid = ResponseGrid(SPEC, SonarModel(), method, 8, half_life=1e9)  # every bit kept
        grid.update_many(*readings, t=np.zeros(200))
        assert np.array_equal(grid.coverage_bits(), bayes.coverage_bits())


def test_apply_rows_equals_update_many() -> None:
    readings = _readings(300, 11)
    want = ResponseGrid(SPEC, SonarModel(), "dempster-shafer", 8)
    want.update_many(*readings)
    grid = ResponseGrid(SPEC, SonarModel(), "dempster-shafer", 8)
    params, _ = batching.pack_batch(grid.packing, batching.BatchReadings(*readings, None))
    grid.apply_rows(params)
    assert (grid.used, grid.clipped) == (want.used, want.clipped)
    for name, layer in want.layers().items():
        assert np.array_equal(grid.layers()[name], layer)
    forgetting = ResponseGrid(SPEC, SonarModel(), "bayes", 8, half_life=5.0)
    with pytest.raises(ConfigError, match="needs update_many"):
        forgetting.apply_rows(params)
