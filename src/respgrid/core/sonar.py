"""The sonar model: beam geometry, range limits and the paper's sensor-model constants.

One frozen :class:`SonarModel` carries every constant the update rules use, so a map's
metadata records them all. The values the fusion methods add per cell are derived here:

- Bayesian, eq. 10: ``p(r | R) = 0.05`` in front of the range, ``0.5`` beyond it (which
  leaves eq. 27 unchanged, so nothing beyond the arc is touched) and
  ``min(alpha / r, echo_cap)`` on the arc;
- Dempster-Shafer, eq. 20: masses ``(0, 0.95, 0.05)`` in front, ``(0, 0, 1)`` beyond and
  ``(min(alpha / r, echo_cap), 0, rest)`` on the arc;
- winner-take-all, eq. 24-25: evidence ``1 / s`` (1/m) for a response on the arc and
  against one in front.

``alpha`` (eq. 10) is a length in metres. The paper defines it as the constant that makes the
probabilities along the arc sum to one; ``"per-metre"`` (the default, ``1 / beam_width``)
normalises per metre of arc and ``"per-cell"`` (``resolution / beam_width``) per cell of
arc. ``docs/paper-notes.md`` gives the evidence for the default.
"""

from __future__ import annotations

import enum
import math
from dataclasses import asdict, dataclass
from typing import Any

from respgrid.errors import ConfigError

__all__ = ["AlphaRule", "NoEchoPolicy", "SonarModel"]


class AlphaRule(enum.StrEnum):
    """How ``alpha`` of eq. 10 is derived when it is not given as a length."""

    PER_METRE = "per-metre"
    PER_CELL = "per-cell"


class NoEchoPolicy(enum.StrEnum):
    """What a no-echo reading (``r = inf`` or ``r >= max_range``) does."""

    FREE = "free"  # the whole cone up to max_range is "in front", with no arc
    IGNORE = "ignore"  # the reading changes nothing (counted as skipped)


def _parse_enum(kind: type[enum.StrEnum], value: Any, name: str) -> Any:
    try:
        return kind(value)
    except ValueError:
        valid = ", ".join(repr(v.value) for v in kind)
        raise ConfigError(f"{name} must be one of {valid} (got {value!r})") from None


@dataclass(frozen=True, slots=True, kw_only=True)
class SonarModel:
    """Beam, ranges and sensor-model constants of one kind of sonar.

    Parameters
    ----------
    beam_width : float
        Full cone angle in radians, in ``(0, pi)``; a cell is in the cone when the bearing
        to its centre is within ``beam_width / 2`` of the beam axis. Default 20 degrees.
    max_range : float
        Metres. A range ``>= max_range`` (or ``inf``) means no echo. Default 10 m.
    min_range : float
        Metres. Cells nearer than this get no update; a range below it is invalid.
        Default 0.1 m.
    alpha : float or str
        Eq. 10's normalisation, a length in metres, or ``"per-metre"`` (``1 / beam_width``,
        the default) or ``"per-cell"`` (``resolution / beam_width``).
    tol : float or None
        Half-width of the arc in metres: ``|s - r| <= tol`` counts as ``s = r``. ``None``
        (default) means half a cell.
    echo_cap : float
        Upper bound on ``alpha / r`` (eq. 10 and eq. 20), in ``(0, 1)``. Default 0.95.
    p_front : float
        Eq. 10's ``p(r | R)`` for cells in front of the range. Default 0.05.
    m_front : float
        Eq. 20's ``m(not R | r)`` for cells in front of the range. Default 0.95.
    no_echo : str
        ``"free"`` (default): a no-echo reading clears its whole cone up to ``max_range``;
        ``"ignore"``: no-echo readings change nothing.

    Examples
    --------
    >>> sonar = SonarModel(beam_width=math.radians(20))
    >>> round(sonar.alpha_for(0.04), 4)
    2.8648
    >>> round(SonarModel(alpha="per-cell").alpha_for(0.04), 4)
    0.1146
    """

    beam_width: float = math.radians(20.0)
    max_range: float = 10.0
    min_range: float = 0.1
    alpha: float | str = AlphaRule.PER_METRE.value
    tol: float | None = None
    echo_cap: float = 0.95
    p_front: float = 0.05
    m_front: float = 0.95
    no_echo: str = NoEchoPolicy.FREE.value

    def __post_init__(self) -> None:
        if not (math.isfinite(self.beam_width) and 0.0 < self.beam_width < math.pi):
            raise ConfigError(
                f"beam_width must be in (0, pi) rad, i.e. (0, 180) degrees (got {self.beam_width})"
            )
        if not (math.isfinite(self.max_range) and self.max_range > 0.0):
            raise ConfigError(f"max_range must be a finite length > 0 m (got {self.max_range})")
        if not (math.isfinite(self.min_range) and self.min_range >= 0.0):
            raise ConfigError(f"min_range must be a finite length >= 0 m (got {self.min_range})")
        if self.min_range >= self.max_range:
            raise ConfigError(
                f"min_range must be below max_range (got min_range {self.min_range} m, "
                f"max_range {self.max_range} m)"
            )
        if isinstance(self.alpha, str):
            object.__setattr__(self, "alpha", _parse_enum(AlphaRule, self.alpha, "alpha").value)
        elif isinstance(self.alpha, bool) or not isinstance(self.alpha, int | float):
            raise ConfigError(
                "alpha must be a length in metres or 'per-metre' or 'per-cell' "
                f"(got {self.alpha!r})"
            )
        elif not (math.isfinite(self.alpha) and self.alpha > 0.0):
            raise ConfigError(f"alpha must be a finite length > 0 m (got {self.alpha})")
        else:
            object.__setattr__(self, "alpha", float(self.alpha))
        if self.tol is not None and not (math.isfinite(self.tol) and self.tol >= 0.0):
            raise ConfigError(f"tol must be a finite length >= 0 m or None (got {self.tol})")
        for name in ("echo_cap", "p_front", "m_front"):
            value = getattr(self, name)
            if not (math.isfinite(value) and 0.0 < value < 1.0):
                raise ConfigError(f"{name} must be in (0, 1) (got {value})")
        object.__setattr__(
            self, "no_echo", _parse_enum(NoEchoPolicy, self.no_echo, "no_echo").value
        )

    @classmethod
    def polaroid_6500(cls) -> SonarModel:
        """The paper's Polaroid ranger: 20 degree beam, 10 m range (section 2.1)."""
        return cls(beam_width=math.radians(20.0), max_range=10.0, min_range=0.1)

    def alpha_for(self, resolution: float) -> float:
        """``alpha`` of eq. 10 in metres for cells of ``resolution`` metres."""
        if self.alpha == AlphaRule.PER_METRE.value:
            return 1.0 / self.beam_width
        if self.alpha == AlphaRule.PER_CELL.value:
            return resolution / self.beam_width
        return float(self.alpha)

    def tol_for(self, resolution: float) -> float:
        """Arc half-width in metres for cells of ``resolution`` metres."""
        return 0.5 * resolution if self.tol is None else float(self.tol)

    def p_echo(self, r: float, resolution: float) -> float:
        """``min(alpha / r, echo_cap)``: eq. 10's p(r | R) and eq. 20's m(R | r) on the arc."""
        return min(self.alpha_for(resolution) / r, self.echo_cap)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields (inverse of :meth:`from_dict`)."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> SonarModel:
        """Rebuild a model written by :meth:`to_dict`; unknown keys are an error."""
        names = set(cls.__dataclass_fields__)
        unknown = sorted(set(data) - names)
        if unknown:
            raise ConfigError(f"unknown sonar model fields {unknown}; valid: {sorted(names)}")
        return cls(**data)
