"""Export of a response grid: map_server (read back by map_server's rules), PNG, ROS 2 bag."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, OutputExistsError, StateFormatError
from respgrid.io.export import (
    ExportOptions,
    export_grid,
    export_outputs,
    export_state,
    free_space_map,
)
from respgrid.io.mapserver import occupancy_grid_values, read_map_server
from respgrid.mapping.freespace import FreeSpaceThresholds, classify
from respgrid.mapping.mapper import ResponseGrid


def _grid(method: str = "bayes") -> ResponseGrid:
    """A wall at x = 3 m, seen from (1, 2) in two direction bins."""
    spec = GridSpec.from_bounds(0.0, 0.0, 4.0, 4.0, resolution=0.1)
    grid = ResponseGrid(spec, SonarModel(max_range=5.0), method=method, directions=8)
    b = math.radians(60)
    for _ in range(3):
        grid.update(1.0, 2.0, 0.0, 2.0)
        grid.update(1.0, 2.0 - math.tan(b), b, 2.0 / math.cos(b))
    return grid


@pytest.mark.parametrize("method", ["bayes", "dempster-shafer", "winner-take-all"])
def test_map_server_round_trip(tmp_path: Path, method: str) -> None:
    grid = _grid(method)
    yaml_path, pgm = export_grid(grid, "map-server", tmp_path / "m")
    assert (yaml_path.name, pgm.name) == ("m.yaml", "m.pgm")
    back = read_map_server(yaml_path)
    expected = classify(grid.occupancy(), grid.coverage(), FreeSpaceThresholds.for_method(method))
    assert back.spec == grid.spec
    np.testing.assert_array_equal(back.occupied, expected.occupied)
    np.testing.assert_array_equal(back.free, expected.free)
    np.testing.assert_array_equal(back.unknown, expected.unknown)
    assert back.free.any()
    assert back.occupied.any()


def test_scale_mode_marks_never_measured_transparent(tmp_path: Path) -> None:
    grid = _grid()
    m = free_space_map(grid, mode="scale")
    never = grid.coverage() == 0.0
    assert np.isnan(m.probability[never]).all()
    yaml_path, png = export_grid(grid, "map-server", tmp_path / "s", ExportOptions(mode="scale"))
    assert png.suffix == ".png"
    back = read_map_server(yaml_path)
    assert back.mode == "scale"
    np.testing.assert_array_equal(back.unknown, m.unknown)
    np.testing.assert_array_equal(np.isnan(back.probability), never & m.unknown)
    with pytest.raises(ConfigError, match="mode must be 'trinary' or 'scale'"):
        free_space_map(grid, mode="raw")


def test_thresholds_can_be_replaced(tmp_path: Path) -> None:
    grid = _grid()
    strict = ExportOptions(coverage=1.0)
    yaml_path, _ = export_grid(grid, "map-server", tmp_path / "m", strict)
    assert not read_map_server(yaml_path).free.any()  # no cell is measured in every bin


def test_png_layers(tmp_path: Path) -> None:
    from PIL import Image

    grid = _grid()
    paths = export_grid(grid, "png", tmp_path / "p")
    assert [p.name for p in paths] == [
        "p-occupancy.png",
        "p-coverage.png",
        "p-direction.png",
        "p-classes.png",
    ]
    with Image.open(paths[1]) as img:
        coverage = np.flipud(np.asarray(img))
    np.testing.assert_array_equal(coverage, np.rint(255 * grid.coverage()).astype(np.uint8))
    with Image.open(paths[2]) as img:
        assert img.mode == "RGB"
        assert img.size == (grid.spec.cols, grid.spec.rows)
    with pytest.raises(OutputExistsError, match=r"p-occupancy\.png exists"):
        export_grid(grid, "png", tmp_path / "p")


def test_rosbag_export(tmp_path: Path) -> None:
    pytest.importorskip("rosbags")
    from respgrid.io.mapbag import read_occupancy_grid_bag

    grid = _grid()
    (bag,) = export_grid(grid, "rosbag", tmp_path / "mapbag", ExportOptions(storage="mcap"))
    spec, values, frame = read_occupancy_grid_bag(bag)
    assert spec == grid.spec
    assert frame == "map"
    np.testing.assert_array_equal(values, occupancy_grid_values(free_space_map(grid)))
    assert set(np.unique(values).tolist()) == {-1, 0, 100}


def test_export_state_refuses_and_leaves_nothing(tmp_path: Path) -> None:
    grid = _grid()
    state = grid.save(tmp_path / "g.npz")
    (tmp_path / "m.pgm").write_bytes(b"keep")
    with pytest.raises(OutputExistsError, match=r"m\.pgm exists"):
        export_state(state, "map-server", tmp_path / "m")
    assert not (tmp_path / "m.yaml").exists()
    assert export_state(state, "map-server", tmp_path / "m", ExportOptions(overwrite=True))
    with pytest.raises(ConfigError, match=r"format must be one of map-server, png, rosbag"):
        export_state(state, "geotiff", tmp_path / "x")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(StateFormatError, match=r"bad\.npz"):
        export_state(tmp_path / "bad.npz", "png", tmp_path / "x")


def test_outputs_and_options() -> None:
    assert export_outputs("map-server", "a/b", "scale") == [Path("a/b.yaml"), Path("a/b.png")]
    assert export_outputs("rosbag", "a/b") == [Path("a/b")]
    with pytest.raises(ConfigError, match="export mode must be 'trinary' or 'scale'"):
        ExportOptions(mode="raw")
    with pytest.raises(ConfigError, match="bag storage must be 'sqlite3' or 'mcap'"):
        ExportOptions(storage="zip")


def test_without_pillow(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(ConfigError, match="writing PNG images needs Pillow"):
        export_grid(_grid(), "png", tmp_path / "p")
    assert list(tmp_path.iterdir()) == []


def test_failed_png_export_leaves_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import respgrid.io.export as export

    real = export.atomic_write_bytes
    calls: list[int] = []

    def second_fails(path: Path, data: bytes, *, overwrite: bool = False) -> Path:
        calls.append(1)
        if len(calls) == 2:
            raise OSError("disk full")
        return real(path, data, overwrite=overwrite)

    monkeypatch.setattr(export, "atomic_write_bytes", second_fails)
    with pytest.raises(OSError, match="disk full"):
        export_grid(_grid(), "png", tmp_path / "p")
    assert list(tmp_path.iterdir()) == []
