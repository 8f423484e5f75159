"""Echo physics of a Polaroid 6500-class ranger: beam pattern, levels, detection constants.

Everything the simulator assumes about the sensor lives in one frozen :class:`EchoModel`.
Levels are in dB *relative to the detection threshold*: an echo is detected when its level
is above 0 dB. The level of an echo that travels a path of length ``L`` (metres, out and
back) and leaves and returns at angles ``phi_out`` and ``phi_back`` from the beam axis is::

    level = M + 20 log10(A) + 20 log10(B(phi_out)) + 20 log10(B(phi_back))
              - (1 - g) * (20 log10(L / L_ref) + a_air * (L - L_ref))

with ``M`` the on-axis margin of a perfect plane at the reference range (``L_ref = 2 *
reference_range``), ``A`` the target's amplitude relative to such a plane (a plane ``R``, a
right-angle corner ``R_a R_b``, an edge ``C_e sqrt(lambda / 2r)``, a pole ``R sqrt(a / (a +
2r))``), ``B`` the one-way pattern of a baffled piston, ``g`` the fraction of spreading and
absorption that the time-varying gain compensates and ``a_air`` the air absorption (dB per
metre of path). ``docs/simulator.md`` gives the sources of each default.

The pattern is ``B(x) = 2 J1(x) / x`` with ``x = k a sin(phi)``. With ``side_lobes =
"filled"`` (the default) the side lobes are replaced beyond the point where they meet by
their envelope ``2 sqrt(2 / pi) x^-1.5`` (nulls filled: a real echo is a pulse of several
frequencies and a finite target, so the nulls are never deep); ``"exact"`` keeps the nulls
and ``"none"`` cuts the pattern at the first null (main lobe only).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, fields, replace
from typing import Any

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.errors import ConfigError

__all__ = [
    "EchoModel",
    "SideLobes",
    "beam_pattern",
    "bessel_j1",
    "one_way_pattern",
    "plane_visibility_angle",
]

_FIRST_NULL_X = 3.8317059702075125  # first zero of J1
_ENVELOPE = 2.0 * math.sqrt(2.0 / math.pi)  # 2 J1(x)/x ~ _ENVELOPE x^-1.5 |cos(...)|


class SideLobes(enum.StrEnum):
    """How the beam pattern treats its side lobes."""

    FILLED = "filled"  # main lobe, then the side-lobe envelope (nulls filled)
    EXACT = "exact"  # 2 J1(x)/x with its nulls
    NONE = "none"  # main lobe only: zero beyond the first null
    OMNI = "omni"  # no pattern at all (B = 1 all round): for checking path geometry


_SIDE_LOBE_CODE = {SideLobes.FILLED: 0, SideLobes.EXACT: 1, SideLobes.NONE: 2, SideLobes.OMNI: 3}

# The columns of EchoModel.kernel_params(), the echo model as the numba kernels read it (numba
# reads these module constants as literals): the pattern's ka, side-lobe code and fill point;
# margin (dB), reference path (m), absorption (dB/m), gain fraction; blanking and maximum range
# (m); late crossing per unit amplitude (m), wavelength (m), wavenumber (rad/m); edge and
# diffuse coefficients; multipath order; the cone searched for echoes (rad).
P_KA, P_SIDE, P_XFILL, P_MARGIN, P_LREF, P_ABS, P_TVG, P_BLANK, P_MAXR = range(9)
P_RISE, P_LAMBDA, P_K, P_EDGE, P_DIFFUSE, P_ORDER, P_CONE = range(9, 16)
N_PARAMS = 16


# Abramowitz & Stegun: 9.4.4, J1(x) / x for |x| <= 3 (error < 1.3e-8) in powers of (x/3)^2;
# 9.4.6, the amplitude f1 and the phase t1 - x of J1 for x > 3 (error < 1e-7) in powers of 3/x.
_J1_SMALL = (0.5, -0.56249985, 0.21093573, -0.03954289, 0.00443319, -0.00031761, 0.00001109)
_J1_F1 = (0.79788456, 0.00000156, 0.01659667, 0.00017105, -0.00249511, 0.00113653, -0.00020033)
_J1_T1 = (-2.35619449, 0.12499612, 0.00005650, -0.00637879, 0.00074348, 0.00079824, -0.00029166)


@numba.njit(cache=True, nogil=True)
def _horner(z: float, coefficients: tuple[float, ...]) -> float:
    """``c0 + z (c1 + z (c2 + ...))``, innermost first."""
    acc = coefficients[-1]
    for i in range(len(coefficients) - 2, -1, -1):
        acc = coefficients[i] + z * acc
    return acc


@numba.njit(cache=True, nogil=True)
def _j1(x: float) -> float:
    ax = abs(x)
    if ax <= 3.0:
        return x * _horner((x / 3.0) ** 2, _J1_SMALL)
    z = 3.0 / ax
    f1 = _horner(z, _J1_F1)
    t1 = ax + _J1_T1[0] + z * _horner(z, _J1_T1[1:])
    value = f1 * math.cos(t1) / math.sqrt(ax)
    return value if x >= 0.0 else -value


@numba.njit(cache=True, nogil=True)
def one_way_pattern(phi: float, ka: float, mode: int, x_fill: float) -> float:
    """One-way amplitude pattern (0..1) at ``phi`` rad off axis; 0 behind the baffle."""
    if mode == 3:
        return 1.0
    c = math.cos(phi)
    if c <= 0.0:
        return 0.0
    x = ka * abs(math.sin(phi))
    if x < 1e-8:
        return 1.0
    if mode == 2 and x >= _FIRST_NULL_X:
        return 0.0
    if mode == 0 and x > x_fill:
        return float(_ENVELOPE * x**-1.5)
    return float(abs(2.0 * _j1(x) / x))


def _fill_point() -> float:
    # Where the main lobe meets the envelope (x ~ 2.45); beyond it the filled pattern is the
    # envelope, so that it decreases monotonically.
    lo, hi = 1.5, _FIRST_NULL_X
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        if 2.0 * _j1(mid) / mid > _ENVELOPE * mid**-1.5:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


X_FILL = _fill_point()


def bessel_j1(x: ArrayLike) -> NDArray[np.float64]:
    """Bessel function of the first kind of order 1 (polynomial approximation, error < 1e-7).

    Examples
    --------
    >>> round(float(bessel_j1(1.0)), 6)
    0.440051
    """
    values = np.asarray(x, dtype=np.float64)
    return np.asarray(np.vectorize(_j1, otypes=[np.float64])(values), dtype=np.float64)


@dataclass(frozen=True, slots=True, kw_only=True)
class EchoModel:
    """The simulated sensor: beam, level budget, targets, detection and noise.

    Parameters
    ----------
    frequency : float
        Carrier, Hz (49.4 kHz).
    sound_speed : float
        m/s (343.3, air at about 20 degC; gives a wavelength of 6.95 mm).
    transducer_radius : float
        Piston radius ``a``, metres (19.2 mm; first null at 12.7 degrees).
    side_lobes : SideLobes or str
        ``"filled"`` (default), ``"exact"`` or ``"none"``; see the module docstring.
    margin_db : float
        On-axis level of a perfect plane at ``reference_range`` over the threshold, dB
        (default 44; :meth:`paper` uses 55).
    reference_range : float
        Range (m) at which ``margin_db`` holds; the gain compensates relative to it (1 m).
    absorption_db_per_m : float
        Air absorption per metre of path (1.6 dB/m at 49.4 kHz).
    tvg_fraction : float
        Fraction in [0, 1] of spreading and absorption that the time-varying gain removes (0.8).
    blanking : float
        Minimum range (m): echoes arriving earlier are lost in the transducer's ringing (0.41).
    max_range : float
        Maximum range (m); no echo before it gives a ``no-echo`` reading (10.7).
    rise_time : float
        Seconds for a detected echo's envelope to rise to its peak (0.32 ms, 16 cycles); an echo
        ``E`` dB over threshold crosses it ``rise_time * 10^(-E/20)`` late.
    noise_floor, noise_fraction : float
        Gaussian range noise, std ``noise_floor + noise_fraction * range`` (5 mm, 0.5 %).
    quantum : float
        Reported ranges are rounded to this (1 cm); 0 disables rounding.
    spurious_rate : float
        Probability in [0, 1) that a reading is a spurious short one (0.01).
    edge_coefficient : float
        ``C_e`` of convex edges, amplitude ``C_e sqrt(lambda / 2r)`` (0.5).
    diffuse_coefficient : float
        Amplitude of the diffuse backscatter of a fully rough surface at normal incidence,
        relative to a plane (0.1); scaled by ``sqrt(1 - exp(-(2 k sigma)^2)) cos(incidence)``.
    multipath_order : int
        Extra reflections allowed on a path: 0 turns multipath off; 1 adds two-wall paths and
        mirror views of corners, edges and poles; 2 (default) adds three-wall paths.

    Examples
    --------
    >>> model = EchoModel.paper()
    >>> round(math.degrees(model.first_null), 2)
    12.75
    >>> round(math.degrees(plane_visibility_angle(model)), 1)
    40.5
    """

    frequency: float = 49.4e3
    sound_speed: float = 343.3
    transducer_radius: float = 0.0192
    side_lobes: SideLobes | str = SideLobes.FILLED
    margin_db: float = 44.0
    reference_range: float = 1.0
    absorption_db_per_m: float = 1.6
    tvg_fraction: float = 0.8
    blanking: float = 0.41
    max_range: float = 10.7
    rise_time: float = 0.32e-3
    noise_floor: float = 0.005
    noise_fraction: float = 0.005
    quantum: float = 0.01
    spurious_rate: float = 0.01
    edge_coefficient: float = 0.5
    diffuse_coefficient: float = 0.1
    multipath_order: int = 2

    def __post_init__(self) -> None:
        try:
            object.__setattr__(self, "side_lobes", SideLobes(self.side_lobes))
        except ValueError:
            valid = ", ".join(repr(v.value) for v in SideLobes)
            raise ConfigError(
                f"echo model: side_lobes must be one of {valid} (got {self.side_lobes!r})"
            ) from None
        positive = ("frequency", "sound_speed", "transducer_radius", "reference_range", "max_range")
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"echo model: {name} must be finite and > 0 (got {value})")
        non_negative = (
            "absorption_db_per_m",
            "blanking",
            "rise_time",
            "noise_floor",
            "noise_fraction",
            "quantum",
            "edge_coefficient",
            "diffuse_coefficient",
        )
        for name in non_negative:
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"echo model: {name} must be finite and >= 0 (got {value})")
        if not math.isfinite(self.margin_db):
            raise ConfigError(f"echo model: margin_db must be finite (got {self.margin_db})")
        if not 0.0 <= self.tvg_fraction <= 1.0:
            raise ConfigError(
                f"echo model: tvg_fraction must be in [0, 1] (got {self.tvg_fraction})"
            )
        if not 0.0 <= self.spurious_rate < 1.0:
            raise ConfigError(
                f"echo model: spurious_rate must be in [0, 1) (got {self.spurious_rate})"
            )
        if self.blanking >= self.max_range:
            raise ConfigError(
                f"echo model: blanking must be < max_range (got {self.blanking} and "
                f"{self.max_range} m)"
            )
        if isinstance(self.multipath_order, bool) or self.multipath_order not in (0, 1, 2):
            raise ConfigError(
                f"echo model: multipath_order must be 0, 1 or 2 (got {self.multipath_order!r})"
            )

    @classmethod
    def paper(cls) -> EchoModel:
        """The paper's sensor (section 5): margin 55 dB, so smooth walls answer to ~40 deg."""
        return cls(margin_db=55.0)

    @classmethod
    def ideal(cls) -> EchoModel:
        """A noiseless sensor for tests and illustrations: no noise, rounding, late crossing
        or spurious readings; the physics is that of :meth:`paper`."""
        return replace(
            cls.paper(),
            noise_floor=0.0,
            noise_fraction=0.0,
            quantum=0.0,
            rise_time=0.0,
            spurious_rate=0.0,
        )

    def replace(self, **changes: Any) -> EchoModel:
        """A copy with some fields changed (validated again)."""
        valid = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - valid)
        if unknown:
            raise ConfigError(f"echo model: unknown fields {unknown}; valid: {sorted(valid)}")
        return replace(self, **changes)

    @property
    def wavelength(self) -> float:
        """Metres."""
        return self.sound_speed / self.frequency

    @property
    def wavenumber(self) -> float:
        """``k = 2 pi / lambda``, rad/m."""
        return 2.0 * math.pi / self.wavelength

    @property
    def ka(self) -> float:
        """``k a``: the pattern's argument is ``x = ka sin(phi)``."""
        return self.wavenumber * self.transducer_radius

    @property
    def first_null(self) -> float:
        """Angle (rad) of the pattern's first null, ``asin(3.8317 / ka)``."""
        return math.asin(min(1.0, _FIRST_NULL_X / self.ka))

    def residual_loss_db(self, path: ArrayLike) -> NDArray[np.float64]:
        """Spreading and absorption (dB) left after the gain, for path lengths (m, out and back)."""
        length = np.asarray(path, dtype=np.float64)
        ref = 2.0 * self.reference_range
        raw = 20.0 * np.log10(length / ref) + self.absorption_db_per_m * (length - ref)
        return np.asarray((1.0 - self.tvg_fraction) * raw)

    def level_db(
        self, amplitude: ArrayLike, phi_out: ArrayLike, phi_back: ArrayLike, path: ArrayLike
    ) -> NDArray[np.float64]:
        """Echo level over threshold (dB) of a target; see the module docstring."""
        amp = np.asarray(amplitude, dtype=np.float64)
        with np.errstate(divide="ignore"):
            return np.asarray(
                self.margin_db
                + 20.0 * np.log10(amp)
                + 20.0 * np.log10(beam_pattern(phi_out, self))
                + 20.0 * np.log10(beam_pattern(phi_back, self))
                - self.residual_loss_db(path)
            )

    def kernel_params(self) -> NDArray[np.float64]:
        """The model packed for the numba kernels: ``(N_PARAMS,)``, columns ``P_*``."""
        p = np.empty(N_PARAMS, dtype=np.float64)
        p[P_KA] = self.ka
        p[P_SIDE] = float(_SIDE_LOBE_CODE[SideLobes(self.side_lobes)])
        p[P_XFILL] = X_FILL
        p[P_MARGIN] = self.margin_db
        p[P_LREF] = 2.0 * self.reference_range
        p[P_ABS] = self.absorption_db_per_m
        p[P_TVG] = self.tvg_fraction
        p[P_BLANK] = self.blanking
        p[P_MAXR] = self.max_range
        p[P_RISE] = 0.5 * self.sound_speed * self.rise_time
        p[P_LAMBDA] = self.wavelength
        p[P_K] = self.wavenumber
        p[P_EDGE] = self.edge_coefficient
        p[P_DIFFUSE] = self.diffuse_coefficient
        p[P_ORDER] = float(self.multipath_order)
        p[P_CONE] = cone_limit(self)
        return p


def beam_pattern(phi: ArrayLike, model: EchoModel) -> NDArray[np.float64]:
    """One-way amplitude pattern ``|B(phi)|`` in [0, 1] at angles ``phi`` (rad) off axis.

    Examples
    --------
    >>> m = EchoModel(side_lobes="exact")
    >>> float(beam_pattern(m.first_null, m)) < 1e-6
    True
    """
    code = _SIDE_LOBE_CODE[SideLobes(model.side_lobes)]
    angles = np.asarray(phi, dtype=np.float64)
    flat = [one_way_pattern(float(a), model.ka, code, X_FILL) for a in angles.reshape(-1)]
    return np.array(flat, dtype=np.float64).reshape(angles.shape)


def _angle_where(model: EchoModel, budget_db: float) -> float:
    """Largest angle at which the two-way filled pattern still gives ``40 log10 B > -budget``."""
    if budget_db <= 0.0:
        return 0.0
    code = _SIDE_LOBE_CODE[SideLobes(model.side_lobes)]
    # The filled pattern is decreasing, so bisection finds its single crossing; for "exact"
    # it bounds the lobes from above, for "none" it stops at the first null.
    mode = 2 if code == 2 else 0
    lo, hi = 0.0, 0.5 * math.pi
    if (
        40.0 * math.log10(max(one_way_pattern(hi - 1e-9, model.ka, mode, X_FILL), 1e-300))
        > -budget_db
    ):
        return hi
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        b = one_way_pattern(mid, model.ka, mode, X_FILL)
        if b > 0.0 and 40.0 * math.log10(b) > -budget_db:
            lo = mid
        else:
            hi = mid
    return lo


def plane_visibility_angle(
    model: EchoModel, reflection: float = 1.0, range_: float | None = None
) -> float:
    """Largest incidence (rad) at which a smooth plane still answers: the critical angle.

    Solves ``M + 20 log10(R) + 40 log10 B(phi) - loss(2 r) = 0`` for ``phi`` on the pattern
    (the filled envelope unless ``side_lobes`` is ``"none"``), at ``range_`` (default: the
    reference range, where the loss is 0).

    Examples
    --------
    >>> m = EchoModel.paper()
    >>> round(math.degrees(plane_visibility_angle(m)), 1)
    40.5
    >>> round(math.degrees(plane_visibility_angle(m, reflection=0.95, range_=3.0)), 1)
    34.4
    """
    r = model.reference_range if range_ is None else range_
    budget = (
        model.margin_db + 20.0 * math.log10(reflection) - float(model.residual_loss_db(2.0 * r))
    )
    return _angle_where(model, budget)


def cone_limit(model: EchoModel) -> float:
    """Largest angle off axis (rad) at which any target could still be detected.

    Bounds the search for echoes: a perfect plane at the blanking range, plus 1 dB of slack.
    """
    if SideLobes(model.side_lobes) == SideLobes.OMNI:
        return math.pi
    near = max(model.blanking, 1e-3)
    budget = model.margin_db - float(model.residual_loss_db(2.0 * near)) + 1.0
    return min(0.5 * math.pi, _angle_where(model, budget) + math.radians(0.5))
