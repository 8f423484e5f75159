"""Invariants of the three methods: ranges, mass sums, order independence, the Elfes case."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from respgrid import GridSpec, ResponseGrid, SonarModel
from respgrid.fusion import bayes
from respgrid.fusion.reference import ReferenceGrid

SPEC = GridSpec(resolution=0.05, shape=(24, 24), origin=(0.0, 0.0))
SONAR = SonarModel(max_range=1.4)

readings_strategy = st.lists(
    st.tuples(
        st.floats(0.0, 1.2),
        st.floats(0.0, 1.2),
        st.floats(-math.pi, math.pi),
        st.one_of(st.floats(0.1, 1.6), st.just(math.inf)),
    ),
    min_size=1,
    max_size=30,
)


def _build(method: str, n: int, readings: list[tuple[float, float, float, float]]) -> ResponseGrid:
    grid = ResponseGrid(SPEC, SONAR, method=method, directions=n)
    arr = np.array(readings, dtype=np.float64).reshape(-1, 4)
    grid.update_many(arr[:, 0], arr[:, 1], arr[:, 2], arr[:, 3])
    return grid


@given(readings_strategy, st.sampled_from([1, 4, 8]))
def test_probabilities_and_masses_in_range(
    readings: list[tuple[float, float, float, float]], n: int
) -> None:
    b = _build("bayes", n, readings)
    for values in (b.occupancy(), b.responses()):
        assert np.all((values >= 0) & (values <= 1))
    d = _build("dempster-shafer", n, readings)
    layers = d.layers()
    m_r, m_n = layers["m_response"], layers["m_no_response"]
    assert np.all((m_r >= 0) & (m_n >= 0))
    assert np.all(m_r + m_n <= 1 + 1e-12)
    assert np.all((d.occupancy() >= 0) & (d.occupancy() <= 1))
    w = _build("winner-take-all", n, readings)
    assert np.all(w.occupancy() >= 0)
    assert np.all(w.occupancy() <= 1 / SONAR.min_range + 1e-6)


@given(readings_strategy, st.randoms(use_true_random=False))
def test_order_independence(readings: list[tuple[float, float, float, float]], rnd: object) -> None:
    shuffled = list(readings)
    rnd.shuffle(shuffled)  # type: ignore[attr-defined]
    for method in ("bayes", "dempster-shafer", "winner-take-all"):
        a = _build(method, 8, readings)
        b = _build(method, 8, shuffled)
        if method == "winner-take-all":
            np.testing.assert_array_equal(a.occupancy(), b.occupancy())
        else:  # float32 sums in another order differ by rounding only
            np.testing.assert_allclose(a.occupancy(), b.occupancy(), atol=1e-5)


def test_empty_grid_occupancy_exact() -> None:
    for n in (1, 3, 8, 16, 64):
        assert np.all(ResponseGrid(SPEC, SONAR, "bayes", n).occupancy() == 0.5)
        assert bayes.prior_probability(n) == 1 - 0.5 ** (1 / n)
    assert np.all(ResponseGrid(SPEC, SONAR, "dempster-shafer", 8).occupancy() == 0.0)
    assert np.all(ResponseGrid(SPEC, SONAR, "winner-take-all", 8).occupancy() == 0.0)


def test_n1_bayes_is_the_textbook_elfes_log_odds_grid() -> None:
    # A textbook log-odds grid: l = l0 + sum logit(p(r | occupied)), l0 = logit(0.5) = 0,
    # with the same inverse sensor model (eq. 10) and the same cone.
    rng = np.random.default_rng(11)
    x, y = rng.uniform(0, 1.2, 30), rng.uniform(0, 1.2, 30)
    theta, r = rng.uniform(-math.pi, math.pi, 30), rng.uniform(0.2, 1.3, 30)
    r[::7] = math.inf
    grid = ResponseGrid(SPEC, SONAR, method="bayes", directions=1)
    grid.update_many(x, y, theta, r)
    cone = ReferenceGrid(SPEC, SONAR, "bayes", 1)
    log_odds = np.zeros(SPEC.shape)
    alpha = SONAR.alpha_for(SPEC.resolution)
    for xi, yi, ti, ri in zip(x, y, theta, r, strict=True):
        for row in range(SPEC.rows):
            for col in range(SPEC.cols):
                kind = cone.classify(xi, yi, ti, ri, row, col)
                if kind == "front":
                    log_odds[row, col] += math.log(0.05 / 0.95)
                elif kind == "arc":
                    p = min(alpha / ri, 0.95)
                    log_odds[row, col] += math.log(p / (1 - p))
    elfes = 1.0 / (1.0 + np.exp(-log_odds))
    np.testing.assert_allclose(grid.occupancy(), elfes, atol=1e-5)
