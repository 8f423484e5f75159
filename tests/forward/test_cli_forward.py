"""``respgrid build --method forward`` and what the other commands do with a forward map."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from respgrid import ForwardMap
from respgrid.cli import main


def _readings(tmp_path: Path, count: int = 96) -> Path:
    lines = ["t,x,y,theta,range,sensor"]
    for i in range(count):
        theta = math.radians(7.5 * (i % 48))
        x = 1.0 + 0.01 * i
        c, s = math.cos(theta), math.sin(theta)
        d = min(
            (4.0 - x) / c if c > 1e-9 else math.inf,
            (0.0 - x) / c if c < -1e-9 else math.inf,
            1.5 / s if s > 1e-9 else math.inf,
            -1.5 / s if s < -1e-9 else math.inf,
        )
        lines.append(f"{0.1 * i},{x},1.5,{theta},{d if i % 10 else 'inf'},head")
    path = tmp_path / "run.csv"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("forward")
    assert (
        main(
            [
                "build",
                str(_readings(tmp)),
                "--method",
                "forward",
                "--resolution",
                "0.05",
                "--out",
                str(tmp / "map"),
            ]
        )
        == 0
    )
    return tmp / "map"


def test_build_writes_a_forward_map(built: Path, capsys: pytest.CaptureFixture[str]) -> None:
    fmap = ForwardMap.load(f"{built}.npz")
    assert fmap.used == 96
    assert Path(f"{built}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    # Unbounded (no --bounds): the grid holds every sensor position and echo, plus the margin.
    xmin, ymin, xmax, _ = fmap.spec.bounds
    assert xmin <= -0.5 + 1e-9
    assert xmax >= 4.5 - 0.05
    assert ymin <= -0.5 + 1e-9


def test_build_reports_iterations(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _readings(tmp_path, 48)
    code = main(
        [
            "build",
            str(csv),
            "--method",
            "forward",
            "--bounds=-0.5,-0.5,4.5,3.5",
            "--resolution",
            "0.05",
            "--out",
            str(tmp_path / "m"),
        ]
    )
    out = capsys.readouterr().out
    assert code == 0
    assert "method     forward" in out
    assert "iterations " in out
    assert "critical angle" in out
    fmap = ForwardMap.load(tmp_path / "m.npz")
    assert f"iterations {fmap.iterations} " in out


@pytest.mark.parametrize(
    ("option", "match"),
    [
        (["--half-life", "3"], "--half-life does not apply to --method forward"),
        (["--workers", "2"], "--workers does not apply to --method forward"),
        (["--scheduler", "tcp://x:1"], "--scheduler does not apply"),
        (["--checkpoint-every", "10"], "--checkpoint-every does not apply"),
        (["--resume"], "--resume does not apply"),
    ],
)
def test_build_refuses_incremental_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: list[str], match: str
) -> None:
    csv = _readings(tmp_path, 10)
    assert (
        main(["build", str(csv), "--method", "forward", "--out", str(tmp_path / "m"), *option]) == 1
    )
    assert match in capsys.readouterr().err
    assert not (tmp_path / "m.npz").exists()


def test_export_takes_a_forward_map(built: Path, tmp_path: Path) -> None:
    assert main(["export", f"{built}.npz", "--format", "png", "--out", str(tmp_path / "e")]) == 0
    assert (tmp_path / "e-occupancy.png").exists()
    assert (tmp_path / "e-direction.png").exists()
    assert (
        main(["export", f"{built}.npz", "--format", "map-server", "--out", str(tmp_path / "ms")])
        == 0
    )
    assert (tmp_path / "ms.yaml").exists()


def test_diagnostics_and_merge_refuse_a_forward_map(
    built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    state = f"{built}.npz"
    assert main(["export", state, "--format", "diagnostics", "--out", str(tmp_path / "d")]) == 1
    assert "export --format diagnostics does not apply to a forward map" in capsys.readouterr().err
    assert main(["merge", state, state, "--out", str(tmp_path / "m.npz")]) == 1
    assert "merge does not apply to a forward map" in capsys.readouterr().err
