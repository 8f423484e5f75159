"""tf chains (map -> odom -> base_link) in the bag reader, and the chain arithmetic itself."""

from __future__ import annotations

import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

pytest.importorskip("rosbags")

from _bags import odometry, sonar_range, tf, transform, typestore, write_bag

from respgrid.errors import BagFormatError, ConfigError
from respgrid.io.rosbag import BagOptions, read_bag
from respgrid.io.sonarmsgs import cloud2_points
from respgrid.io.tfchain import ChainLink, PoseSeries, compose_chain, compose_poses, find_chain

RANGE = "sensor_msgs/msg/Range"
ODOM = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"


def chain_bag(tmp_path: Path, *, with_map: bool = True) -> Path:
    """Odometry drives x = t along odom's x; a SLAM node says odom sits at (1, 2), turned 90 deg
    in map at t = 0.01 s, and at (1, 3) at t = 2.01 s (a drift corrected in y)."""
    ts = typestore("ros1")
    messages = [
        ("/tf_static", TF, 0.1, tf(ts, [transform(ts, 0.0, "base_link", "sonar", 0.5, 0.0, 0.0)])),
    ]
    for t in (0.0, 0.5, 1.0, 1.5, 2.0, 2.5):
        messages.append(("/odom", ODOM, t + 0.01, odometry(ts, t + 0.01, t + 0.01, 0.0, 0.0)))
    if with_map:
        for t, y in ((0.01, 2.0), (2.01, 3.0)):
            slam = transform(ts, t, "map", "odom", 1.0, y, math.pi / 2)
            messages.append(("/tf", TF, t + 0.001, tf(ts, [slam])))
    for t in (0.51, 1.01, 2.51):
        messages.append(("/sonar", RANGE, t, sonar_range(ts, t, "sonar", 1.0)))
    return write_bag(tmp_path / "chain.bag", "ros1", ts, messages)


def test_poses_composed_up_the_chain(tmp_path: Path) -> None:
    bag = chain_bag(tmp_path)
    log = read_bag(bag, BagOptions(map_frame="map"))
    rd = log.readings
    assert rd.t is not None
    # The reading at 2.51 s is after the last map -> odom sample: tf would not extrapolate.
    np.testing.assert_allclose(rd.t, [0.51, 1.01])
    # At 0.51 s: robot at x = 0.51 in odom, the sonar 0.5 ahead (x = 1.01); odom in map is
    # (1, 2 + 0.5/2) turned 90 deg, so the sonar sits at (1, 2.25 + 1.01), looking along +y.
    np.testing.assert_allclose([rd.x[0], rd.y[0], rd.theta[0]], [1.0, 2.25 + 1.01, math.pi / 2])
    np.testing.assert_allclose([rd.x[1], rd.y[1]], [1.0, 2.5 + 1.51])
    assert dict(log.summary.skipped) == {"pose outside the map chain's transforms": 1}
    # Without --map-frame the reader keeps the odometry frame, as before.
    plain = read_bag(bag)
    assert plain.readings.t is not None
    np.testing.assert_allclose(plain.readings.x, [1.01, 1.51, 3.01])


def test_missing_chain_names_the_transforms(tmp_path: Path) -> None:
    bag = chain_bag(tmp_path, with_map=False)
    with pytest.raises(
        BagFormatError,
        match=r"no chain of transforms from 'world' to the "
        r"poses' frame 'odom'.*base_link -> sonar",
    ):
        read_bag(bag, BagOptions(map_frame="world"))
    with pytest.raises(ConfigError, match="map_frame must not be empty"):
        BagOptions(map_frame="/")


def test_readings_mapped_in_stamp_order(tmp_path: Path) -> None:
    ts = typestore("ros1")
    static = tf(
        ts,
        [
            transform(ts, 0.0, "base_link", "a", 0.0, 0.0, 0.0),
            transform(ts, 0.0, "base_link", "b", 0.0, 0.0, 1.0),
        ],
    )
    messages = [("/tf_static", TF, 0.0, static)]
    stamps = np.arange(1, 21) / 10.0
    messages += [("/odom", ODOM, t, odometry(ts, t, t, 0.0, 0.0)) for t in stamps.tolist()]
    # Stored late: b's reading at 0.5 s and a's at 0.5 s come after a's at 0.7 s.
    messages += [
        ("/sonar/a", RANGE, 1.01, sonar_range(ts, 0.7, "a", 1.0)),
        ("/sonar/b", RANGE, 1.11, sonar_range(ts, 0.5, "b", 2.0)),
        ("/sonar/a", RANGE, 1.21, sonar_range(ts, 0.5, "a", 3.0)),
    ]
    log = read_bag(write_bag(tmp_path / "late.bag", "ros1", ts, messages))
    assert log.readings.sensor is not None
    assert log.readings.sensor.tolist() == ["a", "b", "a"]
    np.testing.assert_allclose(log.readings.r, [3.0, 2.0, 1.0])


def test_chain_arithmetic_by_hand() -> None:
    # odom -> base_link: (1, 0, 0); map -> odom: (0, 0, 90 deg) fixed: the robot at (0, 1).
    turned = ChainLink("map", "odom", fixed=(0.0, 0.0, math.pi / 2))
    poses, ok = compose_chain(np.array([0.0]), np.array([[1.0, 0.0, 0.0]]), [turned])
    np.testing.assert_allclose(poses, [[0.0, 1.0, math.pi / 2]], atol=1e-15)
    assert ok.tolist() == [True]
    # An empty sampled link answers nothing.
    empty = ChainLink("map", "odom", series=PoseSeries("map", "odom"))
    assert compose_chain(np.array([0.0]), np.zeros((1, 3)), [empty])[1].tolist() == [False]
    outer = np.array([[2.0, 1.0, math.pi]])
    np.testing.assert_allclose(
        compose_poses(outer, np.array([[1.0, 1.0, 0.5]])), [[1.0, 0.0, math.pi + 0.5]], atol=1e-15
    )


def test_find_chain_prefers_static_and_stops_on_loops() -> None:
    static = {"odom": ("map", 1.0, 0.0, 0.0)}
    dynamic = {"odom": PoseSeries("world", "odom"), "map": PoseSeries("odom", "map")}
    links = find_chain("odom", "map", static, dynamic)
    assert links is not None
    assert [link.fixed for link in links] == [(1.0, 0.0, 0.0)]
    assert find_chain("odom", "nowhere", {}, dynamic) is None  # odom -> map -> odom -> ...


def test_series_refuses_bad_samples_and_trims() -> None:
    series = PoseSeries("odom", "base_link")
    assert series.add(1.0, 0.0, 0.0, 0.0)
    assert not series.add(0.5, 0.0, 0.0, 0.0)
    assert not series.add(2.0, math.nan, 0.0, 0.0)
    for t in (2.0, 3.0, 4.0):
        series.add(t, t, 0.0, 0.0)
    series.drop_before(3.5)
    assert series.t == [3.0, 4.0]
    assert series.skipped == {"pose time going backwards": 1, "non-finite pose": 1}


def test_pointcloud2_data_as_bytes() -> None:
    # rospy hands PointCloud2 data over as bytes, rosbags as a uint8 array.
    field = SimpleNamespace
    data = np.array([(1.5, -2.0)], dtype="<f4").tobytes()
    msg = SimpleNamespace(
        fields=[field(name="x", offset=0, datatype=7), field(name="y", offset=4, datatype=7)],
        point_step=8,
        width=1,
        height=1,
        data=data,
        is_bigendian=False,
    )
    np.testing.assert_array_equal(cloud2_points(msg, "/c"), [[1.5, -2.0]])
