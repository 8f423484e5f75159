"""The paper's three fusion methods (section 3), as an enum plus a registry.

Each :class:`FusionRule` names the float32 layers a method stores per direction and how
many values per cell its state holds (section 5: ``n + 1`` for Bayes, ``2n + 1`` for the
other two, the ``+ 1`` being the cached occupancy).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from respgrid.errors import ConfigError
from respgrid.fusion import kernels

__all__ = ["REGISTRY", "FusionRule", "Method", "get_rule"]


class Method(enum.StrEnum):
    """The fusion methods; values are the names the API and CLI accept."""

    BAYES = "bayes"
    DEMPSTER_SHAFER = "dempster-shafer"
    WINNER_TAKE_ALL = "winner-take-all"


@dataclass(frozen=True, slots=True, kw_only=True)
class FusionRule:
    """What the mapper needs to know about one method."""

    method: Method
    code: int  # the kernel's method code
    stored: tuple[str, ...]  # names of the per-direction float32 layers
    description: str

    def values_per_cell(self, directions: int) -> int:
        """Float32 values per cell of the fusion state, the cached occupancy included."""
        return len(self.stored) * directions + 1


REGISTRY: dict[Method, FusionRule] = {
    Method.BAYES: FusionRule(
        method=Method.BAYES, code=kernels.BAYES, stored=("log_odds",),
        description="Bayesian response probabilities (eq. 7, 9, 10, 27)",
    ),
    Method.DEMPSTER_SHAFER: FusionRule(
        method=Method.DEMPSTER_SHAFER, code=kernels.DEMPSTER_SHAFER,
        stored=("w_response", "w_no_response"),
        description="Dempster-Shafer masses as summed weights of evidence (eq. 13, 18-20)",
    ),
    Method.WINNER_TAKE_ALL: FusionRule(
        method=Method.WINNER_TAKE_ALL, code=kernels.WINNER_TAKE_ALL,
        stored=("ev_response", "ev_no_response"),
        description="winner-take-all max-combined evidence in 1/m (eq. 21-25, 31)",
    ),
}  # fmt: skip


def get_rule(method: str | Method) -> FusionRule:
    """The rule for a method name; an unknown name lists the valid ones."""
    try:
        return REGISTRY[Method(method)]
    except ValueError:
        valid = ", ".join(repr(m.value) for m in Method)
        raise ConfigError(f"unknown method {method!r}; valid methods: {valid}") from None
