"""Whether ROS 1 is here, and what a test does when it is not (skip; fail under CI=true)."""

from __future__ import annotations

import os
import shutil

import pytest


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


def require_ros() -> None:
    """Fail (under ``CI=true``) or skip, saying why, when ROS 1 is missing."""
    reason = ros_missing()
    if reason is None:
        return
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI=true: the live tests must run against a real master, but {reason}")
    pytest.skip(reason)
