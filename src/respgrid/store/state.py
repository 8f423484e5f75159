"""The state file: a response grid's full state and metadata in one ``.npz``.

Layout: an uncompressed NumPy ``.npz`` (a zip of ``.npy`` members) holding

- ``__meta__``: UTF-8 JSON as a uint8 array: ``{"format": "respgrid-state", "version": 1,
  "checksum": "sha256:...", ...}`` plus whatever the writer adds (method, directions,
  grid, sonar model, counts);
- one member per named array.

The checksum is SHA-256 over every array's name, dtype, shape and bytes, in name order.
Reading checks, before allocating anything, that each member's header agrees with the
member's size, so a hostile header cannot make the reader allocate gigabytes; a foreign,
truncated, corrupt or newer-version file is refused with :class:`StateFormatError`.
"""

from __future__ import annotations

import hashlib
import io
import json
import struct
import zipfile
import zlib
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.lib import format as npy_format
from numpy.typing import NDArray

from respgrid.core.atomic import atomic_write_with
from respgrid.errors import StateFormatError

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "FORWARD_KIND",
    "KIND_KEY",
    "array_checksum",
    "read_state",
    "write_state",
]

FORMAT_NAME = "respgrid-state"
FORMAT_VERSION = 1
# The metadata key naming what a state file holds: absent for a response grid's state (the
# files written before kinds existed), FORWARD_KIND for a forward map (respgrid.forward.store).
KIND_KEY = "kind"
FORWARD_KIND = "forward-map"
_META = "__meta__"
_ALLOWED_KINDS = "biuf"  # bool, signed, unsigned, float: never objects


def array_checksum(arrays: dict[str, NDArray[Any]]) -> str:
    """``sha256:<hex>`` over each array's name, dtype, shape and bytes, in name order."""
    digest = hashlib.sha256()
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        digest.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        digest.update(a.tobytes())
    return "sha256:" + digest.hexdigest()


def write_state(
    path: str | Path,
    meta: dict[str, Any],
    arrays: dict[str, NDArray[Any]],
    *,
    overwrite: bool = False,
) -> Path:
    """Write ``meta`` and ``arrays`` atomically as a state file; refuse to overwrite unless told."""
    if _META in arrays:
        raise StateFormatError(f"array name {_META!r} is reserved")
    full = {"format": FORMAT_NAME, "version": FORMAT_VERSION, **meta}
    full["checksum"] = array_checksum(arrays)
    meta_bytes = np.frombuffer(json.dumps(full, sort_keys=True).encode("utf-8"), dtype=np.uint8)

    def write(handle: IO[bytes]) -> None:
        np.savez(handle, **{_META: meta_bytes}, **arrays)  # type: ignore[arg-type]

    return atomic_write_with(path, write, overwrite=overwrite)


def _read_member(archive: zipfile.ZipFile, info: zipfile.ZipInfo, source: str) -> NDArray[Any]:
    name = info.filename
    with archive.open(info) as raw:
        try:
            version = npy_format.read_magic(raw)
            if version == (1, 0):
                shape, fortran, dtype = npy_format.read_array_header_1_0(raw)
            elif version == (2, 0):
                shape, fortran, dtype = npy_format.read_array_header_2_0(raw)
            else:
                raise ValueError(f"unsupported .npy version {version}")
        except Exception as exc:  # numpy parses the header with ast and tokenize:
            # a hostile header raises ValueError, SyntaxError, tokenize.TokenError, ...: all
            # of them mean the same thing here.
            raise StateFormatError(
                f"{source}: member {name!r} is not a valid array: {exc}"
            ) from None
        if dtype.kind not in _ALLOWED_KINDS or dtype.hasobject:
            raise StateFormatError(f"{source}: member {name!r} has unsupported dtype {dtype}")
        count = int(np.prod(shape, dtype=np.int64)) if shape else 1
        expected = count * dtype.itemsize
        header_size = raw.tell()
        if count < 0 or header_size + expected != info.file_size:
            raise StateFormatError(
                f"{source}: member {name!r} declares shape {shape} of {dtype} "
                f"({expected} bytes) but holds {info.file_size - header_size} bytes"
            )
        data = raw.read(expected)
    if len(data) != expected:
        raise StateFormatError(f"{source}: member {name!r} is truncated")
    array = np.frombuffer(data, dtype=dtype).reshape(shape, order="F" if fortran else "C")
    return array.copy()


def read_state(path: str | Path) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """Read a state file: ``(meta, arrays)``, checked for format, version and checksum."""
    source = str(path)
    try:
        blob = Path(path).read_bytes()
    except FileNotFoundError:
        raise StateFormatError(f"{source}: no such file") from None
    except OSError as exc:
        raise StateFormatError(f"{source}: cannot read: {exc}") from None
    try:
        archive = zipfile.ZipFile(io.BytesIO(blob))
        infos = archive.infolist()
    except (
        zipfile.BadZipFile,
        ValueError,
        OSError,
        EOFError,
        NotImplementedError,
        struct.error,
    ) as exc:  # NotImplementedError: a directory declaring a zip version from the future
        raise StateFormatError(
            f"{source}: not a respgrid state file (not an .npz archive: {exc})"
        ) from None
    arrays: dict[str, NDArray[Any]] = {}
    meta_array: NDArray[Any] | None = None
    try:
        for info in infos:
            if not info.filename.endswith(".npy"):
                raise StateFormatError(f"{source}: unexpected member {info.filename!r}")
            name = info.filename[: -len(".npy")]
            array = _read_member(archive, info, source)
            if name == _META:
                meta_array = array
            else:
                arrays[name] = array
    except (
        zipfile.BadZipFile,
        OSError,
        EOFError,
        NotImplementedError,
        RuntimeError,
        ValueError,
        zlib.error,
        struct.error,
    ) as exc:  # a corrupt directory seeks before the start (ValueError), bad deflate data
        raise StateFormatError(f"{source}: corrupt archive: {exc}") from None
    if meta_array is None:
        raise StateFormatError(f"{source}: not a respgrid state file (no {_META} member)")
    try:
        meta = json.loads(meta_array.astype(np.uint8).tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StateFormatError(f"{source}: unreadable metadata: {exc}") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT_NAME:
        found = meta.get("format") if isinstance(meta, dict) else None
        raise StateFormatError(f"{source}: not a respgrid state file (format {found!r})")
    version = meta.get("version")
    if version != FORMAT_VERSION:
        raise StateFormatError(
            f"{source}: state format version {version!r} is not supported "
            f"(this respgrid reads version {FORMAT_VERSION})"
        )
    if meta.get("checksum") != array_checksum(arrays):
        raise StateFormatError(f"{source}: checksum mismatch: the file is corrupt or was altered")
    return meta, arrays
