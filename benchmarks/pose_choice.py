"""The sweep poses chosen by the forward model, measured run by run (docs/forward-map.md, 5).

Run: ``python benchmarks/pose_choice.py --seeds 1000,1001 [--perfect] [--cells WORLD:DB,...]``.

For each run it builds the forward map (default options otherwise) at the logged poses and
at the sweep pose graph's correction with its likelihood-ratio test left out, and prints per
run: whether the graph's test kept the correction, the last E-step's log-likelihood of each
(nats, total and its difference), the graph's noise gain, and the top-K F1 of each. Any rule
``corrected when LL_corrected - LL_logged > c * noise`` can then be scored from the rows
(the summary does so for a few ``c``, with and without the test deciding first). Tuning uses
seeds >= 1000 only.

``--summarise FILE`` reads the rows a run appended to ``FILE`` (``--json FILE``) and prints,
per rule and cell, the mean top-K F1 the rule's choice would score: ``test`` (the graph's
test), ``final`` (the EMs' last log-likelihoods), ``common`` (the log-likelihoods after as
many iterations as both EMs ran: ``ForwardOptions(pose_choice="likelihood")``), ``rej-``
(the rule asked only where the test rejected: ``pose_choice="rejected"``), ``always`` and
``never`` (the correction without its test; the logged poses), ``c`` the penalty
(``ForwardOptions.pose_penalty``); ``held-out`` and ``rej-held-out`` the held-out judge
(``pose_choice="held-out"``), everywhere and where the test rejected. Each row also holds
both EM maps' expected surface (the posterior's sum over the observed cells, its cells above
0.5 and the observed cells), for a judge that charges a map for its surfaces.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from dataclasses import replace

import numpy as np

from respgrid import ForwardOptions, forward_map
from respgrid.evaluate import evaluate_map
from respgrid.experiments.study import Variant, _sonar_for, make_run
from respgrid.forward.inference import _corrected_poses, _held_out, _sweep_folds
from respgrid.forward.poses import graph_options

PENALTIES = (0.0, 1.0, 2.0, 4.0)


def _build(run, sonar, poses, options):
    rd = run.sim.readings
    fmap = forward_map(run.truth.spec, sonar, *poses, rd.r, options=options)
    truth = run.truth
    f1 = evaluate_map(fmap.occupancy(), "forward", occupied=truth.occupied, seen=truth.seen).f1
    # the EM's own map (before the fusion) over the cells the readings saw: its expected
    # surface (the sum of the occupancy) and its occupied cells, for a judge that charges a
    # map for its surfaces
    em = fmap.posterior()
    seen = fmap.observed()
    surface = (float(em[seen].sum()), int(np.count_nonzero(em[seen] > 0.5)), int(seen.sum()))
    return f1, fmap.report.log_likelihood, fmap.iterations, surface


def _margin(row: dict, how: str) -> float:
    """The corrected poses' log-likelihood less the logged poses' (nats) by rule ``how``."""
    a, b = row["ll_logged"], row["ll_corrected"]
    if how == "final":
        return b[-1] - a[-1]
    both = min(len(a), len(b))
    return b[both - 1] - a[both - 1]


def summarise(path: str) -> None:
    """The rules of the module docstring scored from the rows in ``path``."""
    with open(path) as lines:
        rows = [json.loads(line) for line in lines]
    rules = {"test": lambda row: row["kept"]}
    for how in ("final", "common"):
        for c in (0, 4, 12, 24, 32):
            rules[f"{how} c={c}"] = lambda row, h=how, c=c: _margin(row, h) > c * row["noise"]
            rules[f"rej-{how} c={c}"] = lambda row, h=how, c=c: (
                row["kept"] or (_margin(row, h) > c * row["noise"])
            )
    if all("held_logged" in row for row in rows):  # rows written from session 10 on
        rules["held-out"] = lambda row: row["held_corrected"][0] > row["held_logged"][0]
        rules["rej-held-out"] = lambda row: (
            row["kept"] or row["held_corrected"][0] > row["held_logged"][0]
        )
    rules["always"] = lambda row: True
    rules["never"] = lambda row: False
    groups: dict[tuple, list[dict]] = {}
    for row in rows:
        groups.setdefault((row["perfect"], row["world"], row["margin"]), []).append(row)
    for perfect in (False, True):
        keys = [key for key in groups if key[0] == perfect]
        if not keys:
            continue
        names = " ".join(f"{w}:{m:.0f}({len(groups[(p, w, m)])})" for p, w, m in keys)
        print(f"{'perfect' if perfect else 'drifting'} odometry: {names}")
        for name, rule in rules.items():
            means = [
                statistics.fmean(
                    row["f1_corrected"] if rule(row) else row["f1_logged"] for row in groups[key]
                )
                for key in keys
            ]
            picks = sum(bool(rule(row)) for key in keys for row in groups[key])
            row_text = " ".join(f"{m:.3f}" for m in means)
            print(f"  {name:<16} {row_text}  mean {statistics.fmean(means):.4f}  corrected {picks}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="1000,1001,1002,1003,1004")
    parser.add_argument("--perfect", action="store_true")
    parser.add_argument("--cells", default="")
    parser.add_argument("--json", default="", help="append one JSON row per run to this file")
    parser.add_argument("--summarise", default="", help="score the rules from these rows")
    args = parser.parse_args()
    if args.summarise:
        summarise(args.summarise)
        return 0
    seeds = [int(s) for s in args.seeds.split(",")]
    if args.cells:
        cells = [(c.split(":")[0], float(c.split(":")[1])) for c in args.cells.split(",")]
    else:
        cells = [(w, m) for w in ("paper-lab", "mirror-hallway") for m in (31.0, 44.0, 55.0)]
    off = replace(ForwardOptions(), poses=False)
    rules = {"test": []} | {f"ll c={c:g}": [] for c in PENALTIES}
    rules |= {f"rej c={c:g}": [] for c in PENALTIES}
    per_cell: dict[str, list[float]] = {name: [] for name in rules}
    for world, margin in cells:
        cell: dict[str, list[float]] = {name: [] for name in rules}
        for seed in seeds:
            run = make_run(world, seed, margin_db=margin, perfect_odometry=args.perfect)
            sonar, _, _ = _sonar_for(Variant(method="bayes", directions=8), run)
            rd = run.sim.readings
            models = [sonar] * rd.x.size
            logged = (rd.x, rd.y, rd.theta)
            _, tested = _corrected_poses(logged, rd.r, models, graph_options(2))
            free, fix = _corrected_poses(
                logged, rd.r, models, replace(graph_options(2), test_level=0.0)
            )
            start = time.thread_time()
            f1_l, ll_l, it_l, s_l = _build(run, sonar, logged, off)
            f1_u, ll_u, it_u, s_u = _build(run, sonar, free, off)
            cost = time.thread_time() - start
            # the held-out judge (pose_choice="held-out"): odd and even sweeps in turn
            folds = _sweep_folds(logged)
            both = (sonar, None, models)
            held_l = _held_out(run.truth.spec, both, logged, (rd.r, None), folds, off)
            held_u = _held_out(run.truth.spec, both, free, (rd.r, None), folds, off)
            row = {
                "world": world,
                "margin": margin,
                "seed": seed,
                "perfect": args.perfect,
                "kept": bool(tested.kept),
                "gain": fix.gain,
                "noise": fix.noise_gain,
                "ll_logged": list(ll_l),
                "ll_corrected": list(ll_u),
                "f1_logged": f1_l,
                "f1_corrected": f1_u,
                "surface_logged": list(s_l),
                "surface_corrected": list(s_u),
                "held_logged": list(held_l),
                "held_corrected": list(held_u),
                "readings": int(rd.x.size),
                "sweeps": int(fix.shift.shape[0]),
            }
            if args.json:
                with open(args.json, "a") as out:
                    out.write(json.dumps(row) + "\n")
            ll_l, ll_u = ll_l[-1], ll_u[-1]
            diff = ll_u - ll_l
            print(
                f"{world:<15}{margin:.0f} dB seed {seed}: test {'kept' if tested.kept else 'rej '}"
                f" gain {fix.gain:7.1f} noise {fix.noise_gain:6.1f} | LL logged {ll_l:10.1f}"
                f" corrected {ll_u:10.1f} diff {diff:+8.1f} | F1 logged {f1_l:.3f} "
                f"corrected {f1_u:.3f} | held-out diff {held_u[0] - held_l[0]:+8.1f} "
                f"| it {it_l}/{it_u} {cost:.1f} s",
                flush=True,
            )
            cell["test"].append(f1_u if tested.kept else f1_l)
            for c in PENALTIES:
                pick = diff > c * fix.noise_gain
                cell[f"ll c={c:g}"].append(f1_u if pick else f1_l)
                cell[f"rej c={c:g}"].append(f1_u if (tested.kept or pick) else f1_l)
        print(
            f"{world:<15}{margin:.0f} dB  "
            + "  ".join(f"{n} {statistics.fmean(v):.3f}" for n, v in cell.items()),
            flush=True,
        )
        for name, values in cell.items():
            per_cell[name].append(statistics.fmean(values))
    for name, values in per_cell.items():
        row = " / ".join(f"{v:.3f}" for v in values)
        print(f"{name:<10} {row}  mean {statistics.fmean(values):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
