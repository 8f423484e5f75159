"""A map out as a ROS 2 bag: one ``nav_msgs/OccupancyGrid`` on ``/map``, written and read back.

The bag is what RViz and ``ros2 bag play`` take; the topic is offered latched, as map_server
does. ``rosbags`` is imported only inside the functions (``pip install 'respgrid[ros]'``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.core.atomic import atomic_folder, check_writable
from respgrid.core.grid import GridSpec
from respgrid.errors import BagFormatError, ConfigError
from respgrid.io.rosbag import OCCUPANCY_GRID, bag_topics, open_bag, quaternion_yaw

__all__ = ["read_occupancy_grid_bag", "write_occupancy_grid_bag"]


def write_occupancy_grid_bag(
    path: str | Path,
    spec: GridSpec,
    values: NDArray[np.int8],
    *,
    frame_id: str = "map",
    storage: str = "sqlite3",
    overwrite: bool = False,
) -> Path:
    """Write one ``nav_msgs/OccupancyGrid`` on ``/map`` into a new ROS 2 bag directory.

    The topic is offered latched (reliable, transient local, depth 1), as map_server does.

    Parameters
    ----------
    path : path
        The bag directory to create (atomically: built beside it, then renamed).
    spec : GridSpec
        Resolution and origin (``info.origin``, the lower-left corner, yaw 0).
    values : int8 array, shape (rows, cols)
        -1 unknown, 0..100 occupancy; row 0 = lowest y, the OccupancyGrid's own order.
    frame_id : str
        ``header.frame_id``. Default ``map``.
    storage : str
        ``"sqlite3"`` (default, readable by every ROS 2 release) or ``"mcap"``.
    overwrite : bool
        Replace an existing bag.

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> spec = GridSpec(resolution=0.05, shape=(1, 3), origin=(-1.0, 2.0))
    >>> bag = write_occupancy_grid_bag(d / "map", spec, np.array([[-1, 0, 100]], np.int8))
    >>> back, values, frame = read_occupancy_grid_bag(bag)
    >>> back == spec, values.tolist(), frame
    (True, [[-1, 0, 100]], 'map')
    """
    target = Path(path)
    grid = np.asarray(values)
    if grid.shape != spec.shape or grid.dtype != np.int8:
        raise ConfigError(
            f"values must be int8 of shape {spec.shape} (got {grid.dtype} {grid.shape})"
        )
    if storage not in ("sqlite3", "mcap"):
        raise ConfigError(f"storage must be 'sqlite3' or 'mcap' (got {storage!r})")
    check_writable(target, overwrite=overwrite, folder=True)
    try:
        from rosbags.interfaces import (
            Qos,
            QosDurability,
            QosHistory,
            QosLiveliness,
            QosReliability,
            QosTime,
        )
        from rosbags.rosbag2 import StoragePlugin, Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ConfigError("writing ROS bags needs rosbags (pip install 'respgrid[ros]')") from None
    # A latched map, as map_server offers it: `ros2 bag play` republishes with this QoS, so
    # RViz's Map display (transient local by default) receives it whenever it subscribes.
    zero = QosTime(sec=0, nsec=0)
    latched = Qos(
        history=QosHistory.KEEP_LAST,
        depth=1,
        reliability=QosReliability.RELIABLE,
        durability=QosDurability.TRANSIENT_LOCAL,
        deadline=zero,
        lifespan=zero,
        liveliness=QosLiveliness.AUTOMATIC,
        liveliness_lease_duration=zero,
        avoid_ros_namespace_conventions=False,
    )
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    stamp = T["builtin_interfaces/msg/Time"](sec=0, nanosec=0)
    ox, oy = spec.origin
    message = T[OCCUPANCY_GRID](
        header=T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame_id),
        info=T["nav_msgs/msg/MapMetaData"](
            map_load_time=stamp,
            resolution=spec.resolution,
            width=spec.cols,
            height=spec.rows,
            origin=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=ox, y=oy, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
            ),
        ),
        data=np.ascontiguousarray(grid.reshape(-1)),
    )
    with atomic_folder(target, overwrite=overwrite) as built:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        with Writer(built, version=8, storage_plugin=plugin) as writer:
            conn = writer.add_connection(
                "/map", OCCUPANCY_GRID, typestore=ts, offered_qos_profiles=[latched]
            )
            writer.write(conn, 1, ts.serialize_cdr(message, OCCUPANCY_GRID))
    return target


def read_occupancy_grid_bag(
    path: str | Path, topic: str = "/map"
) -> tuple[GridSpec, NDArray[np.int8], str]:
    """The last ``nav_msgs/OccupancyGrid`` on ``topic``: ``(spec, values, frame_id)``.

    ``values`` is int8 ``(rows, cols)``, row 0 = lowest y. A rotated origin is refused.
    """
    source = Path(path)
    topics = bag_topics(source)
    match = [t for t in topics if t.name == topic]
    if not match or match[0].msgtype != OCCUPANCY_GRID:
        listing = ", ".join(f"{t.name} [{t.msgtype}]" for t in topics) or "none"
        raise BagFormatError(f"{source}: no OccupancyGrid topic {topic!r}; the bag has: {listing}")
    last: Any = None
    with open_bag(source) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        for connection, _ts, raw in reader.messages(connections=conns):
            last = reader.deserialize(raw, connection.msgtype)
    if last is None:
        raise BagFormatError(f"{source}: topic {topic!r} has no messages")
    info = last.info
    if abs(quaternion_yaw(info.origin.orientation)) > 1e-9:
        raise BagFormatError(f"{source}: the map origin is rotated; not supported")
    try:
        spec = GridSpec(
            # The message holds float32: take its shortest decimal form (0.05, not 0.0500000007).
            resolution=float(str(np.float32(info.resolution))),
            shape=(int(info.height), int(info.width)),
            origin=(float(info.origin.position.x), float(info.origin.position.y)),
        )
    except ConfigError as exc:
        raise BagFormatError(f"{source}: {exc}") from None
    data = np.asarray(last.data, dtype=np.int8)
    if data.size != spec.size:
        raise BagFormatError(
            f"{source}: map has {data.size} cells, info says {spec.rows} x {spec.cols}"
        )
    return spec, data.reshape(spec.shape), str(last.header.frame_id)
