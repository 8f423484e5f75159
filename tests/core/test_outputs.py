"""Output sets: staged files renamed together, removed on failure, partial sets named."""

from __future__ import annotations

import doctest
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

import respgrid.core.outputs
from respgrid.core.atomic import (
    atomic_folder,
    atomic_output,
    atomic_write_text,
    check_place,
    check_writable,
)
from respgrid.core.outputs import (
    MANIFEST_PREFIX,
    OutputSet,
    active_set,
    make_folder,
    outside_set,
    partial_set_listing,
)
from respgrid.errors import OutputError, OutputExistsError


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


def test_module_examples_run() -> None:
    result = doctest.testmod(respgrid.core.outputs, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0


def test_files_appear_together_at_the_end(tmp_path: Path) -> None:
    with OutputSet() as outputs:
        atomic_write_text(tmp_path / "a.txt", "a")
        atomic_write_text(tmp_path / "sub" / "b.txt", "b")
        assert outputs.targets == [tmp_path / "a.txt", tmp_path / "sub" / "b.txt"]
        assert not (tmp_path / "a.txt").exists()
        assert active_set() is outputs
    assert active_set() is None
    assert _names(tmp_path) == ["a.txt", "sub"]  # no manifest, no temporaries
    assert (tmp_path / "sub" / "b.txt").read_text() == "b"


@pytest.mark.parametrize("fault", [KeyboardInterrupt, RuntimeError])
def test_a_failure_removes_every_staged_file_and_made_folder(
    tmp_path: Path, fault: type[BaseException]
) -> None:
    (tmp_path / "kept").mkdir()

    def command() -> None:
        with OutputSet():
            make_folder(tmp_path / "new" / "deeper")
            atomic_write_text(tmp_path / "new" / "deeper" / "a.txt", "a")
            atomic_write_text(tmp_path / "kept" / "b.txt", "b")
            raise fault

    with pytest.raises(fault):
        command()
    assert _names(tmp_path) == ["kept"]
    assert _names(tmp_path / "kept") == []


def test_a_nested_set_joins_the_outer_one(tmp_path: Path) -> None:
    with OutputSet() as outer:
        with OutputSet() as inner:
            atomic_write_text(tmp_path / "a.txt", "a")
        assert inner is outer
        assert not (tmp_path / "a.txt").exists()
    assert (tmp_path / "a.txt").exists()


def test_outside_set_writes_at_once(tmp_path: Path) -> None:
    def command() -> None:
        with OutputSet():
            with outside_set():
                atomic_write_text(tmp_path / "checkpoint", "c")
            assert (tmp_path / "checkpoint").exists()
            raise RuntimeError

    with pytest.raises(RuntimeError):
        command()
    assert _names(tmp_path) == ["checkpoint"]


def test_a_file_that_appears_meanwhile_is_not_replaced(tmp_path: Path) -> None:
    def command() -> None:
        with OutputSet():
            atomic_write_text(tmp_path / "a.txt", "mine")
            atomic_write_text(tmp_path / "b.txt", "mine")
            (tmp_path / "a.txt").write_text("theirs")

    with pytest.raises(OutputExistsError, match=r"a.txt appeared while writing; not replaced"):
        command()
    assert _names(tmp_path) == ["a.txt"]
    assert (tmp_path / "a.txt").read_text() == "theirs"


def test_overwrite_replaces_within_a_set(tmp_path: Path) -> None:
    (tmp_path / "a.txt").write_text("old")
    with OutputSet():
        atomic_write_text(tmp_path / "a.txt", "new", overwrite=True)
    assert (tmp_path / "a.txt").read_text() == "new"


def _manifest(tmp_path: Path, pid: int, outputs: list[Path], temporaries: list[Path]) -> Path:
    path = tmp_path / f"{MANIFEST_PREFIX}{pid}-0000.json"
    path.write_text(
        json.dumps(
            {
                "format": "respgrid-outputs",
                "version": 1,
                "pid": pid,
                "host": os.uname().nodename,
                "outputs": [str(p) for p in outputs],
                "temporaries": [str(p) for p in temporaries],
            }
        )
    )
    return path


def _dead_pid() -> int:
    """The pid of a process that has exited (and been reaped)."""
    code = "import os; print(os.getpid())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return int(out.stdout)


def test_a_dead_runs_partial_set_is_named_and_replaced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "m.npz").write_text("half of an old set")
    stale_tmp = tmp_path / ".m.png.x.tmp"
    stale_tmp.write_text("never renamed")
    pid = _dead_pid()
    manifest = _manifest(tmp_path, pid, [tmp_path / "m.npz", tmp_path / "m.png"], [stale_tmp])
    assert partial_set_listing(tmp_path / "m.npz") == (
        f"m.npz is the incomplete output set of an interrupted run (pid {pid}; m.png not "
        f"written; manifest {manifest.name})"
    )
    assert partial_set_listing(tmp_path / "other.npz") is None
    with OutputSet():
        atomic_write_text(tmp_path / "m.npz", "new")
        atomic_write_text(tmp_path / "m.png", "new")
    assert "note: m.npz is the incomplete output set" in capsys.readouterr().err
    assert _names(tmp_path) == ["m.npz", "m.png"]  # the manifest and its temporary are gone


def test_a_live_runs_manifest_and_foreign_files_protect_the_outputs(tmp_path: Path) -> None:
    (tmp_path / "m.npz").write_text("being written by a live run")
    _manifest(tmp_path, os.getpid(), [tmp_path / "m.npz"], [])
    (tmp_path / f"{MANIFEST_PREFIX}junk.json").write_text("not json")
    with pytest.raises(OutputExistsError, match=r"m.npz exists; pass overwrite"):
        check_writable(tmp_path / "m.npz", overwrite=False)


def test_check_writable_and_place(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")
    (tmp_path / "adir").mkdir()
    with pytest.raises(OutputExistsError, match=r"adir is a directory, not a file"):
        check_writable(tmp_path / "adir", overwrite=True)
    with pytest.raises(OutputExistsError, match=r"afile is a file, not a folder"):
        check_writable(tmp_path / "afile", overwrite=True, folder=True)
    with pytest.raises(OutputError, match=r"cannot write .*afile/x/m.npz: .*afile is a file"):
        check_place(tmp_path / "afile" / "x" / "m.npz")
    with pytest.raises(OutputError, match=r"cannot create files in /proc"):
        check_place("/proc/respgrid/m.npz")
    assert check_place(tmp_path / "new" / "m.npz") == tmp_path / "new" / "m.npz"
    assert _names(tmp_path) == ["adir", "afile"]  # the probe left nothing


def test_writers_turn_os_errors_into_output_errors(tmp_path: Path) -> None:
    (tmp_path / "afile").write_text("x")

    def write_file() -> None:
        with atomic_output(tmp_path / "afile" / "m.bin") as handle:
            handle.write(b"never")

    def write_folder() -> None:
        with atomic_folder(tmp_path / "afile" / "bag"):
            pass

    with pytest.raises(OutputError, match=r"cannot write .*afile/m.bin: "):
        write_file()
    with pytest.raises(OutputError, match=r"cannot write .*afile/bag: "):
        write_folder()


def test_folders_are_staged_and_replace_old_ones(tmp_path: Path) -> None:
    (tmp_path / "bag").mkdir()
    (tmp_path / "bag" / "old").write_text("old")
    with OutputSet():
        with atomic_folder(tmp_path / "bag", overwrite=True) as built:
            built.mkdir()
            (built / "new").write_text("new")
        assert (tmp_path / "bag" / "old").exists()
    assert _names(tmp_path) == ["bag"]
    assert _names(tmp_path / "bag") == ["new"]

    def failing() -> None:
        with atomic_folder(tmp_path / "other") as built:
            built.mkdir()
            raise RuntimeError

    with pytest.raises(RuntimeError):
        failing()
    assert _names(tmp_path) == ["bag"]


def test_a_manifest_that_cannot_be_written_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    def refuse(src: object, dst: object) -> None:
        raise OSError(28, "No space left on device")

    def command() -> None:
        with OutputSet():
            atomic_write_text(tmp_path / "a.txt", "a")
            monkeypatch.setattr(respgrid.core.outputs.os, "replace", refuse)

    with pytest.raises(OutputError, match=r"cannot write the outputs' manifest in .*: No space"):
        command()
    monkeypatch.undo()
    assert _names(tmp_path) == []


def test_a_failed_rename_leaves_a_set_the_next_run_replaces(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    real, calls = respgrid.core.outputs._rename, []

    def second_fails(temporary: Path, target: Path) -> None:
        calls.append(target)
        if len(calls) == 2:
            raise OSError(5, "Input/output error")
        real(temporary, target)

    def command() -> None:
        with OutputSet():
            atomic_write_text(tmp_path / "a.txt", "a")
            atomic_write_text(tmp_path / "b.txt", "b")

    monkeypatch.setattr(respgrid.core.outputs, "_rename", second_fails)
    with pytest.raises(OutputError, match=r"cannot put .*b.txt in place \(Input/output error\)"):
        command()
    monkeypatch.undo()
    assert "a.txt" in _names(tmp_path)
    # This process is alive, so its own manifest still protects a.txt; a new process would
    # find it stale. Pretend to be that process: the manifest names another, dead pid.
    manifest = next(p for p in tmp_path.iterdir() if p.name.startswith(MANIFEST_PREFIX))
    data = json.loads(manifest.read_text())
    manifest.write_text(json.dumps({**data, "pid": _dead_pid()}))
    command()
    assert _names(tmp_path) == ["a.txt", "b.txt"]
    assert "note: a.txt is the incomplete output set" in capsys.readouterr().err
