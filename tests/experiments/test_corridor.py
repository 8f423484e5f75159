"""``respgrid figures corridor``: the real-log measures of every paper configuration."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from respgrid.cli import main
from respgrid.errors import ConfigError
from respgrid.experiments.beyond import run_figure
from respgrid.experiments.study import PAPER_CONFIGS

SPEC_EXAMPLE = (
    Path(__file__).resolve().parents[2] / "docs" / "examples" / "udacity-robond-8sonar.toml"
)


def test_corridor_needs_a_log(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(ConfigError, match=r"figure 'corridor' reads a log: give it with --log"):
        run_figure("corridor", tmp_path)
    with pytest.raises(ConfigError, match=r"unknown figure 'nope'; valid: .*transforms, corridor"):
        run_figure("nope", tmp_path)
    assert main(["figures", "corridor", "--out", str(tmp_path)]) == 1
    assert "error: figure 'corridor' reads a log" in capsys.readouterr().err


def test_udacity_corridor_measures(
    tmp_path: Path, shared_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = shared_dir / "datasets" / "udacity-robond-8sonar"
    if not data.is_dir():
        pytest.skip("the Udacity corridor is not in ../shared")
    spec = tmp_path / "udacity.toml"
    spec.write_text(SPEC_EXAMPLE.read_text().replace('file = "', f'file = "{data.resolve()}/'))
    assert main(["figures", "corridor", "--log", str(spec), "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "corridor: udacity.toml, 3304 readings, 5 cm cells" in out
    numbers = json.loads((tmp_path / "corridor.json").read_text(encoding="utf-8"))
    maps = numbers["maps"]
    assert set(maps) >= {v.label for v in PAPER_CONFIGS} | {"echo points"}
    bayes8, dots = maps["bayes n=8"], maps["echo points"]
    assert bayes8["echo_support"] > 0.88  # the "about 90 %"
    assert bayes8["path_occupied"] <= 0.02
    assert bayes8["stretches"] >= 30  # both walls of both legs, metre by metre
    # the echo points touch the walls at least as often as Bayes n = 8 does, with full
    # echo support and a free path; only asking for the wall along each stretch fails them
    assert dots["echo_support"] == 1.0
    assert dots["touched"] >= bayes8["touched"]
    assert dots["completeness"] < 0.5 * bayes8["completeness"]
    assert (tmp_path / "corridor.png").read_bytes()[:4] == b"\x89PNG"
