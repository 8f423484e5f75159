import math

import pytest

from respgrid import ConfigError, SonarModel


def test_defaults_follow_the_paper() -> None:
    sonar = SonarModel()
    assert sonar.beam_width == pytest.approx(math.radians(20.0))
    assert (sonar.max_range, sonar.min_range) == (10.0, 0.1)
    assert (sonar.p_front, sonar.m_front, sonar.echo_cap) == (0.05, 0.95, 0.95)
    assert SonarModel.polaroid_6500() == sonar


def test_alpha_rules() -> None:
    # per metre of arc: 1 / beam; per cell of arc: cell / beam (0.04 / 0.349 = 0.1146 m).
    assert SonarModel().alpha_for(0.04) == pytest.approx(2.864789, rel=1e-6)
    assert SonarModel(alpha="per-cell").alpha_for(0.04) == pytest.approx(0.1145916, rel=1e-6)
    assert SonarModel(alpha=0.5).alpha_for(0.04) == 0.5
    assert SonarModel(alpha=1).alpha == 1.0
    assert SonarModel().p_echo(2.0, 0.04) == 0.95  # capped
    assert SonarModel().p_echo(4.0, 0.04) == pytest.approx(0.716197, rel=1e-6)


def test_tolerance_defaults_to_half_a_cell() -> None:
    assert SonarModel().tol_for(0.04) == 0.02
    assert SonarModel(tol=0.05).tol_for(0.04) == 0.05


def test_dict_round_trip() -> None:
    sonar = SonarModel(alpha="per-cell", tol=0.01, no_echo="ignore")
    assert SonarModel.from_dict(sonar.to_dict()) == sonar
    with pytest.raises(ConfigError, match=r"unknown sonar model fields \['bogus'\]"):
        SonarModel.from_dict({"bogus": 1})


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (
            {"beam_width": 0.0},
            r"beam_width must be in \(0, pi\) rad, i.e. \(0, 180\) degrees \(got 0.0\)",
        ),
        ({"beam_width": 7.0}, r"\(got 7.0\)"),
        ({"beam_width": math.pi}, "beam_width must be in"),
        ({"max_range": math.inf}, "max_range must be a finite length"),
        ({"min_range": -1.0}, "min_range must be a finite length >= 0"),
        ({"min_range": 10.0}, r"min_range must be below max_range \(got min_range 10.0 m"),
        ({"alpha": "bogus"}, r"alpha must be one of 'per-metre', 'per-cell' \(got 'bogus'\)"),
        ({"alpha": -1.0}, "alpha must be a finite length > 0"),
        ({"alpha": True}, "alpha must be a length in metres"),
        ({"tol": -0.1}, "tol must be a finite length >= 0"),
        ({"echo_cap": 1.0}, r"echo_cap must be in \(0, 1\)"),
        ({"p_front": 0.0}, r"p_front must be in \(0, 1\)"),
        ({"m_front": 1.5}, r"m_front must be in \(0, 1\)"),
        ({"no_echo": "drop"}, "no_echo must be one of 'free', 'ignore'"),
    ],
)
def test_validation(kwargs: dict[str, object], match: str) -> None:
    with pytest.raises(ConfigError, match=match):
        SonarModel(**kwargs)  # type: ignore[arg-type]
