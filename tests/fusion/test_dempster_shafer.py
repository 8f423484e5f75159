"""The summed-weights form of Dempster's rule against eq. 18 done sequentially and exactly."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from respgrid.fusion import dempster_shafer as ds


def _combine(m1: tuple[Fraction, ...], m2: tuple[Fraction, ...]) -> tuple[Fraction, ...]:
    """Eq. 18-19 for the frame {R, not R}, expanded by hand: masses (R, not R, either)."""
    r1, n1, t1 = m1
    r2, n2, t2 = m2
    kappa = r1 * n2 + n1 * r2  # R and not R intersect in the empty set
    return (
        (r1 * r2 + r1 * t2 + t1 * r2) / (1 - kappa),
        (n1 * n2 + n1 * t2 + t1 * n2) / (1 - kappa),
        (t1 * t2) / (1 - kappa),
    )


def _sequential(evidence: list[tuple[str, float]]) -> tuple[Fraction, ...]:
    m = (Fraction(0), Fraction(0), Fraction(1))  # eq. 17 / 28: ignorance
    for kind, mass in evidence:
        f = Fraction(mass)
        m = _combine(m, (f, Fraction(0), 1 - f) if kind == "R" else (Fraction(0), f, 1 - f))
    return m


def _closed_form(evidence: list[tuple[str, float]]) -> tuple[float, float, float]:
    w_r = sum(-math.log1p(-m) for k, m in evidence if k == "R")
    w_n = sum(-math.log1p(-m) for k, m in evidence if k == "N")
    m_r, m_n, m_t = ds.masses(np.array([w_r], dtype=np.float32), np.array([w_n], dtype=np.float32))
    return float(m_r[0]), float(m_n[0]), float(m_t[0])


@given(
    st.lists(st.tuples(st.sampled_from(["R", "N"]), st.floats(0.01, 0.95)), min_size=0, max_size=8)
)
def test_summed_weights_equal_sequential_dempster_rule(evidence: list[tuple[str, float]]) -> None:
    exact = _sequential(evidence)
    assert sum(exact) == 1
    closed = _closed_form(evidence)
    # float32 storage of the weights limits agreement to about 1e-6.
    assert closed == pytest.approx(tuple(float(v) for v in exact), abs=2e-6)
    assert sum(closed) == pytest.approx(1.0, abs=1e-12)


def test_conflicting_readings_do_not_lock() -> None:
    # Six misses then six echoes, and the other order, in float32 masses updated one by one,
    # lock at (0, 1) and (1, 0). Dempster's rule is order-free: both give the same masses.
    misses = [("N", 0.95)] * 6
    echoes = [("R", 0.95)] * 6
    a = _closed_form(misses + echoes)
    b = _closed_form(echoes + misses)
    assert a == b
    assert a[0] == pytest.approx(0.5, abs=1e-6)
    assert a[1] == pytest.approx(0.5, abs=1e-6)
    exact = _sequential(misses + echoes)
    assert (float(exact[0]), float(exact[1])) == pytest.approx(a[:2], abs=1e-9)


def test_float32_sequential_masses_would_lock() -> None:
    # The reason for the closed form: eq. 18 on float32 masses, one reading at a time.
    def step(m: np.ndarray, e: np.ndarray) -> np.ndarray:
        kappa = m[0] * e[1] + m[1] * e[0]
        return np.array(
            [
                m[0] * e[0] + m[0] * e[2] + m[2] * e[0],
                m[1] * e[1] + m[1] * e[2] + m[2] * e[1],
                m[2] * e[2],
            ],
            dtype=np.float32,
        ) / np.float32(1 - kappa)

    m = np.array([0, 0, 1], dtype=np.float32)
    for _ in range(8):
        m = step(m, np.array([0, 0.95, 0.05], dtype=np.float32))
    for _ in range(8):
        m = step(m, np.array([0.95, 0, 0.05], dtype=np.float32))
    # After eight misses m(not R) rounds to 1 and m(R or not R) keeps only 0.05^8: the
    # masses lose their normalisation (measured: they sum to 0.006 instead of 1).
    assert float(m.sum()) < 0.01
    closed = _closed_form([("N", 0.95)] * 8 + [("R", 0.95)] * 8)
    assert closed[:2] == pytest.approx((0.5, 0.5), abs=1e-6)


def test_huge_weights_stay_finite() -> None:
    w = np.array([1e4, 1e4, 1e4, 0.0, 50.0], dtype=np.float32)
    v = np.array([1e4, 0.0, 50.0, 1e4, 1e4], dtype=np.float32)
    m_r, m_n, m_t = ds.masses(w, v)
    assert np.all(np.isfinite(m_r) & np.isfinite(m_n) & np.isfinite(m_t))
    np.testing.assert_allclose(m_r + m_n + m_t, 1.0, atol=1e-12)
    assert m_r[0] == pytest.approx(0.5)
    assert m_r[1] == pytest.approx(1.0)
    assert m_n[3] == pytest.approx(1.0)
    assert ds.conflict(w, v)[0] == pytest.approx(1.0)
