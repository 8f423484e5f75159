"""The paper's claims (sections 5 and 6) as numeric checks against the study's results.

Each check states its criterion and returns ``holds`` with the numbers behind it. The
results are those of the primary world (``paper-lab``), the default alpha and the paper's
critical angle; means are over seeds. Some verdicts follow from the equations before
running (C6 by the layers a grid allocates; C8 fails because eq. 27 with ``p(r|R) = 0.05``
in front takes ``p(O)`` below 0.5): they are still measured, never assumed, and a check
without the maps it needs does not hold.

:func:`forward_targets` checks issue 14's targets for the forward map against the best of
the paper's nine configurations and the runs' observability ceiling.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Callable
from typing import Any

import numpy as np

from respgrid.experiments.study import FORWARD, PAPER_CONFIGS, MapResult, Variant

__all__ = ["SENSOR_RATE_HZ", "check_claims", "forward_targets"]

# A Polaroid ranger waits for the echo of its longest range (10.7 m: 62 ms there and back)
# before the next pulse; 20 readings per second is a generous upper bound on its rate.
SENSOR_RATE_HZ = 20.0


def _of(results: list[MapResult], method: str) -> list[MapResult]:
    return [r for r in results if r.variant.method == method]


def _pick(results: list[MapResult], method: str, n: int) -> list[MapResult]:
    return [r for r in _of(results, method) if r.variant.directions == n]


def _mean(results: list[MapResult], method: str, n: int, metric: str) -> float:
    items = _pick(results, method, n)
    if metric == "us_per_reading":
        vals = [r.us_per_reading for r in items]
    else:
        vals = [v for r in items if (v := r.metrics.to_dict()[metric]) is not None]
    return statistics.fmean(vals) if vals else math.nan


def _claim(cid: str, text: str, criterion: str, holds: bool, evidence: str) -> dict[str, Any]:
    return {
        "id": cid,
        "text": text,
        "criterion": criterion,
        "holds": bool(holds),
        "evidence": evidence,
    }


def _jaccard(a: np.ndarray, b: np.ndarray) -> float:
    union = int((a | b).sum())
    return float((a & b).sum() / union) if union else 1.0


def c1(results: list[MapResult]) -> dict[str, Any]:
    bayes, ds = _pick(results, "bayes", 8), _pick(results, "dempster-shafer", 8)
    pairs = [(a.top_k, b.top_k) for a, b in zip(bayes, ds, strict=True)]
    jac = statistics.fmean(_jaccard(a, b) for a, b in pairs if a is not None and b is not None)
    f1_b, f1_d = _mean(results, "bayes", 8, "f1"), _mean(results, "dempster-shafer", 8, "f1")
    holds = jac >= 0.8 and abs(f1_b - f1_d) <= 0.03
    return _claim(
        "C1",
        "Bayes and Dempster-Shafer give very similar maps (n = 8)",
        "top-K Jaccard overlap of the two maps >= 0.8 and top-K F1 within 0.03",
        holds,
        f"Jaccard {jac:.3f}; F1 Bayes {f1_b:.3f}, Dempster-Shafer {f1_d:.3f}",
    )


def c2(results: list[MapResult]) -> dict[str, Any]:
    f1 = {m: _mean(results, m, 8, "f1") for m in ("bayes", "dempster-shafer", "winner-take-all")}
    noise = {m: _mean(results, m, 8, "noise_cells") for m in f1}
    ghost = {m: _mean(results, m, 8, "ghost_cells") for m in f1}
    w = "winner-take-all"
    better = f1["bayes"] > f1[w] and f1["dempster-shafer"] > f1[w]
    noisier = noise[w] > max(noise["bayes"], noise["dempster-shafer"])
    ghostlier = ghost[w] > max(ghost["bayes"], ghost["dempster-shafer"])
    return _claim(
        "C2",
        "Bayes and Dempster-Shafer are better than winner-take-all, whose map is noisier "
        "and shows multipath ghosts (n = 8)",
        "F1 of both above winner-take-all's, and winner-take-all has more noise cells and more "
        "ghost cells than either (threshold maps)",
        better and noisier and ghostlier,
        "F1 "
        + ", ".join(f"{m} {v:.3f}" for m, v in f1.items())
        + "; noise cells "
        + ", ".join(f"{m} {v:.0f}" for m, v in noise.items())
        + "; ghost cells "
        + ", ".join(f"{m} {v:.0f}" for m, v in ghost.items()),
    )


def _collapse(results: list[MapResult]) -> tuple[bool, list[str]]:
    parts, holds = [], True
    for m in ("bayes", "dempster-shafer", "winner-take-all"):
        f1_1, f1_8 = _mean(results, m, 1, "f1"), _mean(results, m, 8, "f1")
        holds &= f1_1 <= 0.7 * f1_8
        parts.append(f"{m} F1 n=1 {f1_1:.3f} vs n=8 {f1_8:.3f}")
    return holds, parts


def c3(results: list[MapResult], others: list[MapResult]) -> dict[str, Any]:
    holds, parts = _collapse(results)
    angle = results[0].run.critical_angle_deg if results else math.nan
    evidence = f"at the preset's critical angle ({angle:.0f} deg): " + "; ".join(parts)
    for other in sorted({r.run.critical_angle_deg for r in others}):
        at = [r for r in others if r.run.critical_angle_deg == other]
        other_holds, other_parts = _collapse(at)
        verdict = "holds" if other_holds else "does not hold"
        evidence += f". At {other:.0f} deg it {verdict}: " + "; ".join(other_parts)
    return _claim(
        "C3",
        "Quality falls sharply as n shrinks; n = 1 (the classic occupancy grid) collapses",
        "for every method, top-K F1 at n = 1 is at most 0.7 x F1 at n = 8 (verdict at the "
        "preset's critical angle; other angles reported)",
        holds,
        evidence,
    )


def c4(results: list[MapResult]) -> dict[str, Any]:
    parts, holds = [], True
    ns = sorted({n for r in _of(results, "bayes") if (n := r.variant.directions) is not None})
    for m in ("bayes", "dempster-shafer", "winner-take-all"):
        n8, n16 = _mean(results, m, 8, "noise_cells"), _mean(results, m, 16, "noise_cells")
        curve = {n: _mean(results, m, n, "f1") for n in ns}
        best = max(curve, key=lambda n: -math.inf if math.isnan(curve[n]) else curve[n])
        holds &= n8 < n16 and 6 <= best <= 12
        parts.append(
            f"{m}: noise n=8 {n8:.0f} vs n=16 {n16:.0f}, best n {best} (F1 {curve[best]:.3f})"
        )
    return _claim(
        "C4",
        "n = 8 is less noisy than n = 16, and about 8 is the best n for this set-up",
        f"for every method, fewer noise cells at n = 8 than at n = 16, and the best top-K F1 "
        f"over n in {ns} lies at n in 6..12",
        holds,
        "; ".join(parts),
    )


def c5(results: list[MapResult]) -> dict[str, Any]:
    t = {
        m: _mean(results, m, 8, "us_per_reading")
        for m in ("bayes", "dempster-shafer", "winner-take-all")
    }
    wta_speedup = t["bayes"] / t["winner-take-all"]
    bayes_vs_ds = t["dempster-shafer"] / t["bayes"]
    holds = wta_speedup >= 1.2 and bayes_vs_ds > 1.0
    return _claim(
        "C5",
        "Winner-take-all is significantly faster; Bayes is slightly faster than Dempster-Shafer",
        "time per reading (same run, n = 8): Bayes / winner-take-all >= 1.2 and "
        "Dempster-Shafer / Bayes > 1.0",
        holds,
        "µs per reading: "
        + ", ".join(f"{m} {v:.2f}" for m, v in t.items())
        + f"; Bayes / winner-take-all {wta_speedup:.2f}, "
        f"Dempster-Shafer / Bayes {bayes_vs_ds:.2f}. "
        "Here Bayes and Dempster-Shafer are additions of precomputed log-odds or weights, while "
        "winner-take-all evaluates 1/s per cell: the paper's multiplication-versus-max argument "
        "does not carry over to this implementation.",
    )


def c6(results: list[MapResult]) -> dict[str, Any]:
    parts, holds = [], True
    # The paper's count (section 5), float32 values per direction bin: n + 1 and 2n + 1.
    per_bin = {"bayes": 1, "dempster-shafer": 2}
    for m, values in per_bin.items():
        measured = False
        for n in (1, 8, 16):
            items = _pick(results, m, n)
            if items:
                got = items[0].bytes_per_cell  # the grid's allocated layers over its cells
                want = 4 * (values * n + 1)
                holds &= got == want
                measured = True
                parts.append(f"{m} n={n}: {got} B (paper {want} B)")
        if not measured:
            holds = False
            parts.append(f"{m}: no map at n = 1, 8 or 16 to measure")
    return _claim(
        "C6",
        "Memory: n + 1 values per cell for Bayes, 2n + 1 for Dempster-Shafer",
        "fusion state bytes per cell, the nbytes of the stored layers and the cached occupancy "
        "of each built grid over its cells, = 4 (n + 1) for Bayes and 4 (2n + 1) for "
        "Dempster-Shafer (float32; the optional coverage layer not counted)",
        holds,
        "; ".join(parts),
    )


def c7(results: list[MapResult]) -> dict[str, Any]:
    budget = 1e6 / SENSOR_RATE_HZ
    worst = max(r.us_per_reading for r in results)
    return _claim(
        "C7",
        "All three methods keep up with the sensor in real time",
        f"every map's time per reading below the sensor's period, {budget:.0f} µs "
        f"({SENSOR_RATE_HZ:g} readings/s)",
        worst < budget,
        f"slowest map: {worst:.2f} µs per reading ({budget / worst:,.0f}x headroom) "
        "on this machine (not a 386)",
    )


def c8(results: list[MapResult]) -> dict[str, Any]:
    items = _of(results, "bayes")
    low = min(r.min_value for r in items)
    share = statistics.fmean(r.share_below_half for r in items)
    return _claim(
        "C8",
        "Bayesian cell values always lie in [0.5, 1]",
        "minimum p(O) over every cell of every Bayesian map >= 0.5",
        low >= 0.5,
        f"minimum p(O) {low:.4f}; {100 * share:.1f} % of cells below 0.5 on average. Eq. 27 with "
        "p(r|R) = 0.05 in front lowers p(R) below its prior, so p(O) falls below 0.5 wherever a "
        "cell is seen in front of a range: the claim cannot hold for the printed equations.",
    )


def c9(results: list[MapResult]) -> dict[str, Any]:
    parts = []
    items = [r for r in results if r.variant.directions == 8 and r.variant.method != "classic"]
    hard_low = [
        r.occupied_below_half for r in _of(items, "bayes") if not math.isnan(r.occupied_below_half)
    ]
    for method in ("dempster-shafer", "winner-take-all"):
        vals = [r.min_value for r in _of(items, method)]
        parts.append(f"{method}: lowest value {min(vals):.3g} = its no-evidence value 0")
    low_share = statistics.fmean(hard_low) if hard_low else math.nan
    parts.insert(
        0,
        f"Bayes: {100 * low_share:.1f} % of the truly occupied seen cells have p(O) < 0.5, "
        "so a low "
        "value is no proof of emptiness",
    )
    return _claim(
        "C9",
        "None of the methods can say a cell is empty",
        "Dempster-Shafer's Sup(O) and winner-take-all's Bel(O) have no value below 'no evidence'; "
        "Bayes' values below 0.5 also occur on truly occupied cells (smooth walls seen obliquely)",
        all(
            min(r.min_value for r in _of(items, m)) >= 0.0
            for m in ("dempster-shafer", "winner-take-all")
        )
        and low_share > 0.0,
        "; ".join(parts)
        + ". The coverage layer (respgrid.mapping.freespace) is our answer: free = not "
        "occupied and well measured.",
    )


CHECKS: tuple[Callable[..., dict[str, Any]], ...] = (
    c1,
    c2,
    c3,
    c4,
    c5,
    c6,
    c7,
    c8,
    c9,
)


def check_claims(
    results: list[MapResult], other_angles: list[MapResult] | None = None
) -> list[dict[str, Any]]:
    """Every claim, in order C1..C9.

    ``results`` are the primary world's maps at the preset critical angle; ``other_angles``
    the same world at other critical angles, which C3 reports beside its verdict.
    """
    others = other_angles or []
    return [c3(results, others) if check is c3 else check(results) for check in CHECKS]


# The cells of issue 14's targets: worlds scored at every critical angle with drifting
# odometry, and the office with perfect odometry (forward at least the best there).
TARGET_WORLDS = ("paper-lab", "mirror-hallway")
PERFECT_ODOMETRY_WORLD = "office"
TARGET_MIN_GAIN = 0.03
TARGET_SEED_SHARE = 0.8  # forward above the best in at least 8 of 10 paired seeds


def _f1_by_seed(items: list[MapResult], variant: Variant) -> dict[int, float]:
    return {r.run.seed: r.metrics.f1 for r in items if r.variant == variant}


def _target_cell(
    items: list[MapResult], world: str, angle: float, odometry: str
) -> dict[str, Any] | None:
    """One cell of the targets table (None when the cell has no paper configuration)."""
    configs = {v: _f1_by_seed(items, v) for v in PAPER_CONFIGS}
    configs = {v: f for v, f in configs.items() if f}
    if not configs:
        return None
    means = {v: statistics.fmean(f.values()) for v, f in configs.items()}
    best = max(means, key=lambda v: means[v])
    ceilings = {r.run.seed: r.run.ceiling for r in items}
    ceiling = statistics.fmean(ceilings.values())
    strict = odometry == "drift"
    target = (
        means[best] + max(TARGET_MIN_GAIN, (ceiling - means[best]) / 3.0) if strict else means[best]
    )
    forward = _f1_by_seed(items, FORWARD)
    cell: dict[str, Any] = {
        "world": world,
        "critical_angle_deg": angle,
        "odometry": odometry,
        "best": best.label,
        "best_f1": means[best],
        "ceiling": ceiling,
        "target": target,
        "forward_f1": None,
        "seeds": len(configs[best]),
        "forward_above_best_seeds": None,
        "passes": None,
    }
    if forward:
        paired = sorted(set(forward) & set(configs[best]))
        above = sum(forward[s] > configs[best][s] for s in paired)
        mean = statistics.fmean(forward.values())
        enough = above >= math.ceil(TARGET_SEED_SHARE * len(paired) - 1e-9)
        cell.update(
            forward_f1=mean,
            seeds=len(paired),
            forward_above_best_seeds=above,
            passes=bool(mean >= target and (enough or not strict)),
        )
    return cell


def forward_targets(results: list[MapResult]) -> list[dict[str, Any]]:
    """Issue 14's targets for the forward map, cell by cell.

    For each of :data:`TARGET_WORLDS` at each critical angle (drifting odometry): ``best``
    is the paper configuration (:data:`PAPER_CONFIGS`) with the highest mean top-K F1 in
    that cell, ``target = best + max(0.03, (ceiling - best) / 3)`` with ``ceiling`` the
    mean observability ceiling of the cell's runs, and the forward map passes when its mean
    F1 reaches the target and it beats ``best`` in at least 80 % of the paired seeds. With
    perfect odometry (the office) it passes when its mean F1 reaches ``best``. Cells
    without forward maps report ``forward_f1`` and ``passes`` as None.
    """
    cells = sorted(
        {
            (r.run.world, round(r.run.critical_angle_deg, 1), r.run.odometry)
            for r in results
            if (r.run.world in TARGET_WORLDS and r.run.odometry == "drift")
            or (r.run.world == PERFECT_ODOMETRY_WORLD and r.run.odometry == "perfect")
        }
    )
    out = []
    for world, angle, odometry in cells:
        items = [
            r
            for r in results
            if r.run.world == world
            and r.run.odometry == odometry
            and round(r.run.critical_angle_deg, 1) == angle
        ]
        cell = _target_cell(items, world, angle, odometry)
        if cell is not None:
            out.append(cell)
    return out
