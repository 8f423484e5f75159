"""The demo end to end on one seed: files, metrics.json schema, claims, replacement notice."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from respgrid import ConfigError, GridSpec, ResponseGrid
from respgrid.cli import main
from respgrid.experiments.demo import DemoConfig

ROW_KEYS = {
    "world",
    "odometry",
    "method",
    "directions",
    "seeds",
    "alpha",
    "critical_angle_deg",
    "auc",
    "f1",
    "precision",
    "recall",
    "f1_threshold",
    "ghost_cells",
    "noise_cells",
    "specular_hard_recall",
    "map_score",
    "us_per_reading",
    "bytes_per_cell",
    "ceiling",
    "ceiling_share",
    "iterations",
}
METRICS = ROW_KEYS - {
    "world",
    "odometry",
    "method",
    "directions",
    "seeds",
    "alpha",
    "critical_angle_deg",
}


@pytest.fixture(scope="module")
def demo_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("demo")
    assert main(["demo", "--out", str(out), "--seeds", "2"]) == 0
    return out


def test_demo_writes_its_files(demo_dir: Path) -> None:
    for name in ("figure2.png", "truth.png", "metrics.json", "report.md"):
        assert (demo_dir / name).stat().st_size > 0
    assert (demo_dir / "figure2.png").read_bytes()[:4] == b"\x89PNG"
    report = (demo_dir / "report.md").read_text(encoding="utf-8")
    assert "## The paper's claims" in report
    assert "**C9:" in report


def test_metrics_json_schema(demo_dir: Path) -> None:
    data = json.loads((demo_dir / "metrics.json").read_text(encoding="utf-8"))
    assert data["version"] == 1
    assert data["config"]["seeds"] == 2
    methods = {row["method"] for row in data["results"]}
    assert methods == {"bayes", "dempster-shafer", "winner-take-all", "classic"}
    for row in data["results"]:
        assert set(row) == ROW_KEYS
        assert row["seeds"] == 2
        for name in METRICS:
            assert set(row[name]) == {"mean", "std"}
    ids = [c["id"] for c in data["claims"]]
    assert ids == [f"C{i}" for i in range(1, 10)]
    for claim in data["claims"]:
        assert set(claim) == {"id", "text", "criterion", "holds", "evidence"}
        assert isinstance(claim["holds"], bool)
    by_id = {c["id"]: c for c in data["claims"]}
    assert by_id["C6"]["holds"] is True  # measured from the grids' layers
    assert by_id["C8"]["holds"] is False  # eq. 27 with 0.05 in front takes p(O) below 0.5
    # The study's bytes per cell are the nbytes of a built grid's stored layers and its
    # float32 occupancy cache over the cells.
    spec = GridSpec(resolution=0.1, shape=(6, 7))
    for method in ("bayes", "dempster-shafer", "winner-take-all"):
        grid = ResponseGrid(spec, method=method, directions=8, coverage=False)
        layers = grid.state_arrays()
        nbytes = sum(layers[name].nbytes for name in grid.rule.stored)
        nbytes += grid.occupancy().astype(np.float32).nbytes
        row = next(r for r in data["results"] if r["method"] == method and r["directions"] == 8)
        assert row["bytes_per_cell"]["mean"] == nbytes / spec.size


def test_demo_replaces_its_own_output(demo_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (demo_dir / "notes.txt").write_text("mine", encoding="utf-8")
    assert main(["demo", "--out", str(demo_dir), "--seeds", "1"]) == 0
    out = capsys.readouterr().out
    assert f"replacing the earlier demo output in {demo_dir}" in out
    assert (demo_dir / "notes.txt").read_text(encoding="utf-8") == "mine"
    assert (
        json.loads((demo_dir / "metrics.json").read_text(encoding="utf-8"))["config"]["seeds"] == 1
    )


def test_demo_config_errors(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(
        ConfigError, match="unknown world atlantis; valid worlds: .*paper-lab.*, or 'all'"
    ):
        DemoConfig(worlds=("atlantis",))
    with pytest.raises(ConfigError, match=r"seeds must be an integer >= 1 \(got 0\)"):
        DemoConfig(seeds=0)
    assert main(["demo", "--worlds", "atlantis"]) == 1
    assert "error: unknown world atlantis" in capsys.readouterr().err


def test_which_runs_get_the_forward_row() -> None:
    from respgrid.experiments.demo import QUICK_DEMO_FORWARD, _study_rows
    from respgrid.experiments.study import FORWARD, STUDY_ROWS

    assert _study_rows(DemoConfig(worlds=("all",))) == list(STUDY_ROWS)
    assert FORWARD not in _study_rows(DemoConfig(worlds=("all",), forward=False))
    assert (FORWARD in _study_rows(DemoConfig())) is QUICK_DEMO_FORWARD
    assert FORWARD in _study_rows(DemoConfig(forward=True))


def test_every_row_tables_follow_the_rows_order() -> None:
    # The report's per-world tables come in the order of the rows (drifting odometry first),
    # the same on every run: not in a set's order, which follows Python's hash seed.
    from respgrid.experiments.demo import _every_row_lines

    stat = {"mean": 0.5, "std": 0.0}
    rows = [
        {
            "world": world,
            "odometry": odometry,
            "alpha": "per-metre",
            "method": "bayes",
            "directions": 8,
            "critical_angle_deg": 40.5,
            "ceiling": stat,
            "f1": stat,
            "ceiling_share": stat,
        }
        for world, odometry in [
            ("office", "perfect"),
            ("paper-lab", "drift"),
            ("mirror-hallway", "drift"),
            ("office", "drift"),
            ("paper-lab", "drift"),
        ]
    ]
    lines = _every_row_lines(DemoConfig(worlds=("all",)), rows)
    headers = [line for line in lines if line.startswith("### ")]
    assert headers == [
        "### paper-lab",
        "### mirror-hallway",
        "### office",
        "### office, perfect odometry",
    ]
    assert "| bayes n=8 | 0.500 ± 0.000 (50 %) |" in lines
