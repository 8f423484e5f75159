"""Map quality against ground truth: the metrics of the paper reproduction.

Inputs are ``(rows, cols)`` arrays on the map's grid: the method's occupancy values
(``p(O)``, ``Sup(O)`` or ``Bel(O)``), and from the ground truth the ``occupied`` cells,
the ``seen`` cells (those some sensor could have observed: line of sight and range) and
the ``specular_hard`` cells (occupied cells on surfaces only ever seen beyond the
critical angle). "Within one cell" means Chebyshev distance <= 1 (the 8-neighbourhood).

Metrics
-------
``auc``
    ROC-AUC of the occupancy value as a score for "occupied" over the seen cells: the
    probability that a random occupied cell scores above a random free one, ties counting
    one half (Mann-Whitney U / (P N)).
``precision``, ``recall``, ``f1`` (top-K)
    Predicted set: the K highest-valued seen cells, K = number of seen occupied cells,
    taking only cells above the method's no-evidence value (0.5 for Bayes, 0 for the
    others), ties broken by cell order. Precision: share of predicted cells within one cell
    of a true occupied cell. Recall: share of true occupied (seen) cells within one cell of a
    predicted cell. ``f1 = 2 P R / (P + R)``.
``f1_threshold``
    The same F1 with the predicted set ``value > occupied`` of
    the method's rule (:attr:`respgrid.fusion.FusionRule.occupied_threshold`: 0.65 for Bayes and
    Dempster-Shafer, 0.2 /m for winner-take-all), over the seen cells.
``ghost_cells``, ``noise_cells``
    False occupied cells of the threshold set (farther than one cell from any true occupied
    cell): ghosts are those outside the seen region (behind walls, where only multipath can
    put them), noise those inside it (in free space the robot could see).
``specular_hard_recall``
    Share of specular-hard cells within one cell of a top-K predicted cell (NaN without any).
``map_score``
    Martin and Moravec's match score of two evidence grids, per seen cell
    ``1 + log2(p q + (1 - p)(1 - q))`` summed and divided by the number of seen cells, with
    ``q`` the ideal map (1 occupied, 0 free) and ``p`` the map's probability clipped to
    [0.001, 0.999]. For Dempster-Shafer and winner-take-all, which express no evidence of
    emptiness (claim C9), ``p = 0.5 + 0.5 v`` with ``v`` the value normalised to [0, 1].
    1 is a perfect certain map; 0 an empty map of 0.5; negative means confidently wrong.

``method`` names a fusion method or ``"classic"``, the study's classic grid (a Bayesian map
with ``n = 1`` and the textbook sensor model), scored as Bayes.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import GridSpec
from respgrid.errors import ConfigError
from respgrid.fusion import FusionRule, Method, rule_for

__all__ = [
    "MapMetrics",
    "arc_cells",
    "dilate",
    "evaluate_map",
    "f1_score",
    "map_score",
    "no_evidence_value",
    "observability_ceiling",
    "roc_auc",
    "tolerant_precision_recall",
    "top_k_mask",
]


# Names of maps that are not a fusion method's own, by the rule that scores them: a forward
# map's p(occupied) is a probability with 0.5 for no evidence (respgrid.forward.map), as Bayes's.
_SCORED_AS = {"classic": Method.BAYES, "forward": Method.BAYES}


def _rule(method: str) -> FusionRule:
    """The rule that scores ``method``'s maps (``"classic"`` and ``"forward"`` maps are scored
    as Bayesian maps)."""
    return rule_for(_SCORED_AS.get(method, method))


def no_evidence_value(method: str) -> float:
    """The occupancy value of a cell with no evidence of a response (0.5 Bayes, else 0)."""
    return _rule(method).no_evidence


def dilate(mask: NDArray[np.bool_], radius: int = 1) -> NDArray[np.bool_]:
    """Cells within Chebyshev distance ``radius`` of a True cell."""
    out = mask.copy()
    rows, cols = mask.shape
    for dr in range(-radius, radius + 1):
        for dc in range(-radius, radius + 1):
            if dr == 0 and dc == 0:
                continue
            src = mask[max(0, -dr) : rows - max(0, dr), max(0, -dc) : cols - max(0, dc)]
            out[max(0, dr) : rows - max(0, -dr), max(0, dc) : cols - max(0, -dc)] |= src
    return out


def roc_auc(scores: NDArray[np.float64], labels: NDArray[np.bool_]) -> float:
    """ROC-AUC by the rank-sum statistic with average ranks for ties (NaN if one class is empty).

    Examples
    --------
    >>> roc_auc(np.array([0.1, 0.4, 0.35, 0.8]), np.array([False, False, True, True]))
    0.75
    """
    s = np.asarray(scores, dtype=np.float64).ravel()
    y = np.asarray(labels, dtype=bool).ravel()
    pos = int(y.sum())
    neg = y.size - pos
    if pos == 0 or neg == 0:
        return math.nan
    order = np.argsort(s, kind="mergesort")
    ranks = np.empty(s.size, dtype=np.float64)
    sorted_s = s[order]
    boundaries = np.flatnonzero(np.diff(sorted_s)) + 1
    starts = np.concatenate([[0], boundaries])
    ends = np.concatenate([boundaries, [s.size]])
    for a, b in zip(starts, ends, strict=True):
        ranks[order[a:b]] = 0.5 * (a + b - 1) + 1.0
    u = ranks[y].sum() - pos * (pos + 1) / 2.0
    return float(u / (pos * neg))


def tolerant_precision_recall(
    predicted: NDArray[np.bool_], truth: NDArray[np.bool_], tolerance: int = 1
) -> tuple[float, float]:
    """Precision and recall with a ``tolerance``-cell slack (NaN where undefined)."""
    n_pred = int(predicted.sum())
    n_true = int(truth.sum())
    precision = float((predicted & dilate(truth, tolerance)).sum() / n_pred) if n_pred else math.nan
    recall = float((truth & dilate(predicted, tolerance)).sum() / n_true) if n_true else math.nan
    return precision, recall


def f1_score(precision: float, recall: float) -> float:
    """``2 P R / (P + R)``: 0 when either is 0 (an empty prediction has recall 0), else NaN
    when either is undefined."""
    if precision == 0.0 or recall == 0.0:
        return 0.0
    if math.isnan(precision) or math.isnan(recall):
        return math.nan
    return 2.0 * precision * recall / (precision + recall)


def top_k_mask(
    values: NDArray[np.float64], region: NDArray[np.bool_], k: int, floor: float
) -> NDArray[np.bool_]:
    """The ``k`` highest ``values`` inside ``region`` that exceed ``floor`` (ties by cell order)."""
    flat = np.where(region & (values > floor), values, -np.inf).ravel()
    candidates = int(np.isfinite(flat).sum())
    take = min(k, candidates)
    out = np.zeros(flat.size, dtype=bool)
    if take > 0:
        order = np.argsort(-flat, kind="stable")[:take]
        out[order] = True
    return out.reshape(values.shape)


def map_score(
    values: NDArray[np.float64], method: str, truth: NDArray[np.bool_], seen: NDArray[np.bool_]
) -> float:
    """Martin-Moravec match score per seen cell against the ideal map (see module docstring)."""
    count = int(seen.sum())
    if count == 0:
        return math.nan
    p = np.clip(_rule(method).as_probability(values)[seen], 1e-3, 1 - 1e-3)
    q = truth[seen].astype(np.float64)
    return float(np.sum(1.0 + np.log2(p * q + (1.0 - p) * (1.0 - q))) / count)


@dataclass(frozen=True, slots=True, kw_only=True)
class MapMetrics:
    """Every metric of one map (see the module docstring for the formulas)."""

    auc: float
    precision: float
    recall: float
    f1: float
    f1_threshold: float
    ghost_cells: int
    noise_cells: int
    specular_hard_recall: float
    map_score: float

    def to_dict(self) -> dict[str, Any]:
        """Plain values, NaN as None (JSON-ready)."""
        return {
            k: (None if isinstance(v, float) and math.isnan(v) else v)
            for k, v in asdict(self).items()
        }


def evaluate_map(
    values: NDArray[np.float64],
    method: str,
    *,
    occupied: NDArray[np.bool_],
    seen: NDArray[np.bool_],
    specular_hard: NDArray[np.bool_] | None = None,
    threshold: float | None = None,
) -> MapMetrics:
    """All metrics of one map against the truth masks (each ``(rows, cols)``)."""
    shapes = {a.shape for a in (values, occupied, seen)}
    if specular_hard is not None:
        shapes.add(specular_hard.shape)
    if len(shapes) != 1:
        raise ConfigError(f"evaluate_map: arrays must share one shape (got {sorted(shapes)})")
    values = np.asarray(values, dtype=np.float64)
    truth_seen = occupied & seen
    auc = roc_auc(values[seen], occupied[seen])
    k = int(truth_seen.sum())
    top = top_k_mask(values, seen, k, no_evidence_value(method))
    precision, recall = tolerant_precision_recall(top, truth_seen)
    cut = _rule(method).occupied_threshold if threshold is None else threshold
    above = values > cut
    p_t, r_t = tolerant_precision_recall(above & seen, truth_seen)
    false = above & ~dilate(occupied)
    hard = None if specular_hard is None else specular_hard & seen
    if hard is None or not hard.any():
        hard_recall = math.nan
    else:
        hard_recall = float((hard & dilate(top)).sum() / hard.sum())
    return MapMetrics(
        auc=auc,
        precision=precision,
        recall=recall,
        f1=f1_score(precision, recall),
        f1_threshold=f1_score(p_t, r_t),
        ghost_cells=int((false & ~seen).sum()),
        noise_cells=int((false & seen).sum()),
        specular_hard_recall=hard_recall,
        map_score=map_score(values, method, occupied, seen),
    )


def arc_cells(
    spec: GridSpec,
    sensor2map: NDArray[np.float64],
    r: NDArray[np.float64],
    beam_width: float | NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Cells the echo arcs pass through: ``(rows, cols)`` bool.

    The arc of a reading is the circle of radius ``r`` about the sensor, across the beam:
    bearings ``theta +- beam_width / 2``. It is sampled every quarter cell of arc length
    (both ends included), and each sample marks the cell that holds it. Readings whose
    ``r`` is not finite and positive mark nothing, nor do samples outside the grid.

    Parameters
    ----------
    spec : GridSpec
    sensor2map : array, shape (N, 3)
        Sensor poses ``(x, y, theta)`` in the map frame (m, rad).
    r : array, shape (N,)
        Echo ranges (m).
    beam_width : float or array, shape (N,)
        Full beam width (rad).

    Examples
    --------
    >>> spec = GridSpec(resolution=1.0, shape=(3, 3), origin=(-1.5, -0.5))
    >>> arc_cells(spec, np.array([[0.0, 0.0, np.pi / 2]]), np.array([1.2]), 0.2).astype(int)
    array([[0, 0, 0],
           [0, 1, 0],
           [0, 0, 0]])
    """
    poses = np.asarray(sensor2map, dtype=np.float64).reshape(-1, 3)
    ranges = np.asarray(r, dtype=np.float64).reshape(-1)
    width = np.broadcast_to(np.asarray(beam_width, dtype=np.float64), ranges.shape)
    out = np.zeros(spec.shape, dtype=bool)
    ok = np.isfinite(ranges) & (ranges > 0.0)
    if not ok.any():
        return out
    poses, ranges, width = poses[ok], ranges[ok], width[ok]
    counts = np.maximum(2, np.ceil(ranges * width / (0.25 * spec.resolution)).astype(np.int64) + 1)
    which = np.repeat(np.arange(ranges.size), counts)
    first = np.cumsum(counts) - counts
    step = (np.arange(which.size) - first[which]) / (counts[which] - 1)
    bearing = poses[which, 2] + width[which] * (step - 0.5)
    px = poses[which, 0] + ranges[which] * np.cos(bearing)
    py = poses[which, 1] + ranges[which] * np.sin(bearing)
    rows, cols = spec.to_cell(px, py)
    inside = spec.contains(rows, cols)
    out[rows[inside], cols[inside]] = True
    return out


def observability_ceiling(
    arcs: NDArray[np.bool_], occupied: NDArray[np.bool_], seen: NDArray[np.bool_]
) -> tuple[float, NDArray[np.bool_]]:
    """The top-K F1 of the best map the echoes allow, and that map.

    The map marks exactly the truly occupied seen cells within one cell of an echo arc
    (``arcs``, from :func:`arc_cells` of the direct echoes); scored as
    :func:`evaluate_map` scores top-K (it has at most K cells, all of them true), so its
    precision is 1 and its F1 is ``2 R / (1 + R)`` with ``R`` the share of the truly
    occupied seen cells within one cell of a marked one. A surface no echo came from is
    invisible to any method that maps from those readings: this is what they can reach.

    Examples
    --------
    >>> occupied = np.array([[True, True, True, True, True]])
    >>> arcs = np.array([[True, False, False, False, False]])
    >>> f1, best = observability_ceiling(arcs, occupied, np.ones_like(occupied))
    >>> best.astype(int).tolist(), round(f1, 4)
    ([[1, 1, 0, 0, 0]], 0.75)
    """
    shapes = {a.shape for a in (arcs, occupied, seen)}
    if len(shapes) != 1:
        raise ConfigError(
            f"observability_ceiling: arrays must share one shape (got {sorted(shapes)})"
        )
    truth = occupied & seen
    best = dilate(arcs, 1) & truth
    precision, recall = tolerant_precision_recall(best, truth)
    return f1_score(precision, recall), best
