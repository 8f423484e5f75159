"""Messages as they arrive to readings in the order the bag reader maps them (no ROS here).

A live node cannot read ahead the way :func:`respgrid.io.rosbag.read_bag` does, so
:class:`LiveFeed` buffers: a reading waits until the robot pose after its stamp has arrived
(the reader interpolates between the poses before and after) and until every sonar topic
that is still talking has sent a message as recent (each subscription runs in its own
thread, so arrival order varies across topics). Then the waiting readings are released in
``header.stamp`` order, ties by sensor, through the reader's own functions
(:mod:`respgrid.io.sonarmsgs`, :mod:`respgrid.io.tfchain`): a bag played to the node gives
the same readings, bit for bit, as the bag read offline, unless a reading arrives after
later ones were mapped (counted as dropped, *late*).

The feed is not thread-safe: one thread (the node's mapper) calls it.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from respgrid.core.sonar import SonarModel
from respgrid.errors import BagFormatError, ConfigError
from respgrid.io.rigs import BUILTIN_RIGS, Rig, SensorMount
from respgrid.io.sonarmsgs import CloudFilter, range_mount, readings_in_stamp_order
from respgrid.io.tfchain import PoseSeries, compose_chain, find_chain, record_transform
from respgrid.pipeline.checkpoint import ReadingBatch

__all__ = ["FeedCounts", "FeedOptions", "LiveFeed", "RangeMessage"]

# Waiting readings beyond this many are mapped (or skipped) at once: a node whose poses
# stopped keeps its memory bounded.
_MAX_PENDING = 200_000


@dataclass(frozen=True, slots=True, kw_only=True)
class FeedOptions:
    """How readings are made from messages (the bag reader's options, and the waits).

    Parameters
    ----------
    rig : Rig or None
        Mounts of RosAria clouds (default ``p3dx``) and of Range frames ``/tf_static`` does
        not place.
    robot_frame : str
        The robot's tf frame. Default ``base_link``.
    map_frame : str or None
        Carry the poses up the tf chain to this frame; None: the poses' own frame.
    time_tolerance : float
        Seconds: a reading needs a pose this close. Default 0.1.
    keep_repeats : bool
        Keep RosAria's stale repeats.
    wait : float
        Wall seconds a reading waits for its pose, and a silent sonar topic is waited for,
        before the reading is mapped with what has arrived. Default 1.
    """

    rig: Rig | None = None
    robot_frame: str = "base_link"
    map_frame: str | None = None
    time_tolerance: float = 0.1
    keep_repeats: bool = False
    wait: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_tolerance) and self.time_tolerance >= 0.0):
            raise ConfigError(
                f"time_tolerance must be a finite time >= 0 s (got {self.time_tolerance})"
            )
        if not (math.isfinite(self.wait) and self.wait > 0.0):
            raise ConfigError(f"wait must be a finite time > 0 s (got {self.wait})")
        if not self.robot_frame.strip("/"):
            raise ConfigError("robot_frame must not be empty")


@dataclass(frozen=True, slots=True)
class RangeMessage:
    """The fields of a ``sensor_msgs/Range`` the feed reads (seconds, metres, radians)."""

    topic: str
    t: float
    frame: str
    r: float
    fov: float
    rmin: float
    rmax: float


@dataclass(slots=True)
class FeedCounts:
    """What the feed did: readings released, skipped for want of a pose, dropped by reason."""

    released: int = 0
    no_pose: int = 0
    stale_repeats: int = 0
    dropped: dict[str, int] = field(default_factory=dict)
    waits: collections.deque[float] = field(
        default_factory=lambda: collections.deque(maxlen=20_000)
    )  # wall seconds from arrival to release, of the latest readings

    def drop(self, reason: str, count: int = 1) -> None:
        if count:
            self.dropped[reason] = self.dropped.get(reason, 0) + count


@dataclass(slots=True)
class _Pending:
    t: float
    name: str  # the sensor's name: the tie-break of equal stamps, as in the reader
    r: float
    arrived: float  # wall time
    mount: RangeMessage | int  # a Range's fields, or a cloud transducer's index


class LiveFeed:
    """Sonar and pose messages in, map-frame readings out in stamp order (see the module).

    Parameters
    ----------
    options : FeedOptions
        Rig, frames, tolerance, waits.
    sonar : SonarModel
        The base model; each reading gets its sensor's beam and range limits on top.

    Examples
    --------
    >>> feed = LiveFeed(FeedOptions(wait=0.5), SonarModel())
    >>> feed.odometry("odom", 1.0, (0.0, 0.0, 0.0))
    >>> feed.cloud("/RosAria/sonar", 1.05, np.array([[0.069, 1.136]]), now=0.0)
    >>> feed.release(now=0.1) is None  # the pose after 1.05 s has not arrived
    True
    >>> feed.odometry("odom", 1.1, (0.1, 0.0, 0.0))
    >>> batch = feed.release(now=0.2)
    >>> len(batch), round(float(batch.r[0]), 6), feed.frame
    (1, 1.0, 'odom')
    """

    def __init__(self, options: FeedOptions, sonar: SonarModel) -> None:
        self.options = options
        self.sonar = sonar
        self.counts = FeedCounts()
        self._robot = options.robot_frame.strip("/")
        self._bottom = PoseSeries("", self._robot)  # the robot's own transform, as received
        self._composed = 0  # samples of _bottom already carried up the chain
        self._poses = PoseSeries("", self._robot)  # robot2map, final
        self._links: dict[str, PoseSeries] = {}
        self._static: dict[str, tuple[str, float, float, float]] = {}
        self._pending: list[_Pending] = []
        self._topics: dict[str, tuple[float, float]] = {}  # topic -> (latest stamp, arrived)
        self._last_released = -math.inf
        self._cloud_rig = options.rig if options.rig is not None else BUILTIN_RIGS["p3dx"]
        self._clouds = CloudFilter(self._cloud_rig, keep_repeats=options.keep_repeats)
        self._mounts: dict[str, SensorMount] = {}
        self._models: dict[str, SonarModel] = {}
        self._unplaced: set[str] = set()

    @property
    def frame(self) -> str:
        """The map frame: ``map_frame`` if given, else the frame of the poses ('' before any)."""
        if self.options.map_frame is not None:
            return self.options.map_frame.strip("/")
        return self._bottom.parent

    @property
    def pending(self) -> int:
        """Readings waiting for their pose or for the other topics."""
        return len(self._pending)

    @property
    def unplaced(self) -> frozenset[str]:
        """Range sensors neither ``/tf_static`` nor the rig places (their readings dropped)."""
        return frozenset(self._unplaced)

    # -- poses ---------------------------------------------------------------------------

    def odometry(self, frame: str, t: float, pose: tuple[float, float, float]) -> None:
        """A robot pose ``(x, y, yaw)`` at stamp ``t`` in ``frame`` (odometry)."""
        if not self._bottom.parent:
            self._bottom.parent = frame.strip("/")
        self._bottom.add(t, *pose)

    def transforms(
        self, items: list[tuple[str, str, float, tuple[float, float, float]]], *, robot: bool
    ) -> None:
        """``/tf`` transforms ``(parent, child, t, (x, y, yaw))``; the robot's ones are poses
        when ``robot`` (poses from tf), the others links of the chain."""
        for parent, child, t, pose in items:
            parent, child = parent.strip("/"), child.strip("/")
            if child == self._robot:
                if robot:
                    self.odometry(parent, t, pose)
            elif self.options.map_frame is not None:
                record_transform(self._links, parent, child, (t, pose))

    def static(self, items: list[tuple[str, str, tuple[float, float, float]]]) -> None:
        """``/tf_static`` transforms ``(parent, child, (x, y, yaw))``."""
        for parent, child, (x, y, yaw) in items:
            self._static[child.strip("/")] = (parent.strip("/"), x, y, yaw)

    def _carry_up(self, final: bool) -> None:
        """Carry the robot poses whose chain is known up to the map frame (into ``_poses``)."""
        fresh = len(self._bottom.t) - self._composed
        if fresh <= 0:
            return
        top = self.frame
        t = np.asarray(self._bottom.t[self._composed :], dtype=np.float64)
        poses = np.asarray(self._bottom.poses[self._composed :], dtype=np.float64)
        ready, ok = fresh, np.ones(fresh, dtype=bool)
        if top != self._bottom.parent:
            links = find_chain(self._bottom.parent, top, self._static, self._links)
            if links is None:
                if final or fresh > _MAX_PENDING:
                    self.counts.drop(f"pose with no chain of transforms up to {top}", fresh)
                    self._composed += fresh
                    self._trim_bottom()
                return
            # A pose is final once every moving link has a sample at or after it.
            latest = [
                link.series.t[-1] if link.series.t else -math.inf
                for link in links
                if link.series is not None
            ]
            if not final:
                ready = int(np.searchsorted(t, min(latest, default=math.inf), side="right"))
            poses, ok = compose_chain(t[:ready], poses[:ready], links)
            self.counts.drop(
                f"pose outside the {top} chain's transforms", int(np.count_nonzero(~ok))
            )
            needed = float(t[ready] if ready < fresh else t[-1])
            for link in links:
                if link.series is not None:
                    link.series.drop_before(needed)
        self._poses.parent = top
        for stamp, pose in zip(t[:ready][ok].tolist(), poses[ok].tolist(), strict=True):
            self._poses.add(stamp, pose[0], pose[1], pose[2])
        self._composed += ready
        self._trim_bottom()

    def _trim_bottom(self) -> None:
        # Keep the last sample: the next one is checked against it (time going backwards).
        cut = min(self._composed, len(self._bottom.t) - 1)
        if cut > 0:
            del self._bottom.t[:cut]
            del self._bottom.poses[:cut]
            self._composed -= cut

    # -- readings ------------------------------------------------------------------------

    def _arrive(self, topic: str, t: float, now: float) -> bool:
        latest = self._topics.get(topic, (-math.inf, now))[0]
        self._topics[topic] = (max(latest, t), now)
        return t >= self._last_released

    def range(self, msg: RangeMessage, *, now: float) -> None:
        """A ``sensor_msgs/Range`` (ultrasound; the caller skips INFRARED), arrived at ``now``."""
        if not self._arrive(msg.topic, msg.t, now):
            self.counts.drop("late (stamp before readings already mapped)")
            return
        # Many drivers send max_range, not REP 117's +inf, when nothing echoed.
        r = math.inf if msg.r >= msg.rmax else msg.r
        self._pending.append(_Pending(msg.t, msg.frame.strip("/") or msg.topic, r, now, msg))

    def cloud(self, topic: str, t: float, points: NDArray[np.float64], *, now: float) -> None:
        """A RosAria cloud of ``(N, 2)`` points in the robot frame, arrived at ``now``.

        Raises
        ------
        BagFormatError
            More points than the rig has sensors.
        """
        late = not self._arrive(topic, t, now)
        before = self._clouds.stale
        index, ranges = self._clouds.readings(points, where=f"t = {t:.3f} s on {topic}")
        self.counts.stale_repeats += self._clouds.stale - before
        if late:
            self.counts.drop("late (stamp before readings already mapped)", len(index))
            return
        names = self._cloud_rig.sensors
        self._pending += [
            _Pending(t, names[k].name, r, now, k) for k, r in zip(index, ranges, strict=True)
        ]

    @property
    def absent(self) -> int:
        """Cloud points at (0, 0): transducers that reported nothing."""
        return self._clouds.absent

    def _mount(self, item: _Pending) -> SensorMount | None:
        if isinstance(item.mount, int):
            return self._cloud_rig.sensors[item.mount]
        if item.name not in self._mounts:
            m = item.mount
            try:
                self._mounts[item.name] = range_mount(
                    self._static,
                    (m.frame.strip("/"), m.topic, m.fov, m.rmin, m.rmax),
                    self.options.rig,
                    self._robot,
                )
            except BagFormatError:
                self._unplaced.add(item.name)
                return None
        return self._mounts[item.name]

    def _ready(self, now: float, final: bool) -> list[_Pending]:
        """The waiting readings that can be mapped now, in stamp order (ties by sensor)."""
        if final or len(self._pending) > _MAX_PENDING:
            horizon = math.inf
        else:
            posed = self._poses.t[-1] if self._poses.t else -math.inf
            talking = [
                stamp
                for stamp, arrived in self._topics.values()
                if now - arrived <= self.options.wait
            ]
            horizon = min(posed, *talking) if talking else posed
        ready: list[_Pending] = []
        waiting: list[_Pending] = []
        for item in self._pending:
            due = item.t <= horizon or now - item.arrived > self.options.wait
            (ready if due else waiting).append(item)
        self._pending = waiting
        ready.sort(key=lambda item: (item.t, item.name))
        return ready

    def release(self, now: float, *, final: bool = False) -> ReadingBatch | None:
        """The readings ready at wall time ``now`` (all of them if ``final``), or None.

        Returns
        -------
        ReadingBatch or None
            Map-frame readings in stamp order with their times and per-reading sonar models,
            for ``grid.update_many`` (:meth:`ReadingBatch.apply_to`).
        """
        self._carry_up(final)
        ready = self._ready(now, final)
        mounts: list[SensorMount] = []
        index: dict[str, int] = {}
        t: list[float] = []
        sensor: list[int] = []
        r: list[float] = []
        self.counts.waits.extend(now - item.arrived for item in ready)
        for item in ready:
            mount = self._mount(item)
            if mount is None:
                self.counts.drop(f"no pose for sensor frame {item.name!r}")
                continue
            if mount.name not in index:
                index[mount.name] = len(mounts)
                mounts.append(mount)
            t.append(item.t)
            sensor.append(index[mount.name])
            r.append(item.r)
        if not t:
            return None
        self._last_released = max(self._last_released, t[-1])
        rig = Rig(name="live", sensors=tuple(mounts))
        readings, ok = readings_in_stamp_order(
            np.array(t),
            np.array(sensor, dtype=np.int64),
            np.array(r),
            rig,
            self._poses,
            self.options.time_tolerance,
        )
        self.counts.no_pose += int(np.count_nonzero(~ok))
        self.counts.released += len(readings)
        if self._poses.t:
            self._poses.drop_before(self._last_released)
        if not len(readings):
            return None
        assert readings.sensor is not None
        models = [self._model(mounts[rig.index(str(n))]) for n in readings.sensor]
        return ReadingBatch(
            x=readings.x,
            y=readings.y,
            theta=readings.theta,
            r=readings.r,
            t=readings.t,
            models=models,
        )

    def _model(self, mount: SensorMount) -> SonarModel:
        if mount.name not in self._models:
            self._models[mount.name] = mount.sonar_model(self.sonar)
        return self._models[mount.name]
