"""Fleet benchmark: 1,000,000 readings in 20 inputs, on one process and on 1 and 2 Dask workers.

W3-sized (``benchmarks/run.py``'s W3 sizes: 20 degree beam, ranges uniform in 1-5 m, 4 cm
cells, Bayes with n = 8, an unbounded map of 256-cell tiles), written as 20 readings CSVs in a
temporary folder, the logs of 20 robots (or one robot's 20 stretches):

- ``path``: a robot sweeping the 100 x 100 m area in 2 m lanes, readings in time order, each
  input a stretch of the sweep (a band of the map): the case fleet builds are for;
- ``uniform``: sensor positions uniform over the area in every input: every shard touches
  every tile, the worst case for the merges.

Runs, one after the other, each building ``respgrid build DIR`` from the files:

- ``seq``: one process (:func:`respgrid.pipeline.build.build`: read every input, then map
  with the kernel's threads on all cores);
- ``fleet-1`` and ``fleet-2``: the workers read their own inputs
  (:func:`respgrid.pipeline.remote.build_from_paths`) on a local cluster of 1 or 2 worker
  processes, 1 kernel thread each; the client sends paths and ranges only;
- ``scatter-2``: the earlier fleet path on 2 workers, the client reading every input and
  scattering the readings (:func:`respgrid.pipeline.fleet.build_fleet`), for comparison.

Each row gives the wall time (cluster start excluded; reading, the shard builds, the merge
tree and the result's transfer included), the seconds in shard tasks (reading and mapping)
and in merge tasks, the merge share of the wall time, the megabytes of partial states merged,
the bytes the client sent the workers (pickled tasks, or the scattered readings) and the
speed-ups against ``seq`` and ``fleet-1``. Every fleet map is checked against the sequential
one (1e-4 in log-odds) before its row is printed.

Run: ``python benchmarks/bench_fleet.py [--readings N] [--inputs K] [--json out.json]``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numba
import numpy as np

from respgrid.core.sonar import SonarModel
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import GridRecipe, TiledGrid
from respgrid.pipeline.build import BuildConfig, build, read_inputs
from respgrid.pipeline.fleet import FleetOptions, FleetReport, build_fleet
from respgrid.pipeline.remote import build_from_paths
from respgrid.pipeline.sources import list_inputs


def _write_inputs(folder: Path, count: int, inputs: int, workload: str, seed: int = 3) -> None:
    """``inputs`` readings CSVs holding ``count`` readings between them, in time order."""
    rng = np.random.default_rng(seed)
    if workload == "uniform":
        x, y = rng.uniform(0.0, 100.0, count), rng.uniform(0.0, 100.0, count)
    else:  # 50 lanes of 100 m, 2 m apart, driven back and forth
        s = np.linspace(0.0, 5000.0, count, endpoint=False)
        lane = np.floor(s / 100.0)
        along = s - 100.0 * lane
        x = np.where(lane % 2 == 0, along, 100.0 - along)
        y = 1.0 + 2.0 * lane
    rows = np.column_stack(
        [
            np.arange(count) * 0.01,
            x,
            y,
            rng.uniform(0.0, 2 * np.pi, count),
            rng.uniform(1.0, 5.0, count),
        ]
    )
    edges = np.linspace(0, count, inputs + 1).round().astype(int)
    for k in range(inputs):
        np.savetxt(
            folder / f"robot{k:02d}.csv",
            rows[edges[k] : edges[k + 1]],
            delimiter=",",
            header="t,x,y,theta,range",
            comments="",
            fmt="%.6f",
        )


def _recipe() -> GridRecipe:
    return GridRecipe(
        resolution=0.04,
        sonar=SonarModel(max_range=5.5),
        method="bayes",
        directions=8,
        tile_cells=256,
    )


def _same(a: ResponseGrid, b: ResponseGrid) -> bool:
    la, lb = a.layers(), b.layers()
    return a.spec == b.spec and all(np.allclose(la[k], lb[k], rtol=1e-5, atol=1e-4) for k in lb)


def _row(name: str, run: str, wall: float, rep: FleetReport, sent: int) -> dict[str, Any]:
    merge = sum(rep.merge_seconds)
    return {
        "workload": name,
        "run": run,
        "workers": rep.workers,
        "wall_s": wall,
        "shards": rep.shards,
        "shard_s": sum(rep.build_seconds),
        "merge_s": merge,
        "merges": len(rep.merge_seconds),
        "merge_share": merge / wall,
        "state_mb": sum(rep.state_bytes) / 1e6,
        "sent_bytes": sent,
        "readings": rep.readings,
    }


def _cluster(workers: int) -> Any:
    import dask.distributed as dd

    return dd.LocalCluster(
        n_workers=workers,
        threads_per_worker=1,
        processes=True,
        scheduler_port=0,
        dashboard_address=":0",
        silence_logs=50,
    )


def _fleet_runs(
    name: str, config: BuildConfig, warm: BuildConfig, seq: ResponseGrid
) -> list[dict[str, Any]]:
    import dask.distributed as dd

    rows = []
    for workers in (1, 2):
        opts = FleetOptions(workers=workers, kernel_threads=1)
        cluster = _cluster(workers)
        try:
            with dd.Client(cluster) as client:
                build_from_paths(replace(warm, fleet=opts), client=client)  # compile, load
                start = time.perf_counter()
                result = build_from_paths(replace(config, fleet=opts), client=client)
                wall = time.perf_counter() - start
                assert isinstance(result.grid, ResponseGrid)
                if not _same(result.grid, seq):
                    raise SystemExit(f"{name} fleet-{workers}: the map differs from seq")
                rep = result.fleet
                assert rep is not None
                assert rep.sent_bytes is not None
                rows.append(_row(name, f"fleet-{workers}", wall, rep, rep.sent_bytes))
                if workers == 2:  # the earlier path: the client reads and scatters
                    start = time.perf_counter()
                    batch = read_inputs(config).batch()
                    grid, rep = build_fleet(batch, config.grid, opts, client=client)
                    wall = time.perf_counter() - start
                    if not isinstance(grid, TiledGrid) or not _same(grid.to_grid(seq.spec), seq):
                        raise SystemExit(f"{name} scatter-2: the map differs from seq")
                    rows.append(_row(name, "scatter-2", wall, rep, 40 * len(batch)))
        finally:
            cluster.close()
    return rows


def _workload(name: str, count: int, inputs: int) -> list[dict[str, Any]]:
    with tempfile.TemporaryDirectory(prefix="bench_fleet_") as tmp:
        folder = Path(tmp) / "logs"
        folder.mkdir()
        _write_inputs(folder, count, inputs, name)
        small = Path(tmp) / "warm"
        small.mkdir()
        _write_inputs(small, 4000, 2, name)
        recipe = _recipe()
        config = BuildConfig(inputs=list_inputs([folder]), grid=recipe)
        warm = BuildConfig(inputs=list_inputs([small]), grid=recipe)
        build(warm)  # compile / load the kernels first
        start = time.perf_counter()
        seq = build(config)
        seq_wall = time.perf_counter() - start
        assert isinstance(seq.grid, ResponseGrid)
        rows: list[dict[str, Any]] = [
            {
                "workload": name,
                "run": "seq",
                "workers": 0,
                "wall_s": seq_wall,
                "map_s": seq.seconds,
                "readings": len(seq.inputs.readings),
                "cells": seq.grid.spec.rows * seq.grid.spec.cols,
                "state_mb_full": seq.grid.spec.rows
                * seq.grid.spec.cols
                * (seq.grid.state_bytes_per_cell + seq.grid.extra_bytes_per_cell)
                / 1e6,
            }
        ]
        rows += _fleet_runs(name, config, warm, seq.grid)
    one = next(r["wall_s"] for r in rows if r["run"] == "fleet-1")
    for r in rows:
        r["speedup_vs_seq"] = seq_wall / r["wall_s"]
        r["speedup_vs_fleet1"] = one / r["wall_s"]
    return rows


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--readings", type=int, default=1_000_000)
    parser.add_argument("--inputs", type=int, default=20)
    parser.add_argument("--workloads", default="path")
    parser.add_argument("--json", help="also write the results here")
    args = parser.parse_args(argv)
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")
    print(
        f"{args.readings:,} readings in {args.inputs} readings CSVs, 100 x 100 m, 4 cm cells, "
        f"bayes n = 8, 256-cell tiles; {os.cpu_count()} cores (load average {load:.2f}), "
        f"numba {numba.__version__}"
    )
    print(
        f"{'workload':<8} {'run':<9} {'wall s':>7} {'shards':>6} {'shard s':>8} {'merge s':>8} "
        f"{'merge %':>7} {'MB in':>6} {'client sent':>14} {'vs seq':>7} {'vs 1 w':>7}"
    )
    rows: list[dict[str, Any]] = []
    for name in args.workloads.split(","):
        for r in _workload(name, args.readings, args.inputs):
            rows.append(r)
            if r["run"] == "seq":
                print(
                    f"{name:<8} {'seq':<9} {r['wall_s']:>7.2f}   (reading "
                    f"{r['wall_s'] - r['map_s']:.2f} s, mapping {r['map_s']:.2f} s; "
                    f"{r['state_mb_full']:.0f} MB of state)"
                )
                continue
            per_input = r["sent_bytes"] / args.inputs
            sent = (
                f"{per_input / 1e3:.2f} kB/input"
                if per_input < 1e5
                else f"{r['sent_bytes'] / 1e6:.0f} MB"
            )
            print(
                f"{name:<8} {r['run']:<9} {r['wall_s']:>7.2f} {r['shards']:>6} "
                f"{r['shard_s']:>8.2f} {r['merge_s']:>8.2f} {100 * r['merge_share']:>6.1f}% "
                f"{r['state_mb']:>6.0f} {sent:>14} {r['speedup_vs_seq']:>6.2f}x "
                f"{r['speedup_vs_fleet1']:>6.2f}x"
            )
        seq = next(r for r in rows if r["workload"] == name and r["run"] == "seq")
        two = next(r for r in rows if r["workload"] == name and r["run"] == "fleet-2")
        print(
            f"{name:<8} per reading: seq {1e6 * seq['wall_s'] / seq['readings']:.2f} us "
            f"(2 cores, reading included), fleet-2 {1e6 * two['wall_s'] / two['readings']:.2f} "
            f"us wall, {1e6 * two['shard_s'] / two['readings']:.2f} us of worker time "
            "(read + map, one core)"
        )
    if args.json:
        with open(args.json, "w", encoding="utf-8") as handle:
            json.dump(rows, handle, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
