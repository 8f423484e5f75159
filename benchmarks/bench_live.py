"""The live node under load: cost per message while a large map is published (needs ROS 1).

Starts its own master on a free port (ROS_HOME and ROS_LOG_DIR in a temporary folder), then
``respgrid live`` with a 100 x 100 m map at 4 cm (6.25 M cells, Bayes n = 8), full maps at
1 Hz and updates at ``--update-rate``; feeds it 16 ``sensor_msgs/Range`` topics at 25 Hz and
``nav_msgs/Odometry`` at 50 Hz for ``--seconds``, and reads back from the node's
``/diagnostics`` its own callback costs (median and p99 over the run), how long its last
publish took, and how many readings it mapped. It also times serialising one 6.25 M-cell
``OccupancyGrid`` the two ways genpy can: from a Python list, and from numpy (``numpy_msg``,
what the node does), in this process.

Run: ``.venv-ros/bin/python benchmarks/bench_live.py [--seconds 20] [--json out.json]``.
The machine may be shared: rerun before trusting a figure.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import math
import os
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

SONARS = 16


def _free_port() -> int:
    while True:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        if port != 11311:
            return port


def serialise_times(cells: int) -> dict[str, float]:
    """Seconds to serialise an OccupancyGrid of ``cells`` cells: genpy from a list, numpy_msg."""
    from nav_msgs.msg import OccupancyGrid
    from rospy.numpy_msg import numpy_msg

    from respgrid.live.node import _wire

    values = np.zeros(cells, dtype=np.int8)
    plain = OccupancyGrid()
    plain.data = values.tolist()
    start = time.perf_counter()
    plain.serialize(io.BytesIO())
    as_list = time.perf_counter() - start
    fast = numpy_msg(OccupancyGrid)()
    fast.data = _wire(values)
    start = time.perf_counter()
    fast.serialize(io.BytesIO())
    return {"genpy_list_s": as_list, "numpy_msg_s": time.perf_counter() - start}


def _status(received: list[Any]) -> dict[str, str]:
    for array in reversed(received):
        for status in array.status:
            if status.name == "respgrid live: mapping":
                return {kv.key: kv.value for kv in status.values}
    return {}


@contextlib.contextmanager
def master() -> Iterator[None]:
    """A master of our own on a free port, this process a node of it; stopped on exit."""
    home = Path(tempfile.mkdtemp(prefix="respgrid-bench-live-"))
    port = _free_port()
    os.environ.update(
        {
            "ROS_MASTER_URI": f"http://127.0.0.1:{port}",
            "ROS_HOME": str(home),
            "ROS_LOG_DIR": str(home / "log"),
            "ROS_IP": "127.0.0.1",
        }
    )
    process = subprocess.Popen(
        ["roscore", "-p", str(port)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        import rosgraph
        import rospy

        while not rosgraph.is_master_online():
            time.sleep(0.2)
        rospy.init_node("respgrid_bench", disable_signals=True)
        yield
        rospy.signal_shutdown("benchmark done")
    finally:
        os.killpg(process.pid, signal.SIGINT)
        process.wait(timeout=30)


def run(seconds: float, update_rate: float, *, bounded: bool) -> dict[str, Any]:
    """One node under the load, on the running master."""
    import rosgraph
    import rospy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import TransformStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import Range
    from tf2_msgs.msg import TFMessage

    topics = [f"/sonar/s{i}" for i in range(SONARS)]
    cmd = [
        sys.executable,
        "-m",
        "respgrid.cli",
        "live",
        "--resolution",
        "0.04",
        "--odom-topic",
        "/odom",
        "--update-rate",
        str(update_rate),
    ]
    cmd += [a for t in topics for a in ("--sonar-topic", t)]
    cmd += ["--bounds", "0,0,100,100"] if bounded else []
    node = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    subscribers: list[Any] = []
    try:
        received: list[Any] = []
        subscribers.append(rospy.Subscriber("/diagnostics", DiagnosticArray, received.append))
        static = rospy.Publisher("/tf_static", TFMessage, queue_size=1, latch=True)
        mounts = TFMessage()
        for i in range(SONARS):
            tr = TransformStamped()
            tr.header.frame_id, tr.child_frame_id = "base_link", f"sonar_s{i}"
            yaw = 2.0 * math.pi * i / SONARS
            tr.transform.translation.x = 0.2 * math.cos(yaw)
            tr.transform.translation.y = 0.2 * math.sin(yaw)
            tr.transform.rotation.z, tr.transform.rotation.w = math.sin(yaw / 2), math.cos(yaw / 2)
            mounts.transforms.append(tr)
        static.publish(mounts)
        ranges = [rospy.Publisher(t, Range, queue_size=100) for t in topics]
        odom = rospy.Publisher("/odom", Odometry, queue_size=100)
        master_api = rosgraph.Master("/respgrid_bench")
        while True:  # the node subscribed to everything
            subs = {t for t, n in master_api.getSystemState()[1] if "/respgrid_live" in n}
            if set(topics) <= subs and "/odom" in subs:
                break
            time.sleep(0.2)
        time.sleep(2.0)  # connections made
        rng = np.random.default_rng(0)
        rate = rospy.Rate(50)
        start = time.monotonic()
        tick = 0
        while time.monotonic() - start < seconds:
            now = rospy.Time.now()
            t = time.monotonic() - start
            msg = Odometry()
            msg.header.stamp, msg.header.frame_id = now, "odom"
            msg.pose.pose.position.x = 50.0 + 20.0 * math.cos(0.05 * t)
            msg.pose.pose.position.y = 50.0 + 20.0 * math.sin(0.05 * t)
            msg.pose.pose.orientation.w = 1.0
            odom.publish(msg)
            if tick % 2 == 0:
                for i, pub in enumerate(ranges):
                    reading = Range()
                    reading.header.stamp, reading.header.frame_id = now, f"sonar_s{i}"
                    reading.field_of_view, reading.min_range, reading.max_range = 0.35, 0.1, 5.0
                    reading.range = float(rng.uniform(0.5, 5.0))
                    pub.publish(reading)
            tick += 1
            rate.sleep()
        # The node's counts come with its next full map after the stream (a 6.25 M-cell map
        # takes a while to derive on a busy machine).
        seen = len(received)
        deadline = time.monotonic() + 300.0
        while len(received) <= seen and time.monotonic() < deadline:
            time.sleep(0.5)
        status = _status(received)
    finally:
        for sub in subscribers:
            sub.unregister()
        node.send_signal(signal.SIGINT)
        node.wait(timeout=300)
    return {
        "seconds": seconds,
        "sonar_topics": SONARS,
        "range_hz": 25,
        "odometry_hz": 50,
        "map": "100 x 100 m bounded" if bounded else "unbounded (tiles)",
        "update_rate": update_rate,
        "callback_ms_median": float(status.get("callback ms median", "nan")),
        "callback_ms_p99": float(status.get("callback ms p99", "nan")),
        "last_publish_s": float(status.get("last publish s", "nan")),
        "reading_wait_ms_median": float(status.get("reading wait ms median", "nan")),
        "reading_wait_ms_p99": float(status.get("reading wait ms p99", "nan")),
        "readings_used": int(status.get("readings used", "0")),
        "maps_published": int(status.get("maps published", "0")),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--update-rate", type=float, default=4.0)
    parser.add_argument("--json", type=Path)
    args = parser.parse_args()
    rows = []
    with master():
        for bounded in (True, False):
            row = run(args.seconds, args.update_rate, bounded=bounded)
            rows.append(row)
            print(
                f"live node, 16 Range topics at 25 Hz + odometry at 50 Hz, {row['map']} map at "
                f"4 cm: callback median {row['callback_ms_median']:.3f} ms, p99 "
                f"{row['callback_ms_p99']:.3f} ms (goal < 5 ms); a reading waits "
                f"{row['reading_wait_ms_median']:.0f} ms (p99 {row['reading_wait_ms_p99']:.0f} "
                f"ms) to be mapped; last publish {row['last_publish_s']:.2f} s; "
                f"{row['readings_used']} readings mapped, {row['maps_published']} maps",
                flush=True,
            )
    times = serialise_times(2500 * 2500)
    print(
        f"serialising a 6.25 M-cell OccupancyGrid: genpy from a list "
        f"{times['genpy_list_s']:.2f} s, numpy_msg {times['numpy_msg_s']:.3f} s"
    )
    if args.json:
        args.json.write_text(json.dumps({"rows": rows, "serialise": times}, indent=2))


if __name__ == "__main__":
    main()
