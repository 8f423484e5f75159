"""Atomic, non-clobbering file output shared by every writer (state files, images, logs)."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import IO

from respgrid.errors import ConfigError, OutputExistsError

__all__ = [
    "atomic_output",
    "atomic_write_bytes",
    "atomic_write_text",
    "atomic_write_with",
    "check_writable",
]


def check_writable(path: str | Path, *, overwrite: bool) -> Path:
    """Refuse an existing ``path`` unless ``overwrite``; return it as a ``Path``.

    Also refused before any work: a path with no file name, and a path under a file (its
    nearest existing ancestor must be a folder this process can write into).

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``overwrite`` is false, or it is a directory.
    ConfigError
        No file name, or no folder to create it in.
    """
    target = Path(path)
    if not str(path) or target.name in ("", ".", ".."):
        raise ConfigError(f"output {str(path)!r} has no file name")
    ancestor = target.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if ancestor.exists() and not ancestor.is_dir():
        raise ConfigError(f"cannot write {target}: {ancestor} is a file, not a folder")
    if ancestor.is_dir() and not os.access(ancestor, os.W_OK | os.X_OK):
        raise ConfigError(f"cannot write {target}: no permission to write into {ancestor}")
    if target.exists() and not overwrite:
        raise OutputExistsError(f"{target} exists; pass overwrite (--overwrite) to replace it")
    if target.exists() and target.is_dir():
        raise OutputExistsError(f"{target} is a directory, not a file")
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
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    except OSError as exc:  # a read-only or special file system (/proc), a full disk
        raise ConfigError(f"cannot write {target}: {exc.strerror or exc}") from None
    try:
        # mkstemp creates the file 0600; give it the mode an ordinary open() would.
        os.fchmod(fd, 0o666 & ~_umask())
        with os.fdopen(fd, "wb") as handle:
            yield handle
            handle.flush()
            os.fsync(handle.fileno())
        if target.exists() and not overwrite:
            raise OutputExistsError(f"{target} appeared while writing; not replaced")
        os.replace(tmp_name, target)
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
