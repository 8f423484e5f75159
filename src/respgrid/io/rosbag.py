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
  stamp goes backwards.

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
from respgrid.errors import BagFormatError, ConfigError, RigFormatError
from respgrid.io.bagcheck import check_mcap_sizes, check_ros1_sizes
from respgrid.io.rigs import BUILTIN_RIGS, Rig, SensorMount, readings_from_robot_poses
from respgrid.io.robotlog import RobotLog, interpolate_poses, summarise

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
_ULTRASOUND = 0
# ARIA reports a transducer that heard nothing at its maximum range; float32 points put the
# distance a little short of it.
_NO_ECHO_MARGIN = 1e-3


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
    """

    topics: tuple[str, ...] = ()
    rig: Rig | None = None
    robot_frame: str = "base_link"
    time_tolerance: float = 0.1
    keep_repeats: bool = False

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_tolerance) and self.time_tolerance >= 0.0):
            raise ConfigError(
                f"time_tolerance must be a finite time >= 0 s (got {self.time_tolerance})"
            )
        if not self.robot_frame:
            raise ConfigError("robot_frame must not be empty")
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
        AnyReaderError, Reader1Error, Reader2Error, SerdeError, OSError, EOFError,
        struct.error, ValueError, KeyError, IndexError, AssertionError,
        OverflowError,  # a size inside an mcap chunk beyond what a seek can take
    )  # fmt: skip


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
    t = float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)
    return t if t > 0.0 else 1e-9 * fallback_ns


def quaternion_yaw(q: Any) -> float:
    """Yaw (rad) of a ``geometry_msgs/Quaternion``, the rotation about z of its x axis."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def _frame(name: str) -> str:
    return name.lstrip("/")


@dataclass(slots=True)
class _Collected:
    pose_t: list[float] = field(default_factory=list)
    poses: list[tuple[float, float, float]] = field(default_factory=list)
    static: dict[str, tuple[str, float, float, float]] = field(default_factory=dict)
    ranges: list[tuple[float, str, str, float, float, float, float]] = field(default_factory=list)
    clouds: list[tuple[float, NDArray[np.float64]]] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)

    def skip(self, reason: str, count: int = 1) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + count

    def add_pose(self, t: float, x: float, y: float, yaw: float) -> None:
        if not all(math.isfinite(v) for v in (t, x, y, yaw)):
            self.skip("non-finite pose")
        elif self.pose_t and t < self.pose_t[-1]:
            self.skip("pose time going backwards")
        else:
            self.pose_t.append(t)
            self.poses.append((x, y, yaw))


def _collect(reader: Any, chosen: dict[str, str], options: BagOptions) -> _Collected:
    out = _Collected()
    robot = _frame(options.robot_frame)
    wanted = [c for c in reader.connections if c.topic in chosen or c.topic == "/tf_static"]
    for connection, timestamp, raw in reader.messages(connections=wanted):
        msg = reader.deserialize(raw, connection.msgtype)
        kind = connection.msgtype
        if connection.topic == "/tf_static" and kind == TF:
            for tr in msg.transforms:
                v = tr.transform.translation
                yaw = quaternion_yaw(tr.transform.rotation)
                out.static[_frame(tr.child_frame_id)] = (
                    _frame(tr.header.frame_id), float(v.x), float(v.y), yaw,
                )  # fmt: skip
            if connection.topic not in chosen:
                continue
        if kind == RANGE:
            if int(msg.radiation_type) != _ULTRASOUND:
                out.skip("not ultrasound (radiation_type INFRARED)")
                continue
            out.ranges.append((
                _stamp(msg.header, timestamp), _frame(msg.header.frame_id), connection.topic,
                float(msg.range), float(msg.field_of_view), float(msg.min_range),
                float(msg.max_range),
            ))  # fmt: skip
        elif kind == POINT_CLOUD:
            points = np.array([(p.x, p.y) for p in msg.points], dtype=np.float64).reshape(-1, 2)
            out.clouds.append((_stamp(msg.header, timestamp), points))
        elif kind == POINT_CLOUD2:
            out.clouds.append((_stamp(msg.header, timestamp), _points2(msg, connection.topic)))
        elif kind == ODOMETRY:
            p = msg.pose.pose
            out.add_pose(
                _stamp(msg.header, timestamp),
                p.position.x,
                p.position.y,
                quaternion_yaw(p.orientation),
            )
        elif kind == TF:
            for tr in msg.transforms:
                if _frame(tr.child_frame_id) == robot:
                    v = tr.transform.translation
                    out.add_pose(
                        _stamp(tr.header, timestamp), float(v.x), float(v.y),
                        quaternion_yaw(tr.transform.rotation),
                    )  # fmt: skip
    return out


_FLOAT_FIELDS = {7: "f4", 8: "f8"}  # sensor_msgs/PointField FLOAT32, FLOAT64


def _points2(msg: Any, topic: str) -> NDArray[np.float64]:
    """The (x, y) of a ``sensor_msgs/PointCloud2``'s points, in order, shape (N, 2)."""
    fields = {f.name: f for f in msg.fields}
    if not all(k in fields and int(fields[k].datatype) in _FLOAT_FIELDS for k in ("x", "y")):
        got = ", ".join(f"{f.name}:{int(f.datatype)}" for f in msg.fields) or "none"
        raise BagFormatError(f"topic {topic!r}: PointCloud2 needs float x and y fields (got {got})")
    step = int(msg.point_step)
    kinds = [_FLOAT_FIELDS[int(fields[k].datatype)] for k in ("x", "y")]
    offsets = [int(fields[k].offset) for k in ("x", "y")]
    count = int(msg.width) * int(msg.height)
    data = np.asarray(msg.data, dtype=np.uint8).tobytes()
    fits = all(o + int(k[1]) <= step for o, k in zip(offsets, kinds, strict=True))
    if not fits or len(data) < count * step:
        raise BagFormatError(
            f"topic {topic!r}: PointCloud2 of {count} points of {step} bytes, fields x, y at "
            f"{offsets}, holds {len(data)} bytes"
        )
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype({
        "names": ["x", "y"], "formats": [order + k for k in kinds], "offsets": offsets,
        "itemsize": step,
    })  # fmt: skip
    points = np.frombuffer(data, dtype=dtype, count=count)
    return np.column_stack([points["x"], points["y"]]).astype(np.float64)


def _mount_from_static(
    static: dict[str, tuple[str, float, float, float]], frame: str, robot: str
) -> tuple[float, float, float] | None:
    """``sensor2robot`` of ``frame`` through the /tf_static chain, or None if it has none."""
    x, y, yaw = 0.0, 0.0, 0.0
    current = frame
    for _ in range(64):
        if current == robot:
            return x, y, yaw
        if current not in static:
            return None
        parent, px, py, pyaw = static[current]
        # parent2robot composed with current2parent.
        x, y = (
            px + math.cos(pyaw) * x - math.sin(pyaw) * y,
            py + math.sin(pyaw) * x + math.cos(pyaw) * y,
        )
        yaw += pyaw
        current = parent
    return None


def _range_rig(path: Path, data: _Collected, options: BagOptions) -> tuple[Rig, list[int]]:
    """The rig of the Range sensors (one per frame) and each Range reading's sensor index."""
    robot = _frame(options.robot_frame)
    mounts: dict[str, SensorMount] = {}
    index: list[int] = []
    order: dict[str, int] = {}
    for _t, frame, topic, _r, fov, rmin, rmax in data.ranges:
        name = frame or topic
        if name not in order:
            placed = _mount_from_static(data.static, frame, robot) if frame else None
            rig_mount = None
            if options.rig is not None:
                for candidate in (frame, topic, topic.rsplit("/", 1)[-1]):
                    rig_mount = next((s for s in options.rig.sensors if s.name == candidate), None)
                    if rig_mount is not None:
                        break
            if placed is None and rig_mount is None:
                known = ", ".join(printable(f) for f in sorted(data.static)) or "none"
                raise BagFormatError(
                    f"{path}: topic {topic!r}: no pose for sensor frame {frame!r}: not in "
                    f"/tf_static (frames there: {known}) and no rig sensor of that name; "
                    "pass a rig (--rig) whose sensor names are the frames or topics"
                )
            if placed is None:
                assert rig_mount is not None
                placed = (rig_mount.x, rig_mount.y, rig_mount.yaw)
            beam = fov if 0.0 < fov < math.pi else (rig_mount.beam_width if rig_mount else math.nan)
            if not 0.0 < beam < math.pi:
                raise BagFormatError(
                    f"{path}: topic {topic!r}: field_of_view {fov} rad is not in (0, pi) and no "
                    "rig sensor gives a beam width"
                )
            try:
                mounts[name] = SensorMount(
                    name=name, x=placed[0], y=placed[1], yaw=placed[2], beam_width=beam,
                    min_range=max(rmin, 0.0), max_range=rmax,
                )  # fmt: skip
            except RigFormatError as exc:
                raise BagFormatError(f"{path}: topic {topic!r}: {exc}") from None
            order[name] = len(order)
        index.append(order[name])
    return Rig(name=f"{path.name} ranges", sensors=tuple(mounts.values())), index


def _cloud_readings(
    data: _Collected, rig: Rig, options: BagOptions, path: Path
) -> tuple[list[float], list[int], list[float]]:
    mx = np.array([s.x for s in rig.sensors])
    my = np.array([s.y for s in rig.sensors])
    rmax = np.array([s.max_range for s in rig.sensors])
    last = np.full(len(rig.sensors), np.nan)
    times: list[float] = []
    sensors: list[int] = []
    ranges: list[float] = []
    stale = 0
    absent = 0
    for t, points in data.clouds:
        n = points.shape[0]
        if n != len(rig.sensors):  # one point per transducer, in the rig's order
            which = f"rig {rig.name!r}" if options.rig is not None else "the default rig 'p3dx'"
            raise BagFormatError(
                f"{path}: a sonar cloud at t = {t:.3f} s has {n} points but {which} has "
                f"{len(rig.sensors)} sensors; pass the robot's rig (--rig)"
            )
        missing = (points[:, 0] == 0.0) & (points[:, 1] == 0.0)
        absent += int(missing.sum())
        r = np.hypot(points[:, 0] - mx[:n], points[:, 1] - my[:n])
        r = np.where(r >= rmax[:n] - _NO_ECHO_MARGIN, math.inf, r)
        for k in np.flatnonzero(~missing):
            if not options.keep_repeats and r[k] == last[k]:
                stale += 1
                continue
            last[k] = r[k]
            times.append(t)
            sensors.append(int(k))
            ranges.append(float(r[k]))
    if absent:
        data.skip("absent transducer, point (0, 0)", absent)
    data.skip("__stale__", stale)
    return times, sensors, ranges


def read_bag(path: str | Path, options: BagOptions | None = None) -> RobotLog:
    """Read sonar readings and robot poses from a bag into map-frame readings.

    Parameters
    ----------
    path : path
        A ROS 1 ``.bag``, a ROS 2 bag directory, or a ``.db3`` / ``.mcap`` file inside one.
    options : BagOptions, optional
        Topics, rig, robot frame, tolerance, repeats.

    Returns
    -------
    RobotLog
        Readings (map frame = the frame of the poses: odometry's or /tf's parent), the
        effective rig (Range sensors are named by frame) and a summary with the topics and
        the counts of what was skipped.

    Raises
    ------
    BagFormatError
        Unreadable bag, missing topic, unread message type, no sonar or pose topic, a sensor
        frame with no pose, a cloud whose point count is not the rig's sensor count.
    """
    source = Path(path)
    opts = BagOptions() if options is None else options
    topics = bag_topics(source)
    chosen = _select(source, topics, opts)
    with open_bag(source) as reader:
        data = _collect(reader, chosen, opts)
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
        times, sensor_list, ranges = _cloud_readings(data, rig, opts, source)
    stale = data.skipped.pop("__stale__", 0)
    t = np.array(times, dtype=np.float64)
    robot2map, ok = interpolate_poses(data.pose_t, data.poses, t, opts.time_tolerance)
    sensor = np.array(sensor_list, dtype=np.int64)
    readings = readings_from_robot_poses(
        robot2map[ok], sensor[ok], np.array(ranges, dtype=np.float64)[ok], rig, t=t[ok]
    )
    kind = "ROS 1 bag" if source.suffix == ".bag" else "ROS 2 bag"
    summary = summarise(
        readings, source=str(source), kind=kind, sensors=tuple(s.name for s in rig.sensors),
        stale_repeats=stale, no_pose=int(np.count_nonzero(~ok)),
        topics=tuple((tp.name, tp.msgtype, tp.count) for tp in topics),
        skipped=tuple(sorted(data.skipped.items())),
    )  # fmt: skip
    robot_path = np.array(data.poses, dtype=np.float64).reshape(-1, 3)[:, :2]
    return RobotLog(readings=readings, summary=summary, rig=rig, path=robot_path)
