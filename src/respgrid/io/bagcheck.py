"""Check a bag's declared sizes against the file before ``rosbags`` trusts them.

MCAP (ROS 2) and ROS 1 bags. ``rosbags`` reads an MCAP record's 64-bit length (and a
chunk's compressed and uncompressed sizes), or a ROS 1 record's 32-bit lengths, and then
asks the file for that many bytes: a corrupt or hostile length makes it allocate gigabytes,
or raise :class:`MemoryError`, on a file of a few kilobytes. These walks read only the
record heads and the fixed fields of the records that hold sizes or positions, and refuse
any size that does not fit in the file (or an MCAP chunk that would expand beyond
:data:`MAX_CHUNK_BYTES`), so every later read is bounded by the file's own size.

Messages name the place in the file; :func:`respgrid.io.rosbag.open_bag` adds the bag's name.

Format: https://mcap.dev/spec (magic, then records ``opcode u8 | length u64 | content``).
"""

from __future__ import annotations

import struct
from pathlib import Path

from respgrid.errors import BagFormatError

__all__ = ["MAX_CHUNK_BYTES", "check_mcap_sizes", "check_ros1_sizes"]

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
        raise BagFormatError(f"cannot open: {exc}") from None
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
                raise BagFormatError(f"truncated record head at byte {pos}")
            opcode, (length,) = head[0], _U64.unpack_from(head, 1)
            if length > size - 8 - pos - 9:
                raise BagFormatError(
                    f"record at byte {pos} declares {length} bytes, only "
                    f"{max(size - 8 - pos - 9, 0)} remain before the end magic"
                )
            starts.add(pos)
            where = f"record at byte {pos}"
            if opcode == _CHUNK:  # only the fields before the data are read
                _chunk_sizes(handle.read(min(length, 4096)), length, where)
            elif opcode == _CHUNK_INDEX:
                indexes.append((handle.read(length), where))
            elif opcode == _FOOTER:
                footer = _fields(handle.read(length), "<QQ", where)
            pos += 9 + length
        if pos != size - 8:
            raise BagFormatError(f"records end at byte {pos}, not at the end magic")
    for content, where in indexes:
        _chunk_index(content, where, size, starts)
    if footer is not None and any(v and v not in starts for v in footer):
        raise BagFormatError(f"footer points at bytes {footer}, between records")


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


ROS1_MAGIC = b"#ROSBAG V2.0\n"
_OP_BAG_HEADER, _OP_CHUNK_INFO = 0x03, 0x06


def _ros1_header(raw: bytes, where: str) -> dict[bytes, bytes]:
    """The ``name=value`` fields of a ROS 1 record header (each prefixed by its u32 length)."""
    fields: dict[bytes, bytes] = {}
    pos = 0
    while pos < len(raw):
        if pos + 4 > len(raw):
            raise BagFormatError(f"{where}: truncated header field")
        (n,) = struct.unpack_from("<I", raw, pos)
        if n > len(raw) - pos - 4:
            raise BagFormatError(f"{where}: header field of {n} bytes overruns its header")
        name, _, value = raw[pos + 4 : pos + 4 + n].partition(b"=")
        fields[name] = value
        pos += 4 + n
    return fields


def check_ros1_sizes(path: str | Path) -> None:
    """Refuse a ROS 1 bag whose records declare sizes that do not fit in it.

    ``rosbags`` reads a record's 32-bit header and data lengths and asks the file for that
    many bytes (up to 4 GiB each); this walk reads only the record heads and headers, checks
    every length against the bytes left, and that the index position and chunk positions the
    bag declares are record starts. A file without the ROS 1 magic is left alone.

    Raises
    ------
    BagFormatError
        A length beyond the end of the file, or an index or chunk position between records.
    """
    source = Path(path)
    try:
        size = source.stat().st_size
        handle = source.open("rb")
    except OSError as exc:
        raise BagFormatError(f"cannot open: {exc}") from None
    with handle:
        if handle.read(len(ROS1_MAGIC)) != ROS1_MAGIC:
            return
        pos, starts = len(ROS1_MAGIC), set[int]()
        positions: list[tuple[str, int]] = []
        while pos < size:
            where = f"record at byte {pos}"
            handle.seek(pos)
            head = handle.read(4)
            (header_len,) = struct.unpack("<I", head) if len(head) == 4 else (size,)
            if header_len > size - pos - 8:
                raise BagFormatError(f"{where} declares a {header_len}-byte header, past the end")
            header = _ros1_header(handle.read(header_len), where)
            (data_len,) = struct.unpack("<I", handle.read(4))
            if data_len > size - pos - 8 - header_len:
                raise BagFormatError(f"{where} declares {data_len} bytes of data, past the end")
            op = header.get(b"op", b"")
            for key in (b"index_pos", b"chunk_pos"):
                value = header.get(key)
                if (
                    value is not None
                    and len(value) == 8
                    and op[:1]
                    in (
                        bytes([_OP_BAG_HEADER]),
                        bytes([_OP_CHUNK_INFO]),
                    )
                ):
                    positions.append((where, struct.unpack("<Q", value)[0]))
            starts.add(pos)
            pos += 8 + header_len + data_len
    for where, target in positions:
        if target not in starts and target not in (0, size):
            raise BagFormatError(f"{where} points at byte {target}, not a record of the bag")
