"""The slow reference implementation: the test oracle, and nothing else.

Written straight from section 4 of the paper with plain Python loops, one reading and one
cell at a time, with its own cone test (``atan2`` and ``hypot`` rather than the fast
kernel's half-planes and spans). Bayes keeps probabilities and applies eq. 27 as printed;
Dempster-Shafer keeps masses and applies Dempster's rule (eq. 18-19, normalised by
``1 - kappa``) one reading at a time in exact fractions; winner-take-all applies eq. 31.

Only :mod:`respgrid.core.grid`'s :func:`direction_bin` is shared with the fast path, because
the issue demands a single definition of the bins. Never use this module for mapping: it
is thousands of times slower than :class:`respgrid.ResponseGrid`.
"""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import GridSpec, direction_bin
from respgrid.core.sonar import NoEchoPolicy, SonarModel

__all__ = ["ReferenceGrid"]

FRONT = "front"
ARC = "arc"


class ReferenceGrid:
    """A response grid updated by the paper's equations, cell by cell."""

    def __init__(self, spec: GridSpec, sonar: SonarModel, method: str, directions: int) -> None:
        self.spec = spec
        self.sonar = sonar
        self.method = method
        self.n = directions
        rows, cols = spec.shape
        # Per (bin, row, col): p(R) for Bayes, exact masses (R, not R, either) for
        # Dempster-Shafer, (Ev(R), Ev(not R)) for winner-take-all.
        self.bayes: dict[tuple[int, int, int], float] = {}
        self.ds: dict[tuple[int, int, int], tuple[Fraction, Fraction, Fraction]] = {}
        self.wta: dict[tuple[int, int, int], tuple[float, float]] = {}
        self.rows = rows
        self.cols = cols
        self.prior = 1.0 - 0.5 ** (1.0 / directions)  # eq. 9

    def classify(
        self, x: float, y: float, theta: float, r: float, row: int, col: int
    ) -> str | None:
        """The cone class of one cell for one reading: ``"front"``, ``"arc"`` or ``None``."""
        sonar = self.sonar
        res = self.spec.resolution
        cx, cy = self.spec.to_world(row, col)
        s = math.hypot(cx - x, cy - y)
        if s < sonar.min_range:
            return None
        bearing = math.atan2(cy - y, cx - x)
        diff = math.remainder(bearing - theta, 2.0 * math.pi)
        if abs(diff) > sonar.beam_width / 2.0:
            return None
        if r >= sonar.max_range:
            return FRONT if s <= sonar.max_range else None
        tol = sonar.tol_for(res)
        if s < r - tol:
            return FRONT
        if abs(s - r) <= tol:
            return ARC
        return None

    def update(self, x: float, y: float, theta: float, r: float) -> None:
        """Apply one reading to every cell of the grid that its cone covers."""
        sonar = self.sonar
        if math.isnan(r) or r < 0.0 or r < sonar.min_range:
            return
        if r >= sonar.max_range and sonar.no_echo == NoEchoPolicy.IGNORE.value:
            return
        b = direction_bin(theta, self.n)
        p_echo = (
            0.0
            if r >= sonar.max_range
            else min(sonar.alpha_for(self.spec.resolution) / r, sonar.echo_cap)
        )
        for row in range(self.rows):
            for col in range(self.cols):
                kind = self.classify(x, y, theta, r, row, col)
                if kind is None:
                    continue
                cx, cy = self.spec.to_world(row, col)
                s = math.hypot(cx - x, cy - y)
                self._update_cell((b, row, col), kind, p_echo, s)

    def _update_cell(self, key: tuple[int, int, int], kind: str, p_echo: float, s: float) -> None:
        sonar = self.sonar
        if self.method == "bayes":
            prior = self.bayes.get(key, self.prior)
            v = sonar.p_front if kind == FRONT else p_echo  # eq. 10
            self.bayes[key] = v * prior / (v * prior + (1.0 - v) * (1.0 - prior))  # eq. 27
        elif self.method == "dempster-shafer":
            m_r, m_n, m_t = self.ds.get(key, (Fraction(0), Fraction(0), Fraction(1)))
            if kind == FRONT:  # eq. 20
                e_r, e_n, e_t = Fraction(0), Fraction(sonar.m_front), 1 - Fraction(sonar.m_front)
            else:
                e_r, e_n, e_t = Fraction(p_echo), Fraction(0), 1 - Fraction(p_echo)
            kappa = e_r * m_n + e_n * m_r  # eq. 19
            norm = 1 - kappa  # eq. 18 (the printed eq. 29 divides by kappa)
            self.ds[key] = (
                (e_r * m_r + e_t * m_r + e_r * m_t) / norm,
                (e_n * m_n + e_t * m_n + e_n * m_t) / norm,
                (e_t * m_t) / norm,
            )
        else:
            ev_r, ev_n = self.wta.get(key, (0.0, 0.0))
            if kind == ARC:  # eq. 24, 31
                ev_r = max(ev_r, 1.0 / s)
            else:  # eq. 25 ("otherwise" read as "in front"), 31
                ev_n = max(ev_n, 1.0 / s)
            self.wta[key] = (ev_r, ev_n)

    def responses(self) -> NDArray[np.float64]:
        """``p(R)``, ``m(R)`` or ``Bel(R)`` (eq. 22), shape ``(n, rows, cols)``."""
        if self.method == "bayes":
            out = np.full((self.n, self.rows, self.cols), self.prior)
        else:
            out = np.zeros((self.n, self.rows, self.cols))
        for key, p in self.bayes.items():
            out[key] = p
        for key, masses in self.ds.items():
            out[key] = float(masses[0])
        for key, (ev_r, ev_n) in self.wta.items():
            out[key] = ev_r if ev_r > ev_n else 0.0  # eq. 22
        return out

    @property
    def touched(self) -> set[tuple[int, int, int]]:
        """The ``(bin, row, col)`` that some reading updated."""
        return set(self.bayes) | set(self.ds) | set(self.wta)

    def masses(self) -> dict[tuple[int, int, int], tuple[Fraction, Fraction, Fraction]]:
        """Dempster-Shafer masses per touched ``(bin, row, col)`` (exact fractions)."""
        return dict(self.ds)

    def occupancy(self) -> NDArray[np.float64]:
        """Eq. 7 (Bayes), 13 (Dempster-Shafer) or 21 (winner-take-all), ``(rows, cols)``."""
        resp = self.responses()
        if self.method == "winner-take-all":
            return np.asarray(resp.max(axis=0), dtype=np.float64)
        out = np.empty((self.rows, self.cols))
        for row in range(self.rows):
            for col in range(self.cols):
                prod = 1.0
                for b in range(self.n):
                    prod *= 1.0 - resp[b, row, col]
                out[row, col] = 1.0 - prod
        return np.asarray(out, dtype=np.float64)
