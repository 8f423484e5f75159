"""A time window of a ROS bag, read as the whole bag would give it: what a fleet worker reads.

A fleet build (:mod:`respgrid.pipeline.remote`) cuts a large bag into windows of stamps
``start <= t < end`` and has each worker read one. A reading inside a window depends on
messages before it, so the worker reads a *look-back* (and as much after the end) and keeps
only the readings and robot poses stamped inside its window:

- the robot poses around the window's edges: interpolation needs the pose before and after
  each reading, and the window needs a pose at or before its start and one at or after its end;
- every moving link of a ``map_frame`` chain (``map -> odom``) needs samples around those two
  poses, so the composed poses there are the whole read's;
- RosAria's stale-repeat filter compares a transducer's value with its last one: every
  transducer needs a value in the look-back before the window's first cloud;
- ``/tf_static`` is read whole (it is published once, at the start of the bag).

When one of these does not hold, the look-back (and look-ahead) grows fourfold and the window
is read again, up to the whole bag; so a window's readings are the whole read's readings
inside it, bit for bit (``tests/test_fleet_paths.py`` cuts bags between two repeated values
and between two poses). Assumed, not checked: messages are recorded within half the look-back
of their stamps (the worker widens the look-back when it sees a larger lag), pose stamps do
not go backwards at a window's start, and a Range frame's beam and limits do not change over
the bag (its mount comes from its first message in the read).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from respgrid.errors import ConfigError
from respgrid.io.rigs import BUILTIN_RIGS
from respgrid.io.robotlog import RobotLog
from respgrid.io.rosbag import (
    BagOptions,
    Span,
    _bag_log,
    _collect,
    _Collected,
    _frame,
    _select,
    bag_topics,
    open_bag,
)
from respgrid.io.tfchain import find_chain

__all__ = ["LOOK_BACK", "BagSpan", "BagWindow", "bag_span", "read_bag_window"]

#: Seconds read before a window's start (and after its end) at first: a few pose periods.
LOOK_BACK = 2.0
_GROWTH = 4.0


@dataclass(frozen=True, slots=True, kw_only=True)
class BagWindow:
    """The readings stamped ``start <= t < end`` (seconds; ``-inf``/``inf``: open ends).

    ``look_back``: seconds read before ``start`` and after ``end`` at first (> 0).
    """

    start: float = -math.inf
    end: float = math.inf
    look_back: float = LOOK_BACK

    def __post_init__(self) -> None:
        if not self.start < self.end:
            raise ConfigError(
                f"a bag window needs start < end (got {self.start:g} .. {self.end:g} s)"
            )
        if not (math.isfinite(self.look_back) and self.look_back > 0.0):
            raise ConfigError(f"look_back must be a finite time > 0 s (got {self.look_back:g})")


@dataclass(frozen=True, slots=True)
class BagSpan:
    """A bag's recording times (seconds, first and last message) and message count."""

    start: float
    end: float
    messages: int


def bag_span(path: str | Path) -> BagSpan:
    """The recording times and message count of a bag, from its index (no message is read).

    Raises
    ------
    BagFormatError
        No such bag, or it cannot be opened.
    """
    with open_bag(Path(path)) as reader:
        return BagSpan(1e-9 * reader.start_time, 1e-9 * reader.end_time, reader.message_count)


def _edges_hold(data: _Collected, options: BagOptions, window: BagWindow, span: Span) -> bool:
    """Whether a read of ``span`` around ``window`` has what the window's readings need (an
    edge the read takes from the bag's first or to its last message needs nothing)."""
    assert span is not None
    t0 = window.start if span[0] is not None else -math.inf
    t1 = window.end if span[1] is not None else math.inf
    if data.lag > 0.5 * (window.start - 1e-9 * span[0] if span[0] is not None else math.inf):
        return False
    if data.lag > 0.5 * (1e-9 * span[1] - window.end if span[1] is not None else math.inf):
        return False
    if math.isfinite(t0) and any(
        s.skipped.get("pose time going backwards") for s in (data.robot, *data.links.values())
    ):
        return False
    robot_t = np.asarray(data.robot.t, dtype=np.float64)
    before, after = robot_t[robot_t <= t0], robot_t[robot_t >= t1]
    if (math.isfinite(t0) and not before.size) or (math.isfinite(t1) and not after.size):
        return False
    lo = before[-1] if before.size else -math.inf
    hi = after[0] if after.size else math.inf
    if options.map_frame is not None:
        links = find_chain(data.robot.parent, _frame(options.map_frame), data.static, data.links)
        if links is None:
            return False
        for link in links:
            if link.series is not None:
                st = link.series.t
                if (
                    not st
                    or (math.isfinite(lo) and st[0] > lo)
                    or (math.isfinite(hi) and st[-1] < hi)
                ):
                    return False
    if data.clouds and not options.keep_repeats and math.isfinite(t0):
        rig = options.rig if options.rig is not None else BUILTIN_RIGS["p3dx"]
        seen = np.zeros(len(rig.sensors), dtype=bool)
        for t, points in data.clouds:
            if t0 <= t < t1:
                return bool(seen.all())
            if points.shape[0] == seen.size:
                seen |= (points[:, 0] != 0.0) | (points[:, 1] != 0.0)
    return True


def _span(window: BagWindow, margin: float, first: int, last: int) -> Span:
    """The recording times to read, ns (None where the read reaches the bag's end), or None
    for the whole bag."""
    start = window.start - margin
    stop = window.end + margin
    a = None if not math.isfinite(start) or start * 1e9 <= first else math.floor(start * 1e9)
    b = None if not math.isfinite(stop) or stop * 1e9 >= last else math.ceil(stop * 1e9)
    return None if a is None and b is None else (a, b)


def read_bag_window(
    path: str | Path, window: BagWindow, options: BagOptions | None = None
) -> RobotLog:
    """The readings of a bag stamped inside ``window``, equal to those of the whole read.

    Parameters
    ----------
    path : path
        A bag, as :func:`respgrid.io.rosbag.read_bag` takes.
    window : BagWindow
        The stamps kept, and the look-back to start from (see the module).
    options : BagOptions, optional
        As :func:`~respgrid.io.rosbag.read_bag`.

    Returns
    -------
    RobotLog
        The window's readings (stamp order), the robot path inside it and a summary of the
        window (its readings, no-echo, stale repeats and readings without a pose; other
        skipped messages are counted over the whole read, look-back included).

    Raises
    ------
    BagFormatError
        As :func:`~respgrid.io.rosbag.read_bag`.
    """
    source = Path(path)
    opts = BagOptions() if options is None else options
    topics = bag_topics(source)
    chosen = _select(source, topics, opts)
    margin = window.look_back
    with open_bag(source) as reader:
        first, last = int(reader.start_time), int(reader.end_time)
        while True:
            span = None if "/tf_static" in chosen else _span(window, margin, first, last)
            data = _collect(reader, chosen, opts, span)
            if span is None or _edges_hold(data, opts, window, span):
                break
            margin *= _GROWTH
    return _bag_log(source, opts, (topics, chosen, data), (window.start, window.end))
