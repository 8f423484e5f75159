from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from respgrid import ResponseGrid
from respgrid.cli import main


def _readings(tmp_path: Path, count: int = 96) -> Path:
    lines = ["t,x,y,theta,range,sensor"]
    for i in range(count):
        theta = math.radians(7.5 * (i % 48))
        x = 1.0 + 0.01 * i
        # A 4 x 3 m box: distance along the beam to the nearest wall.
        c, s = math.cos(theta), math.sin(theta)
        d = min(
            (4.0 - x) / c if c > 1e-9 else math.inf,
            (0.0 - x) / c if c < -1e-9 else math.inf,
            (3.0 - 1.5) / s if s > 1e-9 else math.inf,
            (0.0 - 1.5) / s if s < -1e-9 else math.inf,
        )
        lines.append(f"{0.1 * i},{x},1.5,{theta},{d if i % 10 else 'inf'},head")
    path = tmp_path / "run.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def test_build_writes_state_and_picture(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _readings(tmp_path)
    prefix = tmp_path / "out" / "map"
    assert (
        main(
            [
                "build",
                str(csv),
                "--method",
                "dempster-shafer",
                "--directions",
                "16",
                "--out",
                str(prefix),
            ]
        )
        == 0
    )
    out = capsys.readouterr().out
    assert "96 readings (10 no echo)" in out
    assert "dempster-shafer, n = 16" in out
    assert f"wrote      {prefix}.npz" in out
    grid = ResponseGrid.load(f"{prefix}.npz")
    assert grid.directions == 16
    assert grid.used == 96
    png = Path(f"{prefix}.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n"
    # Never overwritten without --overwrite, and nothing half-written is left.
    assert main(["build", str(csv), "--out", str(prefix)]) == 1
    assert "exists; pass overwrite (--overwrite)" in capsys.readouterr().err
    assert (
        main(["build", str(csv), "--out", str(prefix), "--overwrite", "--bounds", "0,0,4,3"]) == 0
    )
    assert ResponseGrid.load(f"{prefix}.npz").spec.bounds == pytest.approx((0.0, 0.0, 4.0, 3.0))


@pytest.mark.parametrize(
    ("extra", "match"),
    [
        (
            ["--method", "elfes"],
            "unknown method 'elfes'; valid methods: 'bayes', 'dempster-shafer', 'winner-take-all'",
        ),
        (["--directions", "0"], r"directions must be in 1..1024 \(got 0\)"),
        (
            ["--beam-width-deg", "180"],
            r"--beam-width-deg must be in \(0, 180\) degrees \(got 180\)",
        ),
        (["--min-range", "12"], "min_range must be below max_range"),
        (["--resolution", "0"], "resolution must be a finite length > 0 m"),
        (["--resolution", "0.00001"], "needs .* GB, more than the .* GB of memory available"),
    ],
)
def test_build_errors(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], match: str
) -> None:
    csv = _readings(tmp_path)
    assert main(["build", str(csv), "--out", str(tmp_path / "m"), *extra]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ")
    assert "Traceback" not in err
    import re

    assert re.search(match, err), err
    assert not list(tmp_path.glob("m.*"))


def test_build_reports_bad_input_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,theta,range\n0,1,2,0,1\n0,nan,2,0,1\n", encoding="utf-8")
    assert main(["build", str(bad), "--out", str(tmp_path / "m")]) == 1
    assert "bad.csv:3: column 'x': pose must be finite, got nan" in capsys.readouterr().err
    assert main(["build", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "m")]) == 1
    assert "missing.csv: no such file" in capsys.readouterr().err


def test_argument_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["build", "x.csv", "--out", "m", "--bounds", "1,2,3"])
    assert info.value.code == 2
    assert "expected XMIN,YMIN,XMAX,YMAX" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["build", "x.csv", "--out", "m", "--alpha", "big"])
    assert "expected a length in metres, 'per-metre' or 'per-cell'" in capsys.readouterr().err


def test_invalid_ranges_are_counted(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "r.csv"
    path.write_text("x,y,theta,range\n1,1,0,1.0\n1,1,0,nan\n1,1,0,-3\n", encoding="utf-8")
    assert main(["build", str(path), "--out", str(tmp_path / "m")]) == 0
    assert "1 used, 2 skipped" in capsys.readouterr().out
    assert np.isfinite(ResponseGrid.load(tmp_path / "m.npz").occupancy()).all()


def test_missing_matplotlib_is_a_clear_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)
    csv = _readings(tmp_path)
    assert main(["build", str(csv), "--out", str(tmp_path / "m")]) == 1
    err = capsys.readouterr().err
    assert "error: drawing pictures needs matplotlib: pip install 'respgrid[viz]'" in err
    assert not list(tmp_path.glob("m.*")), "nothing is written when the picture cannot be drawn"
