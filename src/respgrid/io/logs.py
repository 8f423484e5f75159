"""One entry point for every robot log respgrid reads: log specs, column logs, ROS bags.

:func:`read_log` decides by the path: a ``.toml`` file is a log spec
(:mod:`respgrid.io.textlog`); a ``.bag``, ``.db3``, ``.mcap`` file or a folder with a
``metadata.yaml`` is a ROS bag (:mod:`respgrid.io.rosbag`); any other file is a column log
described by :class:`LogOptions` (the default layout of
:meth:`respgrid.io.logspec.LogSpec.from_options`), which then needs a rig.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from pathlib import Path

from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, LogFormatError
from respgrid.io.bagwindow import BagWindow, read_bag_window
from respgrid.io.logspec import LogSpec, Units, read_log_spec
from respgrid.io.rigs import Rig
from respgrid.io.robotlog import RobotLog
from respgrid.io.rosbag import BagOptions, is_bag, read_bag
from respgrid.io.textlog import read_text_log

__all__ = ["LogOptions", "log_kind", "read_log", "sonar_models"]


@dataclass(frozen=True, slots=True, kw_only=True)
class LogOptions:
    """Options for logs that carry no description of their own (and for bags).

    Parameters
    ----------
    rig : Rig or None
        The sensor mounts (column logs: required; bags: RosAria clouds and Range frames that
        ``/tf_static`` does not place).
    poses : Path or None
        Column logs: the poses file, when poses and ranges are in two files.
    units : Units
        Column logs: the units of the columns.
    no_echo : float or None
        Column logs: the no-echo value, in range units.
    time_tolerance : float
        Seconds: how far the nearest pose may be from a reading. Default 0.1.
    bag : BagOptions or None
        Bags: topics, robot frame, repeats, map frame (its ``rig`` and ``time_tolerance`` are
        taken from the fields above).
    """

    rig: Rig | None = None
    poses: Path | None = None
    units: Units = field(default_factory=Units)
    no_echo: float | None = None
    time_tolerance: float = 0.1
    bag: BagOptions | None = None


def log_kind(path: str | Path) -> str:
    """``"spec"``, ``"bag"`` or ``"columns"``: how :func:`read_log` reads ``path``."""
    p = Path(path)
    if p.suffix == ".toml":
        return "spec"
    if is_bag(p):
        return "bag"
    return "columns"


def read_log(
    path: str | Path, options: LogOptions | None = None, window: BagWindow | None = None
) -> RobotLog:
    """Read any log respgrid knows into map-frame readings (see the module docstring).

    ``window``: a bag's readings stamped inside it only, as the whole read gives them
    (:func:`respgrid.io.bagwindow.read_bag_window`; what a fleet worker reads).

    Raises
    ------
    LogFormatError
        The log cannot be read (the message names the file and place).
    ConfigError
        A column log without a rig.
    """
    opts = LogOptions() if options is None else options
    source = Path(path)
    kind = log_kind(source)
    if window is not None and kind != "bag":
        raise ConfigError(f"{source}: a time window is read from a bag, not from a {kind} log")
    if kind == "spec":
        return read_text_log(read_log_spec(source))
    if kind == "bag":
        base = opts.bag or BagOptions()
        bag = replace(base, rig=opts.rig, time_tolerance=opts.time_tolerance)
        return read_bag(source, bag) if window is None else read_bag_window(source, window, bag)
    if not source.exists():
        raise LogFormatError(f"{source}: no such log")
    if opts.rig is None:
        raise ConfigError(
            f"{source}: a column log needs a rig (--rig p3dx|rotating|FILE) or a log spec (.toml)"
        )
    spec = LogSpec.from_options(
        source,
        rig=opts.rig,
        poses_path=opts.poses,
        units=opts.units,
        no_echo=opts.no_echo,
        time_tolerance=opts.time_tolerance,
    )
    return read_text_log(spec)


def sonar_models(log: RobotLog, base: SonarModel) -> list[SonarModel]:
    """One sonar model per reading: the reading's sensor's beam and ranges, the rest from ``base``.

    Examples
    --------
    >>> from respgrid.io.rigs import BUILTIN_RIGS, readings_from_robot_poses
    >>> from respgrid.io.robotlog import summarise
    >>> rig = BUILTIN_RIGS["p3dx"]
    >>> rd = readings_from_robot_poses([[0, 0, 0]], [0], [1.0], rig)
    >>> log = RobotLog(readings=rd, rig=rig, summary=summarise(rd, source="x", kind="x",
    ...                sensors=("s0",)))
    >>> [m.max_range for m in sonar_models(log, SonarModel())]
    [5.0]
    """
    per_sensor = {s.name: s.sonar_model(base) for s in log.rig.sensors}
    names = log.readings.sensor
    if names is None:
        return [base] * len(log.readings)
    return [per_sensor[str(n)] for n in names]
