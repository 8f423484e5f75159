"""Diagnostic pictures: one pixel per cell, the layers a grid has, colours that mean something."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.errors import MissingDependencyError, OutputExistsError
from respgrid.mapping.diagnostics import diagnose
from respgrid.mapping.mapper import ResponseGrid
from respgrid.viz.diagnostics import (
    diagnostic_images,
    diagnostic_outputs,
    diagnostics_figure,
    write_diagnostic_pngs,
)

SPEC = GridSpec(resolution=0.1, shape=(30, 40))


def _grid(**options: float) -> ResponseGrid:
    grid = ResponseGrid(SPEC, method="bayes", directions=8, **options)  # type: ignore[arg-type]
    grid.update_many([0.55, 0.55], [1.55, 1.55], [0.0, math.pi / 2], [1.0, 1.0], t=[0.0, 1.0])
    return grid


def test_images_are_one_pixel_per_cell_and_hue_is_direction() -> None:
    images = diagnostic_images(diagnose(_grid()))
    assert set(images) == {"coverage", "direction", "specularity"}
    for image in images.values():
        assert image.shape == (30, 40, 3)
        assert image.dtype == np.uint8
    # the arc of the reading along +x is reddish (hue 22.5 deg), the one along +y greenish
    red = images["direction"][SPEC.to_cell(1.55, 1.55)]
    green = images["direction"][SPEC.to_cell(0.55, 2.55)]
    assert red[0] == 255 and red[0] > red[1] > red[2]  # noqa: PT018 (one colour, three parts)
    assert green[1] == 255 and green[1] > green[0]  # noqa: PT018
    assert images["direction"][0, 39].tolist() == [255, 255, 255]  # nothing answers: white


def test_outputs_follow_the_layers_the_grid_has(tmp_path: Path) -> None:
    grid = _grid(half_life=10.0)
    names = [p.name for p in diagnostic_outputs(grid, tmp_path / "m")]
    assert names == ["m-coverage.png", "m-direction.png", "m-specularity.png", "m-age.png"]
    written = write_diagnostic_pngs(grid, tmp_path / "m")
    assert [p.name for p in written] == names
    with pytest.raises(OutputExistsError, match=r"m-coverage\.png"):
        write_diagnostic_pngs(grid, tmp_path / "m")


def test_missing_pillow_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(
        MissingDependencyError, match=r"needs Pillow: pip install 'respgrid\[viz\]'"
    ):
        write_diagnostic_pngs(_grid(), tmp_path / "m")


def test_figure_with_cells(tmp_path: Path) -> None:
    grid = ResponseGrid(SPEC, method="dempster-shafer", directions=8, hits=True)
    grid.update(0.55, 1.55, 0.0, 1.0)
    path = diagnostics_figure(grid, tmp_path / "f.png", cells={"arc": (1.55, 1.55)}, title="t")
    assert path.stat().st_size > 5_000
