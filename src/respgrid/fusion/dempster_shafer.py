"""Method 2, Dempster-Shafer (sections 3.2 and 4.2), kept as summed weights of evidence.

Every reading's mass distribution (eq. 20) supports ``R`` alone or ``not R`` alone: it is
a *simple support function* with weight ``w = -ln(1 - m)``. Under Dempster's rule
(eq. 18-19) simple supports for the same proposition combine by adding their weights, so
per direction two sums hold the whole history:

- ``w_response  = -sum ln(1 - m(R | r))``   (arc readings, ``m = min(alpha / r, cap)``);
- ``w_no_response = -sum ln(1 - m(not R | r))`` (readings with the cell in front, ``m = 0.95``).

Combining the two aggregates by eq. 18 gives, with ``u = exp(-w_response)`` and
``v = exp(-w_no_response)`` and ``K = 1 - (1 - u)(1 - v)`` (one minus the conflict
``kappa``)::

    m(R) = (1 - u) v / K,   m(not R) = u (1 - v) / K,   m(R or not R) = u v / K.

This is Dempster's rule exactly, independent of the order of readings, free of the
locking that float32 masses updated one by one suffer, and merges by addition. The
printed eq. 29 divides by ``kappa`` instead of ``1 - kappa`` (see docs/paper-notes.md).

Occupancy is eq. 13: ``Sup(O) = 1 - prod_phi (1 - m(R_phi))``.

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

__all__ = ["RULE", "DempsterShaferRule", "conflict", "masses", "occupancy", "weight"]


def weight(mass: float | NDArray[np.float64]) -> NDArray[np.float64]:
    """Weight of evidence ``-ln(1 - m)`` of a simple support function of mass ``m``."""
    return -np.log1p(-np.asarray(mass, dtype=np.float64))


def masses(
    w_response: NDArray[np.float32], w_no_response: NDArray[np.float32]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``(m(R), m(not R), m(R or not R))`` from the summed weights, each float64.

    Computed relative to ``s = min(w_R, w_N)`` so that nothing underflows to 0 / 0 when
    both weights are large: with ``u' = exp(-(w_R - s))`` and ``v' = exp(-(w_N - s))``
    (one of them is 1) the common factor ``exp(-s)`` cancels from every ratio.
    """
    wr = w_response.astype(np.float64)
    wn = w_no_response.astype(np.float64)
    s = np.minimum(wr, wn)
    us = np.exp(-(wr - s))
    vs = np.exp(-(wn - s))
    e = np.exp(-s)
    one_minus_u = -np.expm1(-wr)
    one_minus_v = -np.expm1(-wn)
    denom = us + vs - e * us * vs  # K / exp(-s), >= 1 since max(us, vs) == 1
    m_r = one_minus_u * vs / denom
    m_n = us * one_minus_v / denom
    m_theta = e * us * vs / denom
    return m_r, m_n, m_theta


def conflict(
    w_response: NDArray[np.float32], w_no_response: NDArray[np.float32]
) -> NDArray[np.float64]:
    """``kappa`` of combining the two aggregates: ``(1 - u)(1 - v)``, eq. 19."""
    return (-np.expm1(-w_response.astype(np.float64))) * (
        -np.expm1(-w_no_response.astype(np.float64))
    )


def occupancy(
    w_response: NDArray[np.float32], w_no_response: NDArray[np.float32]
) -> NDArray[np.float64]:
    """Eq. 13, ``Sup(O) = 1 - prod_phi (1 - m(R_phi))``, shape ``(rows, cols)``."""
    m_r, _, _ = masses(w_response, w_no_response)
    return np.asarray(1.0 - np.prod(1.0 - m_r, axis=0), dtype=np.float64)


class DempsterShaferRule(FusionRule):
    """Method 2: summed weights of evidence (eq. 13, 18-20), see the module docstring."""

    __slots__ = ()

    method: ClassVar[Method] = Method.DEMPSTER_SHAFER
    code: ClassVar[int] = kernels.DEMPSTER_SHAFER
    stored: ClassVar[tuple[str, ...]] = ("w_response", "w_no_response")
    description: ClassVar[str] = (
        "Dempster-Shafer masses as summed weights of evidence (eq. 13, 18-20)"
    )
    label: ClassVar[str] = "Sup(O)"
    # Sup(O) is 0 without response mass: anything below 0.2 has little support.
    occupied_threshold: ClassVar[float] = 0.65
    free_threshold: ClassVar[float] = 0.2
    summary_threshold: ClassVar[float] = 0.3
    no_evidence: ClassVar[float] = 0.0
    has_conflict: ClassVar[bool] = True
    measured_from_values: ClassVar[bool] = True

    def front_delta(self, sonar: SonarModel) -> float:
        """Eq. 20 as a weight of evidence against a response: ``-ln(1 - m_front)``."""
        return float(weight(sonar.m_front))

    def arc_delta(self, p_echo: NDArray[np.float64]) -> NDArray[np.float64]:
        """Eq. 20 as a weight of evidence for a response: ``-ln(1 - min(alpha / r, cap))``."""
        return weight(p_echo)

    def measured(self, layers: Layers) -> NDArray[np.bool_]:
        """A bin holds weight once a reading updated it: the weights start at 0 and every
        update adds a positive one (while :meth:`marks` holds), front to ``w_no_response``,
        arc to ``w_response``."""
        return np.asarray((layers["w_response"] > 0) | (layers["w_no_response"] > 0))

    def marks(self, front: float, arc: float) -> bool:
        """Both weights positive once rounded to float32, as the kernels add them."""
        return bool(np.float32(front) > 0 and np.float32(arc) > 0)

    def occupancy(self, layers: Layers) -> NDArray[np.float64]:
        """Eq. 13, see :func:`occupancy`."""
        return occupancy(layers["w_response"], layers["w_no_response"])

    def responses(self, layers: Layers) -> NDArray[np.float64]:
        """``m(R_phi)`` per direction, see :func:`masses`."""
        return masses(layers["w_response"], layers["w_no_response"])[0]

    def derived_layers(self, layers: Layers) -> dict[str, NDArray[np.float64]]:
        """``m_response`` and ``m_no_response``, see :func:`masses`."""
        m_r, m_n, _ = masses(layers["w_response"], layers["w_no_response"])
        return {"m_response": m_r, "m_no_response": m_n}

    def conflict(self, layers: Layers) -> NDArray[np.float64] | None:
        """Eq. 19, see :func:`conflict`."""
        return conflict(layers["w_response"], layers["w_no_response"])


RULE = DempsterShaferRule()
