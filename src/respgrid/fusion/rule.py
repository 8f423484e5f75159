"""What a fusion rule is: the :class:`Method` names and the :class:`FusionRule` interface.

Each of the paper's three methods is one :class:`FusionRule` object (in
:mod:`~respgrid.fusion.bayes`, :mod:`~respgrid.fusion.dempster_shafer` and
:mod:`~respgrid.fusion.winner_take_all`; :mod:`~respgrid.fusion.registry` finds them by
name). The object carries everything above the kernels that differs between methods:

- its state: the names of the float32 layers stored per direction bin and their values
  before any reading (:meth:`FusionRule.initial`);
- what a reading adds: the front and arc deltas the kernels consume;
- what the state means: occupancy and per-direction responses (eq. 7, 13, 21), the
  response of a bin nothing measured (:meth:`FusionRule.prior`);
- how two states combine (:meth:`FusionRule.merge_start` ... :meth:`FusionRule.merge_end`);
- how its values are thresholded, scored and drawn.

The kernels do not see the object: they switch on its integer :attr:`FusionRule.code`.

Rules hold no per-grid data: one instance per method, shared by every grid.
"""

from __future__ import annotations

import abc
import enum
from collections.abc import Mapping
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from respgrid.core.sonar import SonarModel

__all__ = ["FusionRule", "Layers", "Method"]

# The stored float32 layers of one grid by name (``FusionRule.stored``), each
# ``(directions, rows, cols)``.
Layers = Mapping[str, NDArray[np.float32]]


class Method(enum.StrEnum):
    """The fusion methods; values are the names the API and CLI accept."""

    BAYES = "bayes"
    DEMPSTER_SHAFER = "dempster-shafer"
    WINNER_TAKE_ALL = "winner-take-all"


class FusionRule(abc.ABC):
    """One fusion method's behaviour; see the module docstring.

    Class attributes
    ----------------
    method : Method
        The method this rule implements.
    code : int
        The kernels' method code (:data:`respgrid.fusion.kernels.BAYES`, ...).
    stored : tuple of str
        Names of the per-direction float32 layers, in the kernels' order ``(a, b)``.
    description : str
        One line naming the equations.
    label : str
        What a picture of :meth:`display_values` shows (a colour bar's label).
    occupied_threshold, free_threshold : float
        The default free-space thresholds (``mapping.freespace.FreeSpaceThresholds``):
        occupancy above the first is occupied, below the second (and well measured) free.
    summary_threshold : float
        The occupancy a one-line summary counts cells above (:meth:`summary`).
    no_evidence : float
        The occupancy of a cell with no evidence of a response.
    has_conflict : bool
        Whether the rule's masses have a conflict (eq. 19), see :meth:`conflict`.
    measured_from_values : bool
        Whether :meth:`measured` tells from the values which bins were measured, so that a
        grid need not keep coverage bits while it updates (Bayes: no, log-odds can sum back
        to the prior).
    """

    __slots__ = ()

    method: ClassVar[Method]
    code: ClassVar[int]
    stored: ClassVar[tuple[str, ...]]
    description: ClassVar[str]
    label: ClassVar[str]
    occupied_threshold: ClassVar[float]
    free_threshold: ClassVar[float]
    summary_threshold: ClassVar[float]
    no_evidence: ClassVar[float]
    has_conflict: ClassVar[bool] = False
    measured_from_values: ClassVar[bool] = False

    def __repr__(self) -> str:
        return f"{type(self).__name__}(method={self.method.value!r}, code={self.code})"

    # -- state ---------------------------------------------------------------------------

    def values_per_cell(self, directions: int) -> int:
        """Float32 values per cell of the fusion state, the cached occupancy included
        (section 5: ``n + 1`` for Bayes, ``2n + 1`` for the other two)."""
        return len(self.stored) * directions + 1

    def initial(self, directions: int) -> tuple[float, ...]:
        """The float32 value of each stored layer before any reading (the value forgetting
        decays toward), as Python floats; 0 unless a rule says otherwise."""
        return (0.0,) * len(self.stored)

    def prior(self, directions: int) -> float:
        """The response of a bin no reading measured; 0 unless a rule says otherwise."""
        return 0.0

    # -- what a reading adds -------------------------------------------------------------

    @abc.abstractmethod
    def front_delta(self, sonar: SonarModel) -> float:
        """What a reading adds to a bin in front of its range (the kernels' front value)."""

    @abc.abstractmethod
    def arc_delta(self, p_echo: NDArray[np.float64]) -> NDArray[np.float64]:
        """What a reading adds to a bin on its arc, from ``min(alpha / r, cap)``."""

    # -- which bins were measured --------------------------------------------------------

    def measured(self, layers: Layers) -> NDArray[np.bool_]:
        """Which bins some reading has updated, read from the stored values alone,
        ``(directions, rows, cols)``, for a rule with :attr:`measured_from_values`. Holds
        while every update has left a mark (:meth:`marks`), without forgetting."""
        raise NotImplementedError(f"{self.method.value}: the values do not tell what was measured")

    def marks(self, front: float, arc: float) -> bool:
        """Whether updates whose smallest front delta is ``front`` and smallest arc delta
        (echo readings) ``arc`` all leave a value :meth:`measured` reads as measured."""
        return False

    # -- what the state means ------------------------------------------------------------

    @abc.abstractmethod
    def occupancy(self, layers: Layers) -> NDArray[np.float64]:
        """Cell occupancy from the stored layers, ``(rows, cols)`` float64."""

    @abc.abstractmethod
    def responses(self, layers: Layers) -> NDArray[np.float64]:
        """Per-direction responses from the stored layers, ``(directions, rows, cols)``."""

    def derived_layers(self, layers: Layers) -> dict[str, NDArray[np.float64]]:
        """Layers computed from the stored ones that :meth:`ResponseGrid.layers` adds; none
        unless a rule says otherwise."""
        return {}

    def conflict(self, layers: Layers) -> NDArray[np.float64] | None:
        """The conflict ``kappa`` of each bin (eq. 19), or None for a rule without one."""
        return None

    # -- merging: each stored layer minus its initial value, combined over the grids ----

    def merge_start(self, shape: tuple[int, ...]) -> NDArray[np.float64]:
        """The accumulator of a merge before any grid: 0 (evidence adds)."""
        return np.full(shape, 0.0)

    def merge_into(self, acc: NDArray[np.float64], part: NDArray[np.float64]) -> None:
        """Combine one grid's contribution into ``acc`` in place: addition."""
        acc += part

    def merge_end(self, acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """The accumulator once every grid is in: as it is."""
        return acc

    # -- values for people: thresholds, scores, pictures ---------------------------------

    def as_probability(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Occupancy read as a probability of occupancy for the match score."""
        return np.asarray(0.5 + 0.5 * np.clip(values, 0.0, 1.0), dtype=np.float64)

    def display_values(self, occupancy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Occupancy mapped to [0, 1] for a picture (1 = occupied)."""
        return np.asarray(np.clip(occupancy, 0.0, 1.0), dtype=np.float64)

    def image_values(self, occupancy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Occupancy as an exported image scales it (before clipping to [0, 1])."""
        return occupancy

    def strength_scale(self, strength: NDArray[np.float64]) -> float:
        """The response strength drawn as full saturation: 1."""
        return 1.0

    def summary(self, occupancy: NDArray[np.float64]) -> str:
        """One line on a map's occupied cells, for the CLI's summary."""
        threshold = self.summary_threshold
        return f"{int(np.sum(occupancy > threshold))} cells above {threshold}"
