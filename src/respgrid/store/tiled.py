"""A tiled grid's state as values and arrays, and its state file.

One versioned, checksummed state file (:mod:`respgrid.store.state`) holding every tile's
layers under ``tile_<ti>_<tj>/`` and the lattice in its metadata; :class:`TiledParts` is the
value a :class:`~respgrid.TiledGrid` turns itself into and is rebuilt from.

Examples
--------
>>> import tempfile, pathlib
>>> import numpy as np
>>> from respgrid.store.persistence import layer_layout
>>> layout = layer_layout("bayes", 4, (2, 2), optional=frozenset())
>>> tile = {name: np.zeros(shape, dtype) for name, (shape, dtype) in layout.items()}
>>> parts = TiledParts(resolution=0.5, sonar=SonarModel(), method=Method.BAYES, directions=4,
...                    tile_cells=2, tiles={(0, -1): tile}, used=3)
>>> path = pathlib.Path(tempfile.mkdtemp()) / "t.npz"
>>> _ = write_tiled_state(path, parts)
>>> back = read_tiled_state(path)
>>> sorted(back.tiles), back.used
([(0, -1)], 3)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from numpy.typing import NDArray

from respgrid._version import __version__
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, StateFormatError
from respgrid.fusion import Method, get_rule
from respgrid.store.persistence import layer_layout, take_layers
from respgrid.store.state import read_state, write_state

__all__ = [
    "STATE_KIND",
    "TileKey",
    "TiledParts",
    "read_tiled_state",
    "tiled_parts_of",
    "tiled_state",
    "write_tiled_state",
]

TileKey = tuple[int, int]
STATE_KIND = "tiled"


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class TiledParts:
    """A tiled grid's full state: its lattice, settings, tiles and counts.

    Parameters
    ----------
    resolution, origin, tile_cells
        The lattice: cell side (m), origin ``(ox, oy)`` (m) and tile side in cells.
    sonar, method, directions
        The default sensor model, fusion method and direction bins.
    optional : frozenset of str
        The optional layers every tile keeps (``coverage_bits``, ``hits``, ``t_last``).
    half_life : float or None
        Forgetting half-life in seconds.
    tiles : mapping
        Each allocated tile's layers (:func:`~respgrid.store.persistence.layer_layout`) by
        ``(ti, tj)``.
    extent : list of 4 int or None
        ``row0, row1, col0, col1`` lattice cells of every cone applied; None when empty.
    used, skipped : int
        Reading counts.
    time : float or None
        The grid's log time in seconds.
    """

    resolution: float
    sonar: SonarModel
    method: Method
    directions: int
    tile_cells: int
    origin: tuple[float, float] = (0.0, 0.0)
    optional: frozenset[str] = frozenset()
    half_life: float | None = None
    tiles: Mapping[TileKey, Mapping[str, NDArray[Any]]] = field(default_factory=dict)
    extent: list[int] | None = None
    used: int = 0
    skipped: int = 0
    time: float | None = None


def tiled_state(parts: TiledParts) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """The ``(meta, arrays)`` of a tiled state file (arrays are not copied)."""
    meta = {
        "kind": STATE_KIND,
        "respgrid_version": __version__,
        "method": parts.method.value,
        "directions": parts.directions,
        "resolution": parts.resolution,
        "origin": list(parts.origin),
        "tile_cells": parts.tile_cells,
        "sonar": parts.sonar.to_dict(),
        "counts": {"used": parts.used, "skipped": parts.skipped, "clipped": 0},
        "time": parts.time,
        "coverage": "coverage_bits" in parts.optional,
        "hits": "hits" in parts.optional,
        "half_life": parts.half_life,
        "extent": parts.extent,
        "tiles": [list(k) for k in sorted(parts.tiles)],
    }
    arrays: dict[str, NDArray[Any]] = {}
    for (ti, tj), layers in sorted(parts.tiles.items()):
        for name, arr in layers.items():
            arrays[f"tile_{ti}_{tj}/{name}"] = arr
    return meta, arrays


def write_tiled_state(path: str | Path, parts: TiledParts, *, overwrite: bool = False) -> Path:
    """Write every tile and the metadata to one versioned, checksummed state file."""
    return write_state(path, *tiled_state(parts), overwrite=overwrite)


def read_tiled_state(path: str | Path) -> TiledParts:
    """Read a tiled state written by :func:`write_tiled_state`.

    Raises
    ------
    StateFormatError
        Not a tiled state, corrupt, or with arrays that do not match the metadata.
    """
    meta, arrays = read_state(path)
    return tiled_parts_of(meta, arrays, str(path))


def tiled_parts_of(
    meta: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]], source: str
) -> TiledParts:
    """The parts a tiled state's ``(meta, arrays)`` describe (``source`` names it in messages)."""
    if meta.get("kind") != STATE_KIND:
        raise StateFormatError(
            f"{source}: not a tiled state (kind {meta.get('kind')!r}, expected {STATE_KIND!r})"
        )
    try:
        method = get_rule(meta["method"]).method
        directions, tile_cells = int(meta["directions"]), int(meta["tile_cells"])
        resolution, sonar = float(meta["resolution"]), SonarModel.from_dict(meta["sonar"])
        origin = (float(meta["origin"][0]), float(meta["origin"][1]))
        half_life = None if meta.get("half_life") is None else float(meta["half_life"])
        optional = frozenset(
            name
            for name, kept in (
                ("coverage_bits", meta["coverage"]),
                ("hits", meta["hits"]),
                ("t_last", half_life is not None),
            )
            if kept
        )
        keys = [(int(k[0]), int(k[1])) for k in meta["tiles"]]
        counts = meta["counts"]
        used, skipped = int(counts["used"]), int(counts["skipped"])
        time = None if meta.get("time") is None else float(meta["time"])
        extent = meta.get("extent")
        box = None if extent is None else [int(v) for v in extent][:4]
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise StateFormatError(f"{source}: incomplete or invalid metadata: {exc}") from None
    except ConfigError as exc:
        raise StateFormatError(f"{source}: invalid metadata: {exc}") from None
    if box is not None and len(box) != 4:
        raise StateFormatError(f"{source}: extent must hold 4 integers (got {extent!r})")
    if tile_cells < 1 or directions < 1:  # the grid checks the upper bounds
        raise StateFormatError(
            f"{source}: invalid metadata: tile_cells and directions must be >= 1 "
            f"(got {tile_cells}, {directions})"
        )
    layout = layer_layout(method, directions, (tile_cells, tile_cells), optional=optional)
    tiles = {key: take_layers(layout, arrays, (source, f"tile_{key[0]}_{key[1]}/")) for key in keys}
    expected = {f"tile_{k[0]}_{k[1]}/{name}" for k in keys for name in layout}
    extra = sorted(set(arrays) - expected)
    if extra:
        raise StateFormatError(f"{source}: unexpected arrays {extra[:3]} in a tiled state")
    return TiledParts(
        resolution=resolution,
        sonar=sonar,
        method=method,
        directions=directions,
        tile_cells=tile_cells,
        origin=origin,
        optional=optional,
        half_life=half_life,
        tiles=tiles,
        extent=box,
        used=used,
        skipped=skipped,
        time=time,
    )
