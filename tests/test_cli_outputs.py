"""Outputs as a set and what ``--out`` means, through the command line (issue 15, items 2, 5).

Every command that writes leaves all of its outputs or none: after an error or Ctrl-C
nothing (exit 130, ``interrupted``); after a SIGKILL between two renames the next run names
the partial set and replaces it. ``--out`` keeps each command's meaning and refuses, before
any work, what names no output.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from respgrid.cli import OUT_TABLE, main
from respgrid.core.outputs import MANIFEST_PREFIX
from respgrid.errors import ConfigError
from respgrid.mapping.mapper import ResponseGrid

SRC = Path(__file__).resolve().parents[1] / "src"


def _csv(path: Path, count: int = 400, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, 0.02, (count, 2)), axis=0) + 2.0
    rows = np.column_stack(
        [
            np.arange(count) * 0.01,
            walk[:, 0],
            walk[:, 1],
            rng.uniform(0, 2 * np.pi, count),
            rng.uniform(0.3, 4.0, count),
        ]
    )
    np.savetxt(path, rows, delimiter=",", header="t,x,y,theta,range", comments="", fmt="%.9g")
    return path


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(SRC), "NUMBA_NUM_THREADS": "1"}


# -- errors and Ctrl-C while writing leave nothing -----------------------------------------


@pytest.mark.parametrize("fault", [KeyboardInterrupt, ConfigError])
def test_build_interrupted_while_writing_leaves_no_output(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    fault: type[BaseException],
) -> None:
    csv = _csv(tmp_path / "run.csv")
    import respgrid.viz.maps

    def broken(*args: object, **kwargs: object) -> None:
        raise fault("picture failed")

    # The state is staged first; the picture fails after it, as the Ctrl-C did.
    monkeypatch.setattr(respgrid.viz.maps, "write_map_png", broken)
    status = main(["build", str(csv), "--out", str(tmp_path / "m"), "--resolution", "0.1"])
    err = capsys.readouterr().err
    if fault is KeyboardInterrupt:
        assert (status, err.strip().splitlines()[-1]) == (130, "interrupted")
    else:
        assert (status, err.strip()) == (1, "error: picture failed")
    assert _names(tmp_path) == ["run.csv"]  # no m.npz, no temporaries, no manifest
    monkeypatch.undo()
    assert main(["build", str(csv), "--out", str(tmp_path / "m"), "--resolution", "0.1"]) == 0
    assert _names(tmp_path) == ["m.npz", "m.png", "run.csv"]


def test_ctrl_c_during_a_build_exits_130_with_no_outputs(tmp_path: Path) -> None:
    csv = _csv(tmp_path / "run.csv", count=400_000)
    # --resume without a checkpoint says "resuming ..." on stderr just before the readings
    # are applied: the moment to press Ctrl-C (no checkpoint is written without a policy).
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "respgrid.cli",
            "build",
            str(csv),
            "--out",
            str(tmp_path / "m"),
            "--resolution",
            "0.02",
            "--resume",
        ],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    first = proc.stderr.readline()
    assert first.startswith("resuming   no checkpoint at"), first
    time.sleep(0.5)
    assert proc.poll() is None, "the build finished before Ctrl-C"
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "interrupted"
    assert "Traceback" not in err
    assert out == ""
    assert _names(tmp_path) == ["run.csv"]


def test_ctrl_c_keeps_the_checkpoint_and_says_resume(tmp_path: Path) -> None:
    csv = _csv(tmp_path / "run.csv", count=40_000)
    args = [
        "build",
        str(csv),
        "--out",
        str(tmp_path / "m"),
        "--resolution",
        "0.05",
        "--checkpoint-every",
        "100",
    ]
    proc = subprocess.Popen(
        [sys.executable, "-m", "respgrid.cli", *args],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    checkpoint = tmp_path / "m.checkpoint.npz"
    deadline = time.monotonic() + 120
    while not checkpoint.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    assert proc.poll() is None, "the build finished before Ctrl-C"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert err.strip().splitlines()[-1] == "interrupted; rerun with --resume"
    assert _names(tmp_path) == ["m.checkpoint.npz", "run.csv"]
    assert main([*args, "--resume"]) == 0
    assert _names(tmp_path) == ["m.npz", "m.png", "run.csv"]


_KILL_AT_SECOND_RENAME = """
import os, signal, sys
import respgrid.core.outputs as outputs
real, calls = outputs._rename, []
def rename(temporary, target):
    calls.append(target)
    if len(calls) == 2:
        os.kill(os.getpid(), signal.SIGKILL)
    real(temporary, target)
outputs._rename = rename
from respgrid.cli import main
sys.exit(main(sys.argv[1:]))
"""


def test_sigkill_between_two_renames_then_the_next_run_replaces_the_partial_set(
    tmp_path: Path,
) -> None:
    csv = _csv(tmp_path / "run.csv")
    args = ["build", str(csv), "--out", str(tmp_path / "m"), "--resolution", "0.1"]
    proc = subprocess.run(
        [sys.executable, "-c", _KILL_AT_SECOND_RENAME, *args],
        env=_env(),
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == -signal.SIGKILL
    left = _names(tmp_path)
    assert "m.npz" in left
    assert "m.png" not in left
    assert any(name.startswith(MANIFEST_PREFIX) for name in left)
    # No --overwrite: the partial set is named and replaced, not refused as "exists".
    proc = subprocess.run(
        [sys.executable, "-m", "respgrid.cli", *args],
        env=_env(),
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "note: m.npz is the incomplete output set of an interrupted run" in proc.stderr
    assert "m.png not written" in proc.stderr
    assert _names(tmp_path) == ["m.npz", "m.png", "run.csv"]
    ResponseGrid.load(tmp_path / "m.npz")


def test_a_manifest_of_a_running_process_still_protects_the_outputs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _csv(tmp_path / "run.csv")
    (tmp_path / "m.npz").write_bytes(b"someone else's")
    manifest = {
        "format": "respgrid-outputs",
        "version": 1,
        "pid": os.getpid(),
        "host": os.uname().nodename,
        "outputs": [str(tmp_path / "m.npz")],
        "temporaries": [],
    }
    (tmp_path / f"{MANIFEST_PREFIX}1-ab.json").write_text(json.dumps(manifest))
    assert main(["build", str(csv), "--out", str(tmp_path / "m")]) == 1
    assert "m.npz exists; pass overwrite (--overwrite)" in capsys.readouterr().err


def test_simulate_interrupted_leaves_no_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import respgrid.viz.worlds

    def broken(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(respgrid.viz.worlds, "save_truth_png", broken)
    out = tmp_path / "new" / "run"
    assert main(["simulate", "paper-lab", "--out", str(out), "--sweeps", "2"]) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "interrupted"
    assert _names(tmp_path) == []  # readings.csv, truth.npz staged and removed; folders too


def test_demo_interrupted_leaves_no_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import respgrid.experiments.demo
    from respgrid.core.atomic import atomic_write_text
    from respgrid.core.outputs import make_folder

    def interrupted(config: respgrid.experiments.demo.DemoConfig) -> None:
        make_folder(config.out_dir)
        atomic_write_text(config.out_dir / "metrics.json", "{}")
        raise KeyboardInterrupt

    monkeypatch.setattr(respgrid.experiments.demo, "run_demo", interrupted)
    assert main(["demo", "--out", str(tmp_path / "demo")]) == 130
    assert capsys.readouterr().err.strip() == "interrupted"
    assert _names(tmp_path) == []


def test_export_and_merge_write_all_or_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    csv = _csv(tmp_path / "run.csv")
    assert main(["build", str(csv), "--out", str(tmp_path / "m"), "--resolution", "0.1"]) == 0
    import respgrid.io.mapserver

    real = respgrid.io.mapserver.atomic_write_text

    def broken(path: object, *args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(respgrid.io.mapserver, "atomic_write_text", broken)  # the YAML, 2nd
    state = str(tmp_path / "m.npz")
    assert main(["export", state, "--format", "map-server", "--out", str(tmp_path / "e")]) == 130
    assert not (tmp_path / "e.pgm").exists()
    monkeypatch.setattr(respgrid.io.mapserver, "atomic_write_text", real)
    assert main(["export", state, "--format", "map-server", "--out", str(tmp_path / "e")]) == 0
    assert {"e.pgm", "e.yaml"} <= set(_names(tmp_path))
    capsys.readouterr()


# -- what --out means -----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("out", "message"),
    [
        (
            "",
            r"--out '' is empty, not a prefix: give a prefix such as 'map' "
            r"\(writes map.npz and map.png\)",
        ),
        (".", r"--out '.' names a folder, not a prefix: give a prefix such as './map'"),
        ("..", r"--out '..' names a folder, not a prefix: give a prefix such as '../map'"),
        (
            "newdir/",
            r"--out 'newdir/' names a folder, not a prefix: give a prefix such as "
            r"'newdir/map'",
        ),
    ],
)
def test_build_refuses_prefixes_that_name_no_file(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    out: str,
    message: str,
) -> None:
    csv = _csv(tmp_path / "run.csv")
    monkeypatch.chdir(tmp_path)
    assert main(["build", str(csv), "--out", out]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""  # before any work: no summary
    assert re.fullmatch(f"error: {message}.*\n", captured.err), captured.err
    assert _names(tmp_path) == ["run.csv"]


def test_out_whose_parent_is_a_file_or_unwritable_fails_before_the_map(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _csv(tmp_path / "run.csv")
    (tmp_path / "afile").write_text("x")
    assert main(["build", str(csv), "--out", str(tmp_path / "afile" / "map")]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err == (
        f"error: cannot write {tmp_path}/afile/map.npz: {tmp_path}/afile is a file, not a folder\n"
    )
    assert main(["build", str(csv), "--out", "/proc/respgrid/map"]) == 1
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith(
        "error: cannot write /proc/respgrid/map.npz: cannot create files in /proc ("
    )
    assert main(["simulate", "paper-lab", "--out", str(tmp_path / "afile")]) == 1
    assert "afile is a file, not a folder" in capsys.readouterr().err


def test_folder_commands_refuse_an_empty_out_and_take_dot(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    for command in (["simulate", "paper-lab"], ["demo"], ["figures", "headline"]):
        assert main([*command, "--out", ""]) == 1
        assert capsys.readouterr().err == (
            "error: --out '' is empty: give a folder such as 'out' ('.' for here)\n"
        )
    monkeypatch.chdir(tmp_path)
    assert main(["simulate", "paper-lab", "--out", ".", "--sweeps", "2", "--no-picture"]) == 0
    assert _names(tmp_path) == ["readings.csv", "summary.json", "truth.npz"]
    assert "wrote      ./ (readings.csv" in capsys.readouterr().out


def test_export_prefixes_and_bag_folders(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    csv = _csv(tmp_path / "run.csv")
    assert main(["build", str(csv), "--out", str(tmp_path / "m"), "--resolution", "0.1"]) == 0
    capsys.readouterr()
    monkeypatch.chdir(tmp_path)
    assert main(["export", "m.npz", "--format", "png", "--out", "."]) == 1
    assert "error: --out '.' names a folder, not a prefix" in capsys.readouterr().err
    assert main(["export", "m.npz", "--format", "rosbag", "--out", ".."]) == 1
    assert capsys.readouterr().err == (
        "error: --out '..' names no new folder: a ROS 2 bag is a folder of its own; "
        "give one such as '../map_bag'\n"
    )
    pytest.importorskip("rosbags")
    assert main(["export", "m.npz", "--format", "rosbag", "--out", "bag/"]) == 0
    assert _names(tmp_path / "bag") == ["bag.db3", "metadata.yaml"]


def test_merge_appends_npz_and_says_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    csv = _csv(tmp_path / "run.csv")
    assert main(["build", str(csv), "--out", str(tmp_path / "m"), "--resolution", "0.1"]) == 0
    capsys.readouterr()
    monkeypatch.chdir(tmp_path)
    assert main(["merge", "m.npz", "--out", "merged"]) == 0
    captured = capsys.readouterr()
    assert "note: --out merged: writing merged.npz (.npz appended, as build does)" in captured.err
    assert "wrote      merged.npz" in captured.out
    assert main(["export", "merged.npz", "--format", "map-server", "--out", "merged"]) == 0
    assert main(["merge", "m.npz", "--out", "again.npz"]) == 0
    assert "note" not in capsys.readouterr().err
    assert main(["merge", "m.npz", "--out", "maps/"]) == 1
    assert "error: --out 'maps/' names a folder, not a prefix" in capsys.readouterr().err


def test_negative_bounds_as_written(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _csv(tmp_path / "run.csv")
    args = ["build", str(csv), "--out", str(tmp_path / "m"), "--resolution", "0.1"]
    assert main([*args, "--bounds", "-1,-1.5,7,5"]) == 0
    assert "x -1.00..7.00 m, y -1.50..5.00 m" in capsys.readouterr().out
    assert ResponseGrid.load(tmp_path / "m.npz").spec.origin == (-1.0, -1.5)
    assert (
        main(
            [
                "merge",
                str(tmp_path / "m.npz"),
                "--out",
                str(tmp_path / "t"),
                "--transform",
                "-0.5,-1,90",
            ]
        )
        == 0
    )


def test_help_shows_the_out_table_and_the_bounds_form(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--help"])
    text = capsys.readouterr().out
    assert OUT_TABLE.splitlines()[1] in text
    assert "merge         FILE    the merged state; .npz is appended when missing" in text
    with pytest.raises(SystemExit):
        main(["build", "--help"])
    assert "(--bounds -1,-1,7,5)" in " ".join(capsys.readouterr().out.split())


def test_readme_shows_the_out_table() -> None:
    readme = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    assert OUT_TABLE.split("\nA PREFIX")[0] in readme


def test_picture_commands_refuse_an_out_that_names_no_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["rig", "show", "p3dx", "--out", ""]) == 1
    assert capsys.readouterr().err == "error: --out '' names no file: give one such as 'rig.png'\n"
    assert main(["world", "show", "paper-lab", "--out", f"{tmp_path}/"]) == 1
    assert capsys.readouterr().err == (
        f"error: --out '{tmp_path}/' names no file: give one such as '{tmp_path}/world.png'\n"
    )
