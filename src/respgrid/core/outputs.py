"""Outputs as a set: a command's files appear together, or none of them does.

Inside ``with OutputSet():`` every atomic writer (:mod:`respgrid.core.atomic`) writes its
file to a temporary beside the target and *stages* it instead of renaming it. When the block
ends normally the set commits:

1. every target is checked once more (nothing appeared that may not be replaced);
2. a small manifest, ``.respgrid-outputs-<pid>-<random>.json`` in the folder that holds all
   targets, is written atomically, last of all the set's files: it lists the targets and
   their temporaries and names this process;
3. the temporaries are renamed over their targets, one by one;
4. the manifest is removed.

When the block ends with an exception (an error, Ctrl-C), the temporaries and the folders
the set created are removed: no output of the command is left. Ctrl-C during steps 2-4 is
held back until the renames are done, so it cannot split the set.

Several renames are not atomic together: a process killed (SIGKILL, power loss) between two
renames leaves part of the new set and the manifest. A later run that finds an existing
target listed in a manifest whose process is gone knows that target is part of an
incomplete set, not a finished output: it says so on stderr (``note: ...``), replaces it and
removes the manifest and the stale temporaries, instead of refusing with "exists". See
docs/reliability.md.

Examples
--------
>>> import tempfile, pathlib
>>> from respgrid.core.atomic import atomic_write_text
>>> d = pathlib.Path(tempfile.mkdtemp())
>>> with OutputSet():
...     _ = atomic_write_text(d / "a.txt", "a")
...     (d / "a.txt").exists()
False
>>> sorted(p.name for p in d.iterdir())
['a.txt']
"""

from __future__ import annotations

import contextlib
import json
import os
import secrets
import shutil
import signal
import socket
import sys
import threading
from collections.abc import Iterator
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any

from respgrid.errors import OutputError, OutputExistsError

__all__ = [
    "MANIFEST_PREFIX",
    "OutputSet",
    "active_set",
    "forget_partial",
    "make_folder",
    "outside_set",
    "partial_set_listing",
    "replaceable_partial",
]

MANIFEST_PREFIX = ".respgrid-outputs-"
_FORMAT = "respgrid-outputs"
_ACTIVE: ContextVar[OutputSet | None] = ContextVar("respgrid_output_set", default=None)
_ANNOUNCED: set[str] = set()  # notes about partial sets already printed by this process


@dataclass(frozen=True, slots=True)
class _Staged:
    temporary: Path
    target: Path
    scratch: Path | None  # a folder the temporary was built in, removed after the rename


def active_set() -> OutputSet | None:
    """The output set the current code writes into, or None (files are renamed at once)."""
    return _ACTIVE.get()


def _alive(pid: int, host: str) -> bool:
    if host != socket.gethostname():
        return False  # another machine's run cannot be asked; its manifest is taken as stale
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _read_manifest(path: Path) -> dict[str, Any] | None:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    if not isinstance(data, dict) or data.get("format") != _FORMAT:
        return None
    return data


def _stale_manifests(target: Path) -> Iterator[tuple[Path, dict[str, Any]]]:
    """Manifests of dead runs, in ``target``'s folder or above, that list ``target``."""
    resolved = target.absolute()
    for folder in resolved.parents:
        try:
            found = sorted(folder.glob(f"{MANIFEST_PREFIX}*.json"))
        except OSError:
            found = []
        for path in found:
            data = _read_manifest(path)
            if data is None or str(resolved) not in data.get("outputs", []):
                continue
            if not _alive(int(data.get("pid", -1)), str(data.get("host", ""))):
                yield path, data


def partial_set_listing(target: str | Path) -> str | None:
    """Why ``target`` may be replaced: the incomplete set an interrupted run left, or None."""
    for path, data in _stale_manifests(Path(target)):
        outputs = [Path(p) for p in data.get("outputs", [])]
        present = [p.name for p in outputs if p.exists()]
        missing = [p.name for p in outputs if not p.exists()]
        return (
            f"{', '.join(present)} {'is' if len(present) == 1 else 'are'} the incomplete output "
            f"set of an interrupted run (pid {data.get('pid')}; "
            f"{', '.join(missing) or 'nothing'} not written; manifest {path.name})"
        )
    return None


def replaceable_partial(target: Path) -> bool:
    """Whether ``target`` belongs to an interrupted run's incomplete set (said once, on stderr)."""
    listing = partial_set_listing(target)
    if listing is None:
        return False
    if listing not in _ANNOUNCED:
        _ANNOUNCED.add(listing)
        print(f"note: {listing}; replacing it", file=sys.stderr)
    return True


def forget_partial(target: Path) -> None:
    """Remove the stale manifests that list ``target`` and the temporaries they name."""
    for path, data in list(_stale_manifests(target)):
        for name in data.get("temporaries", []):
            with contextlib.suppress(OSError):
                _remove(Path(name))
        with contextlib.suppress(OSError):
            path.unlink()


@contextlib.contextmanager
def outside_set() -> Iterator[None]:
    """Write at once, even inside an output set (checkpoints are not outputs)."""
    token = _ACTIVE.set(None)
    try:
        yield
    finally:
        _ACTIVE.reset(token)


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def make_folder(folder: str | Path) -> Path:
    """``mkdir -p folder``; inside an output set, the folders made are removed on failure."""
    target = Path(folder)
    missing = [p for p in (target, *target.parents) if not p.exists()]
    target.mkdir(parents=True, exist_ok=True)
    active = _ACTIVE.get()
    if active is not None:
        active._made.extend(reversed(missing))
    return target


class OutputSet:
    """A command's outputs, staged as temporaries and renamed together at the end.

    Used as a context manager; a set opened inside another joins it (the outer one commits).
    """

    def __init__(self) -> None:
        self._staged: list[_Staged] = []
        self._made: list[Path] = []
        self._replace: set[Path] = set()
        self._outer: OutputSet | None = None
        self._token: Any = None

    def __enter__(self) -> OutputSet:
        self._outer = _ACTIVE.get()
        if self._outer is None:
            self._token = _ACTIVE.set(self)
        return self._outer or self

    def __exit__(
        self, kind: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        if self._outer is not None:
            return
        _ACTIVE.reset(self._token)
        if kind is None:
            self.commit()
        else:
            self.discard()

    @property
    def targets(self) -> list[Path]:
        """The files and folders staged so far, in order."""
        return [s.target for s in self._staged]

    def stage(
        self, temporary: Path, target: Path, *, overwrite: bool, scratch: Path | None = None
    ) -> None:
        """Rename ``temporary`` (a complete file or folder) to ``target`` when the set commits.

        ``scratch``: a folder that only held ``temporary``, removed once it is renamed.
        """
        if overwrite:
            self._replace.add(target.absolute())
        self._staged.append(_Staged(temporary, target, scratch))

    def discard(self) -> None:
        """Remove every temporary and every folder the set made (newest first)."""
        for staged in self._staged:
            with contextlib.suppress(OSError):
                _remove(staged.temporary if staged.scratch is None else staged.scratch)
        for folder in reversed(self._made):
            with contextlib.suppress(OSError):
                folder.rmdir()  # only if empty: a folder someone else filled stays
        self._staged.clear()
        self._made.clear()

    def commit(self) -> None:
        """Rename every staged temporary over its target (see the module for the steps)."""
        if not self._staged:
            return
        try:
            for staged in self._staged:
                target = staged.target
                if (
                    target.exists()
                    and target.absolute() not in self._replace
                    and not replaceable_partial(target)
                ):
                    raise OutputExistsError(f"{target} appeared while writing; not replaced")
            manifest = self._write_manifest()
        except BaseException:
            self.discard()
            raise
        with _deferred_interrupt():
            for staged in self._staged:
                try:
                    _rename(staged.temporary, staged.target)
                except OSError as exc:
                    raise OutputError(
                        f"cannot put {staged.target} in place ({exc.strerror or exc}); the "
                        f"outputs renamed so far are an incomplete set (manifest {manifest}), "
                        "which the next run replaces"
                    ) from None
            for staged in self._staged:
                forget_partial(staged.target)
                if staged.scratch is not None:
                    shutil.rmtree(staged.scratch, ignore_errors=True)
            manifest.unlink(missing_ok=True)
        self._staged.clear()
        self._made.clear()

    def _write_manifest(self) -> Path:
        targets = [str(s.target.absolute()) for s in self._staged]
        folder = Path(os.path.commonpath([str(Path(t).parent) for t in targets]))
        data = {
            "format": _FORMAT,
            "version": 1,
            "pid": os.getpid(),
            "host": socket.gethostname(),
            "outputs": targets,
            "temporaries": [str(s.temporary.absolute()) for s in self._staged],
        }
        path = folder / f"{MANIFEST_PREFIX}{os.getpid()}-{secrets.token_hex(4)}.json"
        partial = path.with_name(path.name + ".tmp")
        try:
            partial.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
            os.replace(partial, path)
        except OSError as exc:
            partial.unlink(missing_ok=True)
            raise OutputError(
                f"cannot write the outputs' manifest in {folder}: {exc.strerror or exc}"
            ) from None
        return path


def _rename(temporary: Path, target: Path) -> None:
    """``os.replace`` for a file; a folder replaces an existing one through a side name."""
    if temporary.is_dir() and target.is_dir():
        old = target.with_name(f".{target.name}.old-{secrets.token_hex(4)}")
        os.replace(target, old)
        os.replace(temporary, target)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(temporary, target)


@contextlib.contextmanager
def _deferred_interrupt() -> Iterator[None]:
    """Hold Ctrl-C back while the block runs (the renames of a set take milliseconds)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    caught: list[int] = []

    def hold(signum: int, frame: FrameType | None) -> None:
        caught.append(signum)

    previous = signal.signal(signal.SIGINT, hold)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)
    # A Ctrl-C held back here came when the set was being renamed: the outputs are complete
    # and the command only has its summary left to print, so it finishes.
