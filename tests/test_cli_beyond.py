"""The command line beyond the paper: merge, export --format diagnostics, figures."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from respgrid.cli import main
from respgrid.core.grid import GridSpec
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.merge import Transform2D, merge

SPEC = GridSpec.from_bounds(0.0, 0.0, 3.0, 3.0, resolution=0.05)


def _grid(seed: int, method: str = "dempster-shafer", n: int = 8) -> ResponseGrid:
    rng = np.random.default_rng(seed)
    grid = ResponseGrid(SPEC, method=method, directions=n, hits=True)
    grid.update_many(
        rng.uniform(0.5, 2.5, 50),
        rng.uniform(0.5, 2.5, 50),
        rng.uniform(-math.pi, math.pi, 50),
        rng.uniform(0.3, 1.5, 50),
    )
    return grid


def test_merge_command_equals_the_api(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = _grid(1), _grid(2)
    pa, pb = a.save(tmp_path / "a.npz"), b.save(tmp_path / "b.npz")
    out = tmp_path / "m.npz"
    assert main(["merge", str(pa), str(pb), "--out", str(out)]) == 0
    assert "merged     dempster-shafer, n = 8" in capsys.readouterr().out
    merged = ResponseGrid.load(out)
    np.testing.assert_array_equal(merged.occupancy(), merge(a, b).occupancy())
    assert main(["merge", str(pa), str(pb), "--out", str(out)]) == 1  # no overwrite
    assert "exists" in capsys.readouterr().err


def test_merge_command_with_transforms(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = _grid(1), _grid(2)
    pa, pb = a.save(tmp_path / "a.npz"), b.save(tmp_path / "b.npz")
    out = tmp_path / "m.npz"
    args = [
        "merge",
        str(pa),
        str(pb),
        "--out",
        str(out),
        "--transform",
        "0,0,0",
        "--transform",
        "3,0,90",
    ]
    assert main(args) == 0
    assert "(exact)" in capsys.readouterr().out
    expected = merge(a, b, transforms=[None, Transform2D.from_degrees(3.0, 0.0, 90.0)])
    np.testing.assert_array_equal(ResponseGrid.load(out).occupancy(), expected.occupancy())


def test_merge_command_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pa = _grid(1).save(tmp_path / "a.npz")
    pb = _grid(2, method="bayes").save(tmp_path / "b.npz")
    out = str(tmp_path / "m.npz")
    assert main(["merge", str(pa), str(pb), "--out", out]) == 1
    assert "error: merge: grid 1 has method 'bayes'" in capsys.readouterr().err
    assert main(["merge", str(pa), str(pa), "--out", out, "--transform", "0,0,0"]) == 1
    assert "--transform: got 1 for 2 maps" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["merge", str(pa), "--out", out, "--transform", "1,2"])
    assert "expected X,Y,YAW_DEG" in capsys.readouterr().err


def test_export_diagnostics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    state = _grid(3).save(tmp_path / "s.npz")
    prefix = tmp_path / "d"
    assert main(["export", str(state), "--format", "diagnostics", "--out", str(prefix)]) == 0
    names = sorted(p.name for p in tmp_path.glob("d-*.png"))
    assert names == [
        "d-conflict.png",
        "d-coverage.png",
        "d-direction.png",
        "d-hits.png",
        "d-specularity.png",
    ]
    from PIL import Image

    with Image.open(tmp_path / "d-direction.png") as image:
        assert image.size == (SPEC.cols, SPEC.rows)
    capsys.readouterr()
    assert main(["export", str(state), "--format", "diagnostics", "--out", str(prefix)]) == 1
    assert "exists" in capsys.readouterr().err


def test_figures_headline(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["figures", "headline", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert printed.startswith("headline: ")
    numbers = json.loads((tmp_path / "headline.json").read_text())
    # the classic grid erases walls the response grid keeps
    assert numbers["response"]["found"] > 2 * numbers["classic"]["found"]
    assert numbers["erased_by_classic"] > 100
    assert (tmp_path / "headline.png").stat().st_size > 10_000


def test_unknown_figure_name() -> None:
    from respgrid.errors import ConfigError
    from respgrid.experiments.beyond import run_figure

    with pytest.raises(ConfigError, match=r"unknown figure 'nope'; valid: diagnostics, forgetting"):
        run_figure("nope", "/nonexistent")


def test_build_with_a_half_life(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    timed = tmp_path / "timed.csv"
    timed.write_text("t,x,y,theta,range\n0.0,0.5,1.5,0.0,1.0\n1.0,0.5,1.5,0.3,1.2\n")
    prefix = tmp_path / "map"
    args = ["build", str(timed), "--half-life", "30", "--bounds=0,0,3,3", "--out", str(prefix)]
    assert main(args) == 0
    grid = ResponseGrid.load(tmp_path / "map.npz")
    assert grid.half_life == 30.0
    assert grid.time == 1.0
    untimed = tmp_path / "untimed.csv"
    untimed.write_text("x,y,theta,range\n0.5,1.5,0.0,1.0\n")
    capsys.readouterr()
    args = [
        "build",
        str(untimed),
        "--half-life",
        "30",
        "--bounds=0,0,3,3",
        "--out",
        str(tmp_path / "u"),
    ]
    assert main(args) == 1
    assert "forgetting (half_life) needs times" in capsys.readouterr().err
