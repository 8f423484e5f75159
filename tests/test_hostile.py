"""Hostile input: every reader parses or raises our documented error, and nothing else.

Property-based (hypothesis) over every reader of ``fuzz/targets.py``: valid inputs mutated
(bytes flipped, cut, spliced, duplicated) and raw bytes. Each input must parse or raise a
:class:`respgrid.errors.RespgridError`; no other exception, no file written, and (checked
with tracemalloc) no allocation beyond 64 MB for inputs of a few kilobytes. Then one test
per finding of the fuzzer (regressions), the "10 GB header field" cases, map_server image
paths, and a bounded run of the atheris harness itself.
"""

from __future__ import annotations

import importlib.util
import io
import struct
import subprocess
import sys
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from respgrid.errors import BagFormatError, LogFormatError, MapFormatError, StateFormatError

FUZZ = Path(__file__).resolve().parents[1] / "fuzz"
sys.path.insert(0, str(FUZZ))

from seeds import seeds  # noqa: E402 - fuzz/ is not a package; its modules import each other
from targets import TARGETS, Target, run_target  # noqa: E402

SEEDS = {name: seeds(name) for name in TARGETS}
MAX_PEAK = 64 * 2**20


def _checked(target: Target, data: bytes) -> object:
    tracemalloc.start()
    try:
        result = run_target(target, data)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < MAX_PEAK, f"{target.name}: {peak / 2**20:.0f} MB for a {len(data)}-byte input"
    return result


@st.composite
def _mutated(draw: st.DrawFn, name: str) -> bytes:
    data = bytearray(draw(st.sampled_from(SEEDS[name])))
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "cut", "insert", "duplicate", "int"]))
        pos = draw(st.integers(0, max(len(data) - 1, 0)))
        if op == "flip" and data:
            data[pos] ^= 1 << draw(st.integers(0, 7))
        elif op == "cut":
            del data[pos : pos + draw(st.integers(1, 64))]
        elif op == "insert":
            data[pos:pos] = draw(st.binary(min_size=1, max_size=16))
        elif op == "duplicate":
            data[pos:pos] = data[pos : pos + draw(st.integers(1, 256))]
        elif len(data) >= pos + 8:  # a huge or negative size field
            value = draw(st.sampled_from([2**31 - 1, 2**32 - 1, 2**63 - 1, 10 * 2**30, 0]))
            data[pos : pos + 8] = struct.pack("<Q", value)
    return bytes(data)


def _inputs(name: str) -> st.SearchStrategy[bytes]:
    return st.one_of(_mutated(name), st.binary(max_size=512))


HOSTILE = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_seeds_parse(name: str) -> None:
    results = [_checked(TARGETS[name], data) for data in SEEDS[name]]
    assert any(not isinstance(r, Exception) for r in results)


@pytest.mark.parametrize("name", sorted(TARGETS))
@HOSTILE
@given(data=st.data())
def test_hostile_input_parses_or_raises_our_error(name: str, data: st.DataObject) -> None:
    _checked(TARGETS[name], data.draw(_inputs(name)))


# -- regressions: the fuzzer's findings ------------------------------------------------------


def _record_offsets(blob: bytes) -> list[int]:
    pos, out = 8, []
    while pos < len(blob) - 8:
        out.append(pos)
        pos += 9 + struct.unpack_from("<Q", blob, pos + 1)[0]
    return out


@pytest.mark.parametrize("size", [62208, 10 * 2**30, 2**63 - 1])
def test_mcap_record_sizes_beyond_the_file_are_refused(size: int) -> None:
    meta, mcap = SEEDS["mcap"][0].split(b"\n%%respgrid-file%%\n")
    blob = bytearray(mcap)
    last = _record_offsets(bytes(blob))[-2]
    blob[last + 1 : last + 9] = struct.pack("<Q", size)
    result = _checked(TARGETS["mcap"], meta + b"\n%%respgrid-file%%\n" + bytes(blob))
    assert isinstance(result, BagFormatError)
    assert f"declares {size} bytes, only" in str(result)


def test_mcap_chunk_sizes_are_checked(tmp_path: Path) -> None:
    from respgrid.io.bagcheck import check_mcap_sizes

    _meta, mcap = SEEDS["mcap"][0].split(b"\n%%respgrid-file%%\n")
    blob = bytearray(mcap)
    chunk = next(p for p in _record_offsets(bytes(blob)) if blob[p] == 0x06)
    blob[chunk + 9 + 16 : chunk + 9 + 24] = struct.pack("<Q", 2**40)  # uncompressed size
    (tmp_path / "x.mcap").write_bytes(bytes(blob))
    with pytest.raises(BagFormatError, match=r"chunk declares 1099511627776 uncompressed"):
        check_mcap_sizes(tmp_path / "x.mcap")
    (tmp_path / "y.mcap").write_bytes(mcap[:-3])
    with pytest.raises(BagFormatError, match=r"declares|records end|truncated"):
        check_mcap_sizes(tmp_path / "y.mcap")
    (tmp_path / "z.mcap").write_bytes(b"not an mcap")
    check_mcap_sizes(tmp_path / "z.mcap")  # no MCAP magic: left to rosbags, which names it


def test_state_with_a_corrupt_zip_directory_is_refused(tmp_path: Path) -> None:
    blob = bytearray(SEEDS["state"][0])
    end = blob.rfind(b"PK\x05\x06")
    blob[end + 16 : end + 20] = struct.pack("<I", len(blob) + 5000)  # directory past the end
    (tmp_path / "s.npz").write_bytes(bytes(blob))
    from respgrid.mapping.mapper import ResponseGrid

    with pytest.raises(StateFormatError, match=r"not an \.npz archive|corrupt archive"):
        ResponseGrid.load(tmp_path / "s.npz")
    # Bytes cut from the middle: the directory is found, a member's offset lands before 0
    # (zipfile's seek raised ValueError, the fuzzer's finding).
    whole = SEEDS["state"][0]
    (tmp_path / "m.npz").write_bytes(whole[:100] + whole[1100:])
    with pytest.raises(StateFormatError, match=r"corrupt archive: negative seek value"):
        ResponseGrid.load(tmp_path / "m.npz")


# -- a 10 GB header field must not allocate 10 GB ------------------------------------------


def test_npz_member_declaring_gigabytes_is_refused_without_allocating(tmp_path: Path) -> None:
    from respgrid.store.state import read_state

    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as archive:
        header = np.lib.format.header_data_from_array_1_0(np.zeros(1))
        header["shape"] = (40_000, 40_000)  # 12.8 GB of float64
        raw = io.BytesIO()
        np.lib.format.write_array_header_1_0(raw, header)
        archive.writestr("log_odds.npy", raw.getvalue() + b"\0" * 64)
        archive.writestr("__meta__.npy", raw.getvalue())
    (tmp_path / "big.npz").write_bytes(buf.getvalue())
    tracemalloc.start()
    with pytest.raises(StateFormatError, match=r"declares shape \(40000, 40000\)"):
        read_state(tmp_path / "big.npz")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < MAX_PEAK


def test_pgm_declaring_ten_gigapixels_is_refused_without_allocating() -> None:
    yaml = SEEDS["mapserver"][0].split(b"\n%%respgrid-file%%\n")[0]
    pgm = b"P5\n100000 100000\n255\n" + b"\0" * 100
    result = _checked(TARGETS["mapserver"], yaml + b"\n%%respgrid-file%%\n" + pgm)
    assert isinstance(result, MapFormatError)
    assert "truncated PGM: expected 10000000000 pixels, got 100" in str(result)


def test_png_declaring_gigapixels_is_refused(tmp_path: Path) -> None:
    import zlib

    def chunk(kind: bytes, body: bytes) -> bytes:
        crc = zlib.crc32(kind + body)
        return struct.pack(">I", len(body)) + kind + body + struct.pack(">I", crc)

    png = b"\x89PNG\r\n\x1a\n" + chunk(
        b"IHDR", struct.pack(">IIBBBBB", 60000, 60000, 8, 0, 0, 0, 0)
    )
    png += chunk(b"IDAT", zlib.compress(b"\0" * 100)) + chunk(b"IEND", b"")
    (tmp_path / "map.png").write_bytes(png)
    (tmp_path / "map.yaml").write_text(
        "image: map.png\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n",
        encoding="utf-8",
    )
    from respgrid.io.mapserver import read_map_server

    tracemalloc.start()
    with pytest.raises(MapFormatError, match=r"image too large to read"):
        read_map_server(tmp_path / "map.yaml")
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < MAX_PEAK


def test_ros1_bag_with_a_huge_record_length_is_refused() -> None:
    blob = bytearray(SEEDS["bag1"][0])
    blob[13:17] = struct.pack("<I", 2**32 - 1)  # the first record's header length
    result = _checked(TARGETS["bag1"], bytes(blob))
    assert isinstance(result, BagFormatError)


def test_csv_with_a_gigantic_line_is_read_in_bounded_memory() -> None:
    data = b"t,x,y,theta,range\n0,0,0,0," + b"9" * 100_000 + b"\n"
    result = _checked(TARGETS["readings"], data)
    assert not isinstance(result, Exception) or isinstance(result, LogFormatError)


# -- map_server image paths: relative, absolute, and anything else ------------------------


def _yaml(image: str) -> str:
    return (
        f"image: {image}\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )


def test_image_paths_relative_and_absolute_are_read_and_anything_else_refused(
    tmp_path: Path,
) -> None:
    from respgrid.io.mapserver import read_map_server

    pgm = SEEDS["mapserver"][0].split(b"\n%%respgrid-file%%\n")[1]
    (tmp_path / "images").mkdir()
    (tmp_path / "images" / "m.pgm").write_bytes(pgm)
    (tmp_path / "maps").mkdir()
    cases = {
        "rel.yaml": "../images/m.pgm",
        "abs.yaml": str(tmp_path / "images" / "m.pgm"),
    }
    for name, image in cases.items():
        (tmp_path / "maps" / name).write_text(_yaml(image), encoding="utf-8")
        assert read_map_server(tmp_path / "maps" / name).occupied.shape == (3, 4)
    refused = {
        "dev.yaml": ("/dev/zero", r"not a regular file"),
        "dir.yaml": (str(tmp_path / "images"), r"not a regular file"),
        "none.yaml": ("nowhere.pgm", r"map image not found"),
        "text.yaml": (str(tmp_path / "maps" / "rel.yaml"), r"not a readable image|Pillow"),
        "nul.yaml": ("a\0b.pgm", r"character '\\x00' at offset \d+ is not allowed in YAML"),
    }
    before = sorted(p.name for p in tmp_path.rglob("*"))
    for name, (image, message) in refused.items():
        (tmp_path / "maps" / name).write_text(_yaml(image), encoding="utf-8")
        with pytest.raises(MapFormatError, match=message):
            read_map_server(tmp_path / "maps" / name)
    after = sorted(p.name for p in tmp_path.rglob("*"))
    assert set(after) - set(before) == set(refused)  # only the YAMLs this test wrote


# -- the atheris harness, bounded ---------------------------------------------------------


@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("atheris") is None, reason="atheris not installed")
def test_fuzzing_harness_runs_for_a_bounded_time_without_a_finding(tmp_path: Path) -> None:
    # A fixed seed makes CI's run repeatable; `python fuzz/run.py` alone explores afresh.
    cmd = [
        sys.executable,
        str(FUZZ / "run.py"),
        "--seconds",
        "40",
        "--seed",
        "1",
        "--artifacts",
        str(tmp_path / "artifacts"),
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stdout[-4000:]
    for name in TARGETS:
        assert f"\n{name}" in proc.stdout
    assert "FINDING" not in proc.stdout


def test_state_declaring_a_future_zip_version_is_refused(tmp_path: Path) -> None:
    blob = bytearray(SEEDS["state"][0])
    central = blob.find(b"PK\x01\x02")
    blob[central + 6] = 161  # "version needed to extract" 16.1
    (tmp_path / "v.npz").write_bytes(bytes(blob))
    from respgrid.mapping.mapper import ResponseGrid

    with pytest.raises(StateFormatError, match=r"not an \.npz archive: zip file version 16\.1"):
        ResponseGrid.load(tmp_path / "v.npz")


@pytest.mark.parametrize("size", [2**63 - 1, 2**64 - 1])
def test_mcap_sizes_inside_a_chunk_beyond_a_seek_are_refused(size: int) -> None:
    meta, mcap = SEEDS["mcap"][0].split(b"\n%%respgrid-file%%\n")
    blob = bytearray(mcap)
    chunk = next(p for p in _record_offsets(bytes(blob)) if blob[p] == 0x06)
    (name_len,) = struct.unpack_from("<I", blob, chunk + 9 + 28)
    first = chunk + 9 + 32 + name_len + 8  # the chunk's first inner record
    blob[first + 1 : first + 9] = struct.pack("<Q", size)
    result = _checked(TARGETS["mcap"], meta + b"\n%%respgrid-file%%\n" + bytes(blob))
    assert isinstance(result, BagFormatError)  # rosbags' OverflowError, caught


def test_bag_metadata_with_values_of_the_wrong_type_is_refused() -> None:
    meta, mcap = SEEDS["mcap"][0].split(b"\n%%respgrid-file%%\n")
    bad = meta.replace(b"duration:\n    nanoseconds: 1500000000", b"duration:\n    nanoseconds: x")
    assert bad != meta
    result = _checked(TARGETS["mcap"], bad + b"\n%%respgrid-file%%\n" + mcap)
    assert isinstance(result, BagFormatError)
    assert "cannot read bag" in str(result)
