"""Beam pattern, critical angles and the echo model's validation, against hand-computed numbers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from respgrid.errors import ConfigError
from respgrid.sim.physics import (
    EchoModel,
    SideLobes,
    beam_pattern,
    bessel_j1,
    cone_limit,
    plane_visibility_angle,
)

# Hand values: lambda = 343.3 / 49400 = 6.9494 mm, ka = 2 pi 0.0192 / lambda = 17.359.
KA = 2.0 * math.pi * 0.0192 / (343.3 / 49400.0)


def envelope_angle(margin_db: float) -> float:
    """The issue's rule: 2 sqrt(2/pi) x^-1.5 two-way at -M dB, x = ka sin(angle)."""
    x = (2.0 * math.sqrt(2.0 / math.pi) * 10.0 ** (margin_db / 40.0)) ** (2.0 / 3.0)
    return math.degrees(math.asin(x / KA))


def test_wavelength_ka_and_first_null() -> None:
    m = EchoModel()
    assert m.wavelength == pytest.approx(0.0069494, abs=1e-6)
    assert m.ka == pytest.approx(17.359, abs=1e-3)
    # First zero of J1 at 3.8317: asin(3.8317 / 17.359) = 12.75 degrees.
    assert math.degrees(m.first_null) == pytest.approx(12.75, abs=0.01)


@pytest.mark.parametrize(
    ("x", "expected"),
    [
        (0.0, 0.0),
        (1.0, 0.4400505857),
        (2.0, 0.5767248078),
        (3.8317059702, 0.0),
        (10.0, 0.0434727462),
    ],
)
def test_bessel_j1_table_values(x: float, expected: float) -> None:
    # Abramowitz & Stegun table 9.1.
    assert float(bessel_j1(x)) == pytest.approx(expected, abs=2e-7)


def test_bessel_j1_matches_scipy() -> None:
    special = pytest.importorskip("scipy.special")
    x = np.linspace(-30.0, 30.0, 2001)
    assert np.max(np.abs(bessel_j1(x) - special.j1(x))) < 2e-7


def test_pattern_on_axis_null_and_behind() -> None:
    exact = EchoModel(side_lobes="exact")
    assert float(beam_pattern(0.0, exact)) == 1.0
    assert float(beam_pattern(exact.first_null, exact)) < 1e-6
    assert float(beam_pattern(math.radians(100.0), exact)) == 0.0  # behind the baffle
    none = EchoModel(side_lobes="none")
    assert float(beam_pattern(math.radians(20.0), none)) == 0.0
    filled = EchoModel()
    # Beyond the fill point the envelope: at 30 deg x = 8.680, 2 sqrt(2/pi) x^-1.5 = 0.06241.
    assert float(beam_pattern(math.radians(30.0), filled)) == pytest.approx(
        2.0 * math.sqrt(2.0 / math.pi) * (KA * 0.5) ** -1.5, rel=1e-9
    )
    assert float(beam_pattern(math.radians(30.0), EchoModel(side_lobes="omni"))) == 1.0


@given(st.floats(0.0, 1.5))
def test_filled_pattern_is_monotone_and_bounds_exact(phi: float) -> None:
    filled, exact = EchoModel(), EchoModel(side_lobes="exact")
    b = float(beam_pattern(phi, filled))
    assert 0.0 <= b <= 1.0
    assert float(beam_pattern(phi + 0.01, filled)) <= b + 1e-12
    assert float(beam_pattern(phi, exact)) <= b + 1e-3


@pytest.mark.parametrize(("margin", "degrees"), [(31.0, 15.0), (44.0, 25.2), (55.0, 40.5)])
def test_critical_angle_follows_margin(margin: float, degrees: float) -> None:
    # The figures: roughly 15 deg at 31 dB, 25 at 44 dB, 40 at 55 dB.
    model = EchoModel(margin_db=margin)
    assert envelope_angle(margin) == pytest.approx(degrees, abs=0.1)
    assert math.degrees(plane_visibility_angle(model)) == pytest.approx(
        envelope_angle(margin), abs=0.01
    )


def test_main_lobe_alone_gives_about_ten_degrees() -> None:
    # 2 J1(x)/x = 10^(-31/40) = 0.16788 at x = 3.1850: asin(3.1850 / 17.359) = 10.572 deg.
    model = EchoModel(margin_db=31.0, side_lobes="none")
    assert math.degrees(plane_visibility_angle(model)) == pytest.approx(10.572, abs=0.002)
    # However high the margin, the main lobe stops at its null.
    high = EchoModel(margin_db=200.0, side_lobes="none")
    assert math.degrees(plane_visibility_angle(high)) == pytest.approx(12.75, abs=0.01)


def test_residual_loss_and_level() -> None:
    m = EchoModel.paper()
    # 3 m range: path 6 m, 0.2 * (20 log10(6/2) + 1.6 * (6 - 2)) = 0.2 * 15.942 = 3.188 dB.
    assert float(m.residual_loss_db(6.0)) == pytest.approx(3.1885, abs=1e-4)
    assert float(m.residual_loss_db(2.0)) == 0.0
    # On axis, R = 0.5 at the reference range: 55 + 20 log10(0.5) = 48.979 dB.
    assert float(m.level_db(0.5, 0.0, 0.0, 2.0)) == pytest.approx(48.9794, abs=1e-4)


def test_cone_limit_bounds_every_detectable_angle() -> None:
    m = EchoModel.paper()
    # A perfect plane at the blanking range (+1.9 dB over the reference) plus 1 dB of slack:
    # 57.9 dB on the envelope gives 47.1 deg, plus half a degree.
    assert plane_visibility_angle(m) < cone_limit(m)
    assert math.degrees(cone_limit(m)) == pytest.approx(47.1, abs=0.1)
    assert cone_limit(EchoModel(side_lobes="omni")) == math.pi


def test_paper_and_ideal_presets() -> None:
    assert EchoModel.paper().margin_db == 55.0
    ideal = EchoModel.ideal()
    assert (ideal.noise_floor, ideal.quantum, ideal.rise_time, ideal.spurious_rate) == (0, 0, 0, 0)
    assert ideal.side_lobes is SideLobes.FILLED


@pytest.mark.parametrize(
    ("changes", "match"),
    [
        ({"side_lobes": "wide"}, r"side_lobes must be one of .*'filled'.*\(got 'wide'\)"),
        ({"frequency": 0.0}, r"frequency must be finite and > 0 \(got 0.0\)"),
        ({"noise_floor": -1.0}, r"noise_floor must be finite and >= 0 \(got -1.0\)"),
        ({"margin_db": math.inf}, r"margin_db must be finite \(got inf\)"),
        ({"tvg_fraction": 1.5}, r"tvg_fraction must be in \[0, 1\] \(got 1.5\)"),
        ({"spurious_rate": 1.0}, r"spurious_rate must be in \[0, 1\) \(got 1.0\)"),
        ({"blanking": 11.0}, r"blanking must be < max_range \(got 11.0 and 10.7 m\)"),
        ({"multipath_order": 3}, r"multipath_order must be 0, 1 or 2 \(got 3\)"),
    ],
)
def test_echo_model_rejects_bad_values(changes: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        EchoModel(**changes)  # type: ignore[arg-type]


def test_replace_rejects_unknown_fields() -> None:
    with pytest.raises(ConfigError, match=r"unknown fields \['margin'\]"):
        EchoModel().replace(margin=3.0)
    assert EchoModel().replace(margin_db=30.0).margin_db == 30.0
