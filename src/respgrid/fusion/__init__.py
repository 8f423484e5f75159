"""The paper's three fusion methods (section 3): one rule object per method.

:class:`Method` names the methods; each has a :class:`FusionRule` (in :mod:`.bayes`,
:mod:`.dempster_shafer`, :mod:`.winner_take_all`) that carries its behaviour above the
kernels, found with :func:`rule_for`. :mod:`.kernels` and :mod:`.forgetting` are the numba
kernels that apply readings; they switch on the rule's integer ``code``.
"""

from __future__ import annotations

from respgrid.fusion.registry import REGISTRY, get_rule, rule_for
from respgrid.fusion.rule import FusionRule, Layers, Method

__all__ = ["REGISTRY", "FusionRule", "Layers", "Method", "get_rule", "rule_for"]
