"""The forward map's build step: ``grid_step("forward")`` in the pipeline (issue 14)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from respgrid.cli import main
from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError
from respgrid.forward import ForwardMap
from respgrid.mapping.tiles import GridRecipe
from respgrid.pipeline.build import (
    FORWARD,
    BuildConfig,
    Checkpoints,
    build,
    forward,
    fuse,
    grid_step,
    planned_outputs,
    write_outputs,
)
from respgrid.pipeline.fleet import FleetOptions


def _csv(path: Path, count: int = 200, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, 0.02, (count, 2)), axis=0) + 1.0
    rows = np.column_stack(
        [
            np.arange(count) * 0.01,
            walk[:, 0],
            walk[:, 1],
            rng.uniform(0, 2 * np.pi, count),
            rng.uniform(0.3, 2.0, count),
        ]
    )
    np.savetxt(path, rows, delimiter=",", header="t,x,y,theta,range", comments="", fmt="%.9g")
    return path


def test_forward_is_the_batch_step_chosen_by_name() -> None:
    assert grid_step(FORWARD) is forward
    assert grid_step("bayes") is fuse


def test_a_library_build_equals_the_cli_build(tmp_path: Path) -> None:
    csv = _csv(tmp_path / "run.csv")
    args = ["--method", "forward", "--resolution", "0.1", "--max-range", "3"]
    assert main(["build", str(csv), "--out", str(tmp_path / "cli"), *args]) == 0
    recipe = GridRecipe(resolution=0.1, sonar=SonarModel(max_range=3.0))
    config = BuildConfig(inputs=(csv,), grid=recipe, method=FORWARD)
    seen: list[tuple[int, int]] = []
    result = build(config, progress=lambda done, total: seen.append((done, total)))
    assert isinstance(result.grid, ForwardMap)
    assert seen
    assert seen[-1][0] == result.grid.iterations
    written = write_outputs(result, tmp_path / "api")
    assert written == planned_outputs(config, tmp_path / "api")
    a, b = ForwardMap.load(tmp_path / "cli.npz"), ForwardMap.load(tmp_path / "api.npz")
    assert a.spec == b.spec
    np.testing.assert_array_equal(a.occupancy(), b.occupancy())


def test_a_bounded_forward_build_keeps_the_recipe_bounds(tmp_path: Path) -> None:
    csv = _csv(tmp_path / "run.csv", 50)
    bounds = GridSpec.from_bounds(0.0, 0.0, 2.0, 2.0, resolution=0.1)
    recipe = GridRecipe(resolution=0.1, sonar=SonarModel(max_range=3.0), bounds=bounds)
    result = build(BuildConfig(inputs=(csv,), grid=recipe, method=FORWARD))
    assert result.grid.spec == bounds


def test_the_config_refuses_what_a_forward_map_cannot_do() -> None:
    recipe = GridRecipe(resolution=0.1)
    inputs = (Path("a.csv"),)
    with pytest.raises(ConfigError, match=r"batch method must be 'forward' or None \(got 'em'\)"):
        BuildConfig(inputs=inputs, grid=recipe, method="em")
    with pytest.raises(ConfigError, match=r"--half-life: .* does not forget .*--method forward"):
        BuildConfig(inputs=inputs, grid=GridRecipe(resolution=0.1, half_life=5.0), method=FORWARD)
    with pytest.raises(ConfigError, match=r"--workers/--scheduler: .*one process"):
        BuildConfig(inputs=inputs, grid=recipe, fleet=FleetOptions(workers=2), method=FORWARD)
    checkpoints = Checkpoints(path=Path("c.npz"), every_readings=5)
    with pytest.raises(ConfigError, match=r"--checkpoint-every.*no partial state"):
        BuildConfig(inputs=inputs, grid=recipe, checkpoints=checkpoints, method=FORWARD)
    quiet = BuildConfig(inputs=inputs, grid=recipe, checkpoints=Checkpoints(path=Path("c.npz")))
    assert quiet.name == "bayes"
