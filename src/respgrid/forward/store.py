"""Forward maps on disk: the state file format (:mod:`respgrid.store.state`) with its own kind.

A forward map's state file is a ``respgrid-state`` file whose metadata says ``"kind":
"forward-map"``; it holds ``probability`` (float64 ``(rows, cols)``: the map's p(occupied)),
``posterior`` (the same, the EM's before the rank fusion; only in fused maps, from the
sixth version on), ``orientation`` (float32 ``(K + 1, rows, cols)``) and ``coverage_bits``
(uint8 ``(rows, cols)``), and in its metadata the grid, the sonar model, the options, the
seed and the fit report.
:meth:`respgrid.ResponseGrid.load` refuses such a file and names :meth:`ForwardMap.load`.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from numpy.typing import NDArray

from respgrid.errors import StateFormatError
from respgrid.forward.model import FitReport, ForwardOptions
from respgrid.store.state import FORWARD_KIND, KIND_KEY, read_state, write_state

__all__ = ["is_forward_state", "options_to_dict", "read_forward", "report_to_dict", "write_forward"]


def options_to_dict(options: ForwardOptions) -> dict[str, Any]:
    """JSON-ready options (``ForwardOptions(**d)`` rebuilds them)."""
    return asdict(options)


def report_to_dict(report: FitReport) -> dict[str, Any]:
    """JSON-ready fit report (``FitReport(**d)`` rebuilds it, the log-likelihoods as a tuple)."""
    out = asdict(report)
    out["log_likelihood"] = list(report.log_likelihood)
    return out


def write_forward(
    path: str | Path,
    meta: dict[str, Any],
    arrays: dict[str, NDArray[Any]],
    *,
    overwrite: bool = False,
) -> Path:
    """Write a forward map's ``meta`` and ``arrays`` as a state file of kind ``forward-map``."""
    return write_state(path, {**meta, KIND_KEY: FORWARD_KIND}, arrays, overwrite=overwrite)


def read_forward(path: str | Path) -> tuple[dict[str, Any], dict[str, NDArray[Any]]]:
    """Read a state file that must be of kind ``forward-map``.

    Raises
    ------
    StateFormatError
        Not a state file, or a state file of another kind (a response grid's).
    """
    meta, arrays = read_state(path)
    if meta.get(KIND_KEY) != FORWARD_KIND:
        raise StateFormatError(
            f"{path}: not a forward map (a response grid's state file); "
            "read it with ResponseGrid.load"
        )
    return meta, arrays


def is_forward_state(path: str | Path) -> bool:
    """Whether ``path`` is a readable state file of kind ``forward-map`` (reads the file)."""
    meta, _ = read_state(path)
    return bool(meta.get(KIND_KEY) == FORWARD_KIND)
