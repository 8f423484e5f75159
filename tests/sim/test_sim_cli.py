"""``respgrid simulate`` and ``respgrid world show``, and the issue's "done when" pipeline."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from respgrid.cli import main
from respgrid.errors import ConfigError
from respgrid.io.readings import read_readings_csv


def test_simulate_then_build_paper_lab(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    run = tmp_path / "run"
    assert main(["simulate", "paper-lab", "--seed", "0", "--out", str(run)]) == 0
    out = capsys.readouterr().out
    assert "1440 readings in paper-lab with rig rotating" in out
    for name in ("readings.csv", "truth.npz", "truth.png", "summary.json"):
        assert (run / name).is_file()
    readings = read_readings_csv(run / "readings.csv")
    assert len(readings) == 1440
    assert readings.cause is not None
    assert set(readings.cause) <= {
        "plane",
        "corner",
        "edge",
        "pole",
        "ghost",
        "spurious",
        "no-echo",
    }
    assert np.all(np.isinf(readings.r[readings.cause == "no-echo"]))
    summary = json.loads((run / "summary.json").read_text())
    assert summary["readings"] == 1440
    assert summary["causes"]["ghost"] > 0
    assert summary["causes"]["no-echo"] > 0
    assert main(["build", str(run / "readings.csv"), "--out", str(run / "map")]) == 0
    assert (run / "map.png").is_file()


def test_same_seed_same_bytes(tmp_path: Path) -> None:
    for name in ("a", "b"):
        assert main(["simulate", "mirror-hallway", "--out", str(tmp_path / name)]) == 0
    for name in ("readings.csv", "truth.npz", "truth.png", "summary.json"):
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes()


def test_simulate_refuses_to_overwrite(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    args = ["simulate", "paper-lab", "--sweeps", "2", "--no-picture", "--out", str(tmp_path)]
    assert main(args) == 0
    capsys.readouterr()
    assert main(args) == 1
    assert "error:" in capsys.readouterr().err
    assert main([*args, "--overwrite", "--no-multipath"]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["causes"]["ghost"] == 0
    assert summary["readings"] == 96


def test_simulate_in_a_map_with_a_path(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from respgrid.core.grid import GridSpec
    from respgrid.io.mapserver import MapServerMap, write_map_server

    spec = GridSpec(resolution=0.05, shape=(60, 80))
    occ = np.zeros(spec.shape, dtype=bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    yaml_path, _ = write_map_server(tmp_path / "m.yaml", MapServerMap.from_classes(spec, occ, ~occ))
    out = tmp_path / "run"
    args = ["simulate", str(yaml_path), "--rig", "p3dx", "--path", "1,1 3,2", "--sweeps", "3"]
    assert main([*args, "--no-picture", "--out", str(out)]) == 0
    assert len(read_readings_csv(out / "readings.csv")) == 48
    no_path = ["simulate", str(yaml_path), "--sweeps", "3", "--out", str(tmp_path / "z")]
    assert main(no_path) == 1
    assert "error: world 'm' has no [robot] path to sweep along" in capsys.readouterr().err


def test_simulate_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "atlantis", "--out", str(tmp_path / "x")]) == 1
    assert "error: no world 'atlantis'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["simulate", "paper-lab", "--path", "1,2,3", "--out", str(tmp_path / "y")])
    assert "expected waypoints 'X,Y X,Y ...'" in capsys.readouterr().err
    for seed in ("-1", "1.5"):
        with pytest.raises(SystemExit):
            main(["simulate", "paper-lab", "--seed", seed, "--out", str(tmp_path / "z")])
        assert "argument --seed: expected an integer >= 0" in capsys.readouterr().err
        with pytest.raises(SystemExit):
            main(["figures", "headline", "--seed", seed, "--out", str(tmp_path / "f")])
        assert "argument --seed: expected an integer >= 0" in capsys.readouterr().err
    assert not (tmp_path / "z").exists()


def test_simulate_refuses_a_negative_seed_by_name() -> None:
    from respgrid.sim import load_world, simulate

    with pytest.raises(ConfigError, match=r"the random seed must be an integer >= 0 \(got -3\)"):
        simulate(load_world("paper-lab"), "rotating", rng=-3)


def test_world_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    png = tmp_path / "world.png"
    assert main(["world", "show", "office", "--out", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "world office:" in capsys.readouterr().out
    assert main(["world", "show", "office", "--out", str(png)]) == 1
