"""The live tests: bags from tests/io's writers, and whether ROS 1 is here.

Tests marked ``ros`` need a ROS 1 install (rospy, roscore, rosbag): outside CI they skip,
saying so; with ``CI=true`` a missing ROS fails them (.ci/run installs it).
"""

from __future__ import annotations

import os
import shutil
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "io"))  # _bags, the bag writers


def ros_missing() -> str | None:
    """Why ROS 1 cannot run here, or None."""
    try:
        import rospy  # noqa: F401
    except ImportError as exc:
        return f"ROS 1 is not installed ({exc}); see the README's ROS line"
    for tool in ("roscore", "rosbag", "rosnode"):
        if shutil.which(tool) is None:
            return f"ROS 1 is not installed ({tool} is not on PATH); see the README's ROS line"
    return None


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    reason = ros_missing()
    if reason is None:
        return
    for item in items:
        if item.get_closest_marker("ros") is None:
            continue
        if os.environ.get("CI") == "true":
            item.add_marker(pytest.mark.usefixtures("_ros_required_in_ci"))
        else:
            item.add_marker(pytest.mark.skip(reason=reason))


@pytest.fixture
def _ros_required_in_ci() -> None:
    reason = ros_missing()
    pytest.fail(f"CI=true: the live tests must run against a real master, but {reason}")
