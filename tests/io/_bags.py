"""Small ROS bags written with rosbags' own writers, for the reader tests (no ROS needed)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

Message = tuple[str, str, float, Any]  # topic, msgtype, time (s), message


def typestore(kind: str) -> Any:
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    if kind != "ros1":
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    # The ROS 1 store has no tf2_msgs; a bag embeds the definitions it uses.
    ts.register(
        get_types_from_msg("geometry_msgs/TransformStamped[] transforms", "tf2_msgs/msg/TFMessage")
    )
    return ts


def stamp(ts: Any, t: float) -> Any:
    sec = math.floor(t)
    return ts.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=round((t - sec) * 1e9))


def header(ts: Any, t: float, frame: str) -> Any:
    fields = ts.types["std_msgs/msg/Header"].__dataclass_fields__
    extra = {"seq": 0} if "seq" in fields else {}
    return ts.types["std_msgs/msg/Header"](stamp=stamp(ts, t), frame_id=frame, **extra)


def quaternion(ts: Any, yaw: float) -> Any:
    return ts.types["geometry_msgs/msg/Quaternion"](
        x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)
    )


def transform(ts: Any, t: float, parent: str, child: str, x: float, y: float, yaw: float) -> Any:
    T = ts.types
    return T["geometry_msgs/msg/TransformStamped"](
        header=header(ts, t, parent),
        child_frame_id=child,
        transform=T["geometry_msgs/msg/Transform"](
            translation=T["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0),
            rotation=quaternion(ts, yaw),
        ),
    )


def tf(ts: Any, transforms: Sequence[Any]) -> Any:
    return ts.types["tf2_msgs/msg/TFMessage"](transforms=list(transforms))


def odometry(ts: Any, t: float, x: float, y: float, yaw: float) -> Any:
    T = ts.types
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), orientation=quaternion(ts, yaw)
    )
    twist = T["geometry_msgs/msg/Twist"](
        linear=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.0),
    )
    return T["nav_msgs/msg/Odometry"](
        header=header(ts, t, "odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )


def sonar_range(
    ts: Any,
    t: float,
    frame: str,
    r: float,
    *,
    fov: float = 0.35,
    radiation: int = 0,
    max_range: float = 4.0,
) -> Any:
    return ts.types["sensor_msgs/msg/Range"](
        header=header(ts, t, frame),
        radiation_type=radiation,
        field_of_view=fov,
        min_range=0.1,
        max_range=max_range,
        range=r,
    )


def point_cloud(ts: Any, t: float, points: Sequence[tuple[float, float]]) -> Any:
    T = ts.types
    return T["sensor_msgs/msg/PointCloud"](
        header=header(ts, t, "base_link"),
        points=[T["geometry_msgs/msg/Point32"](x=x, y=y, z=0.0) for x, y in points],
        channels=[],
    )


def laser_scan(ts: Any, t: float) -> Any:
    return ts.types["sensor_msgs/msg/LaserScan"](
        header=header(ts, t, "laser"),
        angle_min=0.0,
        angle_max=1.0,
        angle_increment=0.5,
        time_increment=0.0,
        scan_time=0.1,
        range_min=0.1,
        range_max=10.0,
        ranges=np.zeros(3, np.float32),
        intensities=np.zeros(3, np.float32),
    )


def write_bag(path: Path, kind: str, ts: Any, messages: Sequence[Message]) -> Path:
    """Write ``messages`` (sorted by time) as a ROS 1 bag, or a ROS 2 sqlite3 / mcap bag."""
    topics: dict[str, str] = {}
    for topic, msgtype, _t, _m in messages:
        topics.setdefault(topic, msgtype)
    if kind == "ros1":
        from rosbags.rosbag1 import Writer as Writer1

        with Writer1(path) as writer:
            conns = {tp: writer.add_connection(tp, mt, typestore=ts) for tp, mt in topics.items()}
            for topic, msgtype, t, msg in sorted(messages, key=lambda m: m[2]):
                writer.write(conns[topic], round(t * 1e9), ts.serialize_ros1(msg, msgtype))
        return path
    from rosbags.rosbag2 import StoragePlugin, Writer

    plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=8, storage_plugin=plugin) as writer:
        conns = {tp: writer.add_connection(tp, mt, typestore=ts) for tp, mt in topics.items()}
        for topic, msgtype, t, msg in sorted(messages, key=lambda m: m[2]):
            writer.write(conns[topic], round(t * 1e9), ts.serialize_cdr(msg, msgtype))
    return path


def point_cloud2(
    ts: Any, t: float, points: Sequence[tuple[float, float]], *, big_endian: bool = False
) -> Any:
    """A PointCloud2 with float32 x, y, z fields (12-byte points, 4 bytes of padding)."""
    T = ts.types
    dtype = np.dtype(
        [
            ("x", ">f4" if big_endian else "<f4"),
            ("y", ">f4" if big_endian else "<f4"),
            ("z", ">f4" if big_endian else "<f4"),
            ("pad", "V4"),
        ]
    )
    cloud = np.zeros(len(points), dtype=dtype)
    for i, (x, y) in enumerate(points):
        cloud[i]["x"], cloud[i]["y"] = x, y
    fields = [
        T["sensor_msgs/msg/PointField"](name=n, offset=4 * k, datatype=7, count=1)
        for k, n in enumerate("xyz")
    ]
    return T["sensor_msgs/msg/PointCloud2"](
        header=header(ts, t, "base_link"),
        height=1,
        width=len(points),
        fields=fields,
        is_bigendian=big_endian,
        point_step=16,
        row_step=16 * len(points),
        data=np.frombuffer(cloud.tobytes(), dtype=np.uint8),
        is_dense=True,
    )
