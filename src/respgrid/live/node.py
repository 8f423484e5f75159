"""The ROS 1 node behind ``respgrid live``: subscribers in, a latched map and its updates out.

Three kinds of thread, so that publishing a large map never stalls a subscriber:

- rospy's subscriber threads (one per topic) only decode a message into plain values and put
  them on a queue; their cost per message is measured and published;
- one mapper thread feeds the queue to :class:`~respgrid.live.feed.LiveFeed` (which releases
  readings in stamp order) and applies what it releases to the grid;
- one publisher thread derives the map's values under the grid's lock, then serialises them
  from numpy (``rospy.numpy_msg``; genpy would pack ``int8[]`` from a Python list, seconds for
  millions of cells) and publishes: the changed region as ``map_msgs/OccupancyGridUpdate`` on
  ``<map-topic>_updates`` at ``update_rate``, the full ``nav_msgs/OccupancyGrid`` (latched) at
  ``rate``, each full map right after the update that brings a subscriber's copy up to it.

``rospy`` and the message packages are imported by :func:`run_node` only.
"""

from __future__ import annotations

import collections
import math
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import GridSpec
from respgrid.errors import BagFormatError, ConfigError
from respgrid.io.sonarmsgs import (
    ULTRASOUND,
    cloud2_points,
    cloud_points,
    quaternion_yaw,
    stamp_seconds,
)
from respgrid.live.feed import FeedOptions, LiveFeed, RangeMessage
from respgrid.live.mapping import LiveMap, MapOptions, MapUpdate, changed_region

__all__ = ["NodeOptions", "run_node"]

POSE_SOURCES = ("odometry", "tf")
_COSTS_KEPT = 20_000  # callback costs kept for the median and p99


@dataclass(frozen=True, slots=True, kw_only=True)
class NodeOptions:
    """Everything ``respgrid live`` was asked for.

    Parameters
    ----------
    feed, map : FeedOptions, MapOptions
        How readings are made, and the grid and its publication.
    sonar_topics : tuple of str
        ``sensor_msgs/Range``, ``PointCloud`` or ``PointCloud2`` topics (at most one cloud).
    odom_topic : str
        The ``nav_msgs/Odometry`` topic (``pose_source="odometry"``).
    pose_source : str
        ``"odometry"`` or ``"tf"`` (the robot frame's transform on ``/tf``).
    map_topic : str
        Where the map goes; its updates go to ``<map_topic>_updates``.
    rate, update_rate : float
        Full maps and updates per second (``update_rate`` 0: no updates).
    save : Path or None
        Write ``PREFIX.npz`` on shutdown.
    overwrite : bool
        Replace an existing ``PREFIX.npz``.
    """

    feed: FeedOptions
    map: MapOptions
    sonar_topics: tuple[str, ...] = ("/RosAria/sonar",)
    odom_topic: str = "/RosAria/pose"
    pose_source: str = "odometry"
    map_topic: str = "/map"
    rate: float = 1.0
    update_rate: float = 4.0
    save: Path | None = None
    overwrite: bool = False

    def __post_init__(self) -> None:
        if not self.sonar_topics or any(not t.strip("/") for t in self.sonar_topics):
            raise ConfigError(f"sonar topics must be non-empty names (got {self.sonar_topics})")
        if len(set(self.sonar_topics)) != len(self.sonar_topics):
            raise ConfigError(f"a sonar topic is given twice ({', '.join(self.sonar_topics)})")
        for name in ("odom_topic", "map_topic"):
            if not getattr(self, name).strip("/"):
                raise ConfigError(f"{name} must not be empty")
        if self.pose_source not in POSE_SOURCES:
            raise ConfigError(
                f"pose source must be one of {', '.join(POSE_SOURCES)} (got {self.pose_source!r})"
            )
        if not (math.isfinite(self.rate) and self.rate > 0.0):
            raise ConfigError(
                f"rate must be a finite number of maps per second > 0 (got {self.rate:g})"
            )
        if not (math.isfinite(self.update_rate) and self.update_rate >= 0.0):
            raise ConfigError(
                f"update rate must be finite and >= 0 per second (got {self.update_rate:g})"
            )


class _Bytes(np.ndarray):
    """An int8 array that genpy's numpy serialiser can write: it calls ``tostring()``, which
    numpy 2 removed (Debian 13's system numpy is 2.x)."""

    def tostring(self) -> bytes:
        return self.tobytes()


def _wire(values: NDArray[np.int8]) -> _Bytes:
    return np.ascontiguousarray(values, dtype=np.int8).reshape(-1).view(_Bytes)


@dataclass(slots=True)
class _Stats:
    costs: collections.deque[float] = field(
        default_factory=lambda: collections.deque(maxlen=_COSTS_KEPT)
    )
    skipped: dict[str, int] = field(default_factory=dict)
    maps: int = 0
    updates: int = 0
    publish_seconds: float = 0.0

    def skip(self, reason: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1


class _Node:
    """The node's state and threads; built by :func:`run_node` once rospy is up."""

    def __init__(self, options: NodeOptions, ros: Any) -> None:
        self.options = options
        self.ros = ros
        self.feed = LiveFeed(options.feed, options.map.recipe.sonar)
        self.map = LiveMap(options.map)
        self.lock = threading.Lock()  # the grid, between the mapper and the publisher
        self.inbox: queue.SimpleQueue[tuple[str, Any, float]] = queue.SimpleQueue()
        self.stop = threading.Event()
        self.stats = _Stats()
        self.errors: list[str] = []
        self._classes: dict[str, Any] = {}

    # -- subscriber threads: decode and queue, nothing else ------------------------------

    def _timed(self, handler: Callable[[Any], None]) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            start = time.perf_counter()
            handler(msg)
            self.stats.costs.append(time.perf_counter() - start)

        return callback

    def _stamp(self, header: Any) -> float:
        return stamp_seconds(header.stamp.secs, header.stamp.nsecs, self.ros.rospy.get_time())

    def on_sonar(self, msg: Any) -> None:
        kind = msg._connection_header["type"]
        topic = msg._connection_header["topic"]
        if kind not in self._classes:
            self._classes[kind] = self.ros.get_message_class(kind)
        decoded = self._classes[kind]().deserialize(msg._buff)
        now = time.monotonic()
        if kind == "sensor_msgs/Range":
            if int(decoded.radiation_type) != ULTRASOUND:
                self.inbox.put(("skip", "not ultrasound (radiation_type INFRARED)", now))
                return
            self.inbox.put(
                (
                    "range",
                    RangeMessage(
                        topic,
                        self._stamp(decoded.header),
                        decoded.header.frame_id,
                        float(decoded.range),
                        float(decoded.field_of_view),
                        float(decoded.min_range),
                        float(decoded.max_range),
                    ),
                    now,
                )
            )
        elif kind == "sensor_msgs/PointCloud":
            self.inbox.put(
                ("cloud", (topic, self._stamp(decoded.header), cloud_points(decoded)), now)
            )
        elif kind == "sensor_msgs/PointCloud2":
            try:
                points = cloud2_points(decoded, topic)
            except BagFormatError as exc:
                self.inbox.put(("skip", f"unreadable cloud ({exc})", now))
                return
            self.inbox.put(("cloud", (topic, self._stamp(decoded.header), points), now))
        else:
            self.inbox.put(("skip", f"topic {topic} is a {kind}, not a sonar message", now))

    def on_odometry(self, msg: Any) -> None:
        p = msg.pose.pose
        pose = (p.position.x, p.position.y, quaternion_yaw(p.orientation))
        self.inbox.put(("odometry", (msg.header.frame_id, self._stamp(msg.header), pose), 0.0))

    def _transforms(self, msg: Any) -> list[tuple[str, str, float, tuple[float, float, float]]]:
        out = []
        for tr in msg.transforms:
            v = tr.transform.translation
            pose = (float(v.x), float(v.y), quaternion_yaw(tr.transform.rotation))
            out.append((tr.header.frame_id, tr.child_frame_id, self._stamp(tr.header), pose))
        return out

    def on_tf(self, msg: Any) -> None:
        self.inbox.put(("tf", self._transforms(msg), 0.0))

    def on_tf_static(self, msg: Any) -> None:
        items = [(parent, child, pose) for parent, child, _t, pose in self._transforms(msg)]
        self.inbox.put(("static", items, 0.0))

    # -- the mapper thread ---------------------------------------------------------------

    def _handle(self, kind: str, payload: Any, now: float) -> None:
        if kind == "range":
            self.feed.range(payload, now=now)
        elif kind == "cloud":
            topic, t, points = payload
            try:
                self.feed.cloud(topic, t, points, now=now)
            except BagFormatError as exc:
                self.stats.skip("cloud with more points than the rig has sensors")
                self._error(str(exc))
        elif kind == "odometry":
            frame, t, pose = payload
            self.feed.odometry(frame, t, pose)
        elif kind == "tf":
            self.feed.transforms(payload, robot=self.options.pose_source == "tf")
        elif kind == "static":
            self.feed.static(payload)
        else:
            self.stats.skip(payload)

    def _error(self, text: str) -> None:
        if text not in self.errors:
            self.errors.append(text)
            self.ros.rospy.logwarn("respgrid live: %s", text)

    def drain(self, first: tuple[str, Any, float] | None = None, *, final: bool = False) -> None:
        """Feed ``first`` and every queued message, then map what the feed releases (under the
        lock: the publisher reads the grid and the counts)."""
        with self.lock:
            if first is not None:
                self._handle(*first)
            while True:
                try:
                    kind, payload, now = self.inbox.get_nowait()
                except queue.Empty:
                    break
                self._handle(kind, payload, now)
            batch = self.feed.release(time.monotonic(), final=final)
            if batch is not None:
                self.map.apply(batch)

    def mapper(self) -> None:
        while not self.stop.is_set():
            try:
                item = self.inbox.get(timeout=0.05)
            except queue.Empty:
                item = None
            self.drain(item)

    # -- the publisher thread ------------------------------------------------------------

    def snapshot(self) -> tuple[GridSpec, NDArray[np.int8]] | None:
        with self.lock:
            taken = self.map.snapshot()
        return taken.values()  # a fixed map's full derivation, without holding the mapper up

    def publisher(
        self, publish: Callable[[GridSpec, NDArray[np.int8], MapUpdate | None, bool], None]
    ) -> None:
        o = self.options
        tick = 1.0 / max(o.rate, o.update_rate)
        last: tuple[GridSpec, NDArray[np.int8]] | None = None
        last_full = -math.inf
        while not self.stop.wait(tick):
            start = time.perf_counter()
            current = self.snapshot()
            if current is None:
                continue
            spec, values = current
            full = last is None or last[0] != spec or time.monotonic() - last_full >= 1.0 / o.rate
            update = None
            if o.update_rate > 0 and last is not None and last[0] == spec:
                update = changed_region(last[1], values)
            if update is None and not full:
                continue
            publish(spec, values, update, full)
            if full:
                last_full = time.monotonic()
            if full or o.update_rate > 0:
                last = (spec, values)
            self.stats.publish_seconds = time.perf_counter() - start

    def summary(self) -> tuple[str, list[tuple[str, str]]]:
        """A one-line summary and the key/value pairs of the diagnostics."""
        c = self.feed.counts
        grid = self.map.grid
        dropped = sum(c.dropped.values()) + sum(self.stats.skipped.values())
        median, p99 = _milliseconds(self.stats.costs)
        wait_median, wait_p99 = _milliseconds(c.waits)
        line = (
            f"readings used {grid.used}, skipped {grid.skipped} (invalid or ignored) and "
            f"{c.no_pose} (no pose within tolerance), dropped {dropped}; "
            f"{c.stale_repeats} stale repeats; {self.feed.pending} waiting"
        )
        values = [
            ("readings used", str(grid.used)),
            ("readings skipped (invalid or ignored)", str(grid.skipped)),
            ("readings skipped (no pose within tolerance)", str(c.no_pose)),
            ("readings dropped", str(dropped)),
            ("stale repeats", str(c.stale_repeats)),
            ("absent transducers", str(self.feed.absent)),
            ("readings waiting", str(self.feed.pending)),
            ("maps published", str(self.stats.maps)),
            ("updates published", str(self.stats.updates)),
            ("callback ms median", f"{median:.3f}"),
            ("callback ms p99", f"{p99:.3f}"),
            ("reading wait ms median", f"{wait_median:.1f}"),
            ("reading wait ms p99", f"{wait_p99:.1f}"),
            ("last publish s", f"{self.stats.publish_seconds:.4f}"),
        ]
        values += [(f"dropped: {k}", str(v)) for k, v in sorted(c.dropped.items())]
        values += [(f"skipped: {k}", str(v)) for k, v in sorted(self.stats.skipped.items())]
        return line, values


def _milliseconds(seconds: collections.deque[float]) -> tuple[float, float]:
    """Median and 99th percentile, in milliseconds (0 when empty)."""
    values = np.array(list(seconds), dtype=np.float64)  # list(): one atomic copy
    if not values.size:
        return 0.0, 0.0
    return float(np.median(values)) * 1e3, float(np.percentile(values, 99)) * 1e3


@dataclass(slots=True)
class _Ros:
    """The modules of ROS the node uses, imported when it starts."""

    rospy: Any
    get_message_class: Any
    msgs: dict[str, Any]


def _import_ros() -> _Ros:
    try:
        import rospy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from map_msgs.msg import OccupancyGridUpdate
        from nav_msgs.msg import OccupancyGrid, Odometry
        from roslib.message import get_message_class
        from rospy.numpy_msg import numpy_msg
        from tf2_msgs.msg import TFMessage
    except ImportError as exc:
        raise ConfigError(
            f"respgrid live needs ROS 1 (rospy and its message packages; {exc}): see the "
            "README's ROS line and docs/live.md"
        ) from None
    msgs = {
        "grid": numpy_msg(OccupancyGrid),
        "update": numpy_msg(OccupancyGridUpdate),
        "odometry": Odometry,
        "tf": TFMessage,
        "diagnostics": DiagnosticArray,
        "status": DiagnosticStatus,
        "value": KeyValue,
    }
    return _Ros(rospy=rospy, get_message_class=get_message_class, msgs=msgs)


def _grid_message(ros: _Ros, frame: str, spec: GridSpec, values: NDArray[np.int8]) -> Any:
    msg = ros.msgs["grid"]()
    now = ros.rospy.Time.now()
    msg.header.stamp, msg.header.frame_id = now, frame
    msg.info.map_load_time = now
    msg.info.resolution = spec.resolution
    msg.info.height, msg.info.width = spec.rows, spec.cols
    msg.info.origin.position.x, msg.info.origin.position.y = spec.origin
    msg.info.origin.orientation.w = 1.0
    msg.data = _wire(values)
    return msg


def _update_message(ros: _Ros, frame: str, update: MapUpdate) -> Any:
    msg = ros.msgs["update"]()
    msg.header.stamp, msg.header.frame_id = ros.rospy.Time.now(), frame
    msg.x, msg.y = update.col, update.row
    msg.height, msg.width = update.data.shape
    msg.data = _wire(update.data)
    return msg


def run_node(options: NodeOptions, *, name: str = "respgrid_live") -> int:
    """Run the node until Ctrl-C or ``rosnode kill``; save the state if asked; return 0.

    Raises
    ------
    ConfigError
        ROS 1 is not installed, or no master answers.
    OutputExistsError
        ``PREFIX.npz`` exists and ``overwrite`` is false (checked before anything starts).
    """
    ros = _import_ros()
    rospy = ros.rospy
    o = options
    if o.save is not None:
        LiveMap(o.map).check_save(o.save, overwrite=o.overwrite)
    try:
        import rosgraph

        if not rosgraph.is_master_online():
            raise ConfigError(
                f"no ROS master at {rosgraph.get_master_uri()}: start roscore first "
                "(or set ROS_MASTER_URI)"
            )
    except ImportError:  # pragma: no cover - rosgraph ships with rospy
        pass
    rospy.init_node(name, anonymous=False)
    node = _Node(o, ros)
    map_pub = rospy.Publisher(o.map_topic, ros.msgs["grid"], queue_size=1, latch=True)
    update_pub = rospy.Publisher(o.map_topic + "_updates", ros.msgs["update"], queue_size=10)
    diag_pub = rospy.Publisher("/diagnostics", ros.msgs["diagnostics"], queue_size=10)
    for topic in o.sonar_topics:
        rospy.Subscriber(topic, rospy.AnyMsg, node._timed(node.on_sonar), queue_size=1000)
    if o.pose_source == "odometry":
        rospy.Subscriber(
            o.odom_topic, ros.msgs["odometry"], node._timed(node.on_odometry), queue_size=1000
        )
    if o.pose_source == "tf" or o.feed.map_frame is not None:
        rospy.Subscriber("/tf", ros.msgs["tf"], node._timed(node.on_tf), queue_size=1000)
    rospy.Subscriber("/tf_static", ros.msgs["tf"], node.on_tf_static, queue_size=100)

    def diagnostics() -> None:
        with node.lock:
            line, values = node.summary()
        array = ros.msgs["diagnostics"]()
        array.header.stamp = rospy.Time.now()
        status = ros.msgs["status"]()
        status.name, status.hardware_id = "respgrid live: mapping", rospy.get_name()
        dropped = int(dict(values)["readings dropped"])
        status.level = status.WARN if dropped or node.feed.unplaced else status.OK
        status.message = line
        status.values = [ros.msgs["value"](key=k, value=v) for k, v in values]
        array.status = [status]
        diag_pub.publish(array)

    def publish(
        spec: GridSpec, values: NDArray[np.int8], update: MapUpdate | None, full: bool
    ) -> None:
        frame = node.feed.frame or "odom"  # before the first pose: the usual poses' frame
        try:
            if update is not None:
                update_pub.publish(_update_message(ros, frame, update))
                node.stats.updates += 1
            if full:
                map_pub.publish(_grid_message(ros, frame, spec, values))
                node.stats.maps += 1
                diagnostics()
        except rospy.ROSException:  # shutting down
            pass

    threads = [
        threading.Thread(target=node.mapper, name="respgrid-mapper", daemon=True),
        threading.Thread(
            target=node.publisher, args=(publish,), name="respgrid-publisher", daemon=True
        ),
    ]
    for thread in threads:
        thread.start()
    rospy.loginfo(
        "respgrid live: sonar %s, poses from %s, map on %s (and %s_updates)",
        ", ".join(o.sonar_topics),
        o.odom_topic if o.pose_source == "odometry" else "/tf",
        o.map_topic,
        o.map_topic,
    )
    last_log = time.monotonic()
    try:
        while not rospy.is_shutdown():
            time.sleep(0.1)
            if time.monotonic() - last_log >= 10.0:
                rospy.loginfo("respgrid live: %s", node.summary()[0])
                last_log = time.monotonic()
    except KeyboardInterrupt:  # rospy's SIGINT handler shuts down, then raises this
        pass
    node.stop.set()
    for thread in threads:
        thread.join()
    node.drain(final=True)
    line = node.summary()[0]
    print(f"respgrid live: {line}", file=sys.stderr)
    if o.save is not None:
        written = node.map.save(o.save, overwrite=o.overwrite)
        print(
            f"wrote      {written}" if written else "nothing mapped: no state written",
            file=sys.stderr,
        )
    return 0
