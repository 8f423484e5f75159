"""The fusion rules by method: :data:`REGISTRY` and :func:`rule_for`.

Everything above the kernels asks a method's rule object (:class:`~respgrid.fusion.rule.FusionRule`)
instead of switching on the method; an unknown name fails with the list of valid ones.

Examples
--------
>>> rule_for("dempster-shafer").stored
('w_response', 'w_no_response')
>>> rule_for(Method.BAYES).values_per_cell(8)
9
"""

from __future__ import annotations

from respgrid.errors import ConfigError
from respgrid.fusion import bayes, dempster_shafer, winner_take_all
from respgrid.fusion.rule import FusionRule, Method

__all__ = ["REGISTRY", "get_rule", "rule_for"]

REGISTRY: dict[Method, FusionRule] = {
    rule.method: rule for rule in (bayes.RULE, dempster_shafer.RULE, winner_take_all.RULE)
}


def rule_for(method: str | Method) -> FusionRule:
    """The rule of a method (its name or :class:`Method`).

    Examples
    --------
    >>> rule = rule_for("winner-take-all")
    >>> rule.method, rule.stored
    (<Method.WINNER_TAKE_ALL: 'winner-take-all'>, ('ev_response', 'ev_no_response'))

    Raises
    ------
    ConfigError
        ``method`` names no method; the message lists the valid names.
    """
    try:
        return REGISTRY[Method(method)]
    except ValueError:
        valid = ", ".join(repr(m.value) for m in Method)
        raise ConfigError(f"unknown method {method!r}; valid methods: {valid}") from None


get_rule = rule_for  # the name of 0.1
