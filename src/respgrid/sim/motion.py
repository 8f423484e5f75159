"""Robot motion for the simulator: trajectories from waypoints, and odometry that drifts.

A :class:`Trajectory` turns waypoints into the robot pose (``robot2map``), sensor index and
head angle of every reading, as the rig fires. In ``"stops"`` mode (the paper's) the robot
stops ``sweeps`` times, evenly spaced along the path, and the rig fires one full cycle at
each stop (a rotating head one full turn); in ``"continuous"`` mode the robot moves at
``speed`` and the rig cycles without pause. The robot faces along the path.

An :class:`OdometryModel` perturbs the motion between consecutive readings in the
rotate-translate-rotate form of odometry motion models (random errors proportional to the
motion, plus a systematic scale error and heading drift), and integrates it from the true
start pose: the result is what a robot's log would hold.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.core.memory import require_memory
from respgrid.errors import ConfigError
from respgrid.io.rigs import Rig
from respgrid.sim.world import RobotPath

__all__ = ["MotionMode", "OdometryModel", "Plan", "Trajectory", "odometry_poses"]


# Peak bytes a simulated reading takes (plan, echoes, readings), for the memory check.
_BYTES_PER_READING = 512


class MotionMode(enum.StrEnum):
    """How the robot moves while the rig fires."""

    STOPS = "stops"
    CONTINUOUS = "continuous"


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Plan:
    """Per-reading robot poses ``(N, 3)``, times ``(N,)`` (s), sensor indices and head angles."""

    t: NDArray[np.float64]
    robot2map: NDArray[np.float64]
    sensor: NDArray[np.int64]
    head_angle: NDArray[np.float64]

    def __len__(self) -> int:
        return len(self.t)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Trajectory:
    """Waypoints and how the robot follows them.

    Parameters
    ----------
    waypoints : array, shape (K, 2)
        Path vertices, metres, map frame; K >= 1 (a single point: the robot stays there).
    speed : float
        m/s along the path (0.2).
    mode : MotionMode or str
        ``"stops"`` (default) or ``"continuous"``.
    sweeps : int or None
        Stops mode: number of stops (default 30). Continuous mode: number of rig cycles,
        spread evenly over the path (default: a reading every ``reading_interval``).
    reading_interval : float
        Seconds between consecutive readings (0.05).

    Examples
    --------
    >>> from respgrid.io.rigs import BUILTIN_RIGS
    >>> plan = Trajectory(waypoints=[[0, 0], [1, 0]], sweeps=3).plan(BUILTIN_RIGS["rotating"])
    >>> len(plan), plan.robot2map[48].tolist()
    (144, [0.5, 0.0, 0.0])
    """

    waypoints: NDArray[np.float64]
    speed: float = 0.2
    mode: MotionMode | str = MotionMode.STOPS
    sweeps: int | None = None
    reading_interval: float = 0.05

    def __post_init__(self) -> None:
        pts = np.asarray(self.waypoints, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 2 or pts.shape[0] < 1 or not np.isfinite(pts).all():
            raise ConfigError(
                f"trajectory: waypoints must be finite [x, y] pairs (got shape {pts.shape})"
            )
        pts.setflags(write=False)
        object.__setattr__(self, "waypoints", pts)
        try:
            object.__setattr__(self, "mode", MotionMode(self.mode))
        except ValueError:
            raise ConfigError(
                f"trajectory: mode must be 'stops' or 'continuous' (got {self.mode!r})"
            ) from None
        if not (math.isfinite(self.speed) and self.speed > 0.0):
            raise ConfigError(f"trajectory: speed must be > 0 m/s (got {self.speed})")
        if not (math.isfinite(self.reading_interval) and self.reading_interval > 0.0):
            raise ConfigError(
                f"trajectory: reading_interval must be > 0 s (got {self.reading_interval})"
            )
        if self.sweeps is not None and (isinstance(self.sweeps, bool) or self.sweeps < 1):
            raise ConfigError(f"trajectory: sweeps must be >= 1 (got {self.sweeps!r})")

    @classmethod
    def from_path(cls, path: RobotPath, *, sweeps: int | None = None) -> Trajectory:
        """A world's default run (:class:`respgrid.sim.world.RobotPath`), optionally with
        another number of sweeps."""
        return cls(
            waypoints=path.waypoints,
            speed=path.speed,
            mode=path.mode,
            sweeps=sweeps if sweeps is not None else path.sweeps,
            reading_interval=path.reading_interval,
        )

    @property
    def length(self) -> float:
        """Path length, metres."""
        return float(np.hypot(*np.diff(self.waypoints, axis=0).T).sum())

    def pose_at(self, s: ArrayLike) -> NDArray[np.float64]:
        """Robot poses ``(M, 3)`` at arc lengths ``s`` (m) along the path, facing along it."""
        arc = np.atleast_1d(np.asarray(s, dtype=np.float64))
        pts = self.waypoints
        if pts.shape[0] == 1:
            return np.column_stack(
                [np.full(arc.size, pts[0, 0]), np.full(arc.size, pts[0, 1]), np.zeros(arc.size)]
            )
        steps = np.diff(pts, axis=0)
        lengths = np.hypot(steps[:, 0], steps[:, 1])
        keep = lengths > 0
        steps, lengths, starts = steps[keep], lengths[keep], pts[:-1][keep]
        cum = np.concatenate([[0.0], np.cumsum(lengths)])
        arc = np.clip(arc, 0.0, cum[-1])
        k = np.clip(np.searchsorted(cum, arc, side="right") - 1, 0, len(lengths) - 1)
        frac = (arc - cum[k]) / lengths[k]
        xy = starts[k] + frac[:, None] * steps[k]
        yaw = np.arctan2(steps[k, 1], steps[k, 0])
        return np.column_stack([xy, yaw])

    def plan(self, rig: Rig) -> Plan:
        """Poses, times, sensors and head angles of every reading the rig takes."""
        cycle_sensor: list[int] = []
        cycle_head: list[float] = []
        for i, mount in enumerate(rig.sensors):
            count = mount.steps if mount.rotating else 1
            for k in range(count):
                cycle_sensor.append(i)
                cycle_head.append(2.0 * math.pi * k / count if mount.rotating else 0.0)
        per_cycle = len(cycle_sensor)
        cycles_asked = self.sweeps if self.sweeps is not None else 30
        if self.mode == MotionMode.STOPS or self.sweeps is not None:
            # the plan, the echoes and the readings: a few hundred bytes per reading
            require_memory(
                float(cycles_asked) * per_cycle * _BYTES_PER_READING,
                f"{cycles_asked} sweeps of {per_cycle} readings",
                "use fewer sweeps (--sweeps, or the world's [robot] sweeps)",
            )
        sensors = np.array(cycle_sensor, dtype=np.int64)
        heads = np.array(cycle_head, dtype=np.float64)
        length = self.length
        dt = self.reading_interval
        if self.mode == MotionMode.STOPS:
            stops = self.sweeps if self.sweeps is not None else 30
            arc = np.linspace(0.0, length, stops) if stops > 1 else np.zeros(1)
            poses = np.repeat(self.pose_at(arc), per_cycle, axis=0)
            travel = np.concatenate([[0.0], np.diff(arc) / self.speed])
            start = np.cumsum(travel) + np.arange(stops) * per_cycle * dt
            t = (start[:, None] + np.arange(per_cycle)[None, :] * dt).reshape(-1)
            cycles = stops
        else:
            if self.sweeps is not None:
                # Spread the cycles over the whole path (reading_interval is then ignored).
                n = self.sweeps * per_cycle
                t = np.linspace(0.0, length / self.speed, n)
            else:
                n = max(per_cycle, math.floor(length / self.speed / dt) + 1)
                t = np.arange(n) * dt
            poses = self.pose_at(t * self.speed)
            cycles = -(-n // per_cycle)
        sensor = np.tile(sensors, cycles)[: len(t)]
        head = np.tile(heads, cycles)[: len(t)]
        return Plan(t=t, robot2map=poses, sensor=sensor, head_angle=head)


@dataclass(frozen=True, slots=True, kw_only=True)
class OdometryModel:
    """Odometry errors per unit of motion (rotate-translate-rotate model).

    Parameters
    ----------
    translation_noise : float
        Std of the translation error per metre translated (0.02: 2 %).
    rotation_noise : float
        Std of the rotation error per radian rotated (0.02).
    drift_noise : float
        Std of the heading error per metre translated, rad/m (0.01).
    scale_error : float
        Systematic fraction by which odometry over-reports distance (0.005).
    heading_bias : float
        Systematic heading drift, rad per metre translated (0.005, about 0.3 deg/m).
    """

    translation_noise: float = 0.02
    rotation_noise: float = 0.02
    drift_noise: float = 0.01
    scale_error: float = 0.005
    heading_bias: float = 0.005

    def __post_init__(self) -> None:
        for name in ("translation_noise", "rotation_noise", "drift_noise"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ConfigError(f"odometry: {name} must be finite and >= 0 (got {value})")
        for name in ("scale_error", "heading_bias"):
            value = getattr(self, name)
            if not (math.isfinite(value) and abs(value) < 1.0):
                raise ConfigError(f"odometry: {name} must be finite with |value| < 1 (got {value})")

    @classmethod
    def perfect(cls) -> OdometryModel:
        """Odometry equal to the truth."""
        return cls(
            translation_noise=0.0,
            rotation_noise=0.0,
            drift_noise=0.0,
            scale_error=0.0,
            heading_bias=0.0,
        )


def odometry_poses(
    true_robot2map: NDArray[np.float64], model: OdometryModel, rng: np.random.Generator
) -> NDArray[np.float64]:
    """The poses ``(N, 3)`` drifting odometry reports for true poses ``(N, 3)``.

    Starts at the true first pose; between readings the true motion is decomposed into
    ``rot1, trans, rot2``, perturbed, and integrated.
    """
    poses = np.asarray(true_robot2map, dtype=np.float64)
    n = poses.shape[0]
    if n == 0:
        return poses.copy()
    d = np.diff(poses, axis=0)
    trans = np.hypot(d[:, 0], d[:, 1])
    moving = trans > 1e-12
    heading = np.where(moving, np.arctan2(d[:, 1], d[:, 0]), poses[:-1, 2])
    rot1 = np.where(moving, np.angle(np.exp(1j * (heading - poses[:-1, 2]))), 0.0)
    rot2 = np.angle(np.exp(1j * (d[:, 2] - rot1)))
    noise = rng.standard_normal((3, n - 1))
    m = model
    rot1_o = rot1 + noise[0] * (m.rotation_noise * np.abs(rot1) + 0.5 * m.drift_noise * trans)
    rot1_o += 0.5 * m.heading_bias * trans
    trans_o = trans * (1.0 + m.scale_error) + noise[1] * m.translation_noise * trans
    rot2_o = rot2 + noise[2] * (m.rotation_noise * np.abs(rot2) + 0.5 * m.drift_noise * trans)
    rot2_o += 0.5 * m.heading_bias * trans
    out = np.empty_like(poses)
    out[0] = poses[0]
    x, y, th = poses[0]
    for i in range(n - 1):
        th1 = th + rot1_o[i]
        x += trans_o[i] * math.cos(th1)
        y += trans_o[i] * math.sin(th1)
        th = th1 + rot2_o[i]
        out[i + 1] = (x, y, th)
    return out
