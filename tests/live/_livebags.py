"""Bags for the live tests: a robot driving through a 6 x 4 m box, written with rosbags.

``range_bag``: four ``sensor_msgs/Range`` topics at 10 Hz (two of them fire together, so
stamps tie), placed by ``/tf_static``, odometry at 20 Hz, and optionally a SLAM node's
``map -> odom`` on ``/tf``. ``rosaria_bag``: RosAria's ``/RosAria/sonar`` cloud (with the
stale repeats ARIA sends) and ``/RosAria/pose``, as a P3-DX records them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from _bags import header, odometry, point_cloud, sonar_range, tf, transform, typestore, write_bag

from respgrid.io.rigs import BUILTIN_RIGS

RANGE = "sensor_msgs/msg/Range"
ODOM = "nav_msgs/msg/Odometry"
TF = "tf2_msgs/msg/TFMessage"
CLOUD = "sensor_msgs/msg/PointCloud"
ROOM = (0.0, 0.0, 6.0, 4.0)
# name, x, y, yaw in the robot frame; front and left fire together.
SONARS = (
    ("front", 0.2, 0.0, 0.0),
    ("left", 0.0, 0.15, math.pi / 2),
    ("right", 0.0, -0.15, -math.pi / 2),
    ("back", -0.2, 0.0, math.pi),
)
OFFSETS = {"front": 0.0, "left": 0.0, "right": 0.031, "back": 0.067}


def robot_pose(t: float) -> tuple[float, float, float]:
    return 1.0 + 0.45 * t, 2.0 + 0.4 * math.sin(0.8 * t), 0.5 * math.sin(0.5 * t)


def wall_distance(x: float, y: float, heading: float) -> float:
    """Distance from (x, y) along ``heading`` to the box's walls."""
    c, s = math.cos(heading), math.sin(heading)
    xmin, ymin, xmax, ymax = ROOM
    hits = []
    if c > 1e-12:
        hits.append((xmax - x) / c)
    if c < -1e-12:
        hits.append((xmin - x) / c)
    if s > 1e-12:
        hits.append((ymax - y) / s)
    if s < -1e-12:
        hits.append((ymin - y) / s)
    return min(hits)


def _sensor(t: float, mx: float, my: float, myaw: float) -> tuple[float, float, float]:
    x, y, yaw = robot_pose(t)
    c, s = math.cos(yaw), math.sin(yaw)
    return x + c * mx - s * my, y + s * mx + c * my, yaw + myaw


def range_bag(path: Path, *, seconds: float = 8.0, slam: bool = False) -> Path:
    """Range topics, odometry (and with ``slam`` a drifting ``map -> odom``), ROS 1 bag."""
    ts = typestore("ros1")
    static = [transform(ts, 0.0, "base_link", f"sonar_{n}", x, y, yaw) for n, x, y, yaw in SONARS]
    messages: list[tuple[str, str, float, Any]] = [("/tf_static", TF, 0.001, tf(ts, static))]
    for k in range(1, round((seconds + 0.2) / 0.05)):
        t = 0.05 * k
        messages.append(("/odom", ODOM, t + 0.002, odometry(ts, t, *robot_pose(t))))
    if slam:
        for k in range(round((seconds + 0.5) / 0.2)):
            t = 0.2 * k + 0.01
            shift = transform(ts, t, "map", "odom", 0.3 + 0.01 * t, -0.2, 0.05 + 0.002 * t)
            messages.append(("/tf", TF, t + 0.003, tf(ts, [shift])))
    for name, mx, my, myaw in SONARS:
        for k in range(1, round(seconds / 0.1)):
            t = 0.1 * k + OFFSETS[name]
            x, y, heading = _sensor(t, mx, my, myaw)
            r = wall_distance(x, y, heading)
            r = 4.0 if r >= 4.0 else round(r, 3)  # the driver's no echo: max_range
            msg = sonar_range(ts, t, f"sonar_{name}", r, max_range=4.0)
            messages.append((f"/sonar/{name}", RANGE, t + 0.004, msg))
    return write_bag(path, "ros1", ts, messages)


def rosaria_bag(path: Path, *, seconds: float = 6.0) -> Path:
    """/RosAria/sonar (PointCloud, 16 points in rig order, at 10 Hz; each transducer fires
    every other cloud, ARIA repeating its value between) and /RosAria/pose at 10 Hz."""
    ts = typestore("ros1")
    rig = BUILTIN_RIGS["p3dx"]
    messages: list[tuple[str, str, float, Any]] = []
    for k in range(1, round((seconds + 0.2) / 0.1)):
        t = 0.1 * k
        messages.append(("/RosAria/pose", ODOM, t + 0.001, odometry(ts, t, *robot_pose(t))))
    last = np.zeros((len(rig.sensors), 2))
    for k in range(1, round(seconds / 0.1)):
        t = 0.1 * k + 0.05
        for i, s in enumerate(rig.sensors):
            if (i + k) % 2 == 0:  # fires now; else ARIA repeats the last value
                x, y, heading = _sensor(t, s.x, s.y, s.yaw)
                r = min(wall_distance(x, y, heading), s.max_range)
                last[i] = (s.x + r * math.cos(s.yaw), s.y + r * math.sin(s.yaw))
        points = [(float(px), float(py)) for px, py in last]
        messages.append(("/RosAria/sonar", CLOUD, t + 0.002, point_cloud(ts, t, points)))
    return write_bag(path, "ros1", ts, messages)


__all__ = ["header", "range_bag", "robot_pose", "rosaria_bag"]
