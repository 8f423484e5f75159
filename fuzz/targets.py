"""The readers under fuzz, as functions of raw bytes, and the rule every one must keep.

Each target writes its input bytes to files in a fresh folder (the only place the reader
is pointed at), calls the reader, and accepts exactly two outcomes: the input parses, or
the reader raises its documented error (a :class:`respgrid.errors.RespgridError`). Any
other exception is a finding. :func:`run_target` also checks that no file was created or
changed anywhere in the folder but the inputs themselves, and in the working directory.

Inputs made of several files are one byte string cut at :data:`SEPARATOR` (missing parts
are empty files), so a mutation fuzzer can reach every file of a map_server map or a log.

Used by the atheris harnesses beside this file (``fuzz_<reader>.py``), by ``run.py`` and
by ``tests/test_hostile.py`` (hypothesis).
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from respgrid.errors import RespgridError

__all__ = ["SEPARATOR", "TARGETS", "FindingError", "Target", "run_target", "split"]

SEPARATOR = b"\n%%respgrid-file%%\n"


class FindingError(AssertionError):
    """A reader broke the rule: an undocumented exception or a file written."""


@dataclass(frozen=True, slots=True, kw_only=True)
class Target:
    """One reader: the names of its input files and the call that reads them."""

    name: str
    files: tuple[str, ...]
    read: Callable[[Path], object]


def split(data: bytes, parts: int) -> list[bytes]:
    """``data`` cut at :data:`SEPARATOR` into exactly ``parts`` pieces (padding with b"")."""
    pieces = data.split(SEPARATOR, parts - 1)
    return pieces + [b""] * (parts - len(pieces))


def _readings(folder: Path) -> object:
    from respgrid.io.readings import read_readings_csv

    return read_readings_csv(folder / "run.csv")


def _textlog(folder: Path) -> object:
    from respgrid.io.logspec import read_log_spec
    from respgrid.io.textlog import read_text_log

    return read_text_log(read_log_spec(folder / "spec.toml"))


def _rig(folder: Path) -> object:
    from respgrid.io.rigs import load_rig

    return load_rig(folder / "rig.toml")


def _world(folder: Path) -> object:
    from respgrid.sim.world import load_world

    return load_world(folder / "world.toml")


def _mapserver(folder: Path) -> object:
    from respgrid.io.mapserver import read_map_server

    return read_map_server(folder / "map.yaml")


def _state(folder: Path) -> object:
    from respgrid.mapping.mapper import ResponseGrid
    from respgrid.mapping.tiles import TiledGrid
    from respgrid.pipeline.checkpoint import load_checkpoint

    results: list[object] = []
    for load in (ResponseGrid.load, TiledGrid.load, load_checkpoint):
        try:
            results.append(load(folder / "state.npz"))
        except RespgridError as exc:
            results.append(exc)
    return results


def _bag(name: str) -> Callable[[Path], object]:
    def read(folder: Path) -> object:
        from respgrid.io.rosbag import read_bag

        return read_bag(folder / name if name else folder)

    return read


TARGETS: dict[str, Target] = {
    t.name: t
    for t in (
        Target(name="readings", files=("run.csv",), read=_readings),
        Target(name="textlog", files=("spec.toml", "poses.txt", "ranges.txt"), read=_textlog),
        Target(name="rig", files=("rig.toml",), read=_rig),
        Target(name="world", files=("world.toml",), read=_world),
        Target(name="mapserver", files=("map.yaml", "map.pgm"), read=_mapserver),
        Target(name="state", files=("state.npz",), read=_state),
        Target(name="bag1", files=("run.bag",), read=_bag("run.bag")),
        # A ROS 2 bag folder: its metadata and one mcap file.
        Target(name="mcap", files=("metadata.yaml", "run.mcap"), read=_bag("")),
    )
}


def _snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    out = {}
    for root, _dirs, names in os.walk(folder):
        for n in names:
            p = Path(root) / n
            try:
                st = p.stat()
            except OSError:
                continue
            out[str(p)] = (st.st_size, st.st_mtime_ns)
    return out


def run_target(target: Target, data: bytes) -> object:
    """Feed ``data`` to ``target`` in a fresh folder; raise :class:`FindingError` on a broken rule.

    Returns what the reader returned, or the :class:`RespgridError` it raised.
    """
    with tempfile.TemporaryDirectory(prefix=f"respgrid-fuzz-{target.name}-") as tmp:
        folder = Path(tmp)
        for name, part in zip(target.files, split(data, len(target.files)), strict=True):
            (folder / name).write_bytes(part)
        before, cwd_before = _snapshot(folder), sorted(os.listdir("."))
        try:
            result: object = target.read(folder)
        except RespgridError as exc:
            result = exc
        except (MemoryError, RecursionError) as exc:
            raise FindingError(
                f"{target.name}: {type(exc).__name__} on a {len(data)}-byte input"
            ) from exc
        except Exception as exc:  # the point of the harness: anything else is a finding
            raise FindingError(f"{target.name}: undocumented {type(exc).__name__}: {exc}") from exc
        after, cwd_after = _snapshot(folder), sorted(os.listdir("."))
        if after != before:
            changed = sorted(set(after.items()) ^ set(before.items()))
            raise FindingError(f"{target.name}: the reader wrote files: {changed[:3]}")
        if cwd_after != cwd_before:
            raise FindingError(f"{target.name}: the reader changed the working directory's files")
        return result
