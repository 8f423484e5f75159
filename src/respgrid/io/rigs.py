"""Rigs: where each sonar sits on the robot, and robot poses to map-frame readings.

A rig file is TOML::

    name = "my-robot"            # optional, defaults to the file's stem

    [[sensor]]
    name = "front"               # optional, defaults to "s<index>"
    x = 0.166                    # metres, robot frame (x forward, y left)
    y = 0.027
    yaw_deg = 10.0               # beam axis, degrees counter-clockwise from the robot's x axis
    beam_width_deg = 20.0        # optional, default 20
    min_range = 0.1              # optional, metres, default 0.1
    max_range = 5.0              # optional, metres, default 10
    rotating = false             # optional: a pivoting head whose per-reading angle adds to yaw
    steps = 48                   # optional, rotating heads only: readings per full turn

Built-in rigs: ``p3dx`` (Pioneer 3-DX, 16 sonars, geometry of ARIA's p3dx profile) and
``rotating`` (the paper's single pivoting sensor at the robot's centre, 48 steps of 7.5 deg).

Frames follow the package conventions: ``sensor2robot`` is a sensor's mounting pose,
``robot2map`` a robot pose, and :func:`sensor_poses` composes them into ``sensor2map``.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.core.sonar import SonarModel
from respgrid.errors import RespgridError, RigFormatError
from respgrid.io.readings import Readings

__all__ = [
    "BUILTIN_RIGS",
    "Rig",
    "SensorMount",
    "load_rig",
    "parse_toml",
    "readings_from_robot_poses",
    "rig_from_dict",
    "rig_from_toml",
    "rig_to_toml",
    "sensor_poses",
]


@dataclass(frozen=True, slots=True, kw_only=True)
class SensorMount:
    """One sonar's mounting (``sensor2robot``) and its beam and range limits.

    Parameters
    ----------
    name : str
        Identifier, unique within its rig.
    x, y : float
        Transducer position in the robot frame, metres.
    yaw : float
        Beam axis in the robot frame, radians counter-clockwise from the robot's x axis.
    beam_width, min_range, max_range : float
        As in :class:`respgrid.SonarModel` (radians, metres).
    rotating : bool
        A pivoting head: each reading's head angle is added to ``yaw``.
    steps : int
        Readings per full turn of a rotating head (0 for a fixed sensor).
    """

    name: str
    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0
    beam_width: float = math.radians(20.0)
    min_range: float = 0.1
    max_range: float = 10.0
    rotating: bool = False
    steps: int = 0

    def __post_init__(self) -> None:
        where = f"sensor {self.name!r}"
        if not self.name:
            raise RigFormatError("sensor name must not be empty")
        for field in ("x", "y", "yaw"):
            value = getattr(self, field)
            if not math.isfinite(value):
                raise RigFormatError(f"{where}: {field} must be finite (got {value})")
        if not 0.0 < self.beam_width < math.pi:
            raise RigFormatError(
                f"{where}: beam width must be in (0, 180) degrees "
                f"(got {math.degrees(self.beam_width):g})"
            )
        if not (0.0 <= self.min_range < self.max_range and math.isfinite(self.max_range)):
            raise RigFormatError(
                f"{where}: need 0 <= min_range < max_range < inf "
                f"(got {self.min_range} and {self.max_range} m)"
            )
        if self.steps < 0 or (self.steps > 0 and not self.rotating):
            raise RigFormatError(f"{where}: steps must be 0 for a fixed sensor (got {self.steps})")
        if self.rotating and self.steps < 1:
            raise RigFormatError(f"{where}: a rotating head needs steps >= 1 (got {self.steps})")

    def sonar_model(self, base: SonarModel | None = None) -> SonarModel:
        """A :class:`SonarModel` with this sensor's beam and ranges, other fields from ``base``."""
        base = base if base is not None else SonarModel()
        return replace(
            base, beam_width=self.beam_width, min_range=self.min_range, max_range=self.max_range
        )


@dataclass(frozen=True, slots=True, kw_only=True)
class Rig:
    """A named set of sonar mounts, indexed by position in :attr:`sensors`."""

    name: str
    sensors: tuple[SensorMount, ...]

    def __post_init__(self) -> None:
        if not self.sensors:
            raise RigFormatError(f"rig {self.name!r} has no sensors")
        names = [s.name for s in self.sensors]
        duplicated = sorted({n for n in names if names.count(n) > 1})
        if duplicated:
            raise RigFormatError(f"rig {self.name!r}: duplicate sensor names {duplicated}")

    def index(self, name: str) -> int:
        """Position of the sensor called ``name``."""
        for i, sensor in enumerate(self.sensors):
            if sensor.name == name:
                return i
        valid = ", ".join(s.name for s in self.sensors)
        raise RigFormatError(f"rig {self.name!r} has no sensor {name!r}; it has: {valid}")


def _p3dx() -> Rig:
    # ARIA's p3dx parameter file: (x mm, y mm, heading deg), front ring then rear ring.
    table = [
        (69, 136, 90),
        (114, 119, 50),
        (148, 78, 30),
        (166, 27, 10),
        (166, -27, -10),
        (148, -78, -30),
        (114, -119, -50),
        (69, -136, -90),
        (-157, -136, -90),
        (-203, -119, -130),
        (-237, -78, -150),
        (-255, -27, -170),
        (-255, 27, 170),
        (-237, 78, 150),
        (-203, 119, 130),
        (-157, 136, 90),
    ]
    sensors = tuple(
        SensorMount(
            name=f"s{i}",
            x=x_mm / 1000.0,
            y=y_mm / 1000.0,
            yaw=math.radians(yaw_deg),
            min_range=0.1,
            max_range=5.0,
        )
        for i, (x_mm, y_mm, yaw_deg) in enumerate(table)
    )
    return Rig(name="p3dx", sensors=sensors)


def _rotating() -> Rig:
    # Section 5: one pivoting Polaroid head, 360 degrees in 7.5 degree steps.
    head = SensorMount(name="head", rotating=True, steps=48, min_range=0.1, max_range=10.0)
    return Rig(name="rotating", sensors=(head,))


BUILTIN_RIGS: dict[str, Rig] = {"p3dx": _p3dx(), "rotating": _rotating()}

_FIELDS = {
    "name",
    "x",
    "y",
    "yaw_deg",
    "beam_width_deg",
    "min_range",
    "max_range",
    "rotating",
    "steps",
}


def _number(where: str, table: dict[str, Any], key: str, default: float) -> float:
    value = table.get(key, default)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise RigFormatError(f"{where}: {key} must be a number (got {value!r})")
    return float(value)


_TOML_AT = re.compile(r"^(.*) \(at line (\d+), column (\d+)\)$")


def parse_toml(text: str, *, source: str, error: type[RespgridError]) -> dict[str, Any]:
    """Parse TOML text; a syntax error becomes ``error("source:line: not valid TOML: ...")``.

    Shared by the TOML readers of :mod:`respgrid.io` (rigs, log specs).
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        match = _TOML_AT.match(str(exc))
        if match is None:
            raise error(f"{source}: not valid TOML: {exc}") from None
        what, line, column = match.groups()
        raise error(f"{source}:{line}: not valid TOML: {what} (column {column})") from None


def rig_from_dict(data: dict[str, Any], *, source: str = "<rig>") -> Rig:
    """Build a rig from parsed TOML (``name`` and a ``sensor`` list of tables).

    Used by :func:`rig_from_toml` and by log specs that hold their rig inline.
    """
    unknown_top = sorted(set(data) - {"name", "sensor"})
    if unknown_top:
        raise RigFormatError(
            f"{source}: unknown keys {unknown_top}; expected 'name' and [[sensor]]"
        )
    tables = data.get("sensor")
    if not isinstance(tables, list) or not tables:
        raise RigFormatError(f"{source}: expected at least one [[sensor]] table")
    sensors = []
    for i, table in enumerate(tables):
        if not isinstance(table, dict):
            raise RigFormatError(f"{source}: sensor {i} must be a table (got {table!r})")
        where = f"{source}: sensor {i} ({table.get('name', f's{i}')!r})"
        unknown = sorted(set(table) - _FIELDS)
        if unknown:
            raise RigFormatError(f"{where}: unknown keys {unknown}; valid: {sorted(_FIELDS)}")
        rotating = table.get("rotating", False)
        steps = table.get("steps", 48 if rotating else 0)
        if not isinstance(rotating, bool):
            raise RigFormatError(f"{where}: rotating must be true or false (got {rotating!r})")
        if isinstance(steps, bool) or not isinstance(steps, int):
            raise RigFormatError(f"{where}: steps must be an integer (got {steps!r})")
        name = table.get("name", f"s{i}")
        if not isinstance(name, str):
            raise RigFormatError(f"{where}: name must be a string (got {name!r})")
        try:
            sensors.append(
                SensorMount(
                    name=name,
                    x=_number(where, table, "x", 0.0),
                    y=_number(where, table, "y", 0.0),
                    yaw=math.radians(_number(where, table, "yaw_deg", 0.0)),
                    beam_width=math.radians(_number(where, table, "beam_width_deg", 20.0)),
                    min_range=_number(where, table, "min_range", 0.1),
                    max_range=_number(where, table, "max_range", 10.0),
                    rotating=rotating,
                    steps=steps,
                )
            )
        except RigFormatError as exc:
            raise RigFormatError(f"{source}: {exc}") from None
    name = data.get("name", Path(source).stem)
    try:
        return Rig(name=str(name), sensors=tuple(sensors))
    except RigFormatError as exc:
        raise RigFormatError(f"{source}: {exc}") from None


def rig_from_toml(text: str, *, source: str = "<rig>") -> Rig:
    """Parse a rig from TOML text; errors name ``source`` (with the line for syntax errors)
    and the sensor.

    Examples
    --------
    >>> rig = rig_from_toml('[[sensor]]\\nx = 0.1\\nyaw_deg = 90', source="r.toml")
    >>> rig.name, rig.sensors[0].name, round(rig.sensors[0].yaw, 4)
    ('r', 's0', 1.5708)
    """
    return rig_from_dict(parse_toml(text, source=source, error=RigFormatError), source=source)


def rig_to_toml(rig: Rig) -> str:
    """TOML text that :func:`rig_from_toml` reads back to an equal rig (up to float rounding)."""
    lines = [f"name = {rig.name!r}".replace("'", '"'), ""]
    for s in rig.sensors:
        lines += [
            "[[sensor]]",
            f'name = "{s.name}"',
            f"x = {s.x!r}",
            f"y = {s.y!r}",
            f"yaw_deg = {math.degrees(s.yaw)!r}",
            f"beam_width_deg = {math.degrees(s.beam_width)!r}",
            f"min_range = {s.min_range!r}",
            f"max_range = {s.max_range!r}",
            f"rotating = {'true' if s.rotating else 'false'}",
            f"steps = {s.steps}",
            "",
        ]
    return "\n".join(lines)


def load_rig(name_or_path: str | Path) -> Rig:
    """A built-in rig by name (``p3dx``, ``rotating``) or a rig TOML file by path."""
    key = str(name_or_path)
    if key in BUILTIN_RIGS:
        return BUILTIN_RIGS[key]
    path = Path(name_or_path)
    if not path.is_file():
        valid = ", ".join(sorted(BUILTIN_RIGS))
        raise RigFormatError(f"no rig {key!r}: not a built-in rig ({valid}) nor a file")
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RigFormatError(f"{path}: cannot read rig file: {exc}") from None
    return rig_from_toml(text, source=str(path))


def sensor_poses(
    robot2map: ArrayLike,
    sensor: ArrayLike,
    rig: Rig,
    head_angle: ArrayLike | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Compose robot poses with sensor mounts: the map-frame ``(x, y, theta)`` of each reading.

    Parameters
    ----------
    robot2map : array, shape (N, 3)
        Robot pose ``(x, y, yaw)`` per reading, metres and radians, map frame.
    sensor : array of int, shape (N,)
        Index into ``rig.sensors`` per reading.
    rig : Rig
        The mounts.
    head_angle : array, shape (N,), optional
        Head angle (rad) of rotating sensors, added to their mounting yaw; ignored (may be
        anything) for fixed sensors. Required when the rig has a rotating sensor.

    Returns
    -------
    x, y, theta : arrays of shape (N,)
        ``sensor2map``: transducer position and beam axis, map frame (theta not wrapped).

    Examples
    --------
    >>> rig = BUILTIN_RIGS["p3dx"]
    >>> x, y, th = sensor_poses([[1.0, 2.0, math.pi / 2]], [3], rig)
    >>> round(float(x[0]), 3), round(float(y[0]), 3), round(math.degrees(float(th[0])), 1)
    (0.973, 2.166, 100.0)
    """
    poses = np.asarray(robot2map, dtype=np.float64).reshape(-1, 3)
    index = np.asarray(sensor, dtype=np.int64).reshape(-1)
    if index.shape[0] != poses.shape[0]:
        raise RigFormatError(
            f"got {poses.shape[0]} robot poses but {index.shape[0]} sensor indices"
        )
    if index.size and (index.min() < 0 or index.max() >= len(rig.sensors)):
        raise RigFormatError(
            f"sensor index out of range for rig {rig.name!r} with {len(rig.sensors)} sensors"
        )
    mx = np.array([s.x for s in rig.sensors])[index]
    my = np.array([s.y for s in rig.sensors])[index]
    myaw = np.array([s.yaw for s in rig.sensors])[index]
    rotating = np.array([s.rotating for s in rig.sensors], dtype=bool)[index]
    if rotating.any():
        if head_angle is None:
            raise RigFormatError(f"rig {rig.name!r} has a rotating head: head_angle is required")
        head = np.asarray(head_angle, dtype=np.float64).reshape(-1)
        if head.shape[0] != poses.shape[0]:
            raise RigFormatError(f"got {poses.shape[0]} poses but {head.shape[0]} head angles")
        myaw = myaw + np.where(rotating, head, 0.0)
    c = np.cos(poses[:, 2])
    s = np.sin(poses[:, 2])
    x = poses[:, 0] + c * mx - s * my
    y = poses[:, 1] + s * mx + c * my
    theta = poses[:, 2] + myaw
    return x, y, theta


def readings_from_robot_poses(
    robot2map: ArrayLike,
    sensor: ArrayLike,
    r: ArrayLike,
    rig: Rig,
    *,
    t: ArrayLike | None = None,
    head_angle: ArrayLike | None = None,
) -> Readings:
    """Robot poses, sensor indices and ranges to map-frame :class:`Readings`.

    The one place where a robot pose (``robot2map``) and a mount (``sensor2robot``) become a
    reading's ``sensor2map`` pose (by :func:`sensor_poses`); every log reader goes through it.

    Parameters
    ----------
    robot2map : array, shape (N, 3)
        Robot ``(x, y, yaw)`` per reading, metres and radians, map frame.
    sensor : array of int, shape (N,)
        Index into ``rig.sensors``.
    r : array, shape (N,)
        Ranges in metres (``inf`` no echo, ``-inf`` too close, NaN invalid).
    rig : Rig
        The mounts.
    t : array, shape (N,), optional
        Reading times, seconds.
    head_angle : array, shape (N,), optional
        Head angles of rotating sensors, radians.

    Returns
    -------
    Readings
        With ``sensor`` holding the sensor names.

    Examples
    --------
    >>> rig = BUILTIN_RIGS["p3dx"]
    >>> rd = readings_from_robot_poses([[0.0, 0.0, 0.0]], [0], [1.5], rig)
    >>> float(rd.x[0]), float(rd.y[0]), round(float(rd.theta[0]), 4), str(rd.sensor[0])
    (0.069, 0.136, 1.5708, 's0')
    """
    index = np.asarray(sensor, dtype=np.int64).reshape(-1)
    x, y, theta = sensor_poses(robot2map, index, rig, head_angle)
    ranges = np.asarray(r, dtype=np.float64).reshape(-1)
    if ranges.shape != x.shape:
        raise RigFormatError(f"got {x.shape[0]} robot poses but {ranges.shape[0]} ranges")
    names = np.array([s.name for s in rig.sensors], dtype=np.str_)[index]
    times = None if t is None else np.asarray(t, dtype=np.float64).reshape(-1)
    return Readings(x=x, y=y, theta=theta, r=ranges, t=times, sensor=names)
