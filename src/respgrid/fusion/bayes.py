"""Method 1, Bayesian (sections 3.1 and 4.1), kept as per-direction log-odds.

Eq. 27 multiplies the odds of ``R_theta`` by ``v / (1 - v)`` with ``v = p(r | R_theta)``
(eq. 10), so the log-odds gain ``logit(v)`` per reading: the same numbers as eq. 27, but
a probability never sticks at exactly 0 or 1 and two maps merge by addition.

- prior, eq. 9 / 26: ``p(R) = 1 - 0.5 ** (1 / n)``, so that ``p(O) = 0.5`` with no readings;
- update, eq. 27: ``log_odds += logit(0.05)`` in front, ``logit(min(alpha / r, cap))`` on the
  arc, nothing beyond (``p(r | R) = 0.5`` is the identity of eq. 27);
- occupancy, eq. 7: ``p(O) = 1 - prod(1 - p(R_phi))``.

With ``n = 1`` the prior is 0.5 and this is the classic Elfes/Moravec occupancy grid.

:data:`RULE` is the method's :class:`~respgrid.fusion.rule.FusionRule`; the functions are
the equations it applies.
"""

from __future__ import annotations

import math
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from respgrid.core.sonar import SonarModel
from respgrid.fusion import kernels
from respgrid.fusion.rule import FusionRule, Layers, Method

__all__ = [
    "RULE",
    "BayesRule",
    "logit",
    "occupancy",
    "prior_log_odds",
    "prior_probability",
    "responses",
]


def logit(p: float | NDArray[np.float64]) -> NDArray[np.float64]:
    """``ln(p / (1 - p))``."""
    p = np.asarray(p, dtype=np.float64)
    return np.log(p) - np.log1p(-p)


def prior_probability(directions: int) -> float:
    """Eq. 9: ``1 - 0.5 ** (1 / n)``."""
    return float(1.0 - 0.5 ** (1.0 / directions))


def prior_log_odds(directions: int) -> float:
    """The log-odds of the eq. 9 prior."""
    p = prior_probability(directions)
    return math.log(p) - math.log1p(-p)


def _log_one_minus_p(log_odds: NDArray[np.float32]) -> NDArray[np.float64]:
    # ln(1 - sigmoid(l)) = -softplus(l), computed without overflow for large |l|.
    lo = log_odds.astype(np.float64)
    return -(np.maximum(lo, 0.0) + np.log1p(np.exp(-np.abs(lo))))


def responses(log_odds: NDArray[np.float32]) -> NDArray[np.float64]:
    """``p(R_phi)`` per direction, shape ``(n, rows, cols)``."""
    lo = log_odds.astype(np.float64)
    return 0.5 * (1.0 + np.tanh(0.5 * lo))


def occupancy(log_odds: NDArray[np.float32]) -> NDArray[np.float64]:
    """Eq. 7, ``p(O) = 1 - prod_phi (1 - p(R_phi))``, shape ``(rows, cols)``.

    Cells whose every bin still holds the prior are exactly 0.5 (eq. 9 makes them so;
    float32 rounding of the stored prior would otherwise give 0.5 +- 1e-7).
    """
    n = log_odds.shape[0]
    q = _log_one_minus_p(log_odds).sum(axis=0)
    p = -np.expm1(q)
    untouched = np.all(log_odds == np.float32(prior_log_odds(n)), axis=0)
    p[untouched] = 0.5
    return np.asarray(p, dtype=np.float64)


class BayesRule(FusionRule):
    """Method 1: per-direction log-odds (eq. 7, 9, 10, 27), see the module docstring."""

    __slots__ = ()

    method: ClassVar[Method] = Method.BAYES
    code: ClassVar[int] = kernels.BAYES
    stored: ClassVar[tuple[str, ...]] = ("log_odds",)
    description: ClassVar[str] = "Bayesian response probabilities (eq. 7, 9, 10, 27)"
    label: ClassVar[str] = "p(O)"
    # 0.65 matches map_server's occupied_thresh; 0.5 is the no-information p(O) of eq. 26, so
    # a cell below it has evidence against every response measured.
    occupied_threshold: ClassVar[float] = 0.65
    free_threshold: ClassVar[float] = 0.5
    summary_threshold: ClassVar[float] = 0.5
    no_evidence: ClassVar[float] = 0.5

    def initial(self, directions: int) -> tuple[float, ...]:
        """The eq. 9 prior's log-odds, rounded to float32 as the layer stores it."""
        return (float(np.float32(prior_log_odds(directions))),)

    def prior(self, directions: int) -> float:
        """Eq. 9: ``p(R) = 1 - 0.5 ** (1 / n)``."""
        return prior_probability(directions)

    def front_delta(self, sonar: SonarModel) -> float:
        """Eq. 27 in log-odds form: ``logit(p_front)``."""
        return float(logit(sonar.p_front))

    def arc_delta(self, p_echo: NDArray[np.float64]) -> NDArray[np.float64]:
        """Eq. 27 in log-odds form: ``logit(min(alpha / r, cap))``."""
        return logit(p_echo)

    def occupancy(self, layers: Layers) -> NDArray[np.float64]:
        """Eq. 7, see :func:`occupancy`."""
        return occupancy(layers["log_odds"])

    def responses(self, layers: Layers) -> NDArray[np.float64]:
        """``p(R_phi)``, see :func:`responses`."""
        return responses(layers["log_odds"])

    def as_probability(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        """``p(O)`` is one already (clipped to [0, 1])."""
        return np.asarray(np.clip(values, 0.0, 1.0), dtype=np.float64)


RULE = BayesRule()
