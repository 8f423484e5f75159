"""The build pipeline as a library: inputs -> readings -> grid -> outputs."""

from __future__ import annotations

import doctest
from pathlib import Path

import numpy as np
import pytest

import respgrid.pipeline.build
from respgrid.cli import main
from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, LogFormatError
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import GridRecipe, TiledGrid
from respgrid.pipeline.build import (
    BuildConfig,
    Checkpoints,
    build,
    fuse,
    grid_step,
    make_grid,
    planned_outputs,
    read_inputs,
    write_outputs,
)
from respgrid.pipeline.fleet import FleetOptions

SONAR = SonarModel(max_range=5.0)


def _csv(path: Path, count: int = 500, seed: int = 0) -> Path:
    rng = np.random.default_rng(seed)
    walk = np.cumsum(rng.normal(0.0, 0.02, (count, 2)), axis=0) + 1.0
    rows = np.column_stack(
        [
            np.arange(count) * 0.01,
            walk[:, 0],
            walk[:, 1],
            rng.uniform(0, 2 * np.pi, count),
            rng.uniform(0.3, 4.0, count),
        ]
    )
    np.savetxt(path, rows, delimiter=",", header="t,x,y,theta,range", comments="", fmt="%.9g")
    return path


def test_module_examples_run() -> None:
    result = doctest.testmod(respgrid.pipeline.build, optionflags=doctest.ELLIPSIS)
    assert result.failed == 0
    assert result.attempted > 0


def test_make_grid_is_fixed_with_bounds_and_tiled_without() -> None:
    bounds = GridSpec.from_bounds(-1.0, -1.0, 3.0, 2.0, resolution=0.05)
    fixed = make_grid(
        BuildConfig(
            inputs=(Path("x"),),
            grid=GridRecipe(
                resolution=0.05,
                sonar=SONAR,
                method="winner-take-all",
                directions=4,
                bounds=bounds,
            ),
        )
    )
    assert isinstance(fixed, ResponseGrid)
    assert (fixed.spec, fixed.method.value, fixed.directions) == (bounds, "winner-take-all", 4)
    tiled = make_grid(BuildConfig(inputs=(Path("x"),), grid=GridRecipe(resolution=0.05)))
    assert isinstance(tiled, TiledGrid)


def test_the_fusion_methods_build_with_the_incremental_step() -> None:
    for method in ("bayes", "dempster-shafer", "winner-take-all"):
        assert grid_step(method) is fuse


def test_build_equals_the_cli_build_bit_for_bit(tmp_path: Path) -> None:
    csv = _csv(tmp_path / "run.csv")
    args = ["--method", "dempster-shafer", "--resolution", "0.05", "--max-range", "5"]
    assert main(["build", str(csv), "--out", str(tmp_path / "cli"), *args]) == 0
    config = BuildConfig(
        inputs=(csv,),
        grid=GridRecipe(
            resolution=0.05,
            sonar=SonarModel(max_range=5.0),
            method="dempster-shafer",
        ),
    )
    seen: list[tuple[int, int]] = []
    result = build(config, progress=lambda done, total: seen.append((done, total)))
    assert seen[0] == (0, 500)
    assert seen[-1] == (500, 500)
    written = write_outputs(result, tmp_path / "api")
    assert written == planned_outputs(config, tmp_path / "api")
    a, b = ResponseGrid.load(tmp_path / "cli.npz"), ResponseGrid.load(tmp_path / "api.npz")
    assert a.spec == b.spec
    for name, layer in a.state_arrays().items():
        np.testing.assert_array_equal(b.state_arrays()[name], layer, err_msg=name)


def test_inputs_are_read_in_order_as_one_log(tmp_path: Path) -> None:
    first, second = _csv(tmp_path / "a.csv", 30, seed=1), _csv(tmp_path / "b.csv", 20, seed=2)
    config = BuildConfig(inputs=(first, second), grid=GridRecipe(resolution=0.1))
    inputs = read_inputs(config)
    assert len(inputs.readings) == 50
    assert inputs.models is None
    assert inputs.logs == ()
    assert len(inputs.batch()) == 50


def test_an_empty_input_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "empty.csv").write_text("t,x,y,theta,range\n")
    config = BuildConfig(inputs=(tmp_path / "empty.csv",), grid=GridRecipe(resolution=0.1))
    with pytest.raises(LogFormatError, match=r"empty.csv: no readings after the header"):
        build(config)


def test_config_validates() -> None:
    recipe = GridRecipe(resolution=0.1)
    with pytest.raises(ConfigError, match=r"a build needs at least one input"):
        build(BuildConfig(inputs=(), grid=recipe))
    with pytest.raises(ConfigError, match=r"--margin must be a finite length >= 0 m \(got -1\)"):
        BuildConfig(inputs=(Path("a"),), grid=recipe, margin=-1.0)
    with pytest.raises(ConfigError, match=r"apply to one-process builds"):
        BuildConfig(
            inputs=(Path("a"),),
            grid=recipe,
            fleet=FleetOptions(workers=2),
            checkpoints=Checkpoints(path=Path("c.npz"), resume=True),
        )
    quiet = Checkpoints(path=Path("c.npz"))
    assert (quiet.policy, quiet.active) == (None, False)
    assert Checkpoints(path=Path("c.npz"), every_readings=5).active


def test_a_resumed_build_says_so_and_removes_its_checkpoint(tmp_path: Path) -> None:
    csv = _csv(tmp_path / "run.csv")
    checkpoint = tmp_path / "m.checkpoint.npz"
    config = BuildConfig(
        inputs=(csv,),
        grid=GridRecipe(resolution=0.1),
        chunk=100,
        checkpoints=Checkpoints(path=checkpoint, every_readings=100, resume=True),
    )
    said: list[str] = []
    result = build(config, say=said.append)
    assert said == [f"resuming   no checkpoint at {checkpoint}; starting from the first reading"]
    assert checkpoint.exists()
    said.clear()
    build(config, say=said.append)
    assert said == [f"resuming   {checkpoint}: 500 of 500 readings done"]
    write_outputs(result, tmp_path / "m")
    assert not checkpoint.exists()
