"""The live feed without ROS: bag messages fed in scrambled arrival orders give the bag
reader's readings and ``respgrid build``'s map, bit for bit."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rosbags")

from _livebags import range_bag, rosaria_bag

from respgrid.cli import main
from respgrid.core.sonar import SonarModel
from respgrid.errors import BagFormatError, ConfigError
from respgrid.io.rigs import BUILTIN_RIGS, Rig, SensorMount
from respgrid.io.rosbag import open_bag
from respgrid.io.sonarmsgs import cloud_points, quaternion_yaw, stamp_seconds
from respgrid.live import FeedOptions, LiveFeed, LiveMap, MapOptions, RangeMessage
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles import GridRecipe
from respgrid.pipeline.checkpoint import ReadingBatch

Arrival = tuple[float, str, Any]  # wall time, topic, decoded message


def _messages(bag: Path) -> list[tuple[float, str, str, Any]]:
    out = []
    with open_bag(bag) as reader:
        for conn, timestamp, raw in reader.messages():
            out.append(
                (1e-9 * timestamp, conn.topic, conn.msgtype, reader.deserialize(raw, conn.msgtype))
            )
    return out


def _scrambled(
    messages: list[tuple[float, str, str, Any]], rng: np.random.Generator
) -> list[tuple[float, str, str, Any]]:
    """Each topic in its own order, the topics delayed against each other by up to 40 ms (as
    rospy's one thread per subscription delivers them)."""
    delay = {topic: rng.uniform(0.0, 0.04) for _t, topic, _k, _m in messages}
    jitter = [t + delay[topic] + rng.uniform(0.0, 0.002) for t, topic, _k, _m in messages]
    arrivals: list[tuple[float, str, str, Any]] = []
    last: dict[str, float] = {}
    for (_t, topic, kind, msg), when in zip(messages, jitter, strict=True):
        when = max(when, last.get(topic, -math.inf))
        last[topic] = when
        arrivals.append((when, topic, kind, msg))
    arrivals.sort(key=lambda a: a[0])
    return arrivals


def _stamp(header: Any) -> float:
    return stamp_seconds(header.stamp.sec, header.stamp.nanosec, 0.0)


def _feed_all(feed: LiveFeed, arrivals: list[tuple[float, str, str, Any]], live: LiveMap) -> None:
    """What the node's mapper thread does, message by message, with simulated wall time."""
    for now, topic, kind, msg in arrivals:
        if kind.endswith("Range"):
            feed.range(
                RangeMessage(
                    topic,
                    _stamp(msg.header),
                    msg.header.frame_id,
                    float(msg.range),
                    float(msg.field_of_view),
                    float(msg.min_range),
                    float(msg.max_range),
                ),
                now=now,
            )
        elif kind.endswith("PointCloud"):
            feed.cloud(topic, _stamp(msg.header), cloud_points(msg), now=now)
        elif kind.endswith("Odometry"):
            p = msg.pose.pose
            feed.odometry(
                msg.header.frame_id,
                _stamp(msg.header),
                (p.position.x, p.position.y, quaternion_yaw(p.orientation)),
            )
        else:
            items = [
                (
                    tr.header.frame_id,
                    tr.child_frame_id,
                    _stamp(tr.header),
                    (
                        float(tr.transform.translation.x),
                        float(tr.transform.translation.y),
                        quaternion_yaw(tr.transform.rotation),
                    ),
                )
                for tr in msg.transforms
            ]
            if topic == "/tf_static":
                feed.static([(p, c, pose) for p, c, _t, pose in items])
            else:
                feed.transforms(items, robot=False)
        batch = feed.release(now)
        if batch is not None:
            live.apply(batch)
    batch = feed.release(arrivals[-1][0] + 5.0, final=True)
    if batch is not None:
        live.apply(batch)


def _build(bag: Path, tmp_path: Path, *extra: str) -> ResponseGrid:
    prefix = tmp_path / "offline"
    assert main(["build", str(bag), "--out", str(prefix), "--resolution", "0.05", *extra]) == 0
    return ResponseGrid.load(prefix.with_name("offline.npz"))


def _assert_same(a: ResponseGrid, b: ResponseGrid) -> None:
    assert a.spec == b.spec
    for name, layer in a.layers().items():
        np.testing.assert_array_equal(layer, b.layers()[name], err_msg=name)
    np.testing.assert_array_equal(a.coverage_bits(), b.coverage_bits())
    assert (a.used, a.skipped) == (b.used, b.skipped)


@pytest.mark.parametrize(("slam", "seed"), [(False, 0), (False, 1), (True, 2)])
def test_scrambled_arrivals_map_as_build_does(tmp_path: Path, slam: bool, seed: int) -> None:
    bag = range_bag(tmp_path / "ranges.bag", slam=slam)
    extra = ["--map-frame", "map"] if slam else []
    offline = _build(bag, tmp_path, "--method", "dempster-shafer", *extra)
    sonar = SonarModel()  # build's defaults: 20 deg, 10 m, 0.1 m (each sensor's own on top)
    live = LiveMap(
        MapOptions(recipe=GridRecipe(resolution=0.05, sonar=sonar, method="dempster-shafer"))
    )
    feed = LiveFeed(FeedOptions(map_frame="map" if slam else None), sonar)
    arrivals = _scrambled(_messages(bag), np.random.default_rng(seed))
    _feed_all(feed, arrivals, live)
    assert feed.counts.dropped == {}
    assert feed.frame == ("map" if slam else "odom")
    online = live.fixed()
    assert online is not None
    _assert_same(online, offline)


def test_rosaria_cloud_with_stale_repeats(tmp_path: Path) -> None:
    bag = rosaria_bag(tmp_path / "p3dx.bag")
    offline = _build(bag, tmp_path, "--rig", "p3dx", "--half-life", "3")
    sonar = SonarModel()
    live = LiveMap(MapOptions(recipe=GridRecipe(resolution=0.05, sonar=sonar, half_life=3.0)))
    feed = LiveFeed(FeedOptions(rig=BUILTIN_RIGS["p3dx"]), sonar)
    _feed_all(feed, _scrambled(_messages(bag), np.random.default_rng(3)), live)
    assert feed.counts.stale_repeats > 100
    online = live.fixed()
    assert online is not None
    _assert_same(online, offline)


def _pose_feed(**kwargs: Any) -> LiveFeed:
    feed = LiveFeed(FeedOptions(**kwargs), SonarModel())
    feed.static([("base_link", "s", (0.0, 0.0, 0.0))])
    return feed


def _range(t: float, r: float = 1.0, topic: str = "/a", frame: str = "s") -> RangeMessage:
    return RangeMessage(topic, t, frame, r, 0.3, 0.1, 4.0)


def test_readings_wait_for_the_pose_after_them_and_for_other_topics() -> None:
    feed = _pose_feed()
    feed.odometry("odom", 1.0, (0.0, 0.0, 0.0))
    feed.range(_range(1.05), now=0.0)
    feed.range(_range(1.02, topic="/b"), now=0.0)
    assert feed.release(0.1) is None  # no pose after 1.05 s yet
    feed.odometry("odom", 1.1, (1.0, 0.0, 0.0))
    feed.range(_range(1.2, topic="/b"), now=0.1)
    batch = feed.release(0.2)
    assert batch is not None
    assert batch.t is not None
    assert batch.t.tolist() == [1.02, 1.05]  # stamp order, not arrival order
    np.testing.assert_allclose(batch.x, [0.2, 0.5])
    assert feed.pending == 1  # 1.2 s waits for /a and for a pose
    # A reading older than what is already mapped is dropped, and counted.
    feed.range(_range(1.01), now=0.3)
    assert feed.counts.dropped == {"late (stamp before readings already mapped)": 1}
    # A silent topic is waited for only `wait` seconds; then the reading goes with the poses
    # there are (the last one, within the tolerance: 1.2 - 1.1 = 0.1 s).
    batch = feed.release(5.0)
    assert batch is not None
    assert batch.t is not None
    assert batch.t.tolist() == [1.2]
    assert feed.pending == 0


def test_unplaced_frames_and_no_pose_are_counted() -> None:
    feed = _pose_feed(time_tolerance=0.05)
    feed.odometry("odom", 1.0, (0.0, 0.0, 0.0))
    feed.odometry("odom", 2.0, (0.0, 0.0, 0.0))
    feed.range(_range(1.5), now=0.0)  # 0.5 s from either pose
    feed.range(_range(1.6, frame="nowhere"), now=0.0)
    assert feed.release(0.1) is None
    assert feed.counts.no_pose == 1
    assert feed.counts.dropped == {"no pose for sensor frame 'nowhere'": 1}
    assert feed.unplaced == {"nowhere"}


def test_poses_wait_for_the_chain() -> None:
    feed = _pose_feed(map_frame="map")
    feed.odometry("odom", 1.0, (0.0, 0.0, 0.0))
    feed.odometry("odom", 1.1, (0.1, 0.0, 0.0))
    feed.range(_range(1.05), now=0.0)
    assert feed.release(0.1) is None  # no map -> odom yet
    feed.transforms([("map", "odom", 1.0, (5.0, 0.0, 0.0))], robot=False)
    assert feed.release(0.2) is None  # map -> odom not yet past 1.1 s
    feed.transforms([("map", "odom", 1.2, (5.0, 1.0, 0.0))], robot=False)
    batch = feed.release(0.3)
    assert batch is not None
    np.testing.assert_allclose([batch.x[0], batch.y[0]], [5.05, 0.25])
    assert feed.frame == "map"
    # A chain that never comes: the poses are dropped at the end, counted.
    lost = _pose_feed(map_frame="world")
    lost.odometry("odom", 1.0, (0.0, 0.0, 0.0))
    lost.range(_range(1.0), now=0.0)
    assert lost.release(9.0, final=True) is None
    assert lost.counts.dropped == {"pose with no chain of transforms up to world": 1}
    assert lost.counts.no_pose == 1


def test_poses_from_tf_and_bad_clouds() -> None:
    rig = Rig(name="one", sensors=(SensorMount(name="a", max_range=5.0),))
    feed = LiveFeed(FeedOptions(rig=rig), SonarModel())
    for t in (1.0, 1.2):
        feed.transforms([("odom", "base_link", t, (t, 0.0, 0.0))], robot=True)
    feed.cloud("/c", 1.1, np.array([[2.0, 0.0]]), now=0.0)
    batch = feed.release(0.1)
    assert batch is not None
    np.testing.assert_allclose([batch.x[0], batch.r[0]], [1.1, 2.0])
    assert batch.models is not None
    assert batch.models[0].max_range == 5.0
    with pytest.raises(BagFormatError, match=r"at t = 1\.300 s on /c has 2 points but rig 'one'"):
        feed.cloud("/c", 1.3, np.zeros((2, 2)), now=0.0)


def test_options_are_checked() -> None:
    with pytest.raises(ConfigError, match=r"wait must be a finite time > 0 s \(got 0.0\)"):
        FeedOptions(wait=0.0)
    with pytest.raises(ConfigError, match="time_tolerance must be a finite time >= 0 s"):
        FeedOptions(time_tolerance=-1.0)
    with pytest.raises(ConfigError, match="robot_frame must not be empty"):
        FeedOptions(robot_frame="/")
    recipe = GridRecipe(resolution=0.1)
    with pytest.raises(ConfigError, match=r"margin must be a finite length >= 0 m \(got -1\)"):
        MapOptions(recipe=recipe, margin=-1.0)
    with pytest.raises(ConfigError, match="mode must be 'trinary' or 'scale'"):
        MapOptions(recipe=recipe, mode="raw")


def test_live_map_save_and_values(tmp_path: Path) -> None:
    live = LiveMap(MapOptions(recipe=GridRecipe(resolution=0.1, tile_cells=16), margin=0.2))
    assert live.save(tmp_path / "empty", overwrite=False) is None
    live.apply(ReadingBatch.of([0.0], [0.0], [0.0], [1.0]))
    current = live.values()
    assert current is not None
    spec, values = current
    extent = live.grid.extent() if not isinstance(live.grid, ResponseGrid) else spec
    assert spec.shape == (extent.rows + 4, extent.cols + 4)  # 0.2 m = 2 cells each side
    assert set(np.unique(values).tolist()) <= {-1, 0, 100}
    path = live.save(tmp_path / "run", overwrite=False)
    assert path == tmp_path / "run.npz"
    with pytest.raises(Exception, match="run.npz exists"):
        live.save(tmp_path / "run", overwrite=False)


def test_padded_extent_and_changed_region_refuse_nonsense() -> None:
    from respgrid.live.mapping import changed_region
    from respgrid.mapping.tiles import TiledGrid

    with pytest.raises(ConfigError, match=r"margin must be a finite length >= 0 m \(got nan\)"):
        TiledGrid(0.1).padded_extent(math.nan)
    with pytest.raises(ConfigError, match=r"changed_region: shapes differ \(\(1, 2\) and"):
        changed_region(np.zeros((1, 2), np.int8), np.zeros((2, 1), np.int8))
