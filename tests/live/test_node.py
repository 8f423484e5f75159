"""``respgrid live`` against a real ROS 1 master: bags played with ``rosbag play --clock``, the
map received the way RViz subscribes, updates applied, the state saved on Ctrl-C and on
``rosnode kill``. Each session starts its own master on a free port (never 11311) with
``ROS_HOME`` and ``ROS_LOG_DIR`` in a temporary folder, and stops its whole process group."""

from __future__ import annotations

import contextlib
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest

pytest.importorskip("rosbags")

from _livebags import range_bag, rosaria_bag
from _ros import require_ros

from respgrid.cli import main
from respgrid.io.export import free_space_map
from respgrid.io.mapserver import occupancy_grid_values
from respgrid.mapping.mapper import ResponseGrid

pytestmark = [
    pytest.mark.ros,
    # rospy's and rosgraph's XML-RPC clients leave their sockets to the garbage collector,
    # and rospy's threads call APIs Python deprecates (notifyAll): warnings raised as errors
    # inside those threads would break ROS, not flag our code.
    pytest.mark.filterwarnings("ignore::ResourceWarning"),
    pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning"),
    pytest.mark.filterwarnings("ignore::DeprecationWarning:(rospy|rosgraph|roslib|genpy)"),
]
NODE = "/respgrid_live"
PATIENCE = 90.0  # seconds any one step may take on a loaded machine before the test fails


def _free_port() -> int:
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        if port != 11311:  # the default master's port: never touch a real robot's master
            return port


def _until(what: str, check: Callable[[], Any]) -> Any:
    deadline = time.monotonic() + PATIENCE
    while time.monotonic() < deadline:
        value = check()
        if value:
            return value
        time.sleep(0.1)
    pytest.fail(f"gave up waiting for {what}")


@dataclass
class Ros:
    env: dict[str, str]
    home: Path

    def run(self, *args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            args, env=self.env, capture_output=True, text=True, timeout=PATIENCE, check=False
        )

    def node(self, *args: str) -> subprocess.Popen[str]:
        cmd = [sys.executable, "-m", "respgrid.cli", "live", *args]
        return subprocess.Popen(
            cmd, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
        )

    def ready(
        self, node: subprocess.Popen[str], subscribes: list[str], publishes: list[str]
    ) -> None:
        import rosgraph

        master = rosgraph.Master("/respgrid_test")

        def up() -> bool:
            if node.poll() is not None:
                pytest.fail(f"the node exited with {node.returncode}: {node.communicate()[1]}")
            pubs, subs, _ = master.getSystemState()
            subscribed = {t for t, nodes in subs if NODE in nodes}
            published = {t for t, nodes in pubs if NODE in nodes}
            return set(subscribes) <= subscribed and set(publishes) <= published

        _until(f"{NODE} to subscribe to {subscribes}", up)

    def play(self, bag: Path) -> None:
        # -d: wait after advertising, so the node's subscriptions connect before the first message.
        done = self.run("rosbag", "play", "--clock", "-q", "-d", "1", str(bag))
        assert done.returncode == 0, done.stderr


@pytest.fixture(scope="session")
def ros(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Ros]:
    require_ros()
    home = tmp_path_factory.mktemp("ros-home")
    port = _free_port()
    values = {
        "ROS_MASTER_URI": f"http://127.0.0.1:{port}",
        "ROS_HOME": str(home),
        "ROS_LOG_DIR": str(home / "log"),
        "ROS_IP": "127.0.0.1",
    }
    saved = {k: os.environ.get(k) for k in (*values, "ROS_HOSTNAME")}
    os.environ.pop("ROS_HOSTNAME", None)
    os.environ.update(values)
    env = dict(os.environ)
    master = subprocess.Popen(
        ["roscore", "-p", str(port)],
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        import rosgraph
        import rospy

        _until("the master", lambda: rosgraph.is_master_online())
        rospy.init_node("respgrid_test", anonymous=True, disable_signals=True)
        yield Ros(env=env, home=home)
        rospy.signal_shutdown("tests done")
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(master.pid, signal.SIGINT)
        try:
            master.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(master.pid, signal.SIGKILL)
            master.wait()
        for key, value in saved.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value


@dataclass
class Received:
    """Messages on a topic, in arrival order (rospy's thread appends)."""

    messages: list[Any] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __call__(self, msg: Any) -> None:
        with self.lock:
            self.messages.append(msg)

    def copy(self) -> list[Any]:
        with self.lock:
            return list(self.messages)


def _subscribe(topic: str, kind: Any) -> tuple[Received, Any]:
    import rospy

    got = Received()
    return got, rospy.Subscriber(topic, kind, got)


def _status(diag: Received) -> dict[str, str] | None:
    for array in reversed(diag.copy()):
        for status in array.status:
            if status.name == "respgrid live: mapping":
                return {kv.key: kv.value for kv in status.values}
    return None


def _settled(diag: Received) -> dict[str, str]:
    """The node's counts once two maps in a row saw the same readings and nothing waits."""

    def check() -> dict[str, str] | None:
        statuses = []
        for array in diag.copy():
            statuses += [
                {kv.key: kv.value for kv in s.values}
                for s in array.status
                if s.name == "respgrid live: mapping"
            ]
        if len(statuses) < 2:
            return None
        a, b = statuses[-2], statuses[-1]
        same = a["readings used"] == b["readings used"] and b["readings waiting"] == "0"
        return b if same and int(b["readings used"]) > 0 else None

    return _until("the node to map every reading", check)


def _values(msg: Any) -> np.ndarray:
    return np.array(msg.data, dtype=np.int8).reshape(msg.info.height, msg.info.width)


def _stop(node: subprocess.Popen[str], how: Callable[[], None]) -> str:
    how()
    try:
        _out, err = node.communicate(timeout=PATIENCE)
    except subprocess.TimeoutExpired:
        node.kill()
        _out, err = node.communicate()
        pytest.fail(f"the node did not stop: {err}")
    assert node.returncode == 0, err
    return err


def _build(bag: Path, prefix: Path, *args: str) -> ResponseGrid:
    assert main(["build", str(bag), "--out", str(prefix), *args]) == 0
    return ResponseGrid.load(prefix.with_name(prefix.name + ".npz"))


def _assert_same(a: ResponseGrid, b: ResponseGrid) -> None:
    assert a.spec == b.spec
    for name, layer in a.layers().items():
        np.testing.assert_array_equal(layer, b.layers()[name], err_msg=name)
    assert (a.used, a.skipped) == (b.used, b.skipped)


def test_rosaria_bag_as_a_newcomer_plays_it(ros: Ros, tmp_path: Path) -> None:
    """The exact contract: `respgrid live --rig p3dx` reads /RosAria/sonar and /RosAria/pose
    and publishes the latched map on /map; the map equals `respgrid build` of the bag."""
    import rospy
    from diagnostic_msgs.msg import DiagnosticArray
    from nav_msgs.msg import OccupancyGrid

    bag = rosaria_bag(tmp_path / "p3dx.bag")
    rospy.set_param("/use_sim_time", True)
    node = ros.node("--rig", "p3dx", "--save", str(tmp_path / "live"))
    try:
        ros.ready(
            node, ["/RosAria/sonar", "/RosAria/pose"], ["/map", "/map_updates", "/diagnostics"]
        )
        diag, diag_sub = _subscribe("/diagnostics", DiagnosticArray)
        ros.play(bag)
        counts = _settled(diag)
        # Subscribed now, after the fact, as RViz would: the latched map arrives anyway.
        maps, map_sub = _subscribe("/map", OccupancyGrid)
        latest = _until("the latched /map", lambda: maps.copy())[-1]
        err = _stop(node, lambda: node.send_signal(signal.SIGINT))
    finally:
        if node.poll() is None:
            node.kill()
        rospy.set_param("/use_sim_time", False)
    map_sub.unregister()
    diag_sub.unregister()
    assert "wrote" in err
    offline = _build(bag, tmp_path / "offline", "--rig", "p3dx")
    online = ResponseGrid.load(tmp_path / "live.npz")
    _assert_same(online, offline)
    assert int(counts["readings used"]) == offline.used
    assert int(counts["stale repeats"]) > 100
    assert float(counts["callback ms p99"]) > 0.0
    # The published map is the map_server view of the same state.
    assert latest.header.frame_id == "odom"
    assert (latest.info.width, latest.info.height) == (offline.spec.cols, offline.spec.rows)
    assert latest.info.origin.position.x == pytest.approx(offline.spec.origin[0])
    expected = occupancy_grid_values(free_space_map(offline))
    np.testing.assert_array_equal(_values(latest), expected)


def _apply(state: np.ndarray, update: Any) -> np.ndarray:
    out = state.copy()
    block = np.array(update.data, dtype=np.int8).reshape(update.height, update.width)
    out[update.y : update.y + update.height, update.x : update.x + update.width] = block
    return out


def test_range_topics_tf_chain_and_updates(ros: Ros, tmp_path: Path) -> None:
    """Four Range topics, poses through map -> odom -> base_link, a map topic beside a SLAM
    node's /map; updates applied to the first full map give every later full map."""
    import rospy
    from diagnostic_msgs.msg import DiagnosticArray
    from map_msgs.msg import OccupancyGridUpdate
    from nav_msgs.msg import OccupancyGrid

    bag = range_bag(tmp_path / "ranges.bag", slam=True)
    topics = [f"/sonar/{n}" for n in ("front", "left", "right", "back")]
    # A bounded map: its geometry never changes, so every update applies to the first map.
    options = [
        "--method",
        "winner-take-all",
        "-n",
        "16",
        "--resolution",
        "0.05",
        "--bounds=-1,-1,7,5",
    ]
    options += ["--map-frame", "map"]
    rospy.set_param("/use_sim_time", True)
    maps, map_sub = _subscribe("/sonar_map", OccupancyGrid)
    updates, update_sub = _subscribe("/sonar_map_updates", OccupancyGridUpdate)
    diag, diag_sub = _subscribe("/diagnostics", DiagnosticArray)
    args = [a for t in topics for a in ("--sonar-topic", t)]
    node = ros.node(
        *args,
        "--odom-topic",
        "/odom",
        "--map-topic",
        "/sonar_map",
        "--update-rate",
        "5",
        "--save",
        str(tmp_path / "live"),
        *options,
    )
    try:
        ros.ready(
            node, [*topics, "/odom", "/tf", "/tf_static"], ["/sonar_map", "/sonar_map_updates"]
        )
        ros.play(bag)
        counts = _settled(diag)
        _stop(node, lambda: node.send_signal(signal.SIGINT))
    finally:
        if node.poll() is None:
            node.kill()
        rospy.set_param("/use_sim_time", False)
    for sub in (map_sub, update_sub, diag_sub):
        sub.unregister()
    offline = _build(bag, tmp_path / "offline", *options)
    _assert_same(ResponseGrid.load(tmp_path / "live.npz"), offline)
    assert counts["readings dropped"] == "0"
    full = [_values(m) for m in maps.copy()]
    assert len(full) >= 2  # _settled saw two maps with readings
    # The first full map comes before any update (nothing to update yet); every later full
    # map is the first with some prefix of the updates applied, in order.
    states = [full[0]]
    for update in updates.copy():
        states.append(_apply(states[-1], update))
    assert len(states) > 1  # at least one update between them
    for later in full[1:]:
        assert any(np.array_equal(later, s) for s in states)
    np.testing.assert_array_equal(states[-1], full[-1])
    np.testing.assert_array_equal(full[-1], occupancy_grid_values(free_space_map(offline)))
    assert maps.copy()[-1].header.frame_id == "map"


def test_rosnode_kill_saves_and_exits_zero(ros: Ros, tmp_path: Path) -> None:
    node = ros.node("--bounds", "0,0,2,2", "--save", str(tmp_path / "killed"))
    try:
        ros.ready(node, ["/RosAria/sonar"], ["/map"])
        killed = ros.run("rosnode", "kill", NODE)
        assert killed.returncode == 0, killed.stderr
        _stop(node, lambda: None)
    finally:
        if node.poll() is None:
            node.kill()
    saved = ResponseGrid.load(tmp_path / "killed.npz")
    assert saved.used == 0
    assert saved.spec.shape == (50, 50)


def test_no_master_is_an_error(ros: Ros, tmp_path: Path) -> None:
    env = dict(ros.env, ROS_MASTER_URI=f"http://127.0.0.1:{_free_port()}")
    done = subprocess.run(
        [sys.executable, "-m", "respgrid.cli", "live", "--rig", "p3dx"],
        env=env,
        capture_output=True,
        text=True,
        timeout=PATIENCE,
        check=False,
    )
    assert done.returncode == 1
    assert "error: no ROS master at http://127.0.0.1:" in done.stderr
