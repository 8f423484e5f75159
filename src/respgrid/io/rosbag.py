"""ROS bags without ROS (through ``rosbags``): sonar readings and robot poses in.

The map goes out as a bag through :mod:`respgrid.io.mapbag`.

Bags: ROS 1 ``.bag`` files; ROS 2 bag directories (``metadata.yaml`` with sqlite3 ``.db3`` or
``.mcap`` storage), or a ``.db3`` / ``.mcap`` file inside one. ``rosbags`` is imported only
when a bag is opened (``pip install 'respgrid[ros]'``).

What is read, by message type:

- ``sensor_msgs/Range``: one reading per message; ULTRASOUND only (INFRARED messages are
  skipped and counted). Ranges follow REP 117: ``+inf`` no echo within range, ``-inf`` too
  close, NaN invalid (kept as such and counted; the mapper skips the last two). The beam width
  is ``field_of_view`` and the range limits are ``min_range`` / ``max_range`` (a finite range
  at or above ``max_range``, as many drivers send, is no echo too). Each
  ``header.frame_id`` is one sensor, mounted where ``/tf_static`` puts it relative to the robot
  frame, or else where the rig's sensor of that name (or of the topic's last name) sits.
- ``sensor_msgs/PointCloud`` (RosAria's ``/RosAria/sonar``; or its ``PointCloud2`` twin
  ``/RosAria/sonar_pointcloud2``, float x and y fields): one point per transducer, in rig
  order, in the robot frame. A transducer's range is the distance from its origin in the rig
  to its point; a range within 1 mm of ``max_range`` is no echo. ARIA republishes a transducer's
  last value between firings, so a value equal to that transducer's previous one is dropped as a
  stale repeat (counted; ``keep_repeats`` keeps them). A transducer that is absent reports the
  point (0, 0): ignored and counted.
- ``nav_msgs/Odometry`` or ``tf2_msgs/TFMessage`` on ``/tf`` (transforms whose child is the
  robot frame): robot poses, interpolated to each reading's ``header.stamp``. A reading with no
  pose within ``time_tolerance`` is skipped and counted, as are non-finite poses and poses whose
  stamp goes backwards. With a ``map_frame``, the robot poses are carried up the chain of
  ``/tf`` and ``/tf_static`` transforms to that frame (``map -> odom -> base_link``, a SLAM
  node correcting odometry; :mod:`respgrid.io.tfchain`); without one they are in their own
  frame (odometry's ``header.frame_id``, or the parent of the robot's transform).

Readings are mapped in ``header.stamp`` order (ties: by sensor, then as stored), the order a
live node (:mod:`respgrid.live`) can reproduce whatever order the messages arrive in.

A truncated or corrupt bag, a missing topic (the error lists the topics there) or a topic of a
type we do not read raises :class:`BagFormatError`.
"""

from __future__ import annotations

import contextlib
import math
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.core.text import printable
from respgrid.errors import BagFormatError, ConfigError
from respgrid.io.bagcheck import check_mcap_sizes, check_ros1_sizes
from respgrid.io.rigs import BUILTIN_RIGS, Rig, SensorMount
from respgrid.io.robotlog import RobotLog, summarise
from respgrid.io.sonarmsgs import (
    ULTRASOUND,
    CloudFilter,
    cloud2_points,
    cloud_points,
    quaternion_yaw,
    range_mount,
    readings_in_stamp_order,
    stamp_seconds,
)
from respgrid.io.tfchain import PoseSeries, compose_chain, find_chain, record_transform

__all__ = [
    "BagOptions",
    "BagTopic",
    "bag_topics",
    "is_bag",
    "open_bag",
    "quaternion_yaw",
    "read_bag",
]

RANGE = "sensor_msgs/msg/Range"
POINT_CLOUD = "sensor_msgs/msg/PointCloud"
POINT_CLOUD2 = "sensor_msgs/msg/PointCloud2"
CLOUDS = (POINT_CLOUD, POINT_CLOUD2)
ODOMETRY = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
OCCUPANCY_GRID = "nav_msgs/msg/OccupancyGrid"
READ_TYPES = (RANGE, POINT_CLOUD, POINT_CLOUD2, ODOMETRY, TF)
_SONARS = (RANGE, *CLOUDS)


@dataclass(frozen=True, slots=True, kw_only=True)
class BagOptions:
    """What to read from a bag.

    Parameters
    ----------
    topics : tuple of str
        Topics to read (ranges, sonar clouds, and at most one pose topic). Empty (default):
        every Range topic and every PointCloud topic whose name ends in ``sonar``, with the
        odometry topic (if there is exactly one) or else ``/tf``.
    rig : Rig or None
        Sensor mounts for RosAria clouds (default ``p3dx``) and for Range frames that
        ``/tf_static`` does not place.
    robot_frame : str
        The robot's frame in ``/tf`` and ``/tf_static``. Default ``base_link``.
    time_tolerance : float
        Seconds: a reading needs a pose this close in time. Default 0.1.
    keep_repeats : bool
        Keep RosAria's stale repeated values. Default False.
    map_frame : str or None
        Carry the robot poses up the ``/tf`` and ``/tf_static`` chain to this frame (e.g.
        ``map`` above ``odom``). Default None: the poses' own frame.
    """

    topics: tuple[str, ...] = ()
    rig: Rig | None = None
    robot_frame: str = "base_link"
    time_tolerance: float = 0.1
    keep_repeats: bool = False
    map_frame: str | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_tolerance) and self.time_tolerance >= 0.0):
            raise ConfigError(
                f"time_tolerance must be a finite time >= 0 s (got {self.time_tolerance})"
            )
        if not self.robot_frame:
            raise ConfigError("robot_frame must not be empty")
        if self.map_frame is not None and not self.map_frame.strip("/"):
            raise ConfigError("map_frame must not be empty (None: the poses' own frame)")
        object.__setattr__(self, "topics", tuple(self.topics))


@dataclass(frozen=True, slots=True)
class BagTopic:
    """A topic of a bag: name, message type (ROS 2 spelling) and message count."""

    name: str
    msgtype: str
    count: int


def is_bag(path: str | Path) -> bool:
    """Whether ``path`` looks like a ROS bag (by extension or a ``metadata.yaml``)."""
    p = Path(path)
    if p.is_dir():
        return (p / "metadata.yaml").is_file()
    if p.suffix == ".bag":
        return True
    if p.suffix in (".db3", ".mcap"):
        return True
    if p.is_file():
        with contextlib.suppress(OSError), p.open("rb") as handle:
            return handle.read(13) == b"#ROSBAG V2.0\n"
    return False


def _bag_path(path: Path) -> Path:
    if not path.exists():
        raise BagFormatError(f"{path}: no such bag")
    if path.is_dir():
        if not (path / "metadata.yaml").is_file():
            raise BagFormatError(f"{path}: a ROS 2 bag directory needs a metadata.yaml")
        return path
    if path.suffix in (".db3", ".mcap"):
        if (path.parent / "metadata.yaml").is_file():
            return path.parent
        raise BagFormatError(
            f"{path}: a ROS 2 {path.suffix} file is read from its bag directory, which needs "
            "a metadata.yaml beside it"
        )
    return path


def _read_errors() -> tuple[type[BaseException], ...]:
    from rosbags.highlevel import AnyReaderError
    from rosbags.rosbag1 import ReaderError as Reader1Error
    from rosbags.rosbag2 import ReaderError as Reader2Error
    from rosbags.serde import SerdeError

    # A truncated or corrupt file surfaces from rosbags' parsers as any of these; they are
    # input errors here, reported with the bag's name.
    return (
        AnyReaderError,
        Reader1Error,
        Reader2Error,
        SerdeError,
        OSError,
        EOFError,
        struct.error,
        ValueError,
        KeyError,
        IndexError,
        AssertionError,
        OverflowError,  # a size inside an mcap chunk beyond what a seek can take
    )


@contextlib.contextmanager
def open_bag(path: Path) -> Iterator[Any]:
    """An open ``rosbags`` ``AnyReader`` of the bag at ``path``; read errors become
    :class:`BagFormatError` naming the bag."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ConfigError("reading ROS bags needs rosbags (pip install 'respgrid[ros]')") from None
    errors = _read_errors()
    opening: tuple[type[BaseException], ...] = (*errors, TypeError, AttributeError)
    bag = _bag_path(path)
    # rosbags would trust the sizes the files declare: check them against the files first.
    try:
        for mcap in sorted(bag.glob("*.mcap")) if bag.is_dir() else []:
            check_mcap_sizes(mcap)
        if not bag.is_dir():
            check_ros1_sizes(bag)
    except BagFormatError as exc:
        raise BagFormatError(f"{path}: cannot read bag (truncated or corrupt?): {exc}") from None
    try:
        reader = AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    except opening as exc:
        # TypeError, AttributeError: a metadata.yaml whose values have the wrong types (a
        # string duration) reaches rosbags' arithmetic; only opening is guarded this widely.
        raise BagFormatError(f"{path}: cannot read bag: {exc}") from None
    try:
        yield reader
    except errors as exc:
        raise BagFormatError(f"{path}: cannot read bag (truncated or corrupt?): {exc}") from None
    finally:
        with contextlib.suppress(*errors):
            reader.close()


def bag_topics(path: str | Path) -> list[BagTopic]:
    """The topics of a bag, sorted by name.

    Raises
    ------
    BagFormatError
        No such bag, or the bag cannot be read.
    """
    with open_bag(Path(path)) as reader:
        counts: dict[tuple[str, str], int] = {}
        for c in reader.connections:
            key = (c.topic, c.msgtype)
            counts[key] = counts.get(key, 0) + int(c.msgcount)
    return [BagTopic(name, msgtype, n) for (name, msgtype), n in sorted(counts.items())]


def _select(path: Path, topics: list[BagTopic], options: BagOptions) -> dict[str, str]:
    """topic -> msgtype of what to read, by the options."""
    by_name = {t.name: t.msgtype for t in topics}
    listing = ", ".join(f"{printable(t.name)} [{printable(t.msgtype)}]" for t in topics) or "none"
    chosen: dict[str, str] = {}
    for name in options.topics:
        if name not in by_name:
            raise BagFormatError(f"{path}: no topic {name!r}; the bag has: {listing}")
        if by_name[name] not in READ_TYPES:
            raise BagFormatError(
                f"{path}: topic {name!r} is a {printable(by_name[name])}, which respgrid does "
                f"not read; it reads {', '.join(READ_TYPES)}"
            )
        chosen[name] = by_name[name]
    if not any(m in _SONARS for m in chosen.values()):
        for t in topics:
            if t.msgtype == RANGE or (t.msgtype == POINT_CLOUD and t.name.endswith("sonar")):
                chosen[t.name] = t.msgtype
    if not any(m in _SONARS for m in chosen.values()):
        # Newer RosAria also publishes the cloud as PointCloud2 (.../sonar_pointcloud2).
        for t in topics:
            if t.msgtype == POINT_CLOUD2 and t.name.endswith(("sonar", "sonar_pointcloud2")):
                chosen[t.name] = t.msgtype
                break
    if not any(m in _SONARS for m in chosen.values()):
        raise BagFormatError(
            f"{path}: no sonar topic (sensor_msgs/Range, or a PointCloud named .../sonar); "
            f"the bag has: {listing}"
        )
    clouds = [n for n, m in chosen.items() if m in CLOUDS]
    if len(clouds) > 1:
        raise BagFormatError(
            f"{path}: give one sonar cloud, not {len(clouds)} ({', '.join(map(printable, clouds))})"
        )
    poses = [n for n, m in chosen.items() if m in (ODOMETRY, TF)]
    if len(poses) > 1:
        named = ", ".join(map(printable, poses))
        raise BagFormatError(f"{path}: give one pose topic, not {len(poses)} ({named})")
    if not poses:
        odometry = [t.name for t in topics if t.msgtype == ODOMETRY]
        if len(odometry) == 1:
            chosen[odometry[0]] = ODOMETRY
        elif "/tf" in by_name and by_name["/tf"] == TF:
            chosen["/tf"] = TF
        else:
            raise BagFormatError(
                f"{path}: no pose topic (one nav_msgs/Odometry, or /tf); pass one with --topic; "
                f"the bag has: {listing}"
            )
    return chosen


def _stamp(header: Any, fallback_ns: int) -> float:
    return stamp_seconds(header.stamp.sec, header.stamp.nanosec, 1e-9 * fallback_ns)


def _frame(name: str) -> str:
    return name.lstrip("/")


@dataclass(slots=True)
class _Collected:
    robot: PoseSeries = field(default_factory=lambda: PoseSeries("", ""))
    links: dict[str, PoseSeries] = field(default_factory=dict)
    static: dict[str, tuple[str, float, float, float]] = field(default_factory=dict)
    ranges: list[tuple[float, str, str, float, float, float, float]] = field(default_factory=list)
    clouds: list[tuple[float, NDArray[np.float64]]] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)
    lag: float = 0.0  # the largest |stamp - recording time| seen, seconds (windowed reads)

    def skip(self, reason: str, count: int = 1) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + count

    def add_pose(self, frame: str, t: float, x: float, y: float, yaw: float) -> None:
        if not self.robot.parent:
            self.robot.parent = frame
        self.robot.add(t, x, y, yaw)

    def stamped(self, t: float, timestamp: int) -> float:
        """``t``, with the lag between it and the message's recording time noted."""
        lag = abs(t - 1e-9 * timestamp)
        if lag > self.lag:
            self.lag = lag
        return t


#: ``(start, stop)`` recording times of the messages to read, ns (None: unbounded), or None:
#: every message. ``/tf_static`` is read whole either way (it is published once, at start).
Span = tuple[int | None, int | None] | None


def _passes(connections: list[Any], chosen: dict[str, str], span: Span) -> list[Any]:
    """The reads of a collection: ``(connections, start, stop)``, none of them empty."""
    if span is None:
        return [(connections, None, None)]
    static = [c for c in connections if c.topic == "/tf_static" and c.topic not in chosen]
    rest = [c for c in connections if c.topic != "/tf_static" or c.topic in chosen]
    return [p for p in ((static, None, None), (rest, *span)) if p[0]]


def _collect(
    reader: Any, chosen: dict[str, str], options: BagOptions, span: Span = None
) -> _Collected:
    out = _Collected()
    robot = _frame(options.robot_frame)
    out.robot.child = robot
    chain = options.map_frame is not None
    wanted = [
        c
        for c in reader.connections
        if c.topic in chosen or c.topic == "/tf_static" or (chain and c.topic == "/tf")
    ]
    for connections, start, stop in _passes(wanted, chosen, span):
        for connection, timestamp, raw in reader.messages(connections, start, stop):
            _take(
                out,
                connection,
                timestamp,
                reader.deserialize(raw, connection.msgtype),
                chosen,
                options,
            )
    return out


def _take(
    out: _Collected,
    connection: Any,
    timestamp: int,
    msg: Any,
    chosen: dict[str, str],
    options: BagOptions,
) -> None:
    """One message into ``out``."""
    robot = _frame(options.robot_frame)
    chain = options.map_frame is not None
    kind = connection.msgtype
    if connection.topic == "/tf_static" and kind == TF:
        for tr in msg.transforms:
            v = tr.transform.translation
            yaw = quaternion_yaw(tr.transform.rotation)
            out.static[_frame(tr.child_frame_id)] = (
                _frame(tr.header.frame_id),
                float(v.x),
                float(v.y),
                yaw,
            )
        if connection.topic not in chosen:
            return
    if kind == RANGE:
        if int(msg.radiation_type) != ULTRASOUND:
            out.skip("not ultrasound (radiation_type INFRARED)")
            return
        out.ranges.append(
            (
                out.stamped(_stamp(msg.header, timestamp), timestamp),
                _frame(msg.header.frame_id),
                connection.topic,
                float(msg.range),
                float(msg.field_of_view),
                float(msg.min_range),
                float(msg.max_range),
            )
        )
    elif kind == POINT_CLOUD:
        t = out.stamped(_stamp(msg.header, timestamp), timestamp)
        out.clouds.append((t, cloud_points(msg)))
    elif kind == POINT_CLOUD2:
        t = out.stamped(_stamp(msg.header, timestamp), timestamp)
        out.clouds.append((t, cloud2_points(msg, connection.topic)))
    elif kind == ODOMETRY:
        p = msg.pose.pose
        out.add_pose(
            _frame(msg.header.frame_id),
            out.stamped(_stamp(msg.header, timestamp), timestamp),
            p.position.x,
            p.position.y,
            quaternion_yaw(p.orientation),
        )
    elif kind == TF:
        poses_here = connection.topic in chosen
        for tr in msg.transforms:
            v = tr.transform.translation
            pose = (
                out.stamped(_stamp(tr.header, timestamp), timestamp),
                float(v.x),
                float(v.y),
                quaternion_yaw(tr.transform.rotation),
            )
            child, parent = _frame(tr.child_frame_id), _frame(tr.header.frame_id)
            if child == robot and poses_here:
                out.add_pose(parent, *pose)
            elif child != robot and chain:
                record_transform(out.links, parent, child, (pose[0], pose[1:]))


def _range_rig(path: Path, data: _Collected, options: BagOptions) -> tuple[Rig, list[int]]:
    """The rig of the Range sensors (one per frame) and each Range reading's sensor index."""
    robot = _frame(options.robot_frame)
    mounts: dict[str, SensorMount] = {}
    index: list[int] = []
    order: dict[str, int] = {}
    for _t, frame, topic, _r, fov, rmin, rmax in data.ranges:
        name = frame or topic
        if name not in order:
            try:
                mounts[name] = range_mount(
                    data.static, (frame, topic, fov, rmin, rmax), options.rig, robot
                )
            except BagFormatError as exc:
                raise BagFormatError(f"{path}: {exc}") from None
            order[name] = len(order)
        index.append(order[name])
    return Rig(name=f"{path.name} ranges", sensors=tuple(mounts.values())), index


def _cloud_readings(
    data: _Collected, rig: Rig, options: BagOptions, path: Path, window: Window = None
) -> tuple[list[float], list[int], list[float]]:
    cloud = CloudFilter(rig, keep_repeats=options.keep_repeats)
    times: list[float] = []
    sensors: list[int] = []
    ranges: list[float] = []
    stale = absent = 0
    for t, points in data.clouds:
        before = (cloud.stale, cloud.absent)
        try:
            index, r = cloud.readings(points, where=f"t = {t:.3f} s")
        except BagFormatError as exc:
            raise BagFormatError(f"{path}: {exc}") from None
        times += [t] * len(index)
        sensors += index
        ranges += r
        if window is None or window[0] <= t < window[1]:  # count a window's clouds only
            stale += cloud.stale - before[0]
            absent += cloud.absent - before[1]
    if absent:
        data.skip("absent transducer, point (0, 0)", absent)
    data.skip("__stale__", stale)
    return times, sensors, ranges


def _robot_poses(path: Path, data: _Collected, options: BagOptions) -> PoseSeries:
    """The robot poses, carried up to ``options.map_frame`` when one is given."""
    if options.map_frame is None or not data.robot.t:
        return data.robot
    target = _frame(options.map_frame)
    links = find_chain(data.robot.parent, target, data.static, data.links)
    if links is None:
        known = sorted(
            {f"{s.parent} -> {c}" for c, s in data.links.items()}
            | {f"{p[0]} -> {c}" for c, p in data.static.items()}
        )
        raise BagFormatError(
            f"{path}: no chain of transforms from {target!r} to the poses' frame "
            f"{data.robot.parent!r} in /tf or /tf_static (transforms there: "
            f"{', '.join(known) or 'none'})"
        )
    t = np.asarray(data.robot.t, dtype=np.float64)
    composed, ok = compose_chain(t, np.asarray(data.robot.poses, dtype=np.float64), links)
    if not ok.all():
        data.skip(f"pose outside the {target} chain's transforms", int(np.count_nonzero(~ok)))
    out = PoseSeries(target, data.robot.child)
    for stamp, pose in zip(t[ok].tolist(), composed[ok].tolist(), strict=True):
        out.add(stamp, pose[0], pose[1], pose[2])
    return out


def read_bag(path: str | Path, options: BagOptions | None = None) -> RobotLog:
    """Read sonar readings and robot poses from a bag into map-frame readings.

    Parameters
    ----------
    path : path
        A ROS 1 ``.bag``, a ROS 2 bag directory, or a ``.db3`` / ``.mcap`` file inside one.
    options : BagOptions, optional
        Topics, rig, robot frame, tolerance, repeats, map frame.

    Returns
    -------
    RobotLog
        Readings in stamp order (map frame = ``map_frame``, else the frame of the poses:
        odometry's or /tf's parent), the effective rig (Range sensors are named by frame) and
        a summary with the topics and the counts of what was skipped.

    Raises
    ------
    BagFormatError
        Unreadable bag, missing topic, unread message type, no sonar or pose topic, a sensor
        frame with no pose, a cloud whose point count is not the rig's sensor count, no
        chain of transforms up to ``map_frame``.
    """
    source = Path(path)
    opts = BagOptions() if options is None else options
    topics = bag_topics(source)
    chosen = _select(source, topics, opts)
    with open_bag(source) as reader:
        data = _collect(reader, chosen, opts)
    return _bag_log(source, opts, (topics, chosen, data))


#: ``(start, end)`` stamps, seconds: the readings a windowed read keeps (start <= t < end).
Window = tuple[float, float] | None


def _bag_log(
    source: Path,
    opts: BagOptions,
    read: tuple[list[BagTopic], dict[str, str], _Collected],
    window: Window = None,
) -> RobotLog:
    """The log of what :func:`_collect` gathered; with a ``window``, only the readings and
    robot poses stamped inside it, and only its counts (what :mod:`respgrid.io.bagwindow`
    reads)."""
    topics, chosen, data = read
    if any(m == RANGE for m in chosen.values()) and any(m in CLOUDS for m in chosen.values()):
        raise BagFormatError(
            f"{source}: read Range topics or a sonar cloud, not both; pick with --topic"
        )
    if data.ranges:
        rig, sensor_list = _range_rig(source, data, opts)
        times = [rec[0] for rec in data.ranges]
        # Many drivers send max_range, not REP 117's +inf, when nothing echoed.
        ranges = [math.inf if rec[3] >= rec[6] else rec[3] for rec in data.ranges]
    else:
        rig = opts.rig if opts.rig is not None else BUILTIN_RIGS["p3dx"]
        times, sensor_list, ranges = _cloud_readings(data, rig, opts, source, window)
    stale = data.skipped.pop("__stale__", 0)
    for series in (data.robot, *data.links.values()):
        for reason, count in series.skipped.items():
            data.skip(reason, count)
    poses = _robot_poses(source, data, opts)
    stamps = np.array(times, dtype=np.float64)
    readings, ok = readings_in_stamp_order(
        stamps,
        np.array(sensor_list, dtype=np.int64),
        np.array(ranges, dtype=np.float64),
        rig,
        poses,
        opts.time_tolerance,
    )
    no_pose = ~ok
    robot_path = np.array(poses.poses, dtype=np.float64).reshape(-1, 3)[:, :2]
    if window is not None:
        assert readings.t is not None
        readings = readings.select((readings.t >= window[0]) & (readings.t < window[1]))
        ordered = np.sort(stamps)  # ``ok`` is in stamp order
        no_pose &= (ordered >= window[0]) & (ordered < window[1])
        pose_t = np.array(poses.t, dtype=np.float64)
        robot_path = robot_path[(pose_t >= window[0]) & (pose_t < window[1])]
    kind = "ROS 1 bag" if source.suffix == ".bag" else "ROS 2 bag"
    summary = summarise(
        readings,
        source=str(source),
        kind=kind,
        sensors=tuple(s.name for s in rig.sensors),
        stale_repeats=stale,
        no_pose=int(np.count_nonzero(no_pose)),
        topics=tuple((tp.name, tp.msgtype, tp.count) for tp in topics),
        skipped=tuple(sorted(data.skipped.items())),
    )
    return RobotLog(readings=readings, summary=summary, rig=rig, path=robot_path)
