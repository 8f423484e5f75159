"""Fleet benchmark: a W3-sized build (1,000,000 readings, 100 x 100 m) on 1 and 2 Dask workers.

Two W3-sized workloads (``benchmarks/run.py``'s W3 sizes: 20 degree beam, ranges uniform in
1-5 m, 4 cm cells, Bayes with n = 8, an unbounded map of 256-cell tiles):

- ``path``: a robot sweeping the 100 x 100 m area in 2 m lanes, readings in time order, so a
  shard (a stretch of time) covers a band of the map: the case fleet builds are for;
- ``uniform``: W3's random variant, sensor positions uniform over the area: every shard
  touches every tile, the worst case for the merges.

Runs, measured in the same process, one after the other:

- ``seq``: one process, :func:`respgrid.pipeline.checkpoint.build_in_chunks`, kernel threads on all
  cores (what one machine does without Dask);
- ``fleet-1``: a local cluster of 1 worker process, 1 kernel thread;
- ``fleet-2``: 2 worker processes, 1 kernel thread each (the same cores as ``seq``).

Each fleet row gives the wall time (cluster start excluded, scatter, shard builds, the merge
tree and the transfer of the result included), the speed-up against ``sequential`` and
``fleet-1``, the merge cost (seconds in merge tasks, and their share of the wall time) and
the megabytes of partial states merged. The fleet maps are checked against the sequential
one (1e-4 in log-odds) before a figure is printed.

Run: ``python benchmarks/bench_fleet.py [--readings N] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from typing import Any

import numba
import numpy as np

from respgrid.core.sonar import SonarModel
from respgrid.mapping.tiles import GridRecipe, TiledGrid
from respgrid.pipeline.checkpoint import ReadingBatch, build_in_chunks
from respgrid.pipeline.fleet import FleetOptions, build_fleet


def _batch(count: int, workload: str, seed: int = 3) -> ReadingBatch:
    rng = np.random.default_rng(seed)
    if workload == "uniform":
        x, y = rng.uniform(0.0, 100.0, count), rng.uniform(0.0, 100.0, count)
    else:  # 50 lanes of 100 m, 2 m apart, driven back and forth
        s = np.linspace(0.0, 5000.0, count, endpoint=False)
        lane = np.floor(s / 100.0)
        along = s - 100.0 * lane
        x = np.where(lane % 2 == 0, along, 100.0 - along)
        y = 1.0 + 2.0 * lane
    return ReadingBatch.of(
        x,
        y,
        rng.uniform(0.0, 2 * np.pi, count),
        rng.uniform(1.0, 5.0, count),
        t=np.arange(count) * 0.01,
    )


def _same(a: TiledGrid, b: TiledGrid) -> bool:
    spec = b.extent()
    la, lb = a.to_grid(spec).layers(), b.to_grid(spec).layers()
    return a.extent() == spec and all(np.allclose(la[k], lb[k], rtol=1e-5, atol=1e-4) for k in lb)


def _fleet(batch: ReadingBatch, recipe: GridRecipe, workers: int) -> dict[str, Any]:
    """Build on a fresh local cluster of ``workers`` processes with 1 kernel thread each."""
    import dask.distributed as dd

    cluster = dd.LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=50,
    )
    try:
        with dd.Client(cluster) as client:
            opts = FleetOptions(workers=workers, kernel_threads=1)
            build_fleet(batch.part(0, 2000), recipe, opts, client=client)  # warm the workers
            start = time.perf_counter()
            grid, report = build_fleet(batch, recipe, opts, client=client)
            wall = time.perf_counter() - start
    finally:
        cluster.close()
    assert isinstance(grid, TiledGrid)
    return {"grid": grid, "wall": wall, "report": report}


def _workload(name: str, count: int) -> list[dict[str, Any]]:
    batch = _batch(count, name)
    recipe = GridRecipe(
        resolution=0.04,
        sonar=SonarModel(max_range=5.5),
        method="bayes",
        directions=8,
        tile_cells=256,
    )
    warm = recipe.make()
    build_in_chunks(warm, batch.part(0, 2000))  # compile / load the kernels first
    seq = recipe.make()
    start = time.perf_counter()
    build_in_chunks(seq, batch)
    seq_wall = time.perf_counter() - start
    assert isinstance(seq, TiledGrid)
    rows: list[dict[str, Any]] = [
        {
            "workload": name,
            "run": "seq",
            "workers": 0,
            "wall_s": seq_wall,
            "tiles": len(seq.tiles),
            "state_mb_full": seq.nbytes / 1e6,
        }
    ]
    one = None
    for workers in (1, 2):
        out = _fleet(batch, recipe, workers)
        if not _same(out["grid"], seq):
            raise SystemExit(f"{name} fleet-{workers}: the map differs from the sequential one")
        rep = out["report"]
        merge = sum(rep.merge_seconds)
        one = out["wall"] if workers == 1 else one
        rows.append(
            {
                "workload": name,
                "run": f"fleet-{workers}",
                "workers": workers,
                "wall_s": out["wall"],
                "shards": rep.shards,
                "build_s": sum(rep.build_seconds),
                "merge_s": merge,
                "merges": len(rep.merge_seconds),
                "merge_share": merge / out["wall"],
                "state_mb": sum(rep.state_bytes) / 1e6,
                "speedup_vs_seq": seq_wall / out["wall"],
                "speedup_vs_fleet1": (one or out["wall"]) / out["wall"],
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--readings", type=int, default=1_000_000)
    parser.add_argument("--workloads", default="path,uniform")
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args(argv)
    print(
        f"{args.readings:,} readings, 100 x 100 m, 4 cm cells, bayes n = 8, 256-cell tiles; "
        f"{os.cpu_count()} cores, numba {numba.__version__}"
    )
    print(
        f"{'workload':<8} {'run':<8} {'wall s':>7} {'shards':>6} {'build s':>8} {'merge s':>8} "
        f"{'merge %':>7} {'MB in':>7} {'vs seq':>7} {'vs 1 w':>7}"
    )
    rows: list[dict[str, Any]] = []
    for name in args.workloads.split(","):
        for r in _workload(name, args.readings):
            rows.append(r)
            if r["workers"] == 0:
                print(
                    f"{name:<8} {'seq':<8} {r['wall_s']:>7.2f}   ({r['tiles']} tiles, "
                    f"{r['state_mb_full']:.0f} MB of state)"
                )
                continue
            print(
                f"{name:<8} {r['run']:<8} {r['wall_s']:>7.2f} {r['shards']:>6} "
                f"{r['build_s']:>8.2f} {r['merge_s']:>8.2f} {100 * r['merge_share']:>6.1f}% "
                f"{r['state_mb']:>7.0f} {r['speedup_vs_seq']:>6.2f}x "
                f"{r['speedup_vs_fleet1']:>6.2f}x"
            )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(rows, handle, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
