"""Run a rig along a trajectory through a world: readings as a robot logs them, and the truth.

:func:`simulate` plans the readings (:mod:`respgrid.sim.motion`), finds each one's first
echo (:mod:`respgrid.sim.kernel`), then adds what the electronics add: Gaussian range noise,
spurious short readings and rounding. The sensor poses of :attr:`SimRun.readings` come from
drifting odometry, as in a robot's log; :attr:`SimRun.true_readings` holds the same ranges at
the true poses.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.core.grid import GridSpec, wrap_angle
from respgrid.errors import ConfigError
from respgrid.io.readings import Readings
from respgrid.io.rigs import Rig, load_rig, sensor_poses
from respgrid.sim.kernel import CAUSES, NO_ECHO, SPURIOUS, all_paths, trace_readings
from respgrid.sim.motion import OdometryModel, Trajectory, odometry_poses
from respgrid.sim.physics import EchoModel
from respgrid.sim.truth import Truth, default_spec, ground_truth
from respgrid.sim.world import World, load_world

__all__ = ["Echoes", "Progress", "SimRun", "echo_paths", "first_echoes", "simulate"]

Progress = Callable[[int, int], None]
_CHUNK = 25_000  # readings per kernel call, so that progress can be reported


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class SimRun:
    """The outcome of :func:`simulate`.

    Attributes
    ----------
    readings : Readings
        Logged readings: sensor poses from odometry (map frame), noisy ranges (``inf`` for no
        echo), ``t``, ``sensor`` names and ``cause`` strings (:data:`CAUSES`).
    true_readings : Readings
        The same ranges and causes at the true sensor poses.
    robot_true, robot_odom : arrays, shape (N, 3)
        True and odometry ``robot2map`` poses per reading.
    sensor_index : array of int, shape (N,)
        Index of each reading's sensor in ``rig.sensors``.
    echo_range, level : arrays, shape (N,)
        Noise-free first-echo range (m, ``inf`` for none) and its level over threshold (dB).
    target, legs : arrays of int, shape (N,)
        Segment or point index of the echo's last target (-1 none), and reflection points on
        its path.
    """

    world: World
    rig: Rig
    echo: EchoModel
    readings: Readings
    true_readings: Readings
    robot_true: NDArray[np.float64]
    robot_odom: NDArray[np.float64]
    sensor_index: NDArray[np.int64]
    echo_range: NDArray[np.float64]
    level: NDArray[np.float64]
    target: NDArray[np.int64]
    legs: NDArray[np.int64]

    def __len__(self) -> int:
        return len(self.readings)

    def cause_counts(self) -> dict[str, int]:
        """Readings per cause, in the order of :data:`CAUSES`."""
        causes = self.readings.cause
        assert causes is not None
        return {c: int(np.count_nonzero(causes == c)) for c in CAUSES}

    def truth(self, spec: GridSpec | None = None) -> Truth:
        """The ground truth on ``spec`` (default: the world's bounds at 4 cm, the paper's cells)."""
        return ground_truth(
            self.world, spec if spec is not None else default_spec(self.world), self
        )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Echoes:
    """Noise-free first echoes: ``range`` (m, ``inf`` for none), ``level`` (dB over
    threshold), ``cause`` names and ``legs`` (reflection points on the path)."""

    range: NDArray[np.float64]
    level: NDArray[np.float64]
    cause: NDArray[np.str_]
    legs: NDArray[np.int64]


def first_echoes(
    world: World, x: ArrayLike, y: ArrayLike, theta: ArrayLike, *, echo: EchoModel | None = None
) -> Echoes:
    """The noise-free first echo of readings from sensor poses (map frame, m and rad).

    Uses the echo model's blanking and maximum range; no noise, spurious readings or
    rounding are added (those come from :func:`simulate`).

    Examples
    --------
    >>> import math
    >>> from respgrid.sim import Polyline
    >>> wall = World(name="wall", polylines=(Polyline(name="w", points=[[-9, 2], [9, 2]]),))
    >>> e = first_echoes(wall, [0.0], [0.0], [math.pi / 2], echo=EchoModel.ideal())
    >>> float(e.range[0]), str(e.cause[0])
    (2.0, 'plane')
    """
    model = echo if echo is not None else EchoModel.paper()
    sx, sy, sth = (np.atleast_1d(np.asarray(v, dtype=np.float64)) for v in (x, y, theta))
    poses = np.column_stack(np.broadcast_arrays(sx, sy, sth))
    limits = np.tile([model.blanking, model.max_range], (poses.shape[0], 1))
    out = trace_readings(world.geometry, model.kernel_params(), poses, limits)
    return Echoes(
        range=np.asarray(out["range"], dtype=np.float64),
        level=np.asarray(out["level"], dtype=np.float64),
        cause=np.array(CAUSES)[np.asarray(out["cause"], dtype=np.int64)],
        legs=np.asarray(out["order"], dtype=np.int64),
    )


def echo_paths(
    world: World, x: float, y: float, theta: float, *, echo: EchoModel | None = None
) -> dict[str, NDArray[np.generic]]:
    """Every echo path of one reading that is heard and unobstructed, nearest first.

    Returns arrays ``half_path`` (m), ``range`` (apparent, m), ``level`` (dB), ``cause``
    (names) and ``legs``. With ``EchoModel(side_lobes="omni", margin_db=...)`` high enough,
    these are the image-source paths of the world seen from ``(x, y)``.

    Examples
    --------
    >>> import math
    >>> from respgrid.sim import load_world
    >>> paths = echo_paths(load_world("mirror-hallway"), 4.0, 0.9, math.pi / 2)
    >>> [str(c) for c in paths["cause"][:2]], round(float(paths["half_path"][0]), 3)
    (['plane', 'ghost'], 0.9)
    """
    model = echo if echo is not None else EchoModel.paper()
    out = all_paths(
        world.geometry, model.kernel_params(), (x, y, theta), (model.blanking, model.max_range)
    )
    rng = np.asarray(out["range"], dtype=np.float64)
    keep = (
        np.asarray(out["clear"], dtype=bool)
        & (np.asarray(out["level"], dtype=np.float64) > 0.0)
        & (np.asarray(out["cause"]) >= 0)
        & (rng >= model.blanking)
        & (rng <= model.max_range)
    )
    order = np.argsort(rng[keep], kind="stable")
    result = {key: np.asarray(value)[keep][order] for key, value in out.items() if key != "clear"}
    result["cause"] = np.array(CAUSES)[np.asarray(result["cause"], dtype=np.int64)]
    return result


def _as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    if isinstance(rng, np.random.Generator):
        return rng
    if isinstance(rng, (int, np.integer)) and rng < 0:
        raise ConfigError(f"the random seed must be an integer >= 0 (got {rng})")
    return np.random.default_rng(rng)


def _limits(rig: Rig, sensor: NDArray[np.int64], echo: EchoModel) -> NDArray[np.float64]:
    # The rig's range limits (from its log profile) narrow the physical ones, never widen them.
    blank = np.array([max(echo.blanking, s.min_range) for s in rig.sensors])
    far = np.array([min(echo.max_range, s.max_range) for s in rig.sensors])
    return np.column_stack([blank[sensor], far[sensor]])


def _electronics(
    echo_range: NDArray[np.float64],
    cause: NDArray[np.int64],
    limits: NDArray[np.float64],
    echo: EchoModel,
    rng: np.random.Generator,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Noise, spurious short readings and rounding on top of the noise-free ranges."""
    n = echo_range.shape[0]
    gauss = rng.standard_normal(n)
    spur_draw = rng.random(n)
    spur_pos = rng.random(n)
    heard = np.isfinite(echo_range)
    base = np.where(heard, echo_range, 0.0)
    r = base + gauss * (echo.noise_floor + echo.noise_fraction * base)
    blank, far = limits[:, 0], limits[:, 1]
    spurious = spur_draw < echo.spurious_rate
    upper = np.where(heard, np.minimum(base, far), far)
    r = np.where(spurious, blank + spur_pos * (upper - blank), r)
    if echo.quantum > 0.0:
        r = np.round(r / echo.quantum) * echo.quantum
    r = np.maximum(r, blank)
    cause = np.where(spurious, SPURIOUS, cause)
    lost = (~heard & ~spurious) | (r >= far)
    r = np.where(lost, np.inf, r)
    cause = np.where(lost, NO_ECHO, cause)
    return r, cause


def simulate(
    world: World | str | Path,
    rig: Rig | str | None = None,
    *,
    trajectory: Trajectory | None = None,
    echo: EchoModel | None = None,
    odometry: OdometryModel | None = None,
    rng: np.random.Generator | int | None = 0,
    progress: Progress | None = None,
) -> SimRun:
    """Simulate a rig's readings along a trajectory through a world.

    Parameters
    ----------
    world : World or str or Path
        A world, or a name or path for :func:`respgrid.sim.load_world`.
    rig : Rig or str, optional
        A rig, or a name or path for :func:`respgrid.io.rigs.load_rig`; default the world's
        robot rig (``rotating`` if it names none).
    trajectory : Trajectory, optional
        Default: the world's robot path (stops with one sweep each).
    echo : EchoModel, optional
        The sensor physics; default :meth:`EchoModel.paper` (``multipath_order`` 0 turns
        multipath off).
    odometry : OdometryModel, optional
        Default ``OdometryModel()``; :meth:`OdometryModel.perfect` logs the true poses.
    rng : Generator or int or None
        Seed or generator: the same seed gives the same run.
    progress : callable, optional
        Called as ``progress(done, total)`` after each block of readings.

    Returns
    -------
    SimRun

    Examples
    --------
    >>> run = simulate("paper-lab", rng=0)
    >>> len(run.readings)
    1440
    """
    w = world if isinstance(world, World) else load_world(world)
    if rig is None:
        rig = w.path.rig if w.path is not None else "rotating"
    rig_obj = rig if isinstance(rig, Rig) else load_rig(rig)
    if trajectory is None:
        if w.path is None:
            raise ConfigError(f"world {w.name!r} has no [robot] path; pass a trajectory")
        trajectory = Trajectory.from_path(w.path)
    echo = echo if echo is not None else EchoModel.paper()
    odometry = odometry if odometry is not None else OdometryModel()
    odo_rng, noise_rng = _as_rng(rng).spawn(2)
    plan = trajectory.plan(rig_obj)
    robot_odom = odometry_poses(plan.robot2map, odometry, odo_rng)
    tx, ty, tth = sensor_poses(plan.robot2map, plan.sensor, rig_obj, plan.head_angle)
    ox, oy, oth = sensor_poses(robot_odom, plan.sensor, rig_obj, plan.head_angle)
    limits = _limits(rig_obj, plan.sensor, echo)
    poses = np.column_stack([tx, ty, tth])
    params = echo.kernel_params()
    geometry = w.geometry
    n = len(plan)
    parts: dict[str, list[NDArray[np.generic]]] = {}
    for start in range(0, max(n, 1), _CHUNK):
        stop = min(n, start + _CHUNK)
        out = trace_readings(geometry, params, poses[start:stop], limits[start:stop])
        for key, value in out.items():
            parts.setdefault(key, []).append(value)
        if progress is not None:
            progress(stop, n)
    # each key keeps its kernel's dtype (float64 ranges, int64 causes); numpy's stubs type
    # a concatenation of a list as a generic array
    traced: dict[str, NDArray[Any]] = {k: np.concatenate(v) for k, v in parts.items()}
    r, cause = _electronics(traced["range"], traced["cause"], limits, echo, noise_rng)
    names = np.array([s.name for s in rig_obj.sensors])[plan.sensor]
    cause_names = np.array(CAUSES)[cause]
    logged = Readings(
        x=ox, y=oy, theta=wrap_angle(oth), r=r, t=plan.t, sensor=names, cause=cause_names
    )
    true = Readings(
        x=tx, y=ty, theta=wrap_angle(tth), r=r, t=plan.t, sensor=names, cause=cause_names
    )
    return SimRun(
        world=w,
        rig=rig_obj,
        echo=echo,
        readings=logged,
        true_readings=true,
        robot_true=plan.robot2map,
        robot_odom=robot_odom,
        sensor_index=plan.sensor,
        echo_range=traced["range"],
        level=traced["level"],
        target=traced["target"],
        legs=traced["order"],
    )
