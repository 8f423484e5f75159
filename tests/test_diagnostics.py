"""Diagnostic layers: hand values for specularity, direction, conflict; the layers of a grid."""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError
from respgrid.mapping.diagnostics import (
    conflict,
    diagnose,
    dominant_direction,
    measured_bins,
    specularity,
)
from respgrid.mapping.mapper import ResponseGrid

SPEC = GridSpec(resolution=0.1, shape=(30, 30))
SONAR = SonarModel()


def test_specularity_hand_values() -> None:
    # cells: one answering bin of three; all equal; 0.8, 0.4, 0 -> E = 1.5 -> 1 - 0.5 / 2
    r = np.array([[[0.9, 0.5, 0.8]], [[0.0, 0.5, 0.4]], [[0.0, 0.5, 0.0]]])
    out = specularity(r, np.ones(r.shape, dtype=bool), np.ones((1, 3), dtype=bool))
    np.testing.assert_allclose(out, [[1.0, 0.0, 0.75]])


def test_specularity_counts_only_measured_bins_and_occupied_cells() -> None:
    r = np.array([[[0.9, 0.9, 0.9]], [[0.9, 0.0, 0.0]], [[0.0, 0.0, 0.0]]])
    measured = np.array([[[1, 1, 1]], [[1, 1, 0]], [[0, 0, 0]]], dtype=bool)
    occupied = np.array([[True, True, False]])
    out = specularity(r, measured, occupied)
    assert out[0, 0] == 0.0  # bins 0, 1 both answer
    assert out[0, 1] == 1.0  # bin 1 measured, silent
    assert math.isnan(out[0, 2])  # one measured bin, and not occupied
    assert math.isnan(specularity(r, measured, np.ones((1, 3), dtype=bool))[0, 2])


def test_dominant_direction_is_the_bin_centre_of_the_reading() -> None:
    grid = ResponseGrid(SPEC, SONAR, "bayes", 8)
    grid.update(1.55, 0.55, math.pi / 2, 1.0)  # looking along +y: bin 2
    angle, strength = dominant_direction(grid)
    row, col = SPEC.to_cell(1.55, 1.55)
    assert math.degrees(angle[row, col]) == pytest.approx(112.5)
    assert strength[row, col] == pytest.approx(grid.responses()[2, row, col])
    assert math.isnan(angle[0, 0])  # nothing measured there


def test_conflict_hand_value_and_per_direction() -> None:
    w = np.zeros((2, 1, 1), np.float32)
    w[1] = math.log(2.0)  # m = 0.5 for and 0.5 against: kappa = 0.25
    grid = ResponseGrid.from_layers(
        GridSpec(resolution=1.0, shape=(1, 1)),
        SONAR,
        "dempster-shafer",
        {"w_response": w, "w_no_response": w.copy()},
    )
    assert conflict(grid)[0, 0] == pytest.approx(0.25)
    np.testing.assert_allclose(conflict(grid, per_direction=True)[:, 0, 0], [0.0, 0.25])


def test_conflict_needs_dempster_shafer() -> None:
    with pytest.raises(ConfigError, match=r"conflict is defined for dempster-shafer .*bayes"):
        conflict(ResponseGrid(SPEC, SONAR, "bayes", 8))


def test_diagnose_layers_per_grid() -> None:
    grid = ResponseGrid(SPEC, SONAR, "dempster-shafer", 8, hits=True)
    grid.update_many([0.55, 0.55], [1.55, 1.45], [0.0, 0.1], [1.0, 1.0])
    d = diagnose(grid)
    assert set(d.layers()) == {
        "coverage",
        "direction",
        "strength",
        "specularity",
        "conflict",
        "hits",
    }
    np.testing.assert_array_equal(d.hits, grid.hits())
    np.testing.assert_array_equal(d.coverage, grid.coverage())
    np.testing.assert_array_equal(d.measured, grid.coverage_bits().sum(axis=0))
    plain = diagnose(ResponseGrid(SPEC, SONAR, "winner-take-all", 8))
    assert plain.conflict is None
    assert plain.hits is None
    assert plain.age is None


def test_age_with_forgetting() -> None:
    grid = ResponseGrid(SPEC, SONAR, "bayes", 8, half_life=5.0)
    grid.update(0.55, 1.55, 0.0, 1.0, t=2.0)
    grid.update(0.55, 1.55, math.pi / 2, 1.0, t=7.0)
    d = diagnose(grid)
    assert d.age is not None
    assert d.age[SPEC.to_cell(1.55, 1.55)] == pytest.approx(5.0)
    assert d.age[SPEC.to_cell(0.55, 2.55)] == pytest.approx(0.0)
    assert math.isnan(d.age[0, 29])


def test_measured_bins_without_coverage_layer() -> None:
    with_bits = ResponseGrid(SPEC, SONAR, "bayes", 8)
    without = ResponseGrid(SPEC, SONAR, "bayes", 8, coverage=False)
    for grid in (with_bits, without):
        grid.update(0.55, 1.55, 0.0, 1.0)
    np.testing.assert_array_equal(measured_bins(without), measured_bins(with_bits))
    np.testing.assert_array_equal(diagnose(without).coverage, with_bits.coverage())


def test_pooling_asks_about_the_object() -> None:
    r = np.zeros((2, 3, 3))
    r[0, 1, 1] = 0.9  # bin 0 answers in the centre cell, bin 1 next to it
    r[1, 1, 2] = 0.9
    w = np.zeros((2, 3, 3), np.float32)
    w[:, 1, 1:] = 3.0
    grid = ResponseGrid.from_layers(
        GridSpec(resolution=1.0, shape=(3, 3)),
        SONAR,
        "dempster-shafer",
        {"w_response": w * (r > 0), "w_no_response": np.where(r > 0, 0, w).astype(np.float32)},
    )
    assert diagnose(grid, pool=0).specularity[1, 1] == pytest.approx(1.0)
    assert diagnose(grid, pool=1).specularity[1, 1] == pytest.approx(0.0, abs=1e-6)
    with pytest.raises(ConfigError, match=r"pool must be a whole number of cells >= 0 \(got -1\)"):
        diagnose(grid, pool=-1)
