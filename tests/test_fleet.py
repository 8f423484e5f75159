"""Fleet builds on a 2-worker local Dask cluster equal the sequential build."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import GridRecipe, TiledGrid
from respgrid.pipeline.checkpoint import ReadingBatch
from respgrid.pipeline.fleet import (
    FleetOptions,
    FleetReport,
    Shard,
    build_fleet,
    build_shard,
    merge_grids,
    merge_states,
    sequential_equivalent,
    shard_ranges,
    tree_depth,
)

distributed = pytest.importorskip("distributed")

SONAR = SonarModel(max_range=5.0)
METHODS = ["bayes", "dempster-shafer", "winner-take-all"]


@pytest.fixture(scope="module")
def client() -> Iterator[Any]:
    cluster = distributed.LocalCluster(
        n_workers=2,
        threads_per_worker=1,
        processes=True,
        dashboard_address=":0",
        silence_logs=50,
    )
    with distributed.Client(cluster) as c:
        yield c
    cluster.close()


def _batch(count: int, seed: int = 0, models: bool = False) -> ReadingBatch:
    rng = np.random.default_rng(seed)
    wide = SonarModel(max_range=4.0, beam_width=0.5)
    return ReadingBatch.of(
        rng.uniform(0, 12, count),
        rng.uniform(0, 12, count),
        rng.uniform(-4, 4, count),
        rng.uniform(0.05, 6.0, count),
        t=np.arange(count, dtype=float),
        models=[SONAR if i % 4 else wide for i in range(count)] if models else None,
    )


def _assert_equal(fleet: ResponseGrid, seq: ResponseGrid) -> None:
    assert fleet.spec == seq.spec
    for name, arr in seq.layers().items():
        # Sums (Bayes, Dempster-Shafer) are added in another order: float32 rounding only.
        np.testing.assert_allclose(fleet.layers()[name], arr, rtol=1e-5, atol=1e-4, err_msg=name)
    if seq.method.value == "winner-take-all":
        for name, arr in seq.layers().items():
            np.testing.assert_array_equal(fleet.layers()[name], arr)
    np.testing.assert_allclose(fleet.occupancy(), seq.occupancy(), atol=1e-5)
    np.testing.assert_array_equal(fleet.coverage_bits(), seq.coverage_bits())
    np.testing.assert_array_equal(fleet.hits(), seq.hits())
    assert (fleet.used, fleet.skipped, fleet.time) == (seq.used, seq.skipped, seq.time)


@pytest.mark.parametrize("method", METHODS)
def test_tiled_fleet_build_equals_sequential(client: Any, method: str) -> None:
    batch = _batch(6000, models=method == "bayes")
    recipe = GridRecipe(resolution=0.05, sonar=SONAR, method=method, tile_cells=64, hits=True)
    grid, report = build_fleet(batch, recipe, FleetOptions(workers=2, shards=5), client=client)
    seq = sequential_equivalent(batch, recipe)
    assert isinstance(grid, TiledGrid)
    assert isinstance(seq, TiledGrid)
    assert sorted(grid.tiles) == sorted(seq.tiles)
    assert grid.extent() == seq.extent()
    _assert_equal(grid.to_grid(), seq.to_grid())
    assert report.shards == 5
    assert report.workers == 2
    assert report.readings == 6000
    assert len(report.build_seconds) == 5
    assert len(report.merge_seconds) == 4
    assert "5 shards on 2 workers" in report.text()


def test_fixed_fleet_build_equals_sequential(client: Any) -> None:
    batch = _batch(3000, seed=2)
    spec = GridSpec.from_bounds(1.0, 1.0, 9.0, 9.0, resolution=0.05)
    recipe = GridRecipe(
        resolution=0.05, sonar=SONAR, method="dempster-shafer", bounds=spec, hits=True
    )
    grid, _ = build_fleet(batch, recipe, FleetOptions(workers=2, shards=3), client=client)
    seq = sequential_equivalent(batch, recipe)
    assert isinstance(grid, ResponseGrid)
    assert isinstance(seq, ResponseGrid)
    _assert_equal(grid, seq)
    assert grid.clipped == seq.clipped


def test_cli_fleet_build_on_a_scheduler_equals_the_sequential_cli_build(
    client: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from respgrid.cli import main

    paths = []
    for i in range(2):  # two robots' logs, mapped as one
        b = _batch(1500, seed=10 + i)
        rows = np.column_stack([b.t + 1e4 * i, b.x, b.y, b.theta, b.r])
        path = tmp_path / f"robot{i}.csv"
        np.savetxt(path, rows, delimiter=",", header="t,x,y,theta,range", comments="")
        paths.append(str(path))
    common = ["--resolution", "0.05", "--max-range", "5", "--method", "winner-take-all"]
    assert main(["build", *paths, "--out", str(tmp_path / "seq"), *common]) == 0
    address = client.scheduler.address  # the 2-worker cluster, as an existing scheduler
    fleet_args = ["--out", str(tmp_path / "fleet"), "--scheduler", address, "--shards", "3"]
    assert main(["build", *paths, *fleet_args, *common]) == 0
    assert "fleet      3000 readings in 3 shards on 2 workers" in capsys.readouterr().err
    seq = ResponseGrid.load(tmp_path / "seq.npz")
    fleet = ResponseGrid.load(tmp_path / "fleet.npz")
    assert fleet.spec == seq.spec
    for name, arr in seq.layers().items():
        np.testing.assert_array_equal(fleet.layers()[name], arr)
    assert fleet.used == seq.used


def test_merge_is_exact_without_a_cluster() -> None:
    batch = _batch(800, seed=3)
    recipe = GridRecipe(resolution=0.05, sonar=SONAR, method="bayes", tile_cells=40, hits=True)
    states = [build_shard(Shard.of(batch.part(a, b)), recipe, 1) for a, b in shard_ranges(800, 3)]
    merged = merge_states(merge_states(states[0], states[1]), states[2])
    assert len(merged[0]["fleet_merges"]) == 2
    assert len(merged[0]["fleet_builds"]) == 3
    from respgrid.pipeline.checkpoint import grid_from_state

    grid = grid_from_state(*merged, "merged")
    seq = sequential_equivalent(batch, recipe)
    assert isinstance(grid, TiledGrid)
    assert isinstance(seq, TiledGrid)
    _assert_equal(grid.to_grid(seq.extent()), seq.to_grid())


def test_shards_pack_models_compactly() -> None:
    batch = _batch(100, models=True)
    shard = Shard.of(batch)
    assert len(shard.models) == 2
    assert shard.codes is not None
    assert shard.codes.dtype == np.int32
    assert list(shard.unpack().models or []) == list(batch.models or [])
    assert Shard.of(_batch(3)).unpack().models is None


def test_helpers_and_refusals() -> None:
    assert shard_ranges(10, 3) == [(0, 3), (3, 7), (7, 10)]
    assert shard_ranges(2, 5) == [(0, 1), (1, 2)]
    assert [tree_depth(k) for k in (1, 2, 3, 4, 5)] == [0, 1, 2, 2, 3]
    with pytest.raises(ConfigError, match=r"shards must be >= 1 \(got 0\)"):
        shard_ranges(10, 0)
    with pytest.raises(ConfigError, match=r"exactly one of workers .* or scheduler"):
        FleetOptions()
    with pytest.raises(ConfigError, match=r"exactly one of workers"):
        FleetOptions(workers=2, scheduler="tcp://x:1")
    with pytest.raises(ConfigError, match=r"fleet shards must be an integer >= 1 \(got 0\)"):
        FleetOptions(workers=2, shards=0)
    recipe = GridRecipe(resolution=0.05)
    with pytest.raises(ConfigError, match=r"needs at least one reading"):
        build_fleet(ReadingBatch.of([], [], [], []), recipe, FleetOptions(workers=1))
    a, b = TiledGrid(0.05, tile_cells=8), TiledGrid(0.05, tile_cells=16)
    with pytest.raises(
        ConfigError, match=r"cannot merge .* grids, methods, sensor models or layers differ"
    ):
        merge_grids(a, b)
    fixed = ResponseGrid(GridSpec(resolution=0.05, shape=(2, 2)))
    with pytest.raises(ConfigError, match=r"cannot merge"):
        merge_grids(a, fixed)
    with pytest.raises(ConfigError, match=r"cannot merge"):
        merge_grids(fixed, ResponseGrid(GridSpec(resolution=0.05, shape=(3, 2))))
    with pytest.raises(ConfigError, match=r"recipe bounds have 0.1 m cells, resolution is 0.05"):
        GridRecipe(resolution=0.05, bounds=GridSpec(resolution=0.1, shape=(2, 2)))
    report = FleetReport(
        shards=1, workers=1, readings=1, build_seconds=(0.5,), merge_seconds=(), wall_seconds=1.0
    )
    assert "0 in a tree" in report.text()


def test_unreachable_scheduler_is_a_clear_error() -> None:
    with pytest.raises(
        ConfigError, match=r"cannot reach the Dask scheduler at 'tcp://127.0.0.1:9'"
    ):
        build_fleet(
            _batch(3), GridRecipe(resolution=0.05), FleetOptions(scheduler="tcp://127.0.0.1:9")
        )


def test_a_local_cluster_is_started_and_closed() -> None:
    batch = _batch(200, seed=4)
    recipe = GridRecipe(resolution=0.05, sonar=SONAR, method="winner-take-all", tile_cells=64)
    grid, report = build_fleet(batch, recipe, FleetOptions(workers=1))
    seq = sequential_equivalent(batch, recipe)
    assert isinstance(grid, TiledGrid)
    assert isinstance(seq, TiledGrid)
    assert report.workers == 1
    assert report.shards == 2
    np.testing.assert_array_equal(grid.occupancy(), seq.occupancy())
