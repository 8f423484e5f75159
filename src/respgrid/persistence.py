"""Saving, loading and building a :class:`~respgrid.mapper.ResponseGrid` from its arrays.

The persistence half of the response grid, kept apart so that ``mapper.py`` holds the
updates and the results: :meth:`GridPersistence.save` writes the full state through
:mod:`respgrid.state` (versioned, checksummed), :meth:`GridPersistence.load` reads it back,
:meth:`GridPersistence.from_layers` and :meth:`GridPersistence.state_arrays` move the stored
layers in and out (merging, checkpoints, fleet builds). ``ResponseGrid`` inherits them.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

import numpy as np
from numpy.typing import NDArray

from respgrid._version import __version__
from respgrid.errors import ConfigError, StateFormatError
from respgrid.fusion import FusionRule, Method, get_rule
from respgrid.grid import GridSpec
from respgrid.sonar import SonarModel
from respgrid.state import FORWARD_KIND, KIND_KEY, read_state, write_state

if TYPE_CHECKING:
    from collections.abc import Callable

__all__ = ["GridPersistence"]


class GridPersistence:
    """Mixin of :class:`~respgrid.mapper.ResponseGrid`: its state in and out of files and arrays.

    It relies on the grid's stored layers and settings, declared here for the type checker.
    """

    _rule: FusionRule
    _spec: GridSpec
    _sonar: SonarModel
    _n: int
    _a: NDArray[np.float32]
    _b: NDArray[np.float32]
    _coverage: NDArray[np.uint8]
    _hits: NDArray[np.uint32]
    _t_last: NDArray[np.float64]
    _has_coverage: bool
    _has_hits: bool
    _half_life: float | None
    _dirty: bool
    used: int
    skipped: int
    clipped: int
    time: float | None

    def __init__(self, *args: Any, **kwargs: Any) -> None:  # pragma: no cover - ResponseGrid's
        raise TypeError("GridPersistence is a mixin of ResponseGrid")

    if TYPE_CHECKING:
        occupancy: Callable[[], NDArray[np.float64]]

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write the full state and its metadata to a versioned, checksummed ``.npz``."""
        meta = {
            "respgrid_version": __version__,
            "method": self._rule.method.value,
            "directions": self._n,
            "grid": self._spec.to_dict(),
            "sonar": self._sonar.to_dict(),
            "counts": {"used": self.used, "skipped": self.skipped, "clipped": self.clipped},
            "time": self.time,
            "coverage": self._has_coverage,
            "hits": self._has_hits,
        }
        if self._half_life is not None:
            meta["half_life"] = self._half_life
        arrays: dict[str, NDArray[Any]] = {self._rule.stored[0]: self._a}
        if len(self._rule.stored) == 2:
            arrays[self._rule.stored[1]] = self._b
        arrays["occupancy"] = self.occupancy().astype(np.float32)
        if self._has_coverage:
            arrays["coverage_bits"] = self._coverage
        if self._has_hits:
            arrays["hits"] = self._hits
        if self._half_life is not None:
            arrays["t_last"] = self._t_last  # the lazy state as it is: values and their times
        return write_state(path, meta, arrays, overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> Self:
        """Read a state written by :meth:`save`."""
        meta, arrays = read_state(path)
        source = str(path)
        if meta.get(KIND_KEY) == FORWARD_KIND:
            raise StateFormatError(
                f"{source}: a forward map, not a response grid; read it with ForwardMap.load"
            )
        try:
            spec = GridSpec.from_dict(meta["grid"])
            sonar = SonarModel.from_dict(meta["sonar"])
            grid = cls(
                spec, sonar, method=meta["method"], directions=int(meta["directions"]),
                coverage=bool(meta["coverage"]), hits=bool(meta["hits"]),
                half_life=meta.get("half_life"),
            )  # fmt: skip
            counts = meta["counts"]
        except (KeyError, TypeError, ValueError) as exc:
            raise StateFormatError(f"{source}: incomplete or invalid metadata: {exc}") from None
        except ConfigError as exc:
            raise StateFormatError(f"{source}: invalid metadata: {exc}") from None
        expected: dict[str, tuple[int, ...]] = {name: grid._a.shape for name in grid._rule.stored}
        expected["occupancy"] = spec.shape
        if grid._has_coverage:
            expected["coverage_bits"] = grid._coverage.shape
        if grid._has_hits:
            expected["hits"] = spec.shape
        if grid._half_life is not None:
            expected["t_last"] = grid._a.shape
        for name, shape in expected.items():
            if name not in arrays or arrays[name].shape != shape:
                got = arrays[name].shape if name in arrays else "missing"
                raise StateFormatError(
                    f"{source}: array {name!r} should have shape {shape}, got {got}"
                )
        grid._a[...] = arrays[grid._rule.stored[0]]
        if len(grid._rule.stored) == 2:
            grid._b[...] = arrays[grid._rule.stored[1]]
        if grid._has_coverage:
            grid._coverage[...] = arrays["coverage_bits"]
        if grid._has_hits:
            grid._hits[...] = arrays["hits"]
        grid._dirty = True
        grid.used, grid.skipped, grid.clipped = (
            int(counts[k]) for k in ("used", "skipped", "clipped")
        )
        grid.time = None if meta.get("time") is None else float(meta["time"])
        if grid._half_life is not None:
            grid._t_last[...] = arrays["t_last"]
        return grid

    @classmethod
    def from_layers(
        cls, spec: GridSpec, sonar: SonarModel, method: str | Method,
        layers: dict[str, NDArray[Any]], *, time: float | None = None,
        half_life: float | None = None,
    ) -> Self:  # fmt: skip
        """A grid holding given state arrays (copied), e.g. a merge of maps (:mod:`respgrid.merge`).

        Parameters
        ----------
        spec, sonar, method
            As for the constructor.
        layers : dict of arrays
            The method's stored layers by name (``log_odds``; ``w_response`` and
            ``w_no_response``; ``ev_response`` and ``ev_no_response``), each float32-castable
            ``(n, rows, cols)``; ``n`` is taken from them. Optional: ``coverage_bits`` (uint8
            ``(ceil(n / 8), rows, cols)``, bit ``b & 7`` of byte ``b >> 3`` for bin ``b``) and
            ``hits`` (uint32 ``(rows, cols)``); the grid keeps the layers it is given. With
            ``half_life``: ``t_last``, the float64 reference time of each bin.
        time : float or None
            The grid's log time (:attr:`time`).
        half_life : float or None
            Forgetting half-life in seconds.

        Raises
        ------
        ConfigError
            A layer is missing, unknown or has the wrong shape.

        Examples
        --------
        >>> from respgrid import ResponseGrid
        >>> spec = GridSpec(resolution=0.1, shape=(2, 3))
        >>> w = np.zeros((4, 2, 3), dtype=np.float32)
        >>> w[1, 0, 2] = 3.0
        >>> grid = ResponseGrid.from_layers(
        ...     spec, SonarModel(), "dempster-shafer", {"w_response": w, "w_no_response": 0 * w}
        ... )
        >>> grid.directions, round(float(grid.occupancy()[0, 2]), 4)
        (4, 0.9502)
        """
        rule = get_rule(method)
        missing = [name for name in rule.stored if name not in layers]
        if missing:
            raise ConfigError(
                f"from_layers: {rule.method.value} needs layers {list(rule.stored)} "
                f"(missing {missing})"
            )
        allowed = {*rule.stored, "coverage_bits", "hits", "t_last"}
        unknown = sorted(set(layers) - allowed)
        if unknown:
            raise ConfigError(
                f"from_layers: unknown layers {unknown}; valid for {rule.method.value}: "
                f"{sorted(allowed)}"
            )
        first = np.asarray(layers[rule.stored[0]])
        n = int(first.shape[0]) if first.ndim == 3 else 0
        grid = cls(
            spec, sonar, rule.method, max(n, 1), coverage="coverage_bits" in layers,
            hits="hits" in layers, half_life=half_life,
        )  # fmt: skip
        expected: dict[str, tuple[int, ...]] = {name: grid._a.shape for name in rule.stored}
        expected["coverage_bits"] = grid._coverage.shape
        expected["hits"] = spec.shape
        expected["t_last"] = grid._a.shape
        if half_life is not None and "t_last" not in layers:
            raise ConfigError("from_layers: a grid with half_life needs the layer 't_last'")
        if half_life is None and "t_last" in layers:
            raise ConfigError("from_layers: layer 't_last' is given but half_life is None")
        for name, value in layers.items():
            shape = np.shape(value)
            if shape != expected[name]:
                raise ConfigError(
                    f"from_layers: layer {name!r} should have shape {expected[name]} "
                    f"(n = {n}, grid {spec.shape}), got {shape}"
                )
        grid._a[...] = layers[rule.stored[0]]
        if len(rule.stored) == 2:
            grid._b[...] = layers[rule.stored[1]]
        if "coverage_bits" in layers:
            grid._coverage[...] = layers["coverage_bits"]
        if "hits" in layers:
            grid._hits[...] = layers["hits"]
        if "t_last" in layers:
            grid._t_last[...] = layers["t_last"]
        grid.time = None if time is None else float(time)
        return grid

    def state_arrays(self) -> dict[str, NDArray[Any]]:
        """The stored state as :meth:`from_layers` takes it: copies, not decayed.

        The method's stored layers (float32 ``(n, rows, cols)``), then ``coverage_bits`` and
        ``hits`` when kept and, with forgetting, ``t_last`` (each bin's reference time: its
        value is as of that time, see :mod:`respgrid.fusion.forgetting`).
        """
        out: dict[str, NDArray[Any]] = {self._rule.stored[0]: self._a.copy()}
        if len(self._rule.stored) == 2:
            out[self._rule.stored[1]] = self._b.copy()
        if self._has_coverage:
            out["coverage_bits"] = self._coverage.copy()
        if self._has_hits:
            out["hits"] = self._hits.copy()
        if self._half_life is not None:
            out["t_last"] = self._t_last.copy()
        return out
