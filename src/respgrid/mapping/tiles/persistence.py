"""Saving, loading and rebuilding a :class:`~respgrid.TiledGrid` from its arrays.

The persistence half of the tiled grid (as :mod:`respgrid.store.persistence` is the response
grid's): one versioned, checksummed state file holding every tile's layers under
``tile_<ti>_<tj>/`` and the lattice in its metadata. :func:`layers_from_state` checks the
arrays one grid needs (checkpoints use it too).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

from numpy.typing import NDArray

from respgrid._version import __version__
from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, StateFormatError
from respgrid.mapping.mapper import ResponseGrid
from respgrid.store.state import read_state, write_state

__all__ = ["STATE_KIND", "TileKey", "TiledPersistence", "layers_from_state"]

TileKey = tuple[int, int]
STATE_KIND = "tiled"


class TiledPersistence:
    """Mixin of :class:`~respgrid.TiledGrid`: its state in and out of files and arrays.

    It relies on the grid's settings and tiles, declared here for the type checker.
    """

    _template: ResponseGrid
    _res: float
    _origin: tuple[float, float]
    _t: int
    _tiles: dict[TileKey, ResponseGrid]
    _extent: list[int] | None
    used: int
    skipped: int
    time: float | None

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # pragma: no cover - TiledGrid's
        raise TypeError("TiledPersistence is a mixin of TiledGrid")

    if TYPE_CHECKING:
        tile_spec: Callable[[TileKey], GridSpec]
        _adopt: Callable[[TileKey, ResponseGrid], None]

    def _meta(self) -> dict[str, Any]:
        return {
            "kind": STATE_KIND,
            "respgrid_version": __version__,
            "method": self._template.method.value,
            "directions": self._template.directions,
            "resolution": self._res,
            "origin": list(self._origin),
            "tile_cells": self._t,
            "sonar": self._template.sonar.to_dict(),
            "counts": {"used": self.used, "skipped": self.skipped, "clipped": 0},
            "time": self.time,
            "coverage": self._template.has_coverage,
            "hits": self._template.has_hits,
            "half_life": self._template.half_life,
            "extent": self._extent,
            "tiles": [list(k) for k in sorted(self._tiles)],
        }

    def state_arrays(self) -> dict[str, NDArray[Any]]:
        """The tiles' arrays, named ``tile_<ti>_<tj>/<layer>`` (the members of :meth:`save`)."""
        arrays: dict[str, NDArray[Any]] = {}
        for (ti, tj), tile in sorted(self._tiles.items()):
            for name, arr in tile.state_arrays().items():
                arrays[f"tile_{ti}_{tj}/{name}"] = arr
        return arrays

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write every tile and the metadata to one versioned, checksummed state file."""
        return write_state(path, self._meta(), self.state_arrays(), overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> Self:
        """Read a tiled state written by :meth:`save`.

        Raises
        ------
        StateFormatError
            Not a tiled state, corrupt, or with arrays that do not match the metadata.
        """
        meta, arrays = read_state(path)
        return cls.from_state(meta, arrays, str(path))

    @classmethod
    def from_state(cls, meta: dict[str, Any], arrays: dict[str, NDArray[Any]], source: str) -> Self:
        """Rebuild from the ``(meta, arrays)`` of :func:`respgrid.store.state.read_state`."""
        if meta.get("kind") != STATE_KIND:
            raise StateFormatError(
                f"{source}: not a tiled state (kind {meta.get('kind')!r}, expected {STATE_KIND!r})"
            )
        try:
            grid = cls(
                float(meta["resolution"]), SonarModel.from_dict(meta["sonar"]),
                method=meta["method"], directions=int(meta["directions"]),
                tile_cells=int(meta["tile_cells"]),
                origin=(float(meta["origin"][0]), float(meta["origin"][1])),
                coverage=bool(meta["coverage"]), hits=bool(meta["hits"]),
                half_life=None if meta.get("half_life") is None else float(meta["half_life"]),
            )  # fmt: skip
            keys = [(int(k[0]), int(k[1])) for k in meta["tiles"]]
            counts = meta["counts"]
            grid.used, grid.skipped = int(counts["used"]), int(counts["skipped"])
            grid.time = None if meta.get("time") is None else float(meta["time"])
            extent = meta.get("extent")
            grid._extent = None if extent is None else [int(v) for v in extent][:4]
        except (KeyError, TypeError, ValueError, IndexError) as exc:
            raise StateFormatError(f"{source}: incomplete or invalid metadata: {exc}") from None
        except ConfigError as exc:
            raise StateFormatError(f"{source}: invalid metadata: {exc}") from None
        if grid._extent is not None and len(grid._extent) != 4:
            raise StateFormatError(f"{source}: extent must hold 4 integers (got {extent!r})")
        expected: set[str] = set()
        t = grid._template
        for key in keys:
            prefix = f"tile_{key[0]}_{key[1]}/"
            layers = layers_from_state(t, (grid._t, grid._t), arrays, (source, prefix))
            try:
                tile = ResponseGrid.from_layers(
                    grid.tile_spec(key), t.sonar, t.method, layers, time=grid.time,
                    half_life=t.half_life,
                )  # fmt: skip
            except ConfigError as exc:
                raise StateFormatError(f"{source}: tile {key}: {exc}") from None
            grid._adopt(key, tile)
            expected.update(prefix + name for name in layers)
        extra = sorted(set(arrays) - expected)
        if extra:
            raise StateFormatError(f"{source}: unexpected arrays {extra[:3]} in a tiled state")
        return grid


def layers_from_state(
    template: ResponseGrid, shape: tuple[int, int], arrays: Mapping[str, NDArray[Any]],
    where: tuple[str, str],
) -> dict[str, NDArray[Any]]:  # fmt: skip
    """The state arrays a grid like ``template`` of ``shape`` cells needs, checked.

    ``where`` is ``(source, prefix)``: the file named in messages and the prefix of the
    array names. Every layer must be present with the grid's dtype and shape.

    Raises
    ------
    StateFormatError
        A layer is missing or has another shape or dtype.
    """
    source, prefix = where
    out: dict[str, NDArray[Any]] = {}
    for name, like in template.state_arrays().items():
        want = (*like.shape[:-2], *shape)
        got = arrays.get(prefix + name)
        if got is None or got.shape != want or got.dtype != like.dtype:
            found = "missing" if got is None else f"{got.shape} {got.dtype}"
            raise StateFormatError(
                f"{source}: array {prefix + name!r} should be {want} {like.dtype}, got {found}"
            )
        out[name] = got
    return out
