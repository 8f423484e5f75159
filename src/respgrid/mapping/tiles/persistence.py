"""The tiled grid's state file (0.1 module path): the free functions live in
:mod:`respgrid.store.tiled`; :func:`layers_from_state` checks the arrays of one grid."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from numpy.typing import NDArray

from respgrid.mapping.mapper import ResponseGrid
from respgrid.store.persistence import layer_layout, take_layers
from respgrid.store.tiled import STATE_KIND, TileKey

__all__ = ["STATE_KIND", "TileKey", "layers_from_state"]


def layers_from_state(
    template: ResponseGrid,
    shape: tuple[int, int],
    arrays: Mapping[str, NDArray[Any]],
    where: tuple[str, str],
) -> dict[str, NDArray[Any]]:
    """The state arrays a grid like ``template`` of ``shape`` cells needs, checked.

    ``where`` is ``(source, prefix)``: the file named in messages and the prefix of the
    array names. Every layer must be present with the grid's dtype and shape.

    Raises
    ------
    StateFormatError
        A layer is missing or has another shape or dtype.
    """
    parts = template.parts()
    layout = layer_layout(parts.method, parts.directions, shape, optional=parts.optional)
    return take_layers(layout, arrays, where)
