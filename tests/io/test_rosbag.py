"""ROS bags: Range and RosAria readers on bags written in tmp_path, the OccupancyGrid writer."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")

from _bags import (
    laser_scan,
    odometry,
    point_cloud,
    sonar_range,
    tf,
    transform,
    typestore,
    write_bag,
)

from respgrid.errors import BagFormatError, ConfigError
from respgrid.io.rigs import Rig, SensorMount
from respgrid.io.rosbag import BagOptions, bag_topics, is_bag, read_bag

KINDS = ["ros1", "sqlite3", "mcap"]
RANGE = "sensor_msgs/msg/Range"
ODOM = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
CLOUD = "sensor_msgs/msg/PointCloud"


def _name(tmp_path: Path, kind: str) -> Path:
    return tmp_path / ("log.bag" if kind == "ros1" else "log")


def range_bag(tmp_path: Path, kind: str) -> Path:
    ts = typestore(kind)
    static = tf(
        ts,
        [
            transform(ts, 0.0, "base_link", "sonar_front", 0.2, 0.0, 0.0),
            transform(ts, 0.0, "base_link", "mount", 0.0, 0.1, 0.0),
            transform(ts, 0.0, "mount", "sonar_left", 0.0, 0.0, math.pi / 2),
        ],
    )
    messages = [
        ("/tf_static", TF, 0.5, static),
        ("/odom", ODOM, 1.0, odometry(ts, 1.0, 1.0, 0.0, 0.0)),
        ("/odom", ODOM, 2.0, odometry(ts, 2.0, 2.0, 0.0, math.pi / 2)),
        ("/sonar/front", RANGE, 1.5, sonar_range(ts, 1.5, "sonar_front", 1.0)),
        ("/sonar/left", RANGE, 1.5, sonar_range(ts, 1.5, "sonar_left", math.inf)),
        ("/ir", RANGE, 1.6, sonar_range(ts, 1.6, "sonar_front", 0.5, radiation=1)),
        ("/sonar/left", RANGE, 2.0, sonar_range(ts, 2.0, "sonar_left", -math.inf)),
        ("/sonar/front", RANGE, 2.0, sonar_range(ts, 2.0, "sonar_front", math.nan)),
        ("/sonar/front", RANGE, 5.0, sonar_range(ts, 5.0, "sonar_front", 2.0)),
        ("/scan", "sensor_msgs/msg/LaserScan", 1.0, laser_scan(ts, 1.0)),
    ]
    return write_bag(_name(tmp_path, kind), kind, ts, messages)


TRIO = Rig(
    name="trio",
    sensors=(
        SensorMount(name="a", x=0.1, yaw=0.0, max_range=5.0),
        SensorMount(name="b", y=0.1, yaw=math.pi / 2, max_range=5.0),
        SensorMount(name="c", y=-0.1, yaw=-math.pi / 2, max_range=5.0),
    ),
)


def rosaria_bag(tmp_path: Path, kind: str) -> Path:
    ts = typestore(kind)
    messages = [
        ("/tf", TF, float(t), tf(ts, [transform(ts, float(t), "odom", "base_link", t, 0.0, 0.0)]))
        for t in (0, 1, 2)
    ]
    clouds = [
        (0.5, [(1.1, 0.0), (0.0, 0.6), (0.0, 0.0)]),
        (0.6, [(1.1, 0.0), (0.0, 0.7), (0.0, 0.0)]),  # a stale, b new, c absent
        (0.7, [(1.2, 0.0), (0.0, 0.7), (0.0, -5.1)]),  # a new, b stale, c at max range
    ]
    messages += [("/RosAria/sonar", CLOUD, t, point_cloud(ts, t, pts)) for t, pts in clouds]
    return write_bag(_name(tmp_path, kind), kind, ts, messages)


@pytest.mark.parametrize("kind", KINDS)
def test_range_topics_with_tf_static(tmp_path: Path, kind: str) -> None:
    bag = range_bag(tmp_path, kind)
    assert is_bag(bag)
    # Odometry at 1 s and 2 s only: the readings at 1.5 s need a 0.5 s tolerance.
    log = read_bag(bag, BagOptions(time_tolerance=0.5))
    assert log.readings.sensor is not None
    assert log.readings.t is not None
    # Messages with one stamp come in storage order; compare sorted by (t, sensor).
    rd = log.readings.select(np.lexsort((log.readings.sensor, log.readings.t)))
    assert rd.sensor is not None
    assert rd.t is not None
    assert rd.sensor.tolist() == ["sonar_front", "sonar_left", "sonar_front", "sonar_left"]
    np.testing.assert_allclose(rd.t, [1.5, 1.5, 2.0, 2.0])
    # t = 1.5: robot halfway, (1.5, 0) heading 45 deg; the front sonar 0.2 m ahead of it.
    c = math.cos(math.pi / 4)
    np.testing.assert_allclose(
        [rd.x[0], rd.y[0], rd.theta[0]], [1.5 + 0.2 * c, 0.2 * c, math.pi / 4]
    )
    # t = 2: robot (2, 0) heading 90 deg; the left sonar (0, 0.1) through "mount", yaw 90.
    np.testing.assert_allclose([rd.x[3], rd.y[3], rd.theta[3]], [1.9, 0.0, math.pi], atol=1e-7)
    assert rd.r[0] == pytest.approx(1.0)
    assert rd.r[1] == math.inf
    assert math.isnan(rd.r[2])
    assert rd.r[3] == -math.inf
    s = log.summary
    assert (s.readings, s.no_echo, s.too_close, s.invalid, s.no_pose) == (4, 1, 1, 1, 1)
    assert dict(s.skipped) == {"not ultrasound (radiation_type INFRARED)": 1}
    assert ("/sonar/front", RANGE, 3) in s.topics
    front = log.rig.sensors[log.rig.index("sonar_front")]
    assert front.beam_width == pytest.approx(0.35)
    assert (front.min_range, front.max_range) == pytest.approx((0.1, 4.0))


@pytest.mark.parametrize("kind", KINDS)
def test_rosaria_sonar_cloud(tmp_path: Path, kind: str) -> None:
    bag = rosaria_bag(tmp_path, kind)
    log = read_bag(bag, BagOptions(rig=TRIO, time_tolerance=0.5))
    rd = log.readings
    assert rd.sensor is not None
    assert rd.sensor.tolist() == ["a", "b", "b", "a", "c"]
    np.testing.assert_allclose(rd.r, [1.0, 0.5, 0.6, 1.1, math.inf], rtol=1e-6)
    # Robot at x = t (from /tf): transducer a sits 0.1 m ahead of it.
    np.testing.assert_allclose(rd.x, [0.6, 0.5, 0.6, 0.8, 0.7])
    np.testing.assert_allclose(rd.theta, [0.0, math.pi / 2, math.pi / 2, 0.0, -math.pi / 2])
    s = log.summary
    assert (s.stale_repeats, s.no_echo) == (2, 1)
    assert dict(s.skipped) == {"absent transducer, point (0, 0)": 2}
    every = read_bag(bag, BagOptions(rig=TRIO, keep_repeats=True, time_tolerance=0.5))
    assert len(every.readings) == 7
    assert every.summary.stale_repeats == 0


def test_topics_listed(tmp_path: Path) -> None:
    topics = bag_topics(range_bag(tmp_path, "ros1"))
    assert [t.name for t in topics] == [
        "/ir",
        "/odom",
        "/scan",
        "/sonar/front",
        "/sonar/left",
        "/tf_static",
    ]
    assert topics[3].count == 3


def test_missing_and_unread_topics(tmp_path: Path) -> None:
    bag = range_bag(tmp_path, "sqlite3")
    with pytest.raises(BagFormatError, match=r"no topic '/nope'; the bag has: /ir \[sensor_msgs"):
        read_bag(bag, BagOptions(topics=("/nope",)))
    with pytest.raises(BagFormatError, match=r"'/scan' is a sensor_msgs/msg/LaserScan, which"):
        read_bag(bag, BagOptions(topics=("/scan",)))
    with pytest.raises(BagFormatError, match=r"give one pose topic, not 2"):
        read_bag(bag, BagOptions(topics=("/sonar/front", "/odom", "/tf_static")))
    only = read_bag(bag, BagOptions(topics=("/sonar/left",)))
    assert only.summary.sensors == ("sonar_left",)
    assert (only.summary.readings, only.summary.no_pose) == (1, 1)


def test_rig_places_frames_missing_from_tf_static(tmp_path: Path) -> None:
    ts = typestore("ros1")
    messages = [
        ("/odom", ODOM, 1.0, odometry(ts, 1.0, 0.0, 0.0, 0.0)),
        ("/sonar/b", RANGE, 1.0, sonar_range(ts, 1.0, "", 1.0, fov=0.0)),
    ]
    bag = write_bag(tmp_path / "x.bag", "ros1", ts, messages)
    with pytest.raises(BagFormatError, match=r"no pose for sensor frame '': not in /tf_static"):
        read_bag(bag)
    log = read_bag(bag, BagOptions(rig=TRIO))  # matched by the topic's last name, "b"
    assert log.readings.theta.tolist() == [math.pi / 2]
    assert log.rig.sensors[0].beam_width == TRIO.sensors[1].beam_width  # fov 0: the rig's


def test_bad_field_of_view_without_rig(tmp_path: Path) -> None:
    ts = typestore("ros1")
    messages = [
        ("/tf_static", TF, 0.0, tf(ts, [transform(ts, 0.0, "base_link", "s", 0, 0, 0)])),
        ("/odom", ODOM, 1.0, odometry(ts, 1.0, 0.0, 0.0, 0.0)),
        ("/sonar", RANGE, 1.0, sonar_range(ts, 1.0, "s", 1.0, fov=4.0)),
    ]
    bag = write_bag(tmp_path / "x.bag", "ros1", ts, messages)
    with pytest.raises(BagFormatError, match=r"field_of_view 4.0 rad is not in \(0, pi\)"):
        read_bag(bag)


def test_poses_backwards_and_non_finite_are_counted(tmp_path: Path) -> None:
    ts = typestore("sqlite3")
    messages = [
        ("/tf_static", TF, 0.0, tf(ts, [transform(ts, 0.0, "base_link", "s", 0, 0, 0)])),
        ("/odom", ODOM, 1.0, odometry(ts, 1.0, 0.0, 0.0, 0.0)),
        ("/odom", ODOM, 1.1, odometry(ts, 0.5, 9.0, 0.0, 0.0)),  # stamp goes backwards
        ("/odom", ODOM, 1.2, odometry(ts, 1.2, math.nan, 0.0, 0.0)),
        ("/odom", ODOM, 1.3, odometry(ts, 1.3, 0.3, 0.0, 0.0)),
        ("/sonar", RANGE, 1.3, sonar_range(ts, 1.3, "s", 1.0)),
    ]
    log = read_bag(write_bag(tmp_path / "b", "sqlite3", ts, messages))
    assert dict(log.summary.skipped) == {"non-finite pose": 1, "pose time going backwards": 1}
    assert log.readings.x.tolist() == pytest.approx([0.3])
    assert any("skipped, non-finite pose: 1" in line for line in log.summary.lines())


def test_no_sonar_or_pose_topic(tmp_path: Path) -> None:
    ts = typestore("ros1")
    odom_only = write_bag(
        tmp_path / "a.bag", "ros1", ts, [("/odom", ODOM, 1.0, odometry(ts, 1, 0, 0, 0))]
    )
    with pytest.raises(BagFormatError, match=r"no sonar topic .* the bag has: /odom \[nav_msgs"):
        read_bag(odom_only)
    ranges_only = write_bag(
        tmp_path / "b.bag", "ros1", ts, [("/s", RANGE, 1.0, sonar_range(ts, 1.0, "s", 1.0))]
    )
    with pytest.raises(BagFormatError, match=r"no pose topic \(one nav_msgs/Odometry, or /tf\)"):
        read_bag(ranges_only)


def test_ranges_and_cloud_together_are_refused(tmp_path: Path) -> None:
    ts = typestore("ros1")
    messages = [
        ("/odom", ODOM, 1.0, odometry(ts, 1, 0, 0, 0)),
        ("/s", RANGE, 1.0, sonar_range(ts, 1.0, "a", 1.0)),
        ("/RosAria/sonar", CLOUD, 1.0, point_cloud(ts, 1.0, [(1.0, 0.0)])),
    ]
    bag = write_bag(tmp_path / "a.bag", "ros1", ts, messages)
    with pytest.raises(BagFormatError, match="read Range topics or a sonar cloud, not both"):
        read_bag(bag, BagOptions(rig=TRIO))


def test_cloud_larger_than_rig(tmp_path: Path) -> None:
    ts = typestore("ros1")
    messages = [
        ("/odom", ODOM, 1.0, odometry(ts, 1, 0, 0, 0)),
        ("/RosAria/sonar", CLOUD, 1.0, point_cloud(ts, 1.0, [(1.0, 0.0)] * 4)),
    ]
    bag = write_bag(tmp_path / "a.bag", "ros1", ts, messages)
    with pytest.raises(BagFormatError, match=r"has 4 points but rig 'trio' has 3 sensors"):
        read_bag(bag, BagOptions(rig=TRIO))
    # The default rig is the Pioneer's 16-sonar ring: 4 points are another robot's.
    with pytest.raises(
        BagFormatError,
        match=r"has 4 points but rig 'p3dx' has 16 sensors; pass the robot's rig \(--rig\)",
    ):
        read_bag(bag)


def test_cloud_smaller_than_rig(tmp_path: Path) -> None:
    """A RosAria bag of 8-sonar clouds read with a 16-sonar rig: refused, not a garbage map."""
    ts = typestore("ros1")
    messages = [
        ("/odom", ODOM, 1.0, odometry(ts, 1, 0, 0, 0)),
        ("/RosAria/sonar", CLOUD, 1.0, point_cloud(ts, 1.0, [(1.0, 0.0)] * 2)),
    ]
    bag = write_bag(tmp_path / "a.bag", "ros1", ts, messages)
    with pytest.raises(BagFormatError, match=r"has 2 points but rig 'trio' has 3 sensors"):
        read_bag(bag, BagOptions(rig=TRIO))
    with pytest.raises(BagFormatError, match=r"has 2 points but rig 'p3dx' has 16 sensors"):
        read_bag(bag)


@pytest.mark.parametrize("kind", KINDS)
def test_truncated_bag(tmp_path: Path, kind: str) -> None:
    bag = range_bag(tmp_path, kind)
    files = [bag] if kind == "ros1" else [p for p in bag.iterdir() if p.suffix != ".yaml"]
    for f in files:
        data = f.read_bytes()
        f.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagFormatError, match=r"cannot read bag"):
        read_bag(bag)


def test_corrupt_metadata_and_paths(tmp_path: Path) -> None:
    bag = range_bag(tmp_path, "mcap")
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: [unclosed\n")
    with pytest.raises(BagFormatError, match=r"cannot read bag"):
        read_bag(bag)
    with pytest.raises(BagFormatError, match=r"nope\.bag: no such bag"):
        read_bag(tmp_path / "nope.bag")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagFormatError, match=r"empty: a ROS 2 bag directory needs a metadata"):
        read_bag(tmp_path / "empty")
    (tmp_path / "lone.mcap").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(BagFormatError, match=r"lone\.mcap: a ROS 2 \.mcap file is read from its"):
        read_bag(tmp_path / "lone.mcap")
    (tmp_path / "text.bag").write_text("not a bag")
    with pytest.raises(BagFormatError, match=r"text\.bag: cannot read bag"):
        read_bag(tmp_path / "text.bag")
    mcap = next(p for p in bag.iterdir() if p.suffix == ".mcap")
    assert is_bag(mcap)
    assert not is_bag(tmp_path / "empty")


def test_options_validation() -> None:
    with pytest.raises(ConfigError, match="time_tolerance must be a finite time >= 0 s"):
        BagOptions(time_tolerance=math.nan)
    with pytest.raises(ConfigError, match="robot_frame must not be empty"):
        BagOptions(robot_frame="")


def test_db3_file_inside_its_bag_is_read(tmp_path: Path) -> None:
    bag = range_bag(tmp_path, "sqlite3")
    db3 = next(bag.glob("*.db3"))
    assert read_bag(db3, BagOptions(time_tolerance=0.5)).summary.readings == 4


def test_corrupt_message_data(tmp_path: Path) -> None:
    import sqlite3

    bag = range_bag(tmp_path, "sqlite3")
    db3 = next(bag.glob("*.db3"))
    with sqlite3.connect(db3) as db:
        db.execute("UPDATE messages SET data = X'0001'")
    db.close()
    with pytest.raises(BagFormatError, match=r"cannot read bag \(truncated or corrupt\?\)"):
        read_bag(bag)


def test_static_frames_that_do_not_reach_the_robot(tmp_path: Path) -> None:
    ts = typestore("ros1")
    static = tf(
        ts,
        [
            transform(ts, 0.0, "a", "b", 0, 0, 0),
            transform(ts, 0.0, "b", "a", 0, 0, 0),  # a cycle
            transform(ts, 0.0, "elsewhere", "c", 0, 0, 0),
        ],
    )
    for frame in ("a", "c", "ghost"):
        messages = [
            ("/tf_static", TF, 0.0, static),
            ("/odom", ODOM, 1.0, odometry(ts, 1, 0, 0, 0)),
            ("/s", RANGE, 1.0, sonar_range(ts, 1.0, frame, 1.0)),
        ]
        bag = write_bag(tmp_path / f"{frame}.bag", "ros1", ts, messages)
        with pytest.raises(BagFormatError, match=rf"frame '{frame}': not in /tf_static \(frames"):
            read_bag(bag)


def test_range_limits_that_make_no_sensor(tmp_path: Path) -> None:
    ts = typestore("ros1")
    broken = sonar_range(ts, 1.0, "s", 1.0)
    broken.max_range = 0.05  # below min_range 0.1
    messages = [
        ("/tf_static", TF, 0.0, tf(ts, [transform(ts, 0.0, "base_link", "s", 0, 0, 0)])),
        ("/odom", ODOM, 1.0, odometry(ts, 1, 0, 0, 0)),
        ("/s", RANGE, 1.0, broken),
    ]
    bag = write_bag(tmp_path / "x.bag", "ros1", ts, messages)
    with pytest.raises(BagFormatError, match=r"topic '/s': sensor 's': need 0 <= min_range"):
        read_bag(bag)


def test_summary_lines_count_too_close_and_invalid(tmp_path: Path) -> None:
    lines = read_bag(range_bag(tmp_path, "ros1"), BagOptions(time_tolerance=0.5)).summary.lines()
    assert "  too close: 1 (25.0 %)" in lines
    assert "  invalid: 1 (25.0 %)" in lines
    assert "  topic /sonar/front [sensor_msgs/msg/Range]: 3 messages" in lines


def test_without_rosbags(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    bag = range_bag(tmp_path, "ros1")
    for name in ("rosbags.highlevel", "rosbags.rosbag2"):
        monkeypatch.setitem(sys.modules, name, None)
    with pytest.raises(ConfigError, match=r"reading ROS bags needs rosbags"):
        read_bag(bag)


UDACITY = (
    Path(__file__).resolve().parents[2] / ".." / "shared" / "datasets" / "udacity-robond-8sonar"
)
SPEC_EXAMPLE = (
    Path(__file__).resolve().parents[2] / "docs" / "examples" / "udacity-robond-8sonar.toml"
)


@pytest.mark.skipif(not UDACITY.is_dir(), reason="../shared dataset not present")
@pytest.mark.parametrize(("kind", "cloud"), [("ros1", False), ("mcap", True)])
def test_udacity_log_as_bags_gives_the_same_readings(
    tmp_path: Path, kind: str, cloud: bool
) -> None:
    """The real log as Range topics (ROS 1) or a RosAria cloud (mcap) reads back the same."""
    from respgrid.io.logspec import read_log_spec
    from respgrid.io.textlog import read_text_log

    spec = tmp_path / "u.toml"
    spec.write_text(SPEC_EXAMPLE.read_text().replace('file = "', f'file = "{UDACITY.resolve()}/'))
    text = read_text_log(read_log_spec(spec))
    rig = text.rig
    poses = np.loadtxt(UDACITY / "poses.txt")
    ranges = np.loadtxt(UDACITY / "measurement.txt")
    ts = typestore(kind)
    names = [s.name for s in rig.sensors]
    messages = []
    if not cloud:
        mounts = [transform(ts, 0.0, "base_link", s.name, s.x, s.y, s.yaw) for s in rig.sensors]
        messages.append(("/tf_static", TF, 0.0, tf(ts, mounts)))
    for pose, row in zip(poses, ranges, strict=True):
        t = pose[0] / 1000.0
        yaw = math.radians(pose[3] / 10.0)
        messages.append(("/odom", ODOM, t, odometry(ts, t, pose[1] / 1000, pose[2] / 1000, yaw)))
        r = np.where(row[1:] >= 5110, math.inf, row[1:] / 1000.0)
        if cloud:
            d = np.minimum(r, 5.0)  # ARIA reports "nothing heard" at the maximum range
            pts = [
                (s.x + di * math.cos(s.yaw), s.y + di * math.sin(s.yaw))
                for s, di in zip(rig.sensors, d, strict=True)
            ]
            messages.append(("/RosAria/sonar", CLOUD, t, point_cloud(ts, t, pts)))
        else:
            for n, ri in zip(names, r, strict=True):
                messages.append(
                    (
                        f"/sonar/{n}",
                        RANGE,
                        t,
                        sonar_range(ts, t, n, ri, fov=math.radians(20), max_range=5.0),
                    )
                )
    bag = write_bag(_name(tmp_path, kind), kind, ts, messages)
    log = read_bag(bag, BagOptions(rig=rig, keep_repeats=True))
    a, b = text.readings, log.readings
    assert a.sensor is not None
    assert b.sensor is not None
    order_a = np.lexsort((a.sensor, a.t))
    order_b = np.lexsort((b.sensor, b.t))
    assert len(b) == len(a) == 3304
    np.testing.assert_array_equal(b.sensor[order_b], a.sensor[order_a])
    for field in ("x", "y", "t"):
        np.testing.assert_allclose(
            getattr(b, field)[order_b], getattr(a, field)[order_a], atol=1e-6
        )
    dtheta = np.angle(np.exp(1j * (b.theta[order_b] - a.theta[order_a])))
    np.testing.assert_allclose(dtheta, 0.0, atol=1e-6)
    expected = a.r[order_a]
    # Neither a cloud nor a Range message tells 5.06 m from "nothing heard" at the 5 m
    # maximum; the mapper treats both as no echo.
    expected = np.where(expected >= 5.0, math.inf, expected)
    np.testing.assert_allclose(b.r[order_b], expected, rtol=1e-6)
    if cloud:
        # ARIA's stale repeats: the robot stands still at the start, its sonars repeat.
        assert read_bag(bag, BagOptions(rig=rig)).summary.stale_repeats > 100


def test_robot_path_is_kept(tmp_path: Path) -> None:
    log = read_bag(range_bag(tmp_path, "ros1"), BagOptions(time_tolerance=0.5))
    assert log.path is not None
    np.testing.assert_allclose(log.path, [[1.0, 0.0], [2.0, 0.0]])


@pytest.mark.parametrize("big_endian", [False, True])
def test_rosaria_pointcloud2(tmp_path: Path, big_endian: bool) -> None:
    from _bags import point_cloud2

    ts = typestore("sqlite3")
    messages = [
        ("/tf", TF, float(t), tf(ts, [transform(ts, float(t), "odom", "base_link", t, 0.0, 0.0)]))
        for t in (0, 1)
    ]
    pts = [(1.1, 0.0), (0.0, 0.6), (0.0, 0.0)]
    messages.append(
        (
            "/RosAria/sonar_pointcloud2",
            "sensor_msgs/msg/PointCloud2",
            0.5,
            point_cloud2(ts, 0.5, pts, big_endian=big_endian),
        )
    )
    log = read_bag(
        write_bag(tmp_path / "b", "sqlite3", ts, messages), BagOptions(rig=TRIO, time_tolerance=0.5)
    )
    assert log.readings.sensor is not None
    assert log.readings.sensor.tolist() == ["a", "b"]
    np.testing.assert_allclose(log.readings.r, [1.0, 0.5], rtol=1e-6)


def test_bad_pointcloud2_layouts(tmp_path: Path) -> None:
    from _bags import point_cloud2

    ts = typestore("sqlite3")
    odom = ("/odom", ODOM, 1.0, odometry(ts, 1.0, 0, 0, 0))
    no_y = point_cloud2(ts, 1.0, [(1.0, 0.0)])
    no_y.fields = [f for f in no_y.fields if f.name != "y"]
    short = point_cloud2(ts, 1.0, [(1.0, 0.0)])
    short.width = 5
    for name, msg, message in (
        ("a", no_y, r"PointCloud2 needs float x and y fields \(got x:7, z:7\)"),
        ("b", short, r"PointCloud2 of 5 points of 16 bytes, fields x, y at \[0, 4\], holds 16"),
    ):
        cloud = ("/sonar_pointcloud2", "sensor_msgs/msg/PointCloud2", 1.0, msg)
        bag = write_bag(tmp_path / name, "sqlite3", ts, [odom, cloud])
        with pytest.raises(BagFormatError, match=message):
            read_bag(bag, BagOptions(rig=TRIO))


def test_one_cloud_at_a_time(tmp_path: Path) -> None:
    ts = typestore("ros1")
    messages = [
        ("/odom", ODOM, 1.0, odometry(ts, 1, 0, 0, 0)),
        ("/a/sonar", CLOUD, 1.0, point_cloud(ts, 1.0, [(1.0, 0.0)] * 3)),
        ("/b/sonar", CLOUD, 1.0, point_cloud(ts, 1.0, [(1.0, 0.0)] * 3)),
    ]
    bag = write_bag(tmp_path / "a.bag", "ros1", ts, messages)
    with pytest.raises(BagFormatError, match=r"give one sonar cloud, not 2 \(/a/sonar, /b/sonar\)"):
        read_bag(bag, BagOptions(rig=TRIO))
    assert read_bag(bag, BagOptions(rig=TRIO, topics=("/b/sonar",))).summary.readings == 3


def test_range_at_max_range_is_no_echo(tmp_path: Path) -> None:
    ts = typestore("mcap")
    messages = [
        ("/tf_static", TF, 0.0, tf(ts, [transform(ts, 0.0, "base_link", "s", 0, 0, 0)])),
        ("/odom", ODOM, 1.0, odometry(ts, 1.0, 0.0, 0.0, 0.0)),
        ("/s", RANGE, 1.0, sonar_range(ts, 1.0, "s", 4.0)),  # max_range is 4 m
        ("/s", RANGE, 1.0, sonar_range(ts, 1.0, "s", 3.999)),
    ]
    log = read_bag(write_bag(tmp_path / "b", "mcap", ts, messages))
    assert log.readings.r[0] == math.inf
    assert log.readings.r[1] == pytest.approx(3.999)
    assert log.summary.no_echo == 1
