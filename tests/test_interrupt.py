"""Ctrl-C while the ``respgrid`` command is still importing (respgrid._interrupt)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

from respgrid._interrupt import is_command

SRC = Path(__file__).resolve().parents[1] / "src"


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONPATH": str(SRC), "NUMBA_NUM_THREADS": "1"}


def test_the_command_is_told_from_a_program_that_imports_respgrid() -> None:
    assert is_command(["/venv/bin/respgrid", "build"], ["python3", "/venv/bin/respgrid"])
    assert is_command(["respgrid.exe"], [])
    assert is_command(["-m"], ["python", "-X", "importtime", "-m", "respgrid.cli", "demo"])
    assert not is_command(["-m"], ["python", "-m", "respgrid_tools"])
    assert not is_command(["train.py"], ["python", "train.py", "-m", "respgrid"])
    assert not is_command([], [])


def test_ctrl_c_while_the_command_imports_says_interrupted_without_a_traceback(
    tmp_path: Path,
) -> None:
    out = tmp_path / "demo"
    proc = subprocess.Popen(
        [sys.executable, "-X", "importtime", "-m", "respgrid.cli", "demo", "--out", str(out)],
        env=_env(),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    assert proc.stderr is not None
    seen = []
    for line in proc.stderr:  # -X importtime: one line per finished import
        seen.append(line)
        if line.rstrip().endswith("respgrid._interrupt"):
            break  # SIGINT is held from here: the package's heavy imports follow
    assert seen, "no import reported"
    assert seen[-1].rstrip().endswith("respgrid._interrupt"), seen[-3:]
    proc.send_signal(signal.SIGINT)
    _, rest = proc.communicate(timeout=120)
    err = "".join(seen) + rest
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted" in err.splitlines()
    assert "Traceback" not in err
    assert not out.exists()


def test_a_program_that_imports_respgrid_keeps_its_sigint_handler() -> None:
    code = (
        "import signal, respgrid, respgrid.cli; "
        "print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=_env(), capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == "True"


def test_the_command_gives_ctrl_c_back_once_imported() -> None:
    code = (
        "import sys, signal; sys.argv[0] = 'respgrid'; import respgrid; "
        "held = signal.getsignal(signal.SIGINT) is not signal.default_int_handler; "
        "import respgrid.cli; "
        "print(held, signal.getsignal(signal.SIGINT) is signal.default_int_handler)"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], env=_env(), capture_output=True, text=True, check=True
    )
    assert done.stdout.strip() == "True True"


def test_a_caught_interrupt_from_code_run_as_a_string_is_marked_handled(tmp_path: Path) -> None:
    # CPython 3.11 marks the interpreter when a KeyboardInterrupt leaves exec("...") (scipy
    # imports numpy's submodules that way) and kills the process with SIGINT at exit if the
    # mark is still set; the command's handler clears it (the build's Ctrl-C test exited -2).
    (tmp_path / "stops.py").write_text("raise KeyboardInterrupt\n")
    code = (
        "import ctypes\n"
        "from respgrid import _interrupt\n"
        "flag = ctypes.c_int.in_dll(ctypes.pythonapi, '_Py_UnhandledKeyboardInterrupt')\n"
        "try:\n"
        "    exec('from stops import *', {})\n"
        "except KeyboardInterrupt:\n"
        "    before = flag.value\n"
        "    _interrupt.handled()\n"
        "print(before, flag.value)\n"
    )
    env = {**_env(), "PYTHONPATH": os.pathsep.join([str(tmp_path), _env()["PYTHONPATH"]])}
    done = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    )
    before, after = done.stdout.split()
    assert after == "0"
    assert before in {"0", "1"}  # 1 on CPython 3.11: what the handler clears
