"""Method 3, winner-take-all (sections 3.3 and 4.3).

Evidence is ``1 / s`` (1/m) for the cell's distance ``s`` to the sensor: for a response
when the cell is on the arc (eq. 24), against one when it is in front (eq. 25, whose
"otherwise" is read as "in front", as the other two methods treat cells beyond ``r`` as
unmeasured; see docs/paper-notes.md). Evidence combines by ``max`` (eq. 23, 31);
belief is eq. 22 and occupancy eq. 21. Values are evidence in 1/m, not probabilities.

:data:`RULE` is the method's :class:`~respgrid.fusion.rule.FusionRule`; the functions are
the equations it applies.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from respgrid.core.sonar import SonarModel
from respgrid.fusion import kernels
from respgrid.fusion.rule import FusionRule, Layers, Method

__all__ = ["RULE", "WinnerTakeAllRule", "belief", "evidence_scale", "normalised", "occupancy"]


def belief(
    ev_response: NDArray[np.float32], ev_no_response: NDArray[np.float32]
) -> NDArray[np.float64]:
    """Eq. 22: ``Bel(R) = Ev(R)`` where ``Ev(R) > Ev(not R)``, else 0; shape ``(n, rows, cols)``."""
    er = ev_response.astype(np.float64)
    return np.where(ev_response > ev_no_response, er, 0.0)


def occupancy(
    ev_response: NDArray[np.float32], ev_no_response: NDArray[np.float32]
) -> NDArray[np.float64]:
    """Eq. 21: ``Bel(O) = max_phi Bel(R_phi)`` in 1/m, shape ``(rows, cols)``."""
    return np.asarray(belief(ev_response, ev_no_response).max(axis=0), dtype=np.float64)


def evidence_scale(values: NDArray[np.float64] | NDArray[np.float32]) -> float:
    """The value that pictures and scores treat as "fully occupied": the 99.5th percentile of
    the positive evidence (1/m), so that a few cells very near the sensor do not wash out the
    rest; 1.0 when nothing is positive.

    Examples
    --------
    >>> evidence_scale(np.array([0.0, 0.0]))
    1.0
    """
    array = np.asarray(values, dtype=np.float64)
    positive = array[array > 0]
    return float(np.percentile(positive, 99.5)) if positive.size else 1.0


def normalised(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """Evidence divided by :func:`evidence_scale` and clipped to [0, 1]."""
    return np.asarray(np.clip(values / evidence_scale(values), 0.0, 1.0), dtype=np.float64)


class WinnerTakeAllRule(FusionRule):
    """Method 3: max-combined evidence in 1/m (eq. 21-25, 31), see the module docstring.

    The kernels compute the evidence ``1 / s`` of each cell themselves, so both deltas are 0.
    """

    __slots__ = ()

    method: ClassVar[Method] = Method.WINNER_TAKE_ALL
    code: ClassVar[int] = kernels.WINNER_TAKE_ALL
    stored: ClassVar[tuple[str, ...]] = ("ev_response", "ev_no_response")
    description: ClassVar[str] = "winner-take-all max-combined evidence in 1/m (eq. 21-25, 31)"
    label: ClassVar[str] = "Bel(O) / p99.5"
    # Bel(O) is 1/s of the winning echo: 0.2 /m is an echo from within 5 m.
    occupied_threshold: ClassVar[float] = 0.2
    free_threshold: ClassVar[float] = 0.05
    summary_threshold: ClassVar[float] = 0.0
    no_evidence: ClassVar[float] = 0.0
    measured_from_values: ClassVar[bool] = True

    def front_delta(self, sonar: SonarModel) -> float:
        """0: the kernels compute the evidence against a response (eq. 25) per cell."""
        return 0.0

    def arc_delta(self, p_echo: NDArray[np.float64]) -> NDArray[np.float64]:
        """0: the kernels compute the evidence for a response (eq. 24) per cell."""
        return np.zeros_like(p_echo)

    def measured(self, layers: Layers) -> NDArray[np.bool_]:
        """A bin holds evidence once a reading updated it: the evidence starts at 0 and an
        update keeps the larger of it and ``1 / s > 0`` (eq. 24-25, 31)."""
        return np.asarray((layers["ev_response"] > 0) | (layers["ev_no_response"] > 0))

    def marks(self, front: float, arc: float) -> bool:
        """Always: the kernels' evidence ``1 / s`` is positive whatever the deltas."""
        return True

    def occupancy(self, layers: Layers) -> NDArray[np.float64]:
        """Eq. 21, see :func:`occupancy`."""
        return occupancy(layers["ev_response"], layers["ev_no_response"])

    def responses(self, layers: Layers) -> NDArray[np.float64]:
        """Eq. 22, see :func:`belief`."""
        return belief(layers["ev_response"], layers["ev_no_response"])

    def merge_start(self, shape: tuple[int, ...]) -> NDArray[np.float64]:
        """``-inf``: evidence combines by ``max`` (eq. 23, 31)."""
        return np.full(shape, -np.inf)

    def merge_into(self, acc: NDArray[np.float64], part: NDArray[np.float64]) -> None:
        """``max`` in place (eq. 23, 31)."""
        np.maximum(acc, part, out=acc)

    def merge_end(self, acc: NDArray[np.float64]) -> NDArray[np.float64]:
        """Cells no grid covered hold no evidence: 0."""
        acc[np.isinf(acc)] = 0.0
        return acc

    def as_probability(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """Evidence scaled by :func:`normalised`, mapped to [0.5, 1]."""
        return np.asarray(0.5 + 0.5 * normalised(values), dtype=np.float64)

    def display_values(self, occupancy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Evidence divided by its 99.5th percentile, see :func:`normalised`."""
        return normalised(occupancy)

    def image_values(self, occupancy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Evidence divided by its maximum (unchanged when nothing is positive)."""
        top = float(occupancy.max())
        return occupancy / top if top > 0 else occupancy

    def strength_scale(self, strength: NDArray[np.float64]) -> float:
        """The 99.5th percentile of the positive strengths, see :func:`evidence_scale`."""
        return evidence_scale(strength)

    def summary(self, occupancy: NDArray[np.float64]) -> str:
        """The cells with any belief and the largest, in 1/m."""
        occupied = int(np.sum(occupancy > self.summary_threshold))
        return f"{occupied} cells with belief > 0 (max {occupancy.max():.3g} 1/m)"


RULE = WinnerTakeAllRule()
