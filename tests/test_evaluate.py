"""The map-quality metrics on tiny hand-made grids with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid import ConfigError
from respgrid.core.grid import GridSpec
from respgrid.evaluate import (
    arc_cells,
    dilate,
    evaluate_map,
    f1_score,
    map_score,
    no_evidence_value,
    observability_ceiling,
    roc_auc,
    tolerant_precision_recall,
    top_k_mask,
)


def test_roc_auc_hand_computed() -> None:
    # Positives 0.35, 0.8; negatives 0.1, 0.4: pairs (0.35>0.1), (0.35<0.4), (0.8>both): 3/4.
    assert roc_auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([0, 0, 1, 1], bool)) == 0.75
    # A tie between a positive and a negative counts one half.
    assert roc_auc(np.array([0.5, 0.5]), np.array([True, False])) == 0.5
    assert roc_auc(np.array([0.9, 0.1, 0.1]), np.array([True, False, False])) == 1.0
    assert math.isnan(roc_auc(np.array([0.1, 0.2]), np.array([True, True])))


def test_dilate_is_the_eight_neighbourhood() -> None:
    mask = np.zeros((5, 5), bool)
    mask[2, 2] = True
    out = dilate(mask)
    assert out.sum() == 9
    assert out[1:4, 1:4].all()
    corner = np.zeros((3, 3), bool)
    corner[0, 0] = True
    assert dilate(corner).sum() == 4


def test_tolerant_precision_recall() -> None:
    truth = np.zeros((1, 8), bool)
    truth[0, [1, 2, 3]] = True
    pred = np.zeros((1, 8), bool)
    pred[0, [4, 7]] = True  # 4 is one cell from 3 (hit); 7 is a miss
    p, r = tolerant_precision_recall(pred, truth)
    assert p == 0.5
    assert r == pytest.approx(1 / 3)  # only cell 3 is within one cell of a prediction
    assert f1_score(p, r) == pytest.approx(2 * 0.5 * (1 / 3) / (0.5 + 1 / 3))
    assert f1_score(0.0, 0.0) == 0.0
    assert math.isnan(f1_score(math.nan, 1.0))
    assert f1_score(math.nan, 0.0) == 0.0  # nothing predicted: recall 0, F1 0
    empty = np.zeros((1, 8), bool)
    assert math.isnan(tolerant_precision_recall(empty, truth)[0])


def test_top_k_takes_only_cells_above_the_floor() -> None:
    values = np.array([[0.9, 0.5, 0.7, 0.5]])
    region = np.ones((1, 4), bool)
    assert top_k_mask(values, region, 3, 0.5).tolist() == [[True, False, True, False]]
    assert top_k_mask(values, region, 1, 0.5).tolist() == [[True, False, False, False]]
    outside = np.array([[False, True, True, True]])
    assert top_k_mask(values, outside, 1, 0.5).tolist() == [[False, False, True, False]]


def test_map_score_bounds() -> None:
    truth = np.array([[True, False]])
    seen = np.ones((1, 2), bool)
    assert map_score(np.array([[1.0, 0.0]]), "bayes", truth, seen) == pytest.approx(
        1 + math.log2(0.999)
    )
    assert map_score(np.array([[0.5, 0.5]]), "bayes", truth, seen) == pytest.approx(0.0)
    assert map_score(np.array([[0.0, 1.0]]), "bayes", truth, seen) == pytest.approx(
        1 + math.log2(0.001)
    )
    # Dempster-Shafer 0 means no evidence: p = 0.5, score 0.
    assert map_score(np.array([[0.0, 0.0]]), "dempster-shafer", truth, seen) == pytest.approx(0.0)


def test_evaluate_map_on_a_tiny_room() -> None:
    # A 6 x 6 world: the wall is column 4; the robot saw columns 0..4; column 5 is behind it.
    occupied = np.zeros((6, 6), bool)
    occupied[:, 4] = True
    seen = np.zeros((6, 6), bool)
    seen[:, :5] = True
    hard = np.zeros((6, 6), bool)
    hard[5, 4] = True
    values = np.full((6, 6), 0.5)
    values[0:5, 4] = 0.9  # five of six wall cells found
    values[2, 0] = 0.8  # noise in free space, far from the wall
    values[3, 5] = 0.95  # a ghost behind the wall: within one cell of it, so not counted
    values[0, 5] = 0.7  # within one cell of the wall too
    m = evaluate_map(values, "bayes", occupied=occupied, seen=seen, specular_hard=hard)
    # top-K: K = 6 seen occupied cells; candidates above 0.5 in the seen region: 6 cells
    # (five wall cells and the noise cell). Precision 5/6; recall: all six wall cells lie
    # within one cell of a found wall cell: 6/6.
    assert m.precision == pytest.approx(5 / 6)
    assert m.recall == 1.0
    assert m.f1 == pytest.approx(2 * (5 / 6) / (5 / 6 + 1))
    assert m.noise_cells == 1
    assert m.ghost_cells == 0
    assert m.specular_hard_recall == 1.0
    assert 0.5 < m.auc <= 1.0
    values[3, 5] = 0.5
    far = np.zeros((6, 9), bool)
    far[:, 4] = True
    far_seen = np.zeros((6, 9), bool)
    far_seen[:, :5] = True
    far_values = np.full((6, 9), 0.5)
    far_values[1, 8] = 0.99  # behind the wall and not next to it: a ghost
    far_m = evaluate_map(far_values, "bayes", occupied=far, seen=far_seen)
    assert far_m.ghost_cells == 1
    assert far_m.noise_cells == 0
    assert math.isnan(far_m.specular_hard_recall)
    assert set(far_m.to_dict()) >= {"auc", "f1", "map_score"}
    assert far_m.to_dict()["specular_hard_recall"] is None


def test_evaluate_map_shape_mismatch() -> None:
    with pytest.raises(ConfigError, match="arrays must share one shape"):
        evaluate_map(
            np.zeros((2, 2)), "bayes", occupied=np.zeros((2, 3), bool), seen=np.zeros((2, 2), bool)
        )


def test_methods_score_by_their_rule() -> None:
    assert [no_evidence_value(m) for m in ("bayes", "dempster-shafer", "winner-take-all")] == [
        0.5,
        0.0,
        0.0,
    ]
    # The classic grid is a Bayesian map: scored as one.
    values = np.array([[0.9, 0.2, 0.6]])
    truth = np.array([[True, False, True]])
    seen = np.ones_like(truth)
    assert no_evidence_value("classic") == 0.5
    assert map_score(values, "classic", truth, seen) == map_score(values, "bayes", truth, seen)
    classic = evaluate_map(values, "classic", occupied=truth, seen=seen)
    assert classic == evaluate_map(values, "bayes", occupied=truth, seen=seen)
    with pytest.raises(ConfigError, match="unknown method 'elfes'; valid methods: 'bayes'"):
        no_evidence_value("elfes")


def test_arc_cells_hand_computed() -> None:
    # 10 cm cells, x from -1 m, y from -0.5 m. An echo at 1.05 m straight up, 20 degree beam:
    # the arc spans x = +-1.05 sin(10 deg) = +-0.182 m at y 1.034..1.05 m, i.e. row 15
    # (y 1.0..1.1) and columns 8..11 (x -0.2..0.2).
    spec = GridSpec(resolution=0.1, shape=(20, 20), origin=(-1.0, -0.5))
    pose = np.array([[0.0, 0.0, math.pi / 2]])
    arcs = arc_cells(spec, pose, np.array([1.05]), math.radians(20.0))
    assert sorted(map(tuple, np.argwhere(arcs).tolist())) == [(15, c) for c in range(8, 12)]
    # no echo, a zero range and an arc that leaves the grid mark nothing outside it
    none = arc_cells(spec, np.repeat(pose, 2, axis=0), np.array([np.inf, 0.0]), 0.3)
    assert not none.any()
    far = arc_cells(spec, pose, np.array([30.0]), 0.3)
    assert not far.any()


def test_observability_ceiling_hand_computed() -> None:
    # A wall along row 15, seen at columns 4..15 (12 cells); the echo arc of the test above
    # (row 15, columns 8..11). The best map marks the wall cells within one cell of the arc,
    # columns 7..12; within one cell of those lie columns 6..13 of the 12: recall 8 / 12,
    # precision 1, F1 = 2 (2/3) / (1 + 2/3) = 0.8.
    occupied = np.zeros((20, 20), dtype=bool)
    occupied[15, :] = True
    seen = np.zeros_like(occupied)
    seen[10:18, 4:16] = True
    arcs = np.zeros_like(occupied)
    arcs[15, 8:12] = True
    f1, best = observability_ceiling(arcs, occupied, seen)
    assert f1 == pytest.approx(0.8)
    assert sorted(map(tuple, np.argwhere(best).tolist())) == [(15, c) for c in range(7, 13)]
    # the ceiling is the top-K F1 evaluate_map gives the map of exactly those cells
    metrics = evaluate_map(best.astype(np.float64), "winner-take-all", occupied=occupied, seen=seen)
    assert metrics.f1 == pytest.approx(f1)
    assert observability_ceiling(np.zeros_like(arcs), occupied, seen)[0] == 0.0
    with pytest.raises(ConfigError, match=r"observability_ceiling: arrays must share one shape"):
        observability_ceiling(arcs[:5], occupied, seen)
