"""Whether ROS 1 is here, and what a test does when it is not (skip; fail under CI=true).

Three cases. ROS 1 importable from this Python: the live tests run. ROS 1 installed on the
machine but not visible from this Python (the README's main ``.venv`` does not see the
system's packages; ``.venv-ros`` does): they skip, saying where they run, even under CI,
where ``.ci/run`` runs them again in ``.venv-ros``. ROS 1 not on the machine at all: they
skip, or fail under ``CI=true``, where a missing install is a broken CI set-up.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import pytest

SYSTEM_PYTHON = "/usr/bin/python3"


def ros_missing() -> str | None:
    """Why ROS 1 cannot run from this Python, or None."""
    try:
        import rospy  # noqa: F401
    except ImportError as exc:
        return f"ROS 1 is not installed ({exc}); see the README's ROS line"
    for tool in ("roscore", "rosbag", "rosnode"):
        if shutil.which(tool) is None:
            return f"ROS 1 is not installed ({tool} is not on PATH); see the README's ROS line"
    return None


def ros_on_machine() -> bool:
    """Whether the system's Python can import rospy and roscore is installed."""
    if shutil.which("roscore") is None or not os.path.exists(SYSTEM_PYTHON):
        return False
    probe = subprocess.run(
        [SYSTEM_PYTHON, "-c", "import rospy"], capture_output=True, check=False, timeout=60
    )
    return probe.returncode == 0


def elsewhere_reason() -> str:
    return (
        f"ROS 1 is installed but not visible from {sys.prefix}; the live tests run in a venv "
        "made with --system-site-packages (.venv-ros, the README's ROS line)"
    )


def must_fail(reason: str | None) -> bool:
    """Under CI=true, a missing ROS fails the live tests unless they run in another venv."""
    return reason is not None and os.environ.get("CI") == "true" and not ros_on_machine()


def require_ros() -> None:
    """Fail (under ``CI=true``) or skip, saying why, when ROS 1 is missing."""
    reason = ros_missing()
    if reason is None:
        return
    if must_fail(reason):
        pytest.fail(f"CI=true: the live tests must run against a real master, but {reason}")
    pytest.skip(elsewhere_reason() if ros_on_machine() else reason)
