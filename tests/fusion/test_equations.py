"""One and two readings on an empty grid, checked against the paper's equations by hand.

Scene: 0.1 m cells over x 0..8.2, y 0..2.1 m. Sensor at the centre of cell (10, 0),
(0.05, 1.05), looking along +x (bin 0 of 8), range 4 m, 20 degree beam, tol 0.05 m.
Cells of row 10 at column c lie at s = 0.1 c:
- column 30 (s = 3.0) is in front (s < r - tol = 3.95);
- column 40 (s = 4.0) is on the arc (|s - r| <= 0.05);
- column 41 (s = 4.1) is beyond (s > r + tol = 4.05);
- cell (12, 10): bearing atan(0.2 / 1.0) = 11.3 degrees, outside the +-10 degree cone.
alpha per metre = 1 / 0.349066 = 2.864789 m, so alpha / r = 0.716197 (under the 0.95 cap).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from respgrid import GridSpec, ResponseGrid, SonarModel

SPEC = GridSpec.from_bounds(0.0, 0.0, 8.2, 2.1, resolution=0.1)
SONAR = SonarModel()
ROW = 10
FRONT, ARC, BEYOND, OUTSIDE = (ROW, 30), (ROW, 40), (ROW, 41), (12, 10)
P0 = 0.08299595679532878  # eq. 9: 1 - 0.5 ** (1 / 8)
A = 0.716197243913529  # alpha / r = 2.864789 / 4


def _grid(method: str) -> ResponseGrid:
    grid = ResponseGrid(SPEC, SONAR, method=method, directions=8)
    grid.update(0.05, 1.05, 0.0, 4.0)
    return grid


def test_scene_geometry() -> None:
    assert SPEC.shape == (21, 82)
    assert SPEC.to_world(*ARC) == pytest.approx((4.05, 1.05))
    assert math.degrees(math.atan2(0.2, 1.0)) > 10.0


def test_bayes_one_reading() -> None:
    grid = _grid("bayes")
    p_r = grid.responses()[0]
    # eq. 27 with p(r|R) = 0.05 in front: 0.05 P0 / (0.05 P0 + 0.95 (1 - P0)) = 0.0047410
    assert p_r[FRONT] == pytest.approx(0.004740980906987211, rel=1e-6)
    # eq. 27 with p(r|R) = alpha / r on the arc: 0.18593488
    assert p_r[ARC] == pytest.approx(0.18593488047050155, rel=1e-6)
    assert p_r[BEYOND] == pytest.approx(P0, rel=1e-6)
    assert p_r[OUTSIDE] == pytest.approx(P0, rel=1e-6)
    occ = grid.occupancy()
    # eq. 7: 1 - (1 - p) (1 - P0) ** 7
    assert occ[FRONT] == pytest.approx(0.45733117183711514, rel=1e-6)
    assert occ[ARC] == pytest.approx(0.5561278461300074, rel=1e-6)
    assert occ[BEYOND] == 0.5
    assert occ[OUTSIDE] == 0.5
    # Other bins are untouched.
    assert np.allclose(grid.responses()[1:], P0)


def test_bayes_second_reading_same_bin_and_other_bin() -> None:
    grid = _grid("bayes")
    grid.update(0.05, 1.05, 0.0, 4.0)
    # eq. 27 applied twice: 0.36563992; eq. 7: 0.65411271
    assert grid.responses()[0][ARC] == pytest.approx(0.36563991936032286, rel=1e-6)
    assert grid.occupancy()[ARC] == pytest.approx(0.6541127133841378, rel=1e-6)
    other = _grid("bayes")
    other.update(8.05, 1.05, math.pi, 4.0)  # from the other side: bin 4, same cell on the arc
    assert other.direction_bin(math.pi) == 4
    assert other.responses()[4][ARC] == pytest.approx(0.18593488047050155, rel=1e-6)
    # eq. 7 over two answering bins: 1 - (1 - 0.18593)^2 (1 - P0)^6
    assert other.occupancy()[ARC] == pytest.approx(0.6059550220376271, rel=1e-6)


def test_dempster_shafer_one_reading() -> None:
    grid = _grid("dempster-shafer")
    layers = grid.layers()
    m_r, m_n = layers["m_response"][0], layers["m_no_response"][0]
    assert (m_r[FRONT], m_n[FRONT]) == pytest.approx((0.0, 0.95), abs=1e-6)  # eq. 20, s < r
    assert (m_r[ARC], m_n[ARC]) == pytest.approx((A, 0.0), abs=1e-6)  # eq. 20, s = r
    assert (m_r[BEYOND], m_n[BEYOND]) == (0.0, 0.0)  # eq. 20, s > r: (0, 0, 1)
    assert (m_r[OUTSIDE], m_n[OUTSIDE]) == (0.0, 0.0)
    assert layers["w_no_response"][0][FRONT] == pytest.approx(-math.log(0.05), rel=1e-6)
    assert layers["w_response"][0][ARC] == pytest.approx(-math.log(1 - A), rel=1e-6)
    occ = grid.occupancy()
    assert occ[ARC] == pytest.approx(A, abs=1e-6)  # eq. 13 with one answering bin
    assert occ[FRONT] == 0.0
    assert occ[BEYOND] == 0.0


def test_dempster_shafer_second_reading_against_own_expansion_of_eq_18() -> None:
    grid = _grid("dempster-shafer")
    grid.update(0.05, 1.05, 0.0, 5.0)  # same bin; the arc cell of the first is now in front
    m_r, m_n = grid.layers()["m_response"][0], grid.layers()["m_no_response"][0]
    # eq. 18 by hand: (A, 0, 1 - A) with (0, 0.95, 0.05); kappa = 0.95 A.
    kappa = 0.95 * A
    expected_r = A * 0.05 / (1 - kappa)
    expected_n = (1 - A) * 0.95 / (1 - kappa)
    assert m_r[ARC] == pytest.approx(expected_r, rel=1e-5)
    assert m_n[ARC] == pytest.approx(expected_n, rel=1e-5)
    assert expected_r == pytest.approx(0.112041, rel=1e-5)  # 0.0358099 / 0.3196126
    # Two arcs in one bin: (A, 0, 1 - A) twice gives m(R) = 1 - (1 - A)^2.
    twice = _grid("dempster-shafer")
    twice.update(0.05, 1.05, 0.0, 4.0)
    assert twice.layers()["m_response"][0][ARC] == pytest.approx(1 - (1 - A) ** 2, rel=1e-6)
    # Other bins combine through eq. 13.
    other = _grid("dempster-shafer")
    other.update(8.05, 1.05, math.pi, 4.0)
    assert other.occupancy()[ARC] == pytest.approx(1 - (1 - A) ** 2, rel=1e-6)


def test_winner_take_all_one_and_two_readings() -> None:
    grid = _grid("winner-take-all")
    ev_r, ev_n = grid.layers()["ev_response"][0], grid.layers()["ev_no_response"][0]
    assert ev_r[ARC] == pytest.approx(1 / 4.0, rel=1e-6)  # eq. 24: 1 / s on the arc
    assert ev_n[ARC] == 0.0
    assert ev_n[FRONT] == pytest.approx(1 / 3.0, rel=1e-6)  # eq. 25: 1 / s in front
    assert ev_r[FRONT] == 0.0
    assert (ev_r[BEYOND], ev_n[BEYOND]) == (0.0, 0.0)
    assert grid.occupancy()[ARC] == pytest.approx(0.25, rel=1e-6)  # eq. 22, 21
    assert grid.occupancy()[FRONT] == 0.0
    # eq. 31: a second reading from 2 m nearer keeps the max; the arc cell is now in front
    # of a 5 m reading from x = 2.05 (s = 2.0): Ev(not R) = 0.5 > Ev(R) = 0.25, Bel = 0.
    grid.update(2.05, 1.05, 0.0, 5.0)
    assert grid.layers()["ev_no_response"][0][ARC] == pytest.approx(0.5, rel=1e-6)
    assert grid.layers()["ev_response"][0][ARC] == pytest.approx(0.25, rel=1e-6)
    assert grid.occupancy()[ARC] == 0.0
    other = _grid("winner-take-all")
    other.update(6.05, 1.05, math.pi, 2.0)  # bin 4, arc at s = 2: Bel(R_4) = 0.5
    assert other.occupancy()[ARC] == pytest.approx(0.5, rel=1e-6)  # eq. 21: max over bins


def test_no_echo_clears_whole_cone_without_arc() -> None:
    for method in ("bayes", "dempster-shafer", "winner-take-all"):
        grid = ResponseGrid(SPEC, SonarModel(max_range=5.0), method=method, directions=8)
        grid.update(0.05, 1.05, 0.0, math.inf)
        cov = grid.coverage()
        assert cov[ROW, 49] == pytest.approx(1 / 8)  # s = 4.9 < max_range: in front
        assert cov[ROW, 51] == 0.0  # s = 5.1, beyond max_range
        if method == "bayes":
            assert grid.responses()[0][ROW, 40] == pytest.approx(0.004740980906987211, rel=1e-6)
        grid.update(0.05, 1.05, 0.0, 7.0)  # r >= max_range is no echo too
        assert grid.used == 2


def test_min_range_cells_get_no_update() -> None:
    spec = GridSpec.from_bounds(0.0, 0.0, 2.0, 1.0, resolution=0.1)
    grid = ResponseGrid(spec, SonarModel(min_range=0.25), method="bayes", directions=4)
    grid.update(0.05, 0.55, 0.0, 1.0)
    cov = grid.coverage()
    assert cov[5, 2] == 0.0  # s = 0.2 < 0.25
    assert cov[5, 3] == 0.25  # s = 0.3
