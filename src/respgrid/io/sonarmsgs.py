"""ROS sonar messages to readings: the rules the bag reader and the live node share.

:mod:`respgrid.io.rosbag` reads messages from bags (through ``rosbags``) and
:mod:`respgrid.live` receives them from a ROS master (through ``rospy``); both turn them into
readings with these functions, so a bag played to the node gives the same readings, bit for
bit, as the bag read offline. Messages are duck-typed: only their fields are read.

- :func:`stamp_seconds`: a stamp as one float, the same from both sources.
- :func:`range_mount`: a ``sensor_msgs/Range`` frame's mount, from ``/tf_static`` or a rig.
- :class:`CloudFilter`: RosAria clouds to one reading per transducer, stale repeats dropped.
- :func:`cloud_points`, :func:`cloud2_points`: the points of a ``sensor_msgs/PointCloud``
  and of a ``PointCloud2``.
- :func:`readings_in_stamp_order`: readings at their interpolated robot poses, in stamp order.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.errors import BagFormatError, RigFormatError
from respgrid.io.readings import Readings
from respgrid.io.rigs import Rig, SensorMount, readings_from_robot_poses
from respgrid.io.robotlog import interpolate_poses
from respgrid.io.tfchain import PoseSeries

__all__ = [
    "ULTRASOUND",
    "CloudFilter",
    "cloud2_points",
    "cloud_points",
    "quaternion_yaw",
    "range_mount",
    "readings_in_stamp_order",
    "stamp_seconds",
]

ULTRASOUND = 0  # sensor_msgs/Range radiation_type
# ARIA reports a transducer that heard nothing at its maximum range; float32 points put the
# distance a little short of it.
_NO_ECHO_MARGIN = 1e-3


def stamp_seconds(sec: int, nanosec: int, fallback: float) -> float:
    """A ROS stamp in seconds; a zero stamp (drivers that leave it unset) gives ``fallback``.

    The one conversion, shared with the live node: the same stamp gives the same float.
    """
    t = float(sec) + 1e-9 * float(nanosec)
    return t if t > 0.0 else fallback


def quaternion_yaw(q: Any) -> float:
    """Yaw (rad) of a ``geometry_msgs/Quaternion``, the rotation about z of its x axis."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


_FLOAT_FIELDS = {7: "f4", 8: "f8"}  # sensor_msgs/PointField FLOAT32, FLOAT64


def cloud_points(msg: Any) -> NDArray[np.float64]:
    """The (x, y) of a ``sensor_msgs/PointCloud``'s points, in order, shape (N, 2)."""
    return np.array([(p.x, p.y) for p in msg.points], dtype=np.float64).reshape(-1, 2)


def cloud2_points(msg: Any, topic: str) -> NDArray[np.float64]:
    """The (x, y) of a ``sensor_msgs/PointCloud2``'s points, in order, shape (N, 2).

    ``msg.data`` may be bytes (rospy) or an array of uint8 (rosbags).
    """
    fields = {f.name: f for f in msg.fields}
    if not all(k in fields and int(fields[k].datatype) in _FLOAT_FIELDS for k in ("x", "y")):
        got = ", ".join(f"{f.name}:{int(f.datatype)}" for f in msg.fields) or "none"
        raise BagFormatError(f"topic {topic!r}: PointCloud2 needs float x and y fields (got {got})")
    step = int(msg.point_step)
    kinds = [_FLOAT_FIELDS[int(fields[k].datatype)] for k in ("x", "y")]
    offsets = [int(fields[k].offset) for k in ("x", "y")]
    count = int(msg.width) * int(msg.height)
    raw = msg.data
    data = bytes(raw) if isinstance(raw, bytes | bytearray) else np.asarray(raw, np.uint8).tobytes()
    fits = all(o + int(k[1]) <= step for o, k in zip(offsets, kinds, strict=True))
    if not fits or len(data) < count * step:
        raise BagFormatError(
            f"topic {topic!r}: PointCloud2 of {count} points of {step} bytes, fields x, y at "
            f"{offsets}, holds {len(data)} bytes"
        )
    order = ">" if msg.is_bigendian else "<"
    dtype = np.dtype(
        {
            "names": ["x", "y"],
            "formats": [order + k for k in kinds],
            "offsets": offsets,
            "itemsize": step,
        }
    )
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


def range_mount(
    static: dict[str, tuple[str, float, float, float]],
    reading: tuple[str, str, float, float, float],
    rig: Rig | None,
    robot: str,
) -> SensorMount:
    """The mount of a Range sensor from its first message: ``/tf_static`` first, then the rig.

    ``reading`` is ``(frame, topic, field_of_view, min_range, max_range)``; the sensor is named
    by its frame (or by its topic when the frame is empty). A rig sensor matches by the frame,
    the topic or the topic's last name.

    Raises
    ------
    BagFormatError
        The frame is placed neither by ``/tf_static`` nor by the rig, or the beam width or the
        range limits make no sensor (the message names the topic).
    """
    frame, topic, fov, rmin, rmax = reading
    placed = _mount_from_static(static, frame, robot) if frame else None
    rig_mount = None
    if rig is not None:
        for candidate in (frame, topic, topic.rsplit("/", 1)[-1]):
            rig_mount = next((s for s in rig.sensors if s.name == candidate), None)
            if rig_mount is not None:
                break
    if placed is None and rig_mount is None:
        known = ", ".join(sorted(static)) or "none"
        raise BagFormatError(
            f"topic {topic!r}: no pose for sensor frame {frame!r}: not in "
            f"/tf_static (frames there: {known}) and no rig sensor of that name; "
            "pass a rig (--rig) whose sensor names are the frames or topics"
        )
    if placed is None:
        assert rig_mount is not None
        placed = (rig_mount.x, rig_mount.y, rig_mount.yaw)
    beam = fov if 0.0 < fov < math.pi else (rig_mount.beam_width if rig_mount else math.nan)
    if not 0.0 < beam < math.pi:
        raise BagFormatError(
            f"topic {topic!r}: field_of_view {fov} rad is not in (0, pi) and no "
            "rig sensor gives a beam width"
        )
    try:
        return SensorMount(
            name=frame or topic,
            x=placed[0],
            y=placed[1],
            yaw=placed[2],
            beam_width=beam,
            min_range=max(rmin, 0.0),
            max_range=rmax,
        )
    except RigFormatError as exc:
        raise BagFormatError(f"topic {topic!r}: {exc}") from None


class CloudFilter:
    """RosAria clouds to readings: one per transducer, stale repeats and absent points dropped.

    Feed the clouds of one topic in order (:meth:`readings`); the filter remembers each
    transducer's last value, which ARIA republishes between firings.

    Parameters
    ----------
    rig : Rig
        The transducers, in the cloud's point order.
    keep_repeats : bool
        Keep the stale repeats.

    Examples
    --------
    >>> from respgrid.io.rigs import BUILTIN_RIGS
    >>> cloud = CloudFilter(BUILTIN_RIGS["p3dx"])
    >>> points = np.zeros((16, 2))  # (0, 0): a transducer that did not report
    >>> points[0] = (0.069, 1.136)
    >>> [round(r, 6) for r in cloud.readings(points, where="t = 0")[1]]
    [1.0]
    >>> len(cloud.readings(points, where="t = 1")[0]), cloud.stale
    (0, 1)
    """

    def __init__(self, rig: Rig, *, keep_repeats: bool = False) -> None:
        self.rig = rig
        self.keep_repeats = keep_repeats
        self._mx = np.array([s.x for s in rig.sensors])
        self._my = np.array([s.y for s in rig.sensors])
        self._rmax = np.array([s.max_range for s in rig.sensors])
        self._last = np.full(len(rig.sensors), np.nan)
        self.stale = 0
        self.absent = 0

    def readings(self, points: NDArray[np.float64], *, where: str) -> tuple[list[int], list[float]]:
        """The sensor indices and ranges (``inf`` no echo) of one cloud of ``(N, 2)`` points.

        Raises
        ------
        BagFormatError
            A point count other than the rig's sensor count (``where`` names the cloud): one
            point per transducer, in the rig's order, so a cloud of another size comes from
            another robot (an 8-sonar ring read with the 16-sonar default rig, say).
        """
        n = points.shape[0]
        if n != len(self.rig.sensors):
            raise BagFormatError(
                f"a sonar cloud at {where} has {n} points but rig {self.rig.name!r} has "
                f"{len(self.rig.sensors)} sensors; pass the robot's rig (--rig)"
            )
        missing = (points[:, 0] == 0.0) & (points[:, 1] == 0.0)
        self.absent += int(missing.sum())
        r = np.hypot(points[:, 0] - self._mx[:n], points[:, 1] - self._my[:n])
        r = np.where(r >= self._rmax[:n] - _NO_ECHO_MARGIN, math.inf, r)
        sensors: list[int] = []
        ranges: list[float] = []
        for k in np.flatnonzero(~missing):
            if not self.keep_repeats and r[k] == self._last[k]:
                self.stale += 1
                continue
            self._last[k] = r[k]
            sensors.append(int(k))
            ranges.append(float(r[k]))
        return sensors, ranges


def readings_in_stamp_order(
    t: NDArray[np.float64],
    sensor: NDArray[np.int64],
    r: NDArray[np.float64],
    rig: Rig,
    poses: PoseSeries,
    tolerance: float,
) -> tuple[Readings, NDArray[np.bool_]]:
    """Sensor readings at their robot poses, in stamp order: what a bag and the node map.

    Parameters
    ----------
    t, sensor, r : arrays, shape (N,)
        Stamps (s), indices into ``rig.sensors`` and ranges (m), in arrival order.
    rig : Rig
        The mounts.
    poses : PoseSeries
        Robot poses in the map frame.
    tolerance : float
        Seconds: how far the nearest pose may be.

    Returns
    -------
    readings : Readings
        The readings that have a pose, sorted by stamp, then by sensor name (stable).
    ok : bool array, shape (N,)
        Which of the readings, in that sorted order, had a pose.
    """
    names = np.array([s.name for s in rig.sensors], dtype=np.str_)
    order = np.lexsort((names[sensor], t))
    t, sensor, r = t[order], sensor[order], r[order]
    robot2map, ok = interpolate_poses(poses.t, poses.poses, t, tolerance)
    readings = readings_from_robot_poses(robot2map[ok], sensor[ok], r[ok], rig, t=t[ok])
    return readings, ok
