"""The forward map: the result of :func:`respgrid.forward_map`, a batch map of one log.

It holds, per cell, p(occupied) and the posterior over the cell's surface orientation given
occupied (``K`` normal bins over ``[0, pi)`` and omni), the coverage bits of the directions it
was observed from, and what the inference did (:class:`FitReport`: iterations, the fitted
critical angle and answer rates). It is not a
:class:`~respgrid.mapping.mapper.ResponseGrid`: it takes no further readings (a new reading
can change the explanation of every other one), so streaming, forgetting, checkpoints, fleet
builds and merging do not apply to it.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from respgrid._version import __version__
from respgrid.core.grid import GridSpec, bin_centres
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, StateFormatError
from respgrid.forward.model import COVERAGE_BINS, FitReport, ForwardOptions, incidence_bins
from respgrid.forward.store import options_to_dict, read_forward, report_to_dict, write_forward

__all__ = ["FitReport", "ForwardMap"]

# A never-observed cell's p(occupied) (the contract of ForwardMap.occupancy).
UNOBSERVED = 0.5
# The options a file of an earlier version was built with, where its metadata lacks them
# (continuity: the first two versions; range_per_cell, cell_noise and poses: the first
# three; pose_graph, the readings' redundancy, the falloff and the sweep scale: the first
# four, whose graph, where poses were on, was version 1; the pose choice: the first six).
_FIRST_VERSION = {
    "visibility": False,
    "start": "bayes",
    "start_directions": 8,
    "sweeps": False,
    "gain_tolerance": 0.0,
    "continuity": 0.0,
    "redundancy": "independent",
    "redundancy_scope": "all",
    "redundancy_nominal": False,
    "answer_falloff": False,
    "sweep_scale": 0.8,
    "range_per_cell": False,
    "cell_noise": 1.0,
    "poses": False,
    "pose_graph": 1,
    "pose_choice": "test",
    "pose_penalty": 0.0,
    "fuse": "none",
    "fuse_weight": 0.0,
}


class ForwardMap:
    """A MAP map under the forward sensor model (``docs/forward-map.md``).

    Build one with :func:`respgrid.forward_map`; read one with :meth:`load`.
    """

    def __init__(
        self,
        *,
        spec: GridSpec,
        sonar: SonarModel,
        probability: NDArray[np.float64],
        orientation: NDArray[np.float64],
        seen_bits: NDArray[np.uint8],
        report: FitReport,
        counts: tuple[int, int],
        seed: int,
        options: ForwardOptions,
        posterior: NDArray[np.float64] | None = None,
    ) -> None:
        self._spec = spec
        self._sonar = sonar
        self._p = np.asarray(probability, dtype=np.float64)
        # The EM's posterior before the rank fusion (ForwardOptions.fuse); the same array when
        # the map was not fused.
        self._posterior = self._p if posterior is None else np.asarray(posterior, np.float64)
        self._orientation = np.asarray(orientation, dtype=np.float64)
        self._seen = np.asarray(seen_bits, dtype=np.uint8)
        self.report = report
        self.used, self.skipped = counts
        self.seed = seed
        self.options = options

    @property
    def spec(self) -> GridSpec:
        """The grid's cells and their place in the map frame."""
        return self._spec

    @property
    def sonar(self) -> SonarModel:
        """The (first) sensor model of the log."""
        return self._sonar

    @property
    def iterations(self) -> int:
        """EM iterations the build took (:attr:`report` has the rest)."""
        return self.report.iterations

    @property
    def directions(self) -> int:
        """Direction bins of :meth:`responses` and :meth:`coverage` (8)."""
        return COVERAGE_BINS

    def __repr__(self) -> str:
        rows, cols = self._spec.shape
        return (
            f"ForwardMap({rows} x {cols} cells of {self._spec.resolution} m, "
            f"used={self.used}, iterations={self.report.iterations})"
        )

    def observed(self) -> NDArray[np.bool_]:
        """Cells that at least one reading reached (inside its cone, not hidden behind likely
        surfaces), ``(rows, cols)``."""
        return self._seen > 0

    def occupancy(self) -> NDArray[np.float64]:
        """p(occupied), ``(rows, cols)`` float64 in [0, 1]; exactly 0.5 where never observed."""
        return np.where(self.observed(), np.clip(self._p, 0.0, 1.0), UNOBSERVED)

    def posterior(self) -> NDArray[np.float64]:
        """The EM's p(occupied) before the rank fusion (``ForwardOptions.fuse``), as
        :meth:`occupancy` gives it (0.5 where never observed); :meth:`occupancy` itself when
        the map was not fused."""
        return np.where(self.observed(), np.clip(self._posterior, 0.0, 1.0), UNOBSERVED)

    def orientation(self) -> NDArray[np.float64]:
        """Posterior over each cell's surface given occupied, ``(K + 1, rows, cols)``: normal
        bins ``k`` centred on ``(k + 0.5) pi / K`` rad, then omni. Sums to 1 over axis 0."""
        return self._orientation.copy()

    def coverage(self) -> NDArray[np.float64]:
        """Share of the 8 direction bins (over 2 pi) from which a reading observed each cell."""
        bits = np.unpackbits(self._seen[..., None], axis=-1).sum(axis=-1)
        return np.asarray(bits, dtype=np.float64) / COVERAGE_BINS

    def coverage_bits(self) -> NDArray[np.uint8]:
        """The coverage bits, ``(rows, cols)`` uint8, bit ``b`` for direction bin ``b``."""
        return self._seen.copy()

    def responses(self) -> NDArray[np.float64]:
        """p(a ray arriving from direction bin ``b`` is answered), ``(8, rows, cols)``: the
        response grid's per-direction value, from p(occupied), the orientation posterior and
        the fitted answer model (a ray the surface faces ``rho_hi``, else ``rho_lo``: facing
        within ``facing`` in the visibility model, within the critical angle in the
        narrow-cone model)."""
        k = self._orientation.shape[0] - 1
        if self.options.visibility:
            gamma = self.options.facing_bins()
        else:
            gamma = max(1, round(self.report.critical_angle / (math.pi / k)))
        out = np.zeros((COVERAGE_BINS, *self._spec.shape))
        for b, angle in enumerate(bin_centres(COVERAGE_BINS)):
            m = min(int((angle % math.pi) / (math.pi / k)), k - 1)
            value = self._orientation[k] * self.report.rho_omni
            for kk in range(k):
                rate = (
                    self.report.rho_hi if incidence_bins(m, kk, k) < gamma else self.report.rho_lo
                )
                value = value + self._orientation[kk] * rate
            out[b] = self.occupancy() * value
        return out

    def save(self, path: str | Path, *, overwrite: bool = False) -> Path:
        """Write the map to a state file of kind ``forward-map`` (:mod:`respgrid.store.state`)."""
        meta = {
            "respgrid_version": __version__,
            "grid": self._spec.to_dict(),
            "sonar": self._sonar.to_dict(),
            "counts": {"used": self.used, "skipped": self.skipped},
            "seed": self.seed,
            "options": options_to_dict(self.options),
            "report": report_to_dict(self.report),
        }
        return write_forward(path, meta, self.arrays(), overwrite=overwrite)

    @classmethod
    def load(cls, path: str | Path) -> ForwardMap:
        """Read a map written by :meth:`save`.

        Raises
        ------
        StateFormatError
            Not a forward-map state file, or one that is corrupt or inconsistent.
        """
        meta, arrays = read_forward(path)
        source = str(path)
        try:
            spec = GridSpec.from_dict(meta["grid"])
            sonar = SonarModel.from_dict(meta["sonar"])
            options = ForwardOptions(**{**_FIRST_VERSION, **meta["options"]})
            report = FitReport(
                **{**meta["report"], "log_likelihood": tuple(meta["report"]["log_likelihood"])}
            )
            counts = (int(meta["counts"]["used"]), int(meta["counts"]["skipped"]))
            seed = int(meta["seed"])
        except (KeyError, TypeError, ValueError) as exc:
            raise StateFormatError(f"{source}: incomplete or invalid metadata: {exc}") from None
        except ConfigError as exc:
            raise StateFormatError(f"{source}: invalid metadata: {exc}") from None
        k = options.orientations
        expected = {
            "probability": spec.shape,
            "orientation": (k + 1, *spec.shape),
            "coverage_bits": spec.shape,
        }
        if "posterior" in arrays:  # written from the sixth version on
            expected["posterior"] = spec.shape
        for name, shape in expected.items():
            got = arrays[name].shape if name in arrays else "missing"
            if got != shape:
                raise StateFormatError(
                    f"{source}: array {name!r} should have shape {shape}, got {got}"
                )
        return cls(
            spec=spec,
            sonar=sonar,
            probability=arrays["probability"].astype(np.float64),
            orientation=arrays["orientation"].astype(np.float64),
            seen_bits=arrays["coverage_bits"].astype(np.uint8),
            report=report,
            counts=counts,
            seed=seed,
            options=options,
            posterior=arrays["posterior"].astype(np.float64) if "posterior" in arrays else None,
        )

    def arrays(self) -> dict[str, NDArray[np.generic]]:
        """The stored arrays by name (what :meth:`save` writes); ``posterior`` only when the
        map was fused (else it is ``probability`` itself, and :meth:`load` reads it so)."""
        out: dict[str, NDArray[np.generic]] = {
            "probability": self._p.copy(),
            "orientation": self._orientation.astype(np.float32),
            "coverage_bits": self._seen.copy(),
        }
        if self._posterior is not self._p:
            out["posterior"] = self._posterior.copy()
        return out
