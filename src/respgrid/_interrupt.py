"""Ctrl-C while the ``respgrid`` command is still importing: ``interrupted``, status 130.

The command's own handler (:func:`respgrid.cli.main`) catches ``KeyboardInterrupt`` only
once its module has been imported, and importing it (numpy, numba, the kernels' modules)
takes about half a second, in which Ctrl-C would end the program with Python's traceback.
So, when the process is the ``respgrid`` command (its console script, or ``python -m
respgrid.cli``), the package holds SIGINT from its first line (:func:`hold`) with a handler
that says ``interrupted`` and exits with status 130, as the command does (importing this
module takes it: ``respgrid/__init__.py`` imports it first), and
:mod:`respgrid.cli` gives Python's own handler back once it is imported (:func:`release`).
Nothing is staged before then, so there is nothing to remove. A program that merely
imports respgrid, a thread other than the main one, a process the command started (a
fleet's local workers, which inherit its argv) and a process started with SIGINT ignored
keep their handler untouched.
"""

from __future__ import annotations

import contextlib
import itertools
import multiprocessing
import os
import signal
import sys
import threading
from types import FrameType

__all__ = ["hold", "is_command", "release"]

_COMMANDS = ("respgrid", "respgrid.exe")
_MODULE = "respgrid.cli"


class _Held:
    active = False


def is_command(argv: list[str], orig_argv: list[str]) -> bool:
    """Whether a process with these ``sys.argv`` and ``sys.orig_argv`` is the command.

    >>> is_command(["/venv/bin/respgrid", "demo"], ["python", "/venv/bin/respgrid", "demo"])
    True
    >>> is_command(["-m"], ["python", "-X", "importtime", "-m", "respgrid.cli", "demo"])
    True
    >>> is_command(["script.py"], ["python", "script.py"])
    False
    """
    if argv and os.path.basename(argv[0]) in _COMMANDS:
        return True
    return any(a == "-m" and b == _MODULE for a, b in itertools.pairwise(orig_argv))


def _interrupted(signum: int, frame: FrameType | None) -> None:
    try:
        sys.stderr.write("interrupted\n")
        sys.stderr.flush()
    finally:
        os._exit(130)


def hold() -> None:
    """Exit quietly on Ctrl-C until :func:`release`, if this process is the command."""
    if _Held.active or threading.current_thread() is not threading.main_thread():
        return
    if multiprocessing.parent_process() is not None:
        return  # a worker the command started (its argv is the command's): not the command
    if signal.getsignal(signal.SIGINT) is not signal.default_int_handler:
        return  # ignored, or a handler of the program's own
    if is_command(sys.argv, getattr(sys, "orig_argv", [])):
        signal.signal(signal.SIGINT, _interrupted)
        _Held.active = True


def release() -> None:
    """Give Ctrl-C back to Python's handler (``KeyboardInterrupt``) if :func:`hold` took it."""
    if _Held.active and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGINT, signal.default_int_handler)
        _Held.active = False


def handled() -> None:
    """Tell the interpreter that the ``KeyboardInterrupt`` just caught was handled.

    CPython 3.11 marks the interpreter when a ``KeyboardInterrupt`` leaves code run from a
    string (``exec("...")``; scipy's ``array_api_compat`` imports numpy's submodules that
    way) and, when the process ends, still kills itself with SIGINT if the mark is set, even
    though the exception was caught further up: the command exited -2 instead of 130 about
    one time in three when Ctrl-C came during such an import. The mark is the C global
    ``_Py_UnhandledKeyboardInterrupt``; it is cleared here where the symbol exists (the
    interpreter sets it again for an interrupt that really is unhandled).
    """
    import ctypes  # here: the package's first import stays light

    with contextlib.suppress(AttributeError, ValueError, OSError):
        ctypes.c_int.in_dll(ctypes.pythonapi, "_Py_UnhandledKeyboardInterrupt").value = 0


hold()
