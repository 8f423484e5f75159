"""What each cell tells: coverage, dominant direction, specularity, conflict, readings, age.

A response grid holds ``n`` responses per cell; these layers say *why* a cell is dark.
All are ``(rows, cols)`` float64 (hit counts uint32), row 0 the lowest y, NaN where a
layer is undefined. ``r_b`` is the response of bin ``b``: ``p(R_b)`` (Bayes), ``m(R_b)``
(Dempster-Shafer) or ``Bel(R_b)`` in 1/m (winner-take-all, eq. 22), as of the grid's time.

- **coverage**: the share of the ``n`` bins some reading measured (the paper's "well
  measured" value, section 6; with forgetting each bin counts with the share of its evidence
  it keeps).
- **direction**, **strength**: the centre angle (radians, counter-clockwise from +x, map
  frame) of the bin with the strongest response, and that response ``max_b r_b``. NaN
  direction where no bin has a response above the no-information value (the eq. 9 prior
  for Bayes, 0 for the others).
- **specularity**: how much a cell's answer depends on the direction it is asked from, over
  its measured bins ``M`` (``m = |M| >= 2``), defined for occupied cells (occupancy above
  the method's occupied threshold, :class:`~respgrid.mapping.freespace.FreeSpaceThresholds`)::

      E = sum_{b in M} r_b / max_{b in M} r_b        (1 <= E <= m: answering directions)
      specularity = 1 - (E - 1) / (m - 1)

  1 when exactly one measured direction answers (a smooth wall seen head-on and from
  elsewhere), 0 when every measured direction answers equally (a corner, a pole).
  ``diagnose(grid, pool=k)`` first takes, per bin, the maximum response and the union of
  measured bins over the ``(2k + 1) x (2k + 1)`` cells around each cell (default ``k = 1``):
  a small object answers each direction in a slightly different cell (its front surface
  moves with the viewing direction), and pooling asks about the object rather than the
  cell (``docs/beyond-the-paper.md`` has the measurements).
- **conflict** (Dempster-Shafer only): ``kappa = (1 - e^-w_R)(1 - e^-w_N)`` of each bin
  (eq. 19, the conflict between all its evidence for and all against a response), and per
  cell its maximum over the bins.
- **hits**: readings whose cone touched the cell (the grid's ``hits=True`` layer).
- **age** (forgetting only): seconds since the cell's most recent update in any bin.

Examples
--------
>>> from respgrid.core.grid import GridSpec
>>> from respgrid.mapping.mapper import ResponseGrid
>>> grid = ResponseGrid(GridSpec(resolution=0.1, shape=(30, 30)), method="dempster-shafer",
...                     directions=8, hits=True)
>>> grid.update(0.55, 1.55, 0.0, 1.0)
>>> d = diagnose(grid)
>>> row, col = grid.spec.to_cell(1.55, 1.55)
>>> round(float(np.degrees(d.direction[row, col])), 1), int(d.hits[row, col])
(22.5, 1)
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TypeVar

import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import bin_centres
from respgrid.errors import ConfigError
from respgrid.fusion import Method
from respgrid.mapping.freespace import FreeSpaceThresholds
from respgrid.mapping.mapper import ResponseGrid

_T = TypeVar("_T", bound=np.generic)

__all__ = [
    "Diagnostics",
    "conflict",
    "diagnose",
    "dominant_direction",
    "measured_bins",
    "specularity",
]


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Diagnostics:
    """The diagnostic layers of one grid, each ``(rows, cols)``; see the module docstring.

    ``conflict`` is None unless the method is Dempster-Shafer, ``hits`` unless the grid
    counts hits, ``age`` unless it forgets.
    """

    method: Method
    coverage: NDArray[np.float64]
    measured: NDArray[np.int64]
    direction: NDArray[np.float64]
    strength: NDArray[np.float64]
    specularity: NDArray[np.float64]
    conflict: NDArray[np.float64] | None
    hits: NDArray[np.uint32] | None
    age: NDArray[np.float64] | None

    def layers(self) -> dict[str, NDArray[np.generic]]:
        """The defined layers by name: coverage, direction, strength, specularity, and conflict,
        hits and age where the grid has them."""
        out: dict[str, NDArray[np.generic]] = {
            "coverage": self.coverage,
            "direction": self.direction,
            "strength": self.strength,
            "specularity": self.specularity,
        }
        for name in ("conflict", "hits", "age"):
            value = getattr(self, name)
            if value is not None:
                out[name] = value
        return out


def measured_bins(grid: ResponseGrid) -> NDArray[np.bool_]:
    """Which bins of each cell some reading measured, ``(directions, rows, cols)``.

    From the coverage bits; a grid without them counts a bin as measured when its stored
    state differs from the initial one.

    Examples
    --------
    >>> from respgrid.core.grid import GridSpec
    >>> grid = ResponseGrid(GridSpec(resolution=0.1, shape=(30, 30)), directions=4)
    >>> grid.update(0.55, 1.55, 0.0, 1.0)
    >>> measured_bins(grid)[:, 15, 15].tolist()
    [True, False, False, False]
    """
    if grid.has_coverage:
        return grid.coverage_bits()
    state = grid.state_arrays()
    touched = np.zeros((grid.directions, *grid.spec.shape), dtype=bool)
    for name, initial in zip(grid.rule.stored, grid.rule.initial(grid.directions), strict=True):
        touched |= state[name] != np.float32(initial)
    return touched


def dominant_direction(grid: ResponseGrid) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """``(direction, strength)``: centre angle (rad) of the strongest bin and its response.

    Examples
    --------
    >>> from respgrid.core.grid import GridSpec
    >>> grid = ResponseGrid(GridSpec(resolution=0.1, shape=(30, 30)), directions=4)
    >>> grid.update(0.55, 1.55, 0.0, 1.0)
    >>> angle, strength = dominant_direction(grid)
    >>> row, col = grid.spec.to_cell(1.55, 1.55)
    >>> float(np.degrees(angle[row, col])), round(float(strength[row, col]), 3)
    (45.0, 0.782)
    """
    responses = grid.responses()
    strongest = np.argmax(responses, axis=0)
    strength = np.take_along_axis(responses, strongest[None], axis=0)[0]
    angle = bin_centres(grid.directions)[strongest]
    no_information = grid.rule.prior(grid.directions)
    angle = np.where(strength > no_information * (1 + 1e-6), angle, np.nan)
    return np.asarray(angle, dtype=np.float64), np.asarray(strength, dtype=np.float64)


def specularity(
    responses: NDArray[np.float64], measured: NDArray[np.bool_], occupied: NDArray[np.bool_]
) -> NDArray[np.float64]:
    """``1 - (E - 1) / (m - 1)`` with ``E = sum r_b / max r_b`` over the ``m`` measured bins.

    Parameters
    ----------
    responses : array, shape (n, rows, cols)
        Responses ``r_b >= 0`` per bin.
    measured : bool array, shape (n, rows, cols)
        The bins that count.
    occupied : bool array, shape (rows, cols)
        Where the layer is defined (with ``m >= 2`` and ``max r_b > 0``); NaN elsewhere.

    Examples
    --------
    >>> r = np.array([[[0.9, 0.8]], [[0.0, 0.8]], [[0.0, 0.8]]])   # 3 bins, 2 cells
    >>> specularity(r, np.ones_like(r, dtype=bool), np.ones((1, 2), dtype=bool)).tolist()
    [[1.0, 0.0]]
    """
    r = np.where(measured, responses, 0.0)
    m = measured.sum(axis=0)
    top = r.max(axis=0)
    ok = occupied & (m >= 2) & (top > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        effective = r.sum(axis=0) / top
        value = 1.0 - (effective - 1.0) / (m - 1)
    return np.asarray(np.where(ok, np.clip(value, 0.0, 1.0), np.nan), dtype=np.float64)


def conflict(grid: ResponseGrid, *, per_direction: bool = False) -> NDArray[np.float64]:
    """Dempster-Shafer conflict ``kappa`` (eq. 19): per cell the maximum over its bins, or
    ``(directions, rows, cols)`` with ``per_direction``.

    Raises
    ------
    ConfigError
        The grid's method is not Dempster-Shafer (only its masses have a conflict).

    Examples
    --------
    >>> from respgrid.core.grid import GridSpec
    >>> grid = ResponseGrid(GridSpec(resolution=0.1, shape=(30, 30)), method="dempster-shafer")
    >>> grid.update(0.55, 1.55, 0.0, 1.0)  # an echo at 1 m ...
    >>> grid.update(0.55, 1.55, 0.0, 2.0)  # ... then a pass through the same cell
    >>> row, col = grid.spec.to_cell(1.55, 1.55)
    >>> round(float(conflict(grid)[row, col]), 4)  # 0.95 for times 0.95 against
    0.9025
    """
    kappa = grid.rule.conflict(grid.layers())
    if kappa is None:
        raise ConfigError(
            f"conflict is defined for dempster-shafer grids only (this grid is {grid.method.value})"
        )
    return kappa if per_direction else np.asarray(kappa.max(axis=0), dtype=np.float64)


def _pool_max(a: NDArray[_T], k: int) -> NDArray[_T]:
    """Per-bin maximum over the ``(2k + 1)^2`` cells around each cell (edges padded with 0)."""
    if k == 0:
        return a
    _, rows, cols = a.shape
    padded = np.pad(a, ((0, 0), (k, k), (k, k)))
    out = a.copy()
    for dr in range(2 * k + 1):
        for dc in range(2 * k + 1):
            np.maximum(out, padded[:, dr : dr + rows, dc : dc + cols], out=out)
    return out


def _age(grid: ResponseGrid) -> NDArray[np.float64] | None:
    if grid.half_life is None:
        return None
    t_last = grid.state_arrays()["t_last"].max(axis=0)
    if grid.time is None:
        return np.full(grid.spec.shape, np.nan)
    with np.errstate(invalid="ignore"):
        age = grid.time - t_last
    return np.asarray(np.where(np.isfinite(age), age, np.nan), dtype=np.float64)


def diagnose(grid: ResponseGrid, *, pool: int = 1) -> Diagnostics:
    """Every diagnostic layer of ``grid`` (see the module docstring).

    ``pool`` (cells, >= 0) is the neighbourhood specularity looks at: default 1, the 3 x 3
    cells around each cell (the object rather than the cell; 0 for the cell alone).

    Raises
    ------
    ConfigError
        ``pool`` is not a whole number of cells >= 0.

    Examples
    --------
    >>> from respgrid.core.grid import GridSpec
    >>> grid = ResponseGrid(GridSpec(resolution=0.1, shape=(30, 30)), directions=8)
    >>> grid.update(0.55, 1.55, 0.0, 1.0)
    >>> d = diagnose(grid)
    >>> float(d.coverage[15, 15]), d.conflict is None
    (0.125, True)
    """
    if isinstance(pool, bool) or not isinstance(pool, int) or pool < 0:
        raise ConfigError(f"diagnose: pool must be a whole number of cells >= 0 (got {pool!r})")
    measured = measured_bins(grid)
    direction, strength = dominant_direction(grid)
    thresholds = FreeSpaceThresholds.for_method(grid.method)
    occupied = grid.occupancy() > thresholds.occupied
    coverage = grid.coverage() if grid.has_coverage else measured.mean(axis=0)
    return Diagnostics(
        method=grid.method,
        coverage=np.asarray(coverage, dtype=np.float64),
        measured=np.asarray(measured.sum(axis=0), dtype=np.int64),
        direction=direction,
        strength=strength,
        specularity=specularity(
            _pool_max(grid.responses(), pool), _pool_max(measured, pool), occupied
        ),
        conflict=conflict(grid) if grid.rule.has_conflict else None,
        hits=grid.hits() if grid.has_hits else None,
        age=_age(grid),
    )
