"""OccupancyGrid bags: write, read back, refuse to overwrite, reject malformed maps."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from _bags import header, quaternion, typestore, write_bag

from respgrid.core.grid import GridSpec
from respgrid.errors import BagFormatError, ConfigError, OutputExistsError
from respgrid.io.mapbag import read_occupancy_grid_bag, write_occupancy_grid_bag
from respgrid.io.rosbag import bag_topics


@pytest.mark.parametrize("storage", ["sqlite3", "mcap"])
def test_occupancy_grid_round_trip(tmp_path: Path, storage: str) -> None:
    spec = GridSpec(resolution=0.05, shape=(3, 4), origin=(-1.25, 2.5))
    values = np.array([[-1, 0, 100, 50], [0, 0, 0, 0], [100, -1, -1, 7]], dtype=np.int8)
    out = write_occupancy_grid_bag(tmp_path / "map", spec, values, storage=storage)
    assert [t.name for t in bag_topics(out)] == ["/map"]
    assert "durability: 1" in (out / "metadata.yaml").read_text()  # offered latched
    back_spec, back, frame = read_occupancy_grid_bag(out)
    assert back_spec == spec
    np.testing.assert_array_equal(back, values)
    assert frame == "map"
    with pytest.raises(OutputExistsError, match=r"map exists"):
        write_occupancy_grid_bag(out, spec, values)
    write_occupancy_grid_bag(out, spec, np.zeros((3, 4), np.int8), overwrite=True, storage=storage)
    assert read_occupancy_grid_bag(out)[1].sum() == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["map"]


def test_occupancy_grid_errors(tmp_path: Path) -> None:
    spec = GridSpec(resolution=1.0, shape=(1, 2))
    with pytest.raises(ConfigError, match=r"values must be int8 of shape \(1, 2\)"):
        write_occupancy_grid_bag(tmp_path / "m", spec, np.zeros((2, 1), np.int8))
    with pytest.raises(ConfigError, match=r"storage must be 'sqlite3' or 'mcap'"):
        write_occupancy_grid_bag(tmp_path / "m", spec, np.zeros((1, 2), np.int8), storage="zip")
    ts = typestore("ros1")
    empty = ts.types["std_msgs/msg/String"](data="x")
    bag = write_bag(tmp_path / "s.bag", "ros1", ts, [("/ir", "std_msgs/msg/String", 1.0, empty)])
    with pytest.raises(BagFormatError, match=r"no OccupancyGrid topic '/map'; the bag has: /ir"):
        read_occupancy_grid_bag(bag)


def _grid_message(
    ts: object, *, width: int = 2, height: int = 1, yaw: float = 0.0, cells: int = 2
) -> object:
    T = ts.types  # type: ignore[attr-defined]
    stamp = T["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    return T["nav_msgs/msg/OccupancyGrid"](
        header=header(ts, 0.0, "map"),
        info=T["nav_msgs/msg/MapMetaData"](
            map_load_time=stamp,
            resolution=0.1,
            width=width,
            height=height,
            origin=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                orientation=quaternion(ts, yaw),
            ),
        ),
        data=np.zeros(cells, np.int8),
    )


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"yaw": 0.5}, r"the map origin is rotated; not supported"),
        ({"width": 0, "cells": 0}, r"shape must be \(rows, cols\) with each >= 1"),
        ({"cells": 3}, r"map has 3 cells, info says 1 x 2"),
    ],
)
def test_bad_occupancy_grid_messages(
    tmp_path: Path, kwargs: dict[str, float], message: str
) -> None:
    ts = typestore("sqlite3")
    grid = _grid_message(ts, **kwargs)  # type: ignore[arg-type]
    bag = write_bag(
        tmp_path / "m", "sqlite3", ts, [("/map", "nav_msgs/msg/OccupancyGrid", 1.0, grid)]
    )
    with pytest.raises(BagFormatError, match=message):
        read_occupancy_grid_bag(bag)


def test_occupancy_grid_topic_without_messages(tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer

    ts = typestore("sqlite3")
    with Writer(tmp_path / "m", version=8) as writer:
        writer.add_connection("/map", "nav_msgs/msg/OccupancyGrid", typestore=ts)
    with pytest.raises(BagFormatError, match=r"topic '/map' has no messages"):
        read_occupancy_grid_bag(tmp_path / "m")


def test_without_rosbags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "rosbags.rosbag2", None)
    spec = GridSpec(resolution=1.0, shape=(1, 1))
    with pytest.raises(ConfigError, match=r"writing ROS bags needs rosbags"):
        write_occupancy_grid_bag(tmp_path / "m", spec, np.zeros((1, 1), np.int8))
