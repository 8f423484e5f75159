"""Check an MCAP file's declared sizes against the file before ``rosbags`` trusts them.

``rosbags`` reads an MCAP record's 64-bit length (and a chunk's compressed and uncompressed
sizes) and then asks the file for that many bytes: a corrupt or hostile length makes it
allocate gigabytes, or raise :class:`MemoryError`, on a file of a few kilobytes. This walk
reads only the 9-byte record heads and the fixed fields of chunk, chunk index and footer
records, and refuses any size that does not fit in the file (or a chunk that would expand
beyond :data:`MAX_CHUNK_BYTES`), so every later read is bounded by the file's own size.

Format: https://mcap.dev/spec (magic, then records ``opcode u8 | length u64 | content``).
"""

from __future__ import annotations

import struct
from pathlib import Path

from respgrid.errors import BagFormatError

__all__ = ["MAX_CHUNK_BYTES", "check_mcap_sizes"]

MAGIC = b"\x89MCAP0\r\n"
MAX_CHUNK_BYTES = 1 << 30  # a chunk that decompresses beyond 1 GiB is refused
_FOOTER, _CHUNK, _CHUNK_INDEX = 0x02, 0x06, 0x08
_U64 = struct.Struct("<Q")


def _fields(content: bytes, layout: str, where: str) -> tuple[int, ...]:
    need = struct.calcsize(layout)
    if len(content) < need:
        raise BagFormatError(f"{where}: record holds {len(content)} bytes, needs {need}")
    return struct.unpack_from(layout, content)


def _chunk_index(content: bytes, where: str, size: int, starts: set[int]) -> None:
    _s, _e, offset, length, map_len = _fields(content, "<QQQQI", where)
    pos = 36 + map_len
    if pos + 12 > len(content):
        raise BagFormatError(f"{where}: chunk index map of {map_len} bytes overruns it")
    (name_len,) = struct.unpack_from("<I", content, pos + 8)
    pos += 12 + name_len
    if pos + 16 > len(content):
        raise BagFormatError(f"{where}: chunk index compression name overruns it")
    compressed, uncompressed = struct.unpack_from("<QQ", content, pos)
    if offset not in starts or offset + length > size or compressed > length:
        raise BagFormatError(
            f"{where}: chunk index points at bytes {offset}..{offset + length} "
            f"({compressed} compressed), not a chunk of this {size}-byte file"
        )
    if uncompressed > MAX_CHUNK_BYTES:
        raise BagFormatError(f"{where}: chunk index declares {uncompressed} uncompressed bytes")


def check_mcap_sizes(path: str | Path) -> None:
    """Refuse an MCAP file whose records declare sizes that do not fit in it.

    A file without the MCAP magic is left alone (``rosbags`` reports it).

    Raises
    ------
    BagFormatError
        A record, chunk or index declares more bytes than the file holds, records do not
        end at the closing magic, or the footer points between records.
    """
    source = Path(path)
    try:
        size = source.stat().st_size
        handle = source.open("rb")
    except OSError as exc:
        raise BagFormatError(f"{source}: cannot read bag: {exc}") from None
    with handle:
        if handle.read(8) != MAGIC:
            return
        pos, starts = 8, set[int]()
        indexes: list[tuple[bytes, str]] = []
        footer: tuple[int, ...] | None = None
        while pos < size - 8:
            handle.seek(pos)
            head = handle.read(9)
            if len(head) < 9:
                raise BagFormatError(f"{source}: truncated record head at byte {pos}")
            opcode, (length,) = head[0], _U64.unpack_from(head, 1)
            if length > size - 8 - pos - 9:
                raise BagFormatError(
                    f"{source}: record at byte {pos} declares {length} bytes, only "
                    f"{max(size - 8 - pos - 9, 0)} remain before the end magic"
                )
            starts.add(pos)
            where = f"{source}: record at byte {pos}"
            if opcode == _CHUNK:  # only the fields before the data are read
                _chunk_sizes(handle.read(min(length, 4096)), length, where)
            elif opcode == _CHUNK_INDEX:
                indexes.append((handle.read(length), where))
            elif opcode == _FOOTER:
                footer = _fields(handle.read(length), "<QQ", where)
            pos += 9 + length
        if pos != size - 8:
            raise BagFormatError(f"{source}: records end at byte {pos}, not at the end magic")
    for content, where in indexes:
        _chunk_index(content, where, size, starts)
    if footer is not None and any(v and v not in starts for v in footer):
        raise BagFormatError(f"{source}: footer points at bytes {footer}, between records")


def _chunk_sizes(head: bytes, length: int, where: str) -> None:
    """A chunk record of ``length`` bytes from its first bytes: the sizes it declares."""
    _start, _end, uncompressed, _crc, name_len = _fields(head, "<QQQII", where)
    if 32 + name_len + 8 > len(head):
        raise BagFormatError(f"{where}: chunk compression name of {name_len} bytes overruns it")
    (compressed,) = _U64.unpack_from(head, 32 + name_len)
    if compressed != length - 40 - name_len:
        raise BagFormatError(
            f"{where}: chunk declares {compressed} bytes of data, holds {length - 40 - name_len}"
        )
    if uncompressed > MAX_CHUNK_BYTES or (name_len == 0 and uncompressed != compressed):
        raise BagFormatError(
            f"{where}: chunk declares {uncompressed} uncompressed bytes (at most "
            f"{MAX_CHUNK_BYTES}, and its stored size when not compressed)"
        )
