"""Rank fusion: the forward map's posterior re-ranked with a response grid's map.

The EM's posterior orders the cells it is sure of well (walls it explains, ghosts and
slid-off readings it explains away) and the cells it leaves near the prior badly: on seeds
1000-1009 of the study's paper-lab room fewer than K cells were above 0.5, and the rest of
the top K was filled by cells whose small differences carry little evidence. A
winner-take-all grid with one direction ranks exactly those cells better (its value is the
strongest single reading's evidence). So each observed cell gets the score

    s = (1 - w) rank(posterior) + w rank(other)

(average ranks over the observed cells, ties sharing theirs), and the observed cells take
the posterior's own values in the order of ``s`` (ties in ``s`` broken by the posterior):
the map's histogram is the EM's, so a threshold (the export's 0.5) keeps its meaning and
marks as many cells, only which ones changes. ``w = 0`` is the posterior, bit for bit.
docs/forward-map.md says how it works (section 2) and what was measured, and why the weight
is 0.4 (section 5, the sixth version).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from respgrid.errors import ConfigError

__all__ = ["average_ranks", "rank_fuse"]


def average_ranks(values: NDArray[np.float64]) -> NDArray[np.float64]:
    """0-based ranks of ``values`` (1-D) in ascending order; equal values share their mean."""
    if values.size == 0:
        return np.zeros(0)
    _, inverse, counts = np.unique(values, return_inverse=True, return_counts=True)
    first = np.concatenate(([0], np.cumsum(counts)[:-1]))
    return (first + (counts - 1) / 2.0)[inverse.ravel()]


def rank_fuse(
    posterior: NDArray[np.float64],
    other: NDArray[np.float64],
    observed: NDArray[np.bool_],
    weight: float,
) -> NDArray[np.float64]:
    """The observed cells of ``posterior`` re-ranked with ``other`` (a new array).

    Parameters
    ----------
    posterior : array
        p(occupied) of the EM, any shape.
    other : array, same shape
        The second map's values (only their order counts).
    observed : bool array, same shape
        The cells to re-rank; the others keep the posterior's value.
    weight : float
        Share of ``other``'s rank in the score, in [0, 1].
    """
    if not (isinstance(weight, int | float) and 0.0 <= weight <= 1.0):
        raise ConfigError(f"rank fusion: weight must be in [0, 1] (got {weight!r})")
    if not posterior.shape == other.shape == observed.shape:
        raise ConfigError(
            "rank fusion: the maps must share one shape "
            f"(got {posterior.shape}, {other.shape}, {observed.shape})"
        )
    out = np.array(posterior, dtype=np.float64, copy=True)
    if weight == 0.0:
        return out
    mask = np.asarray(observed, dtype=bool)
    mine = out[mask]
    score = (1.0 - weight) * average_ranks(mine) + weight * average_ranks(
        np.asarray(other, dtype=np.float64)[mask]
    )
    order = np.lexsort((mine, score))  # by score, ties by the posterior
    fused = np.empty_like(mine)
    fused[order] = np.sort(mine)
    out[mask] = fused
    return out
