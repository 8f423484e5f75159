"""What every log reader returns: map-frame readings, their rig and a summary; and the pose
interpolation the readers share.

:func:`interpolate_poses` gives each reading the robot pose at its time; :class:`RobotLog`
holds the readings (:class:`respgrid.io.readings.Readings`, sensor poses in the map frame),
the rig whose sensors took them, and a :class:`LogSummary` of what was read, kept and skipped.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.core.text import printable
from respgrid.io.readings import Readings
from respgrid.io.rigs import Rig

__all__ = ["LogSummary", "RobotLog", "interpolate_poses", "summarise"]


@dataclass(frozen=True, slots=True, kw_only=True)
class LogSummary:
    """What a log held and what reading it kept, dropped and counted.

    ``readings`` counts the readings produced (no-echo, too-close and invalid ones included);
    ``no_pose`` the readings skipped for want of a pose within the tolerance; ``stale_repeats``
    the repeated values dropped (RosAria); ``skipped`` other skipped messages, by reason.
    """

    source: str
    kind: str
    sensors: tuple[str, ...]
    start: float
    end: float
    readings: int
    no_echo: int
    too_close: int = 0
    invalid: int = 0
    stale_repeats: int = 0
    no_pose: int = 0
    topics: tuple[tuple[str, str, int], ...] = ()
    skipped: tuple[tuple[str, int], ...] = ()

    @property
    def duration(self) -> float:
        """``end - start``, seconds."""
        return self.end - self.start

    def lines(self) -> list[str]:
        """A human-readable report, one line each."""

        def share(count: int, total: int) -> str:
            return f"{count} ({100.0 * count / total:.1f} %)" if total else f"{count}"

        out = [f"{printable(self.source)}: {self.kind}"]
        for name, msgtype, count in self.topics:
            out.append(f"  topic {printable(name)} [{printable(msgtype)}]: {count} messages")
        out.append(f"  sensors: {len(self.sensors)} ({', '.join(map(printable, self.sensors))})")
        out.append(f"  duration: {self.duration:.3f} s ({self.start:.3f} .. {self.end:.3f})")
        seen = self.readings + self.stale_repeats + self.no_pose
        out.append(f"  readings: {self.readings}")
        out.append(f"  no echo: {share(self.no_echo, self.readings)}")
        if self.too_close:
            out.append(f"  too close: {share(self.too_close, self.readings)}")
        if self.invalid:
            out.append(f"  invalid: {share(self.invalid, self.readings)}")
        out.append(f"  stale repeats dropped: {share(self.stale_repeats, seen)}")
        out.append(f"  skipped, no pose within tolerance: {share(self.no_pose, seen)}")
        for reason, count in self.skipped:
            out.append(f"  skipped, {printable(reason)}: {count}")
        return out


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RobotLog:
    """Map-frame readings from a log, the rig that took them, and the log's summary.

    ``readings.sensor`` holds names of ``rig``'s sensors, whose beam widths and ranges give
    each reading's sonar model (:meth:`SensorMount.sonar_model`). ``path`` is the robot's
    position at each pose of the log, shape (M, 2), map frame, metres (None if unknown).
    """

    readings: Readings
    summary: LogSummary
    rig: Rig
    path: NDArray[np.float64] | None = None


def summarise(
    readings: Readings, *, source: str, kind: str, sensors: tuple[str, ...], **counts: Any
) -> LogSummary:
    """A :class:`LogSummary` counting the no-echo, too-close and invalid ranges of ``readings``."""
    r = readings.r
    t = readings.t if readings.t is not None and len(readings) else np.zeros(1)
    return LogSummary(
        source=source,
        kind=kind,
        sensors=sensors,
        start=float(t.min()),
        end=float(t.max()),
        readings=len(readings),
        no_echo=int(np.count_nonzero(r == np.inf)),
        too_close=int(np.count_nonzero(r == -np.inf)),
        invalid=int(np.count_nonzero(np.isnan(r) | ((r < 0) & np.isfinite(r)))),
        **counts,
    )


def interpolate_poses(
    pose_t: ArrayLike, robot2map: ArrayLike, t: ArrayLike, tolerance: float
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Robot poses at times ``t``, linearly interpolated; and which ``t`` have one.

    Parameters
    ----------
    pose_t : array, shape (M,)
        Pose times, seconds, non-decreasing.
    robot2map : array, shape (M, 3)
        ``(x, y, yaw)`` at those times (metres, radians).
    t : array, shape (N,)
        Query times, seconds.
    tolerance : float
        A query is answered only if a pose lies within ``tolerance`` seconds of it. Between
        two poses the answer is interpolated (yaw along the shorter turn); before the first or
        after the last pose, it is that pose.

    Returns
    -------
    poses : array, shape (N, 3)
        Interpolated poses (NaN where there is none); yaw is not wrapped.
    ok : bool array, shape (N,)
        Where a pose was found.

    Examples
    --------
    >>> poses, ok = interpolate_poses([0.0, 1.0], [[0, 0, 3.0], [2, 0, -3.0]], [0.25, 5.0], 0.5)
    >>> poses[0].round(4).tolist(), ok.tolist()
    ([0.5, 0.0, 3.0708], [True, False])
    """
    times = np.asarray(pose_t, dtype=np.float64).reshape(-1)
    poses = np.asarray(robot2map, dtype=np.float64).reshape(-1, 3)
    query = np.asarray(t, dtype=np.float64).reshape(-1)
    out = np.full((query.size, 3), np.nan)
    if times.size == 0 or query.size == 0:
        return out, np.zeros(query.size, dtype=bool)
    i1 = np.clip(np.searchsorted(times, query, side="left"), 0, times.size - 1)
    i0 = np.clip(i1 - 1, 0, times.size - 1)
    # At a pose time exactly, or outside the poses' span, use one pose alone.
    alone = (times[i1] == query) | (query <= times[0]) | (query > times[-1])
    i0 = np.where(alone, i1, i0)
    t0, t1 = times[i0], times[i1]
    nearest = np.minimum(np.abs(query - t0), np.abs(t1 - query))
    ok = np.isfinite(query) & (nearest <= tolerance)
    span = t1 - t0
    w = np.where(span > 0, np.clip((query - t0) / np.where(span > 0, span, 1.0), 0.0, 1.0), 0.0)
    p0, p1 = poses[i0], poses[i1]
    dyaw = np.mod(p1[:, 2] - p0[:, 2] + math.pi, 2.0 * math.pi) - math.pi
    out[:, 0] = p0[:, 0] + w * (p1[:, 0] - p0[:, 0])
    out[:, 1] = p0[:, 1] + w * (p1[:, 1] - p0[:, 1])
    out[:, 2] = p0[:, 2] + w * dyaw
    out[~ok] = np.nan
    return out, ok
