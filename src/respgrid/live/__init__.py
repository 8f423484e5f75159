"""Mapping live on the robot: ``respgrid live``, a ROS 1 node that publishes the map.

- :mod:`respgrid.live.feed`: messages as they arrive to readings in the bag reader's order
  (no ROS needed; the tests drive it directly).
- :mod:`respgrid.live.mapping`: the grid, the published ``OccupancyGrid`` values and the
  changed region between two of them.
- :mod:`respgrid.live.node`: the rospy node (subscribers, publishers, diagnostics, shutdown).

``rospy`` is imported only by :mod:`respgrid.live.node`, and only when the node starts:
``import respgrid`` and ``import respgrid.live`` never import it. The set-up (Debian's ROS 1
packages and a venv that sees them) is in ``docs/live.md``.
"""

from __future__ import annotations

from respgrid.live.feed import FeedCounts, FeedOptions, LiveFeed, RangeMessage
from respgrid.live.mapping import LiveMap, MapOptions, MapUpdate

__all__ = [
    "FeedCounts",
    "FeedOptions",
    "LiveFeed",
    "LiveMap",
    "MapOptions",
    "MapUpdate",
    "RangeMessage",
]
