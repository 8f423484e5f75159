"""A response grid's state as values and arrays, and its state file.

Free functions over value objects, below the mapper: :class:`GridParts` is everything a
grid holds (spec, sensor model, method, the stored layers, counts, time), the grid classes
turn themselves into parts and back, and this module writes and reads the parts
(:func:`write_grid_state`, :func:`read_grid_state`) through :mod:`respgrid.store.state`
(versioned, checksummed). :func:`layer_layout` is the one description of the stored layers'
names, shapes and dtypes that every reader checks against.

Examples
--------
>>> import tempfile, pathlib
>>> spec = GridSpec(resolution=0.1, shape=(2, 3))
>>> parts = GridParts(
...     spec=spec, sonar=SonarModel(), method=Method.BAYES, directions=4,
...     layers={"log_odds": np.zeros((4, 2, 3), np.float32)}, used=5,
... )
>>> path = pathlib.Path(tempfile.mkdtemp()) / "m.npz"
>>> _ = write_grid_state(path, parts, np.full((2, 3), 0.5))
>>> back = read_grid_state(path)
>>> back.method.value, back.directions, back.used, sorted(back.layers)
('bayes', 4, 5, ['log_odds'])
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid._version import __version__
from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, StateFormatError
from respgrid.fusion import Method, get_rule
from respgrid.store.state import FORWARD_KIND, KIND_KEY, read_state, write_state

__all__ = [
    "GridParts",
    "LayerLayout",
    "check_layers",
    "invalid_metadata",
    "layer_layout",
    "read_grid_state",
    "take_layers",
    "write_grid_state",
]

#: Per layer name: its shape and dtype.
LayerLayout = dict[str, tuple[tuple[int, ...], np.dtype[Any]]]
_OPTIONAL = ("coverage_bits", "hits", "t_last")


def layer_layout(
    method: str | Method, directions: int, shape: tuple[int, int], *, optional: frozenset[str]
) -> LayerLayout:
    """The stored layers of a grid of ``shape`` cells: ``{name: (shape, dtype)}``, in order.

    The method's per-direction float32 layers ``(n, rows, cols)``, then those of
    ``optional`` the grid keeps: ``coverage_bits`` (uint8 ``(ceil(n / 8), rows, cols)``, bit
    ``b & 7`` of byte ``b >> 3`` for bin ``b``), ``hits`` (uint32 ``(rows, cols)``) and, with
    forgetting, ``t_last`` (float64 ``(n, rows, cols)``, each bin's reference time).

    Examples
    --------
    >>> layout = layer_layout("winner-take-all", 9, (2, 3), optional=frozenset({"coverage_bits"}))
    >>> {name: (s, str(d)) for name, (s, d) in layout.items()}  # doctest: +NORMALIZE_WHITESPACE
    {'ev_response': ((9, 2, 3), 'float32'), 'ev_no_response': ((9, 2, 3), 'float32'),
     'coverage_bits': ((2, 2, 3), 'uint8')}
    """
    n = int(directions)
    out: LayerLayout = {
        name: ((n, *shape), np.dtype(np.float32)) for name in get_rule(method).stored
    }
    if "coverage_bits" in optional:
        out["coverage_bits"] = (((n + 7) // 8, *shape), np.dtype(np.uint8))
    if "hits" in optional:
        out["hits"] = (shape, np.dtype(np.uint32))
    if "t_last" in optional:
        out["t_last"] = ((n, *shape), np.dtype(np.float64))
    return out


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class GridParts:
    """A response grid's full state: what it was built with, its layers and its counts.

    Parameters
    ----------
    spec, sonar, method, directions
        The grid's cells, default sensor model, fusion method and direction bins ``n``.
    layers : mapping of arrays
        The stored layers by name (:func:`layer_layout`): the method's float32
        ``(n, rows, cols)`` layers and the optional ones the grid keeps (``coverage_bits``,
        ``hits``, ``t_last``).
    used, skipped, clipped : int
        The grid's reading counts.
    time : float or None
        The grid's log time in seconds.
    half_life : float or None
        Forgetting half-life in seconds (then ``t_last`` is among the layers).
    """

    spec: GridSpec
    sonar: SonarModel
    method: Method
    directions: int
    layers: Mapping[str, NDArray[Any]] = field(default_factory=dict)
    used: int = 0
    skipped: int = 0
    clipped: int = 0
    time: float | None = None
    half_life: float | None = None

    @property
    def optional(self) -> frozenset[str]:
        """The optional layers held (``coverage_bits``, ``hits``, ``t_last``)."""
        return frozenset(name for name in _OPTIONAL if name in self.layers)

    def meta(self) -> dict[str, Any]:
        """The state file's metadata for these parts (format 0.1, read by :func:`parts_of`)."""
        meta: dict[str, Any] = {
            "respgrid_version": __version__,
            "method": self.method.value,
            "directions": self.directions,
            "grid": self.spec.to_dict(),
            "sonar": self.sonar.to_dict(),
            "counts": {"used": self.used, "skipped": self.skipped, "clipped": self.clipped},
            "time": self.time,
            "coverage": "coverage_bits" in self.layers,
            "hits": "hits" in self.layers,
        }
        if self.half_life is not None:
            meta["half_life"] = self.half_life
        return meta


@contextlib.contextmanager
def invalid_metadata(source: str | Path) -> Iterator[None]:
    """Report a grid that refuses a state's settings as the state file's fault.

    A :class:`~respgrid.errors.ConfigError` raised inside (a grid constructor refusing the
    stored directions, tile size or forgetting) becomes a
    :class:`~respgrid.errors.StateFormatError` naming ``source``.
    """
    try:
        yield
    except ConfigError as exc:
        raise StateFormatError(f"{source}: invalid metadata: {exc}") from None


def check_layers(
    method: str | Method, spec: GridSpec, layers: Mapping[str, Any], half_life: float | None
) -> int:
    """The direction count ``n`` of ``layers`` for a grid of ``spec``, after checking them.

    The checks of :meth:`respgrid.ResponseGrid.from_layers` (see it for the layers).

    Raises
    ------
    ConfigError
        A layer is missing, unknown or has the wrong shape; ``t_last`` without
        ``half_life`` or the reverse.
    """
    rule = get_rule(method)
    missing = [name for name in rule.stored if name not in layers]
    if missing:
        raise ConfigError(
            f"from_layers: {rule.method.value} needs layers {list(rule.stored)} (missing {missing})"
        )
    allowed = {*rule.stored, *_OPTIONAL}
    unknown = sorted(set(layers) - allowed)
    if unknown:
        raise ConfigError(
            f"from_layers: unknown layers {unknown}; valid for {rule.method.value}: "
            f"{sorted(allowed)}"
        )
    first = np.asarray(layers[rule.stored[0]])
    n = int(first.shape[0]) if first.ndim == 3 else 0
    if half_life is not None and "t_last" not in layers:
        raise ConfigError("from_layers: a grid with half_life needs the layer 't_last'")
    if half_life is None and "t_last" in layers:
        raise ConfigError("from_layers: layer 't_last' is given but half_life is None")
    expected = layer_layout(rule.method, max(n, 1), spec.shape, optional=frozenset(_OPTIONAL))
    for name, value in layers.items():
        shape = np.shape(value)
        if shape != expected[name][0]:
            raise ConfigError(
                f"from_layers: layer {name!r} should have shape {expected[name][0]} "
                f"(n = {n}, grid {spec.shape}), got {shape}"
            )
    return max(n, 1)


def take_layers(
    layout: LayerLayout, arrays: Mapping[str, NDArray[Any]], where: tuple[str, str]
) -> dict[str, NDArray[Any]]:
    """The arrays of ``layout`` from a state's ``arrays``, each checked for shape and dtype.

    ``where`` is ``(source, prefix)``: the file named in messages and the prefix of the
    array names (``tile_0_1/`` in a tiled state).

    Raises
    ------
    StateFormatError
        A layer is missing or has another shape or dtype.
    """
    source, prefix = where
    out: dict[str, NDArray[Any]] = {}
    for name, (want, dtype) in layout.items():
        got = arrays.get(prefix + name)
        if got is None or got.shape != want or got.dtype != dtype:
            found = "missing" if got is None else f"{got.shape} {got.dtype}"
            raise StateFormatError(
                f"{source}: array {prefix + name!r} should be {want} {dtype}, got {found}"
            )
        out[name] = got
    return out


def write_grid_state(
    path: str | Path, parts: GridParts, occupancy: NDArray[Any], *, overwrite: bool = False
) -> Path:
    """Write ``parts`` and the grid's ``occupancy`` ``(rows, cols)`` as a state file.

    The members are the method's layers, ``occupancy`` (float32, for readers that want the
    map without respgrid), then the optional layers.
    """
    rule = get_rule(parts.method)
    arrays: dict[str, NDArray[Any]] = {name: parts.layers[name] for name in rule.stored}
    arrays["occupancy"] = np.asarray(occupancy).astype(np.float32)
    arrays.update({name: parts.layers[name] for name in _OPTIONAL if name in parts.layers})
    return write_state(path, parts.meta(), arrays, overwrite=overwrite)


def read_grid_state(path: str | Path) -> GridParts:
    """Read a state file written by :func:`write_grid_state` (respgrid 0.1 on).

    Raises
    ------
    StateFormatError
        Not a state file, corrupt, of another version, or with metadata or arrays that do
        not describe one grid.
    """
    meta, arrays = read_state(path)
    return parts_of(meta, arrays, str(path))


def parts_of(meta: Mapping[str, Any], arrays: Mapping[str, NDArray[Any]], source: str) -> GridParts:
    """The parts a state file's ``(meta, arrays)`` describe (``source`` names it in messages)."""
    if meta.get(KIND_KEY) == FORWARD_KIND:
        raise StateFormatError(
            f"{source}: a forward map, not a response grid; read it with ForwardMap.load"
        )
    try:
        spec = GridSpec.from_dict(meta["grid"])
        sonar = SonarModel.from_dict(meta["sonar"])
        method = get_rule(meta["method"]).method
        directions = int(meta["directions"])
        counts = meta["counts"]
        used, skipped, clipped = (int(counts[k]) for k in ("used", "skipped", "clipped"))
        time = None if meta.get("time") is None else float(meta["time"])
        half_life = meta.get("half_life")
        optional = {
            "coverage_bits": bool(meta["coverage"]),
            "hits": bool(meta["hits"]),
            "t_last": half_life is not None,
        }
    except (KeyError, TypeError, ValueError) as exc:
        raise StateFormatError(f"{source}: incomplete or invalid metadata: {exc}") from None
    except ConfigError as exc:
        raise StateFormatError(f"{source}: invalid metadata: {exc}") from None
    layout = layer_layout(
        method, directions, spec.shape, optional=frozenset(k for k, v in optional.items() if v)
    )
    expected = {name: shape for name, (shape, _) in layout.items()}
    expected["occupancy"] = spec.shape
    for name, shape in expected.items():
        if name not in arrays or arrays[name].shape != shape:
            got = arrays[name].shape if name in arrays else "missing"
            raise StateFormatError(f"{source}: array {name!r} should have shape {shape}, got {got}")
    return GridParts(
        spec=spec,
        sonar=sonar,
        method=method,
        directions=directions,
        layers={name: arrays[name] for name in layout},
        used=used,
        skipped=skipped,
        clipped=clipped,
        time=time,
        half_life=half_life,
    )
