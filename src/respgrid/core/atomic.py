"""Atomic, non-clobbering file output shared by every writer (state files, images, logs).

Inside an :class:`~respgrid.core.outputs.OutputSet` the files are staged and renamed
together when the set commits; outside one, each file is renamed as soon as it is complete.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from respgrid.core.outputs import (
    OutputSet,
    active_set,
    forget_partial,
    make_folder,
    replaceable_partial,
)
from respgrid.errors import ConfigError, OutputError, OutputExistsError

__all__ = [
    "atomic_folder",
    "atomic_output",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_with",
    "check_place",
    "check_writable",
]


def check_writable(path: str | Path, *, overwrite: bool, folder: bool = False) -> Path:
    """Refuse an existing ``path`` unless ``overwrite``; return it as a ``Path``.

    An existing ``path`` that an interrupted run left as part of an incomplete output set
    (:mod:`respgrid.core.outputs`) is not refused: it is named on stderr and replaced.
    ``folder``: the output is a folder (a ROS 2 bag), not a file.
    """
    target = Path(path)
    if not str(path) or target.name in ("", ".", ".."):
        raise ConfigError(f"output {str(path)!r} has no file name")
    if target.exists() and not overwrite and not replaceable_partial(target):
        raise OutputExistsError(f"{target} exists; pass overwrite (--overwrite) to replace it")
    if target.exists() and target.is_dir() != folder:
        kind = "a directory, not a file" if target.is_dir() else "a file, not a folder"
        raise OutputExistsError(f"{target} is {kind}")
    return target


def check_place(path: str | Path) -> Path:
    """Refuse, before any work, an output that cannot be created where it is asked.

    Walks up from ``path`` to the first folder that exists: a file on the way (``afile/map``)
    or a folder this process cannot create files in is an error.

    Raises
    ------
    OutputError
        A parent of ``path`` is a file, or the nearest existing folder is not writable.
    """
    target = Path(path)
    for parent in target.absolute().parents:
        if parent.is_dir():
            break
        if parent.exists() or parent.is_symlink():
            raise OutputError(f"cannot write {target}: {parent} is a file, not a folder")
    else:  # pragma: no cover - the root always exists
        parent = Path("/")
    try:
        fd, probe = tempfile.mkstemp(prefix=".respgrid-probe-", dir=parent)
    except OSError as exc:
        raise OutputError(
            f"cannot write {target}: cannot create files in {parent} ({exc.strerror})"
        ) from None
    os.close(fd)
    os.unlink(probe)
    return target


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_output(path: str | Path, *, overwrite: bool = False) -> Iterator[IO[bytes]]:
    """Open a temporary file beside ``path``; on success rename it over ``path``.

    On any exception the temporary file is removed and ``path`` is left as it was, so a
    reader never sees a half-written file.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> with atomic_output(d / "a.bin") as fh:
    ...     _ = fh.write(b"ok")
    >>> (d / "a.bin").read_bytes()
    b'ok'
    """
    target = check_writable(path, overwrite=overwrite)
    try:
        make_folder(target.parent)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:
        raise OutputError(f"cannot write {target}: {exc.strerror or exc}") from None
    try:
        # mkstemp creates the file 0600; give it the mode an ordinary open() would.
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        outputs = active_set()
        if outputs is not None:
            outputs.stage(Path(tmp_name), target, overwrite=overwrite)
            return
        if target.exists() and not overwrite and not replaceable_partial(target):
            raise OutputExistsError(f"{target} appeared while writing; not replaced")
        os.replace(tmp_name, target)
        forget_partial(target)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp_name)
        raise


def atomic_write_bytes(path: str | Path, data: bytes, *, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically; return the path."""
    with atomic_output(path, overwrite=overwrite) as handle:
        handle.write(data)
    return Path(path)


def atomic_write_text(path: str | Path, text: str, *, overwrite: bool = False) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically; return the path."""
    return atomic_write_bytes(path, text.encode("utf-8"), overwrite=overwrite)


def atomic_write_with(
    path: str | Path, write: Callable[[IO[bytes]], None], *, overwrite: bool = False
) -> Path:
    """Call ``write(handle)`` on a temporary file and rename it to ``path`` on success."""
    with atomic_output(path, overwrite=overwrite) as handle:
        write(handle)
    return Path(path)


@contextlib.contextmanager
def atomic_folder(path: str | Path, *, overwrite: bool = False) -> Iterator[Path]:
    """A path to build a folder output in (not yet created); renamed to ``path`` on success.

    The folder is built as ``<parent>/.<name>.<random>/<name>`` (so files inside that are
    named after the folder keep their names) and replaces ``path`` when the block ends, or
    when the output set commits. On any exception it is removed.
    """
    target = check_writable(path, overwrite=overwrite, folder=True)
    try:
        make_folder(target.parent)
        scratch = Path(tempfile.mkdtemp(prefix=f".{target.name}.", dir=target.parent))
    except OSError as exc:
        raise OutputError(f"cannot write {target}: {exc.strerror or exc}") from None
    built = scratch / target.name
    try:
        yield built
        outputs = active_set()
        if outputs is not None:
            outputs.stage(built, target, overwrite=overwrite, scratch=scratch)
            return
        with OutputSet() as alone:
            alone.stage(built, target, overwrite=overwrite, scratch=scratch)
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
