"""Free space from a response grid, as the paper's conclusion proposes (section 6).

The response grid asserts occupancy, never emptiness: a cell that no reading answered from may
still hold a surface that faces away. The paper suggests a per-cell value of how *well measured*
a cell is, one when measured from every direction and zero when never measured; that value is
:meth:`respgrid.ResponseGrid.coverage` (the share of the cell's ``n`` direction bins that some
reading measured, in front of its range or on its arc). From it and the occupancy:

- **occupied**: ``occupancy > occupied``;
- **free**: not occupied, ``occupancy < free`` and ``coverage >= coverage`` (well measured);
- **unknown**: every other cell.

Occupancy means ``p(O)`` (Bayes, eq. 7), ``Sup(O)`` (Dempster-Shafer, eq. 13) or ``Bel(O)`` in
1/m (winner-take-all, eq. 21), so the occupancy thresholds depend on the method; the defaults
are the rule's (:attr:`respgrid.fusion.FusionRule.occupied_threshold` and ``free_threshold``),
given by :meth:`FreeSpaceThresholds.for_method` and in ``docs/real-logs.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.errors import ConfigError
from respgrid.fusion import Method, rule_for

__all__ = ["CellClasses", "FreeSpaceThresholds", "classify"]

# The forward map's (occupied, free) defaults (see FreeSpaceThresholds.for_method).
_FORWARD = "forward"
_FORWARD_THRESHOLDS = (0.5, 0.1)


@dataclass(frozen=True, slots=True, kw_only=True)
class FreeSpaceThresholds:
    """Thresholds of the free / occupied / unknown classification.

    Parameters
    ----------
    occupied : float
        A cell with ``occupancy > occupied`` is occupied. Default 0.65.
    free : float
        A well-measured cell with ``occupancy < free`` is free. Default 0.5 (Bayes prior).
    coverage : float
        A cell is well measured when ``coverage >= coverage``, in ``(0, 1]``. Default 0.25:
        two of eight direction bins, i.e. measured from two directions at least.

    Examples
    --------
    >>> FreeSpaceThresholds.for_method("winner-take-all")
    FreeSpaceThresholds(occupied=0.2, free=0.05, coverage=0.25)
    """

    occupied: float = 0.65
    free: float = 0.5
    coverage: float = 0.25

    def __post_init__(self) -> None:
        for name in ("occupied", "free", "coverage"):
            value = getattr(self, name)
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
            ):
                raise ConfigError(
                    f"free-space threshold {name} must be a finite number (got {value!r})"
                )
        if self.free > self.occupied:
            raise ConfigError(
                f"free-space thresholds: free ({self.free}) must not exceed "
                f"occupied ({self.occupied})"
            )
        if not 0.0 < self.coverage <= 1.0:
            raise ConfigError(
                f"free-space coverage threshold must be in (0, 1] (got {self.coverage})"
            )

    @classmethod
    def for_method(
        cls,
        method: str | Method,
        *,
        occupied: float | None = None,
        free: float | None = None,
        coverage: float | None = None,
    ) -> FreeSpaceThresholds:
        """The default thresholds for a fusion method (its value), with any of them replaced.

        ``"forward"`` (the forward map, respgrid.forward) is taken too: its p(occupied) is a
        posterior (prior 0.5, ``ForwardOptions.prior``): above 0.5 the map holds a surface more
        likely than not; below 0.1 the readings cleared it.
        """
        if method == _FORWARD:
            default_occupied, default_free = _FORWARD_THRESHOLDS
        elif method not in tuple(Method):
            valid = ", ".join(repr(m.value) for m in Method)
            raise ConfigError(f"method must be one of {valid} (got {method!r})")
        else:
            rule = rule_for(method)
            default_occupied, default_free = rule.occupied_threshold, rule.free_threshold
        return cls(
            occupied=default_occupied if occupied is None else occupied,
            free=default_free if free is None else free,
            coverage=0.25 if coverage is None else coverage,
        )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class CellClasses:
    """Boolean masks ``(rows, cols)``, row 0 = lowest y; exactly one holds in each cell."""

    occupied: NDArray[np.bool_]
    free: NDArray[np.bool_]
    unknown: NDArray[np.bool_]


def classify(
    occupancy: ArrayLike, coverage: ArrayLike, thresholds: FreeSpaceThresholds | None = None
) -> CellClasses:
    """Split cells into occupied, free and unknown.

    Parameters
    ----------
    occupancy : array, shape (rows, cols)
        :meth:`ResponseGrid.occupancy`.
    coverage : array, shape (rows, cols)
        :meth:`ResponseGrid.coverage`, in [0, 1].
    thresholds : FreeSpaceThresholds, optional
        Default ``FreeSpaceThresholds()`` (the Bayes defaults).

    Returns
    -------
    CellClasses

    Examples
    --------
    >>> c = classify([[0.9, 0.3, 0.3, 0.55]], [[0.0, 0.5, 0.125, 0.5]])
    >>> c.occupied.tolist(), c.free.tolist(), c.unknown.tolist()
    ([[True, False, False, False]], [[False, True, False, False]], [[False, False, True, True]])
    """
    th = FreeSpaceThresholds() if thresholds is None else thresholds
    occ = np.asarray(occupancy, dtype=np.float64)
    cov = np.asarray(coverage, dtype=np.float64)
    if occ.ndim != 2 or occ.shape != cov.shape:
        raise ConfigError(
            "occupancy and coverage must be 2-D arrays of one shape "
            f"(got {occ.shape} and {cov.shape})"
        )
    occupied = occ > th.occupied
    free = ~occupied & (occ < th.free) & (cov >= th.coverage)
    return CellClasses(occupied=occupied, free=free, unknown=~(occupied | free))


def check_threshold_range(method: str, thresholds: FreeSpaceThresholds, min_range: float) -> None:
    """Refuse thresholds outside the range of ``method``'s occupancy (no cell could pass them).

    Bayes and Dempster-Shafer occupancies are probabilities or beliefs in [0, 1];
    winner-take-all's is a response in 1/m, in (0, 1/min_range] (eq. 24-25: ``1 / s`` with
    ``s >= min_range``).

    Raises
    ------
    ConfigError
        The occupied or free threshold is outside the range.

    Examples
    --------
    >>> check_threshold_range("bayes", FreeSpaceThresholds(occupied=2.0, free=0.5), 0.1)
    Traceback (most recent call last):
    ...
    respgrid.errors.ConfigError: occupied threshold 2 is outside [0, 1], the range of bayes ...
    """
    key = str(getattr(method, "value", method))
    for name in ("occupied", "free"):
        value = getattr(thresholds, name)
        if key == "winner-take-all":
            top = 1.0 / min_range if min_range > 0 else math.inf
            ok, span = 0.0 < value <= top, f"(0, 1/min_range] = (0, {top:g}] 1/m"
        else:
            ok, span = 0.0 <= value <= 1.0, "[0, 1]"
        if not ok:
            raise ConfigError(
                f"{name} threshold {value:g} is outside {span}, the range of {key} occupancy: "
                "no cell could pass it"
            )


def occupied_summary(method: str, occupancy: ArrayLike) -> str:
    """How many cells the export calls occupied, and by which threshold (for summaries).

    Examples
    --------
    >>> occupied_summary("bayes", [[0.9, 0.6], [0.1, 0.7]])
    '2 cells above 0.65 (the occupied threshold of export)'
    """
    th = FreeSpaceThresholds.for_method(method)
    values = np.asarray(occupancy)
    count = int(np.count_nonzero(values > th.occupied))
    unit = " 1/m" if str(getattr(method, "value", method)) == "winner-take-all" else ""
    return f"{count} cells above {th.occupied:g}{unit} (the occupied threshold of export)"
