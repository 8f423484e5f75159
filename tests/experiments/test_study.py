"""The study's rows, its observability ceiling on a tiny simulated run, and the targets."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.evaluate import MapMetrics
from respgrid.experiments.claims import forward_targets
from respgrid.experiments.study import (
    CLASSIC,
    FORWARD,
    PAPER_CONFIGS,
    STUDY_ROWS,
    MapResult,
    Run,
    Variant,
    aggregate,
    run_ceiling,
    score_variant,
)
from respgrid.io.rigs import Rig, SensorMount
from respgrid.sim import EchoModel, Polyline, Trajectory, World, simulate


def test_study_rows_are_the_nine_configurations_the_classic_grid_and_forward() -> None:
    assert [v.label for v in PAPER_CONFIGS] == [
        f"{m} n={n}" for m in ("bayes", "dempster-shafer", "winner-take-all") for n in (1, 8, 16)
    ]
    assert (*PAPER_CONFIGS, CLASSIC, FORWARD) == STUDY_ROWS
    assert FORWARD.label == "forward"
    assert FORWARD.directions is None


def test_ceiling_of_a_tiny_run_hand_computed() -> None:
    # A mirror wall at y = 1.05 m; one pose at the origin, two fixed sonars (20 degree beam):
    # "up" meets the wall at normal incidence (a plane echo at 1.05 m), "slant" 0.8 rad to
    # the right of it meets the wall 46 degrees off normal, beyond the critical angle: no
    # echo, but the wall cells in its cone are seen.
    world = World(
        name="wall",
        polylines=(Polyline(name="w", points=[[-5.0, 1.05], [5.0, 1.05]], material="mirror"),),
    )
    rig = Rig(
        name="two",
        sensors=(
            SensorMount(name="up", yaw=math.pi / 2),
            SensorMount(name="slant", yaw=math.pi / 2 - 0.8),
        ),
    )
    trajectory = Trajectory(waypoints=np.array([[0.0, 0.0]]), sweeps=1)
    run = simulate(world, rig, trajectory=trajectory, echo=EchoModel.ideal(), rng=0)
    assert run.readings.cause is not None
    assert run.readings.cause.tolist() == ["plane", "no-echo"]
    spec = GridSpec(resolution=0.1, shape=(20, 40), origin=(-2.0, -0.5))
    truth = run.truth(spec)
    seen_wall = np.argwhere(truth.occupied & truth.seen).tolist()
    assert seen_wall == [[15, c] for c in (*range(18, 22), *range(27, 36))]
    f1, best = run_ceiling(run, truth)
    # The echo's arc spans x = +-0.182 m on row 15: columns 18..21; within one cell of it
    # lie columns 17..22, of which the wall's seen cells are 18..21. Recall: those 4 of the
    # 13 seen wall cells (none of the slant cone's is within a cell); F1 = 2 R / (1 + R).
    assert np.argwhere(best).tolist() == [[15, c] for c in range(18, 22)]
    assert f1 == pytest.approx(2 * (4 / 13) / (1 + 4 / 13))


def _result(world: str, seed: int, variant: Variant, f1: float, **run: Any) -> MapResult:
    """A scored map with only what the targets read: world, seed, angle, ceiling, F1."""
    fake = Run(
        world=world,
        seed=seed,
        sim=None,  # type: ignore[arg-type]
        truth=None,  # type: ignore[arg-type]
        critical_angle_deg=run.get("angle", 40.5),
        margin_db=55.0,
        odometry=run.get("odometry", "drift"),
        ceiling=run.get("ceiling", 0.84),
    )
    metrics = MapMetrics(
        auc=0.5,
        precision=f1,
        recall=f1,
        f1=f1,
        f1_threshold=f1,
        ghost_cells=0,
        noise_cells=0,
        specular_hard_recall=math.nan,
        map_score=0.0,
    )
    return MapResult(
        variant=variant,
        run=fake,
        metrics=metrics,
        us_per_reading=1.0,
        bytes_per_cell=None,
        min_value=0.0,
        share_below_half=0.0,
        occupied_below_half=0.0,
    )


def _cell(world: str, forward: list[float], **run: Any) -> list[MapResult]:
    bayes8 = Variant(method="bayes", directions=8)
    out = []
    for seed, fwd in enumerate(forward):
        for v in PAPER_CONFIGS:
            out.append(_result(world, seed, v, 0.60 if v == bayes8 else 0.50, **run))
        out.append(_result(world, seed, CLASSIC, 0.65, **run))  # not one of the nine
        out.append(_result(world, seed, FORWARD, fwd, **run))
    return out


def test_forward_targets_hand_computed() -> None:
    # best of nine: Bayes n = 8 at 0.60 (the classic grid's 0.65 does not count); ceiling
    # 0.84: target 0.60 + max(0.03, 0.24 / 3) = 0.68.
    passes = _cell("paper-lab", [0.75] * 8 + [0.59] * 2)  # mean 0.718, 8 of 10 above
    few = _cell("mirror-hallway", [0.75] * 7 + [0.59] * 3)  # mean 0.702, only 7 above
    low = _cell("paper-lab", [0.69] * 8 + [0.59] * 2, angle=15.0)  # mean 0.67 < 0.68
    office = _cell("office", [0.59] * 10, odometry="perfect")  # below best
    drift_office = _cell("office", [0.9] * 10)  # not a target cell
    cells = forward_targets(passes + few + low + office + drift_office)
    got = {(c["world"], c["critical_angle_deg"]): c for c in cells}
    assert sorted(got) == [
        ("mirror-hallway", 40.5),
        ("office", 40.5),
        ("paper-lab", 15.0),
        ("paper-lab", 40.5),
    ]
    lab = got[("paper-lab", 40.5)]
    assert lab["best"] == "bayes n=8"
    assert lab["best_f1"] == pytest.approx(0.60)
    assert lab["ceiling"] == pytest.approx(0.84)
    assert lab["target"] == pytest.approx(0.68)
    assert lab["forward_f1"] == pytest.approx(0.718)
    assert (lab["forward_above_best_seeds"], lab["seeds"], lab["passes"]) == (8, 10, True)
    assert got[("mirror-hallway", 40.5)]["forward_above_best_seeds"] == 7
    assert got[("mirror-hallway", 40.5)]["passes"] is False
    assert got[("paper-lab", 15.0)]["passes"] is False
    perfect = got[("office", 40.5)]
    assert (perfect["odometry"], perfect["target"], perfect["passes"]) == ("perfect", 0.6, False)
    # the minimum gain binds when the ceiling is close to the best
    near = forward_targets(_cell("paper-lab", [0.7] * 10, ceiling=0.63))
    assert near[0]["target"] == pytest.approx(0.63)
    # without forward maps the cell is reported, unjudged
    nine = [r for r in passes if r.variant != FORWARD]
    assert forward_targets(nine)[0]["passes"] is None


def test_every_study_row_scores_a_tiny_run() -> None:
    # A mirror-walled box, the rotating head on a short path: every row of the study is
    # built from the same readings and lands in one aggregate row of its own.
    world = World(
        name="box",
        polylines=(
            Polyline(
                name="walls",
                points=[[-1.5, -1.0], [1.5, -1.0], [1.5, 1.0], [-1.5, 1.0]],
                closed=True,
                material="mirror",
            ),
        ),
    )
    sim = simulate(
        world,
        "rotating",
        trajectory=Trajectory(waypoints=np.array([[-0.5, 0.0], [0.5, 0.0]]), sweeps=2),
        rng=0,
    )
    truth = sim.truth(GridSpec(resolution=0.05, shape=(48, 68), origin=(-1.7, -1.2)))
    ceiling, ceiling_map = run_ceiling(sim, truth)
    run = Run(
        world="box",
        seed=0,
        sim=sim,
        truth=truth,
        critical_angle_deg=40.5,
        margin_db=55.0,
        ceiling=ceiling,
        ceiling_map=ceiling_map,
    )
    results = [score_variant(v, run, keep_maps=False) for v in STUDY_ROWS]
    forward = results[-1]
    assert forward.variant == FORWARD
    assert forward.bytes_per_cell is None
    assert isinstance(forward.iterations, int)
    assert forward.iterations >= 1
    assert 0.0 <= forward.metrics.f1 <= 1.0
    assert results[0].iterations is None
    assert results[0].bytes_per_cell == 8  # Bayes n = 1: 4 (n + 1)
    rows = aggregate(results)
    assert [(r["method"], r["directions"]) for r in rows] == [
        (v.method, v.directions) for v in STUDY_ROWS
    ]
    share = next(r for r in rows if r["method"] == "forward")["ceiling_share"]["mean"]
    assert share == pytest.approx(forward.metrics.f1 / ceiling)
