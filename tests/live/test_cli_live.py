"""``respgrid live``'s command line, without ROS: what it refuses before it starts a node."""

from __future__ import annotations

import re
import subprocess
import sys

import pytest

from respgrid.cli import main
from respgrid.live.feed import FeedOptions
from respgrid.live.mapping import MapOptions
from respgrid.live.node import NodeOptions
from respgrid.mapping.tiles import GridRecipe


def test_forward_map_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["live", "--rig", "p3dx", "--method", "forward"]) == 1
    err = capsys.readouterr().err
    assert "error: --method forward is a batch method (it needs the whole log at once)" in err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--workers", "2"], "unrecognized arguments: --workers 2"),
        (["--out", "x"], "unrecognized arguments: --out x"),
        (["--checkpoint-every", "10"], "unrecognized arguments: --checkpoint-every 10"),
        (["--topic", "/a"], "unrecognized arguments: --topic /a"),
        (["--rate", "0"], "argument --rate: expected a number > 0 (got '0')"),
        (["--wait", "nan"], "argument --wait: expected a number > 0 (got 'nan')"),
        (["--mode", "raw"], "argument --mode: invalid choice: 'raw'"),
        (["--pose-source", "gps"], "argument --pose-source: invalid choice: 'gps'"),
    ],
)
def test_options_that_mean_nothing_live(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit, match="2"):
        main(["live", *args])
    assert message in capsys.readouterr().err


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--update-rate", "-1"], r"error: update rate must be finite and >= 0 per second"),
        (["--sonar-topic", "/"], r"error: sonar topics must be non-empty names"),
        (["--sonar-topic", "/a", "--sonar-topic", "/a"], "error: a sonar topic is given twice"),
        (["--map-topic", ""], "error: map_topic must not be empty"),
        (["--odom-topic", "/"], "error: odom_topic must not be empty"),
        (["--method", "bays"], "error: .*bays.*bayes"),
        (["--beam-width-deg", "200"], r"error: --beam-width-deg must be in \(0, 180\)"),
        (["--time-tolerance", "-1"], "error: time_tolerance must be a finite time >= 0 s"),
        (["--margin", "-1"], r"error: margin must be a finite length >= 0 m \(got -1\)"),
        (["--robot-frame", "/"], "error: robot_frame must not be empty"),
    ],
)
def test_bad_values_are_errors(
    args: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["live", *args]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ")
    assert re.search(message, err), err


def test_node_options_checked_directly() -> None:
    feed, grid = FeedOptions(), MapOptions(recipe=GridRecipe(resolution=0.1))
    with pytest.raises(Exception, match="pose source must be one of odometry, tf"):
        NodeOptions(feed=feed, map=grid, pose_source="gps")
    with pytest.raises(Exception, match="rate must be a finite number of maps per second > 0"):
        NodeOptions(feed=feed, map=grid, rate=0.0)


def test_without_rospy_the_node_says_what_to_install() -> None:
    # A Python without ROS (the main venv), or one where rospy is hidden.
    code = (
        "import sys; sys.modules['rospy'] = None; from respgrid.cli import main; "
        "sys.exit(main(['live', '--rig', 'p3dx']))"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=False, timeout=300
    )
    assert done.returncode == 1
    assert "error: respgrid live needs ROS 1 (rospy and its message packages" in done.stderr
    assert "README's ROS line" in done.stderr
