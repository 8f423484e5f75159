"""The live tests: bags from tests/io's writers, and whether ROS 1 is here.

Tests marked ``ros`` need a ROS 1 install (rospy, roscore, rosbag): outside CI they skip,
saying so; with ``CI=true`` a missing ROS fails them (.ci/run installs it).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "io"))  # _bags, the bag writers

from _ros import elsewhere_reason, must_fail, ros_missing, ros_on_machine


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    reason = ros_missing()
    if reason is None or must_fail(reason):
        return
    if ros_on_machine():
        reason = elsewhere_reason()
    for item in items:
        if item.get_closest_marker("ros") is not None:
            item.add_marker(pytest.mark.skip(reason=reason))
