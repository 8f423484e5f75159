"""Method 3, winner-take-all (sections 3.3 and 4.3).

Evidence is ``1 / s`` (1/m) for the cell's distance ``s`` to the sensor: for a response
when the cell is on the arc (eq. 24), against one when it is in front (eq. 25, whose
"otherwise" is read as "in front", as the other two methods treat cells beyond ``r`` as
unmeasured; see docs/paper-notes.md). Evidence combines by ``max`` (eq. 23, 31);
belief is eq. 22 and occupancy eq. 21. Values are evidence in 1/m, not probabilities.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

__all__ = ["belief", "evidence_scale", "normalised", "occupancy"]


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
