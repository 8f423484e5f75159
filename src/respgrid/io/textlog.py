"""Column text logs (CSV, TSV or whitespace): robot poses and ranges to map-frame readings.

A *log spec* (TOML) says where the columns are and in which units; paths are relative to
the spec's folder::

    rig = "p3dx"              # built-in rig, a rig TOML path, or an inline [rig] table
    no_echo = 5110            # optional, in range units: a range >= this means no echo
    time_tolerance = 0.1      # optional, seconds: how far the nearest pose may be (default 0.1)

    [units]                   # all optional
    length = "mm"             # m (default) | mm: pose x, y
    range = "mm"              # m | mm: ranges (default: as length)
    angle = "tenth-deg"       # rad (default) | deg | tenth-deg: robot yaw and head angle
    time = "ms"               # s (default) | ms

    [poses]
    file = "poses.txt"
    delimiter = "auto"        # optional: auto (default) | "," | "\\t" | "whitespace"
    header = "auto"           # optional: auto (a first row without numbers) | true | false
    columns = { t = 1, x = 2, y = 3, yaw = 4 }        # 1-based numbers (as awk) or header names

    [ranges]                  # optional; no "file": the poses file (one row = pose + ranges);
                              # no [ranges] at all: the range columns go under [poses]
    file = "measurement.txt"
    columns = { t = 1, ranges = [2, 3, 4, 5, 6, 7, 8, 9] }   # wide: one column per rig sensor
    # long: columns = { t = 1, sensor = 2, range = 3 }       # sensor: name or 0-based index
    # a rotating rig also needs a head angle column: head = 4

With two files, each range row gets the robot pose at its time, interpolated linearly between
the poses around it (yaw along the shorter turn); a row whose nearest pose is further than
``time_tolerance`` away is skipped and counted. Times must not decrease within a file; poses
must be finite. Errors name the file, the line and the column.
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from respgrid.errors import ConfigError, LogFormatError, RespgridError
from respgrid.io.readings import Readings
from respgrid.io.rigs import Rig, load_rig, parse_toml, readings_from_robot_poses, rig_from_dict

__all__ = [
    "AngleUnit",
    "LengthUnit",
    "LogSpec",
    "LogSummary",
    "RobotLog",
    "TableSpec",
    "TimeUnit",
    "Units",
    "interpolate_poses",
    "read_log_spec",
    "read_text_log",
    "summarise",
]


class LengthUnit(enum.StrEnum):
    """Length units of a log's columns."""

    M = "m"
    MM = "mm"

    @property
    def metres(self) -> float:
        """Metres per unit."""
        return {"m": 1.0, "mm": 1e-3}[self.value]


class AngleUnit(enum.StrEnum):
    """Angle units of a log's columns."""

    RAD = "rad"
    DEG = "deg"
    TENTH_DEG = "tenth-deg"

    @property
    def radians(self) -> float:
        """Radians per unit."""
        return {"rad": 1.0, "deg": math.pi / 180.0, "tenth-deg": math.pi / 1800.0}[self.value]


class TimeUnit(enum.StrEnum):
    """Time units of a log's columns."""

    S = "s"
    MS = "ms"

    @property
    def seconds(self) -> float:
        """Seconds per unit."""
        return {"s": 1.0, "ms": 1e-3}[self.value]


def _enum(kind: type[enum.StrEnum], value: Any, name: str) -> Any:
    try:
        return kind(value)
    except ValueError:
        valid = ", ".join(v.value for v in kind)
        raise ConfigError(f"{name} unit must be one of {valid} (got {value!r})") from None


@dataclass(frozen=True, slots=True, kw_only=True)
class Units:
    """The units of a log's columns (strings are accepted and converted)."""

    length: LengthUnit = LengthUnit.M
    range: LengthUnit | None = None  # None: as length
    angle: AngleUnit = AngleUnit.RAD
    time: TimeUnit = TimeUnit.S

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", _enum(LengthUnit, self.length, "length"))
        rng = self.length if self.range is None else _enum(LengthUnit, self.range, "range")
        object.__setattr__(self, "range", rng)
        object.__setattr__(self, "angle", _enum(AngleUnit, self.angle, "angle"))
        object.__setattr__(self, "time", _enum(TimeUnit, self.time, "time"))


ColumnRef = int | str  # a 1-based column number or a header name

_DELIMITERS = {"auto": None, ",": ",", "\t": "\t", "whitespace": " "}
_POSE_KEYS = {"t", "x", "y", "yaw"}
_RANGE_KEYS = {"t", "ranges", "sensor", "range", "head"}


@dataclass(frozen=True, slots=True, kw_only=True)
class TableSpec:
    """One text file of a log and where its columns are.

    Parameters
    ----------
    path : Path
        The file.
    columns : dict
        Column name -> 1-based column number or header name (``ranges``: a tuple of them).
    delimiter : str
        ``"auto"``, ``","``, ``"\\t"`` or ``"whitespace"``.
    header : bool or None
        Whether the first row is a header; ``None`` decides from its content.
    """

    path: Path
    columns: dict[str, ColumnRef | tuple[ColumnRef, ...]]
    delimiter: str = "auto"
    header: bool | None = None

    def __post_init__(self) -> None:
        if self.delimiter not in _DELIMITERS:
            valid = ", ".join(repr(d) for d in _DELIMITERS)
            raise ConfigError(f"delimiter must be one of {valid} (got {self.delimiter!r})")
        for key, ref in self.columns.items():
            if isinstance(ref, tuple) and key != "ranges":
                raise ConfigError(f"column {key!r} must be one column, not a list (got {ref!r})")
            for one in ref if isinstance(ref, tuple) else (ref,):
                if isinstance(one, bool) or not isinstance(one, int | str):
                    raise ConfigError(
                        f"column {key!r} must be a number or a header name (got {one!r})"
                    )
                if isinstance(one, int) and one < 1:
                    raise ConfigError(f"column {key!r}: numbers start at 1 (got {one})")


@dataclass(frozen=True, slots=True, kw_only=True)
class LogSpec:
    """Everything needed to read a column log.

    ``ranges`` is ``None`` when one file holds both (its ``columns`` then also hold the range
    columns). ``no_echo`` is in the range unit; ``time_tolerance`` in seconds.
    """

    poses: TableSpec
    rig: Rig
    ranges: TableSpec | None = None
    units: Units = field(default_factory=Units)
    no_echo: float | None = None
    time_tolerance: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_tolerance) and self.time_tolerance >= 0.0):
            raise ConfigError(
                f"time_tolerance must be a finite time >= 0 s (got {self.time_tolerance})"
            )
        if self.no_echo is not None and not math.isfinite(self.no_echo):
            raise ConfigError(f"no_echo must be a finite range (got {self.no_echo})")
        missing = sorted({"x", "y", "yaw"} - set(self.poses.columns))
        if missing:
            raise ConfigError(f"poses columns need x, y and yaw (missing {missing})")
        table = self.ranges if self.ranges is not None else self.poses
        keys = set(table.columns)
        if ("ranges" in keys) == ("range" in keys):
            raise ConfigError(
                "range columns: give either ranges = [...] (wide) or range = N (long)"
            )
        if "ranges" in keys:
            refs = table.columns["ranges"]
            count = len(refs) if isinstance(refs, tuple) else 1
            if count != len(self.rig.sensors):
                raise ConfigError(
                    f"ranges lists {count} columns but rig {self.rig.name!r} has "
                    f"{len(self.rig.sensors)} sensors"
                )
        if any(s.rotating for s in self.rig.sensors) and "head" not in keys:
            raise ConfigError(f"rig {self.rig.name!r} has a rotating head: a head column is needed")
        if self.ranges is not None and ("t" not in self.poses.columns or "t" not in keys):
            raise ConfigError("two files are matched by time: both need a t column")

    @classmethod
    def from_options(
        cls,
        ranges_path: str | Path,
        *,
        rig: Rig,
        poses_path: str | Path | None = None,
        units: Units | None = None,
        no_echo: float | None = None,
        time_tolerance: float = 0.1,
    ) -> LogSpec:
        """A spec with the default column layout, for logs described by command-line options.

        Two files: poses ``t x y yaw``, ranges ``t r1 ... rN`` (one per rig sensor, rig
        order). One file (no ``poses_path``): ``t x y yaw r1 ... rN``. A rotating rig has a
        head angle column after ``yaw`` (one file) or after ``t`` (range file).

        Examples
        --------
        >>> from respgrid.io.rigs import BUILTIN_RIGS
        >>> spec = LogSpec.from_options("run.txt", rig=BUILTIN_RIGS["rotating"])
        >>> spec.poses.columns
        {'t': 1, 'x': 2, 'y': 3, 'yaw': 4, 'head': 5, 'ranges': (6,)}
        """
        n = len(rig.sensors)
        head = 1 if any(s.rotating for s in rig.sensors) else 0
        if poses_path is None:
            columns: dict[str, ColumnRef | tuple[ColumnRef, ...]] = {
                "t": 1,
                "x": 2,
                "y": 3,
                "yaw": 4,
            }
            if head:
                columns["head"] = 5
            columns["ranges"] = tuple(range(5 + head, 5 + head + n))
            poses = TableSpec(path=Path(ranges_path), columns=columns)
            ranges = None
        else:
            poses = TableSpec(path=Path(poses_path), columns={"t": 1, "x": 2, "y": 3, "yaw": 4})
            cols: dict[str, ColumnRef | tuple[ColumnRef, ...]] = {"t": 1}
            if head:
                cols["head"] = 2
            cols["ranges"] = tuple(range(2 + head, 2 + head + n))
            ranges = TableSpec(path=Path(ranges_path), columns=cols)
        return cls(
            poses=poses, ranges=ranges, rig=rig, units=units or Units(), no_echo=no_echo,
            time_tolerance=time_tolerance,
        )  # fmt: skip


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

        out = [f"{self.source}: {self.kind}"]
        for name, msgtype, count in self.topics:
            out.append(f"  topic {name} [{msgtype}]: {count} messages")
        out.append(f"  sensors: {len(self.sensors)} ({', '.join(self.sensors)})")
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
            out.append(f"  skipped, {reason}: {count}")
        return out


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RobotLog:
    """Map-frame readings from a log, the rig that took them, and the log's summary.

    ``readings.sensor`` holds names of ``rig``'s sensors, whose beam widths and ranges give
    each reading's sonar model (:meth:`SensorMount.sonar_model`).
    """

    readings: Readings
    summary: LogSummary
    rig: Rig


def summarise(
    readings: Readings, *, source: str, kind: str, sensors: tuple[str, ...], **counts: Any
) -> LogSummary:
    """A :class:`LogSummary` counting the no-echo, too-close and invalid ranges of ``readings``."""
    r = readings.r
    t = readings.t if readings.t is not None and len(readings) else np.zeros(1)
    return LogSummary(
        source=source, kind=kind, sensors=sensors, start=float(t.min()), end=float(t.max()),
        readings=len(readings), no_echo=int(np.count_nonzero(r == np.inf)),
        too_close=int(np.count_nonzero(r == -np.inf)),
        invalid=int(np.count_nonzero(np.isnan(r) | ((r < 0) & np.isfinite(r)))), **counts,
    )  # fmt: skip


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


# ---------------------------------------------------------------------------- the spec

_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf)$", re.IGNORECASE)


def _line_of(text: str, section: str | None, key: str) -> int:
    """Line (1-based) of ``key = ...`` in ``[section]`` (or at the top), 0 if not found."""
    current: str | None = None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        header = re.match(r"^\[+\s*([^\]]+?)\s*\]+", stripped)
        if header:
            current = header.group(1)
            continue
        if current == section and re.match(rf"^{re.escape(key)}\s*=", stripped):
            return number
    return 0


def _table(
    data: dict[str, Any], name: str, folder: Path, where: Any, *, default_file: Path | None
) -> TableSpec:
    raw = data.get(name)
    if not isinstance(raw, dict):
        raise LogFormatError(f"{where(None, name)}: expected a [{name}] table")
    unknown = sorted(set(raw) - {"file", "delimiter", "header", "columns"})
    if unknown:
        raise LogFormatError(
            f"{where(name, unknown[0])}: unknown keys {unknown} in [{name}]; "
            "valid: file, delimiter, header, columns"
        )
    file = raw.get("file")
    if file is None and default_file is None:
        raise LogFormatError(f'{where(None, name)}: [{name}] needs file = "..."')
    if file is not None and not isinstance(file, str):
        raise LogFormatError(f"{where(name, 'file')}: file must be a string (got {file!r})")
    header = raw.get("header", "auto")
    if header not in (True, False, "auto"):
        raise LogFormatError(
            f'{where(name, "header")}: header must be true, false or "auto" (got {header!r})'
        )
    columns = raw.get("columns")
    if not isinstance(columns, dict) or not columns:
        raise LogFormatError(
            f"{where(name, 'columns')}: columns must be a table such as {{ t = 1, x = 2 }}"
        )
    valid = _POSE_KEYS if name == "poses" else _RANGE_KEYS
    if (default_file is not None and file is None) or (name == "poses" and "ranges" not in data):
        # One file for both: its columns may be given under either table.
        valid = _POSE_KEYS | _RANGE_KEYS
    bad = sorted(set(columns) - valid)
    if bad:
        raise LogFormatError(
            f"{where(name, 'columns')}: unknown columns {bad}; valid: {sorted(valid)}"
        )
    converted = {k: tuple(v) if isinstance(v, list) else v for k, v in columns.items()}
    path = folder / file if file is not None else default_file
    assert path is not None
    try:
        return TableSpec(
            path=path, columns=converted, delimiter=raw.get("delimiter", "auto"),
            header=None if header == "auto" else bool(header),
        )  # fmt: skip
    except ConfigError as exc:
        raise LogFormatError(f"{where(name, 'columns')}: [{name}] {exc}") from None


def read_log_spec(path: str | Path) -> LogSpec:
    """Read a log spec TOML (see the module docstring); errors name the file and line.

    Raises
    ------
    LogFormatError
        Unreadable file, bad TOML, unknown or bad keys, units or rig.
    """
    source = Path(path)
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LogFormatError(f"{source}: no such log spec") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogFormatError(f"{source}: cannot read log spec: {exc}") from None
    data = parse_toml(text, source=str(source), error=LogFormatError)

    def where(section: str | None, key: str) -> str:
        line = _line_of(text, section, key)
        if not line and section is None:
            line = _line_of(text, key, "") or next(
                (i for i, s in enumerate(text.splitlines(), 1) if s.strip().startswith(f"[{key}")),
                0,
            )
        return f"{source}:{line}" if line else str(source)

    known = {"rig", "no_echo", "time_tolerance", "units", "poses", "ranges"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise LogFormatError(
            f"{where(None, unknown[0])}: unknown keys {unknown}; valid: {sorted(known)}"
        )
    rig_value = data.get("rig")
    try:
        if isinstance(rig_value, str):
            candidate = source.parent / rig_value
            rig = load_rig(candidate if candidate.is_file() else rig_value)
        elif isinstance(rig_value, dict):
            rig = rig_from_dict(rig_value, source=f"{source} [rig]")
        else:
            raise LogFormatError(
                f"{where(None, 'rig')}: rig must be a built-in name, a rig file or a [rig] "
                f"table (got {rig_value!r})"
            )
    except LogFormatError:
        raise
    except RespgridError as exc:
        raise LogFormatError(f"{where(None, 'rig')}: {exc}") from None
    units_raw = data.get("units", {})
    if not isinstance(units_raw, dict):
        raise LogFormatError(f"{where(None, 'units')}: units must be a table")
    bad_units = sorted(set(units_raw) - {"length", "range", "angle", "time"})
    if bad_units:
        raise LogFormatError(
            f"{where('units', bad_units[0])}: unknown units {bad_units}; "
            "valid: angle, length, range, time"
        )
    try:
        units = Units(**units_raw)
    except ConfigError as exc:
        key = next((k for k in units_raw if str(exc).startswith(k)), "length")
        raise LogFormatError(f"{where('units', key)}: {exc}") from None
    poses = _table(data, "poses", source.parent, where, default_file=None)
    ranges = None
    if "ranges" in data:
        ranges = _table(data, "ranges", source.parent, where, default_file=poses.path)
        if ranges.path == poses.path:
            merged = {**poses.columns, **ranges.columns}
            poses = TableSpec(
                path=poses.path, columns=merged, delimiter=poses.delimiter, header=poses.header
            )
            ranges = None
    for key in ("no_echo", "time_tolerance"):
        value = data.get(key)
        if value is not None and (isinstance(value, bool) or not isinstance(value, int | float)):
            raise LogFormatError(f"{where(None, key)}: {key} must be a number (got {value!r})")
    try:
        return LogSpec(
            poses=poses, ranges=ranges, rig=rig, units=units,
            no_echo=None if data.get("no_echo") is None else float(data["no_echo"]),
            time_tolerance=float(data.get("time_tolerance", 0.1)),
        )  # fmt: skip
    except ConfigError as exc:
        raise LogFormatError(f"{source}: {exc}") from None


# ---------------------------------------------------------------------------- the files


@dataclass(frozen=True, slots=True)
class _Rows:
    path: Path
    header: list[str] | None
    rows: list[list[str]]
    lines: list[int]


def _split(line: str, delimiter: str | None) -> list[str]:
    if delimiter is None or delimiter == " ":
        return line.split()
    return [cell.strip() for cell in line.split(delimiter)]


def _read_rows(table: TableSpec) -> _Rows:
    try:
        text = table.path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LogFormatError(f"{table.path}: no such log file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogFormatError(f"{table.path}: cannot read log file: {exc}") from None
    delimiter = _DELIMITERS[table.delimiter]
    rows: list[list[str]] = []
    lines: list[int] = []
    header: list[str] | None = None
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped[0] in "#%":
            continue
        if delimiter is None:
            delimiter = "," if "," in stripped else "\t" if "\t" in stripped else " "
        cells = _split(stripped, delimiter)
        if header is None and not rows:
            is_header = table.header
            if is_header is None:
                is_header = not any(_NUMBER.match(c) for c in cells)
            if is_header:
                header = [c.strip().lower() for c in cells]
                continue
        rows.append(cells)
        lines.append(number)
    if not rows:
        raise LogFormatError(f"{table.path}: empty log: no data rows")
    return _Rows(path=table.path, header=header, rows=rows, lines=lines)


def _index(rows: _Rows, ref: ColumnRef, key: str) -> int:
    if isinstance(ref, int):
        return ref - 1
    if rows.header is None:
        raise LogFormatError(
            f"{rows.path}: column {key!r} is named {ref!r} but the file has no header"
        )
    name = ref.lower()
    if name not in rows.header:
        raise LogFormatError(
            f"{rows.path}:{rows.lines[0] - 1}: no column {ref!r} (for {key!r}); "
            f"the header has {', '.join(rows.header)}"
        )
    return rows.header.index(name)


def _column(
    rows: _Rows, ref: ColumnRef, key: str, *, empty: float | None = None
) -> NDArray[np.float64]:
    index = _index(rows, ref, key)
    values = np.empty(len(rows.rows))
    for i, (cells, line) in enumerate(zip(rows.rows, rows.lines, strict=True)):
        if index >= len(cells):
            raise LogFormatError(
                f"{rows.path}:{line}: column {index + 1} ({key}): "
                f"the line has only {len(cells)} columns"
            )
        cell = cells[index]
        if cell == "" and empty is not None:
            values[i] = empty
            continue
        try:
            values[i] = float(cell)
        except ValueError:
            raise LogFormatError(
                f"{rows.path}:{line}: column {index + 1} ({key}): expected a number, got {cell!r}"
            ) from None
    return values


def _check_finite(rows: _Rows, values: NDArray[np.float64], ref: ColumnRef, key: str) -> None:
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        i = int(bad[0])
        col = _index(rows, ref, key) + 1
        raise LogFormatError(
            f"{rows.path}:{rows.lines[i]}: column {col} ({key}): must be finite, got {values[i]}"
        )


def _check_time(rows: _Rows, t: NDArray[np.float64], ref: ColumnRef) -> None:
    _check_finite(rows, t, ref, "t")
    back = np.flatnonzero(np.diff(t) < 0)
    if back.size:
        i = int(back[0]) + 1
        raise LogFormatError(
            f"{rows.path}:{rows.lines[i]}: column {_index(rows, ref, 't') + 1} (t): time goes "
            f"backwards ({t[i]:g} after {t[i - 1]:g} on line {rows.lines[i - 1]})"
        )


def _sensor_column(rows: _Rows, ref: ColumnRef, rig: Rig) -> NDArray[np.int64]:
    index = _index(rows, ref, "sensor")
    names = {s.name: i for i, s in enumerate(rig.sensors)}
    out = np.empty(len(rows.rows), dtype=np.int64)
    for i, (cells, line) in enumerate(zip(rows.rows, rows.lines, strict=True)):
        cell = cells[index] if index < len(cells) else ""
        if cell in names:
            out[i] = names[cell]
        elif cell.isdigit() and int(cell) < len(rig.sensors):
            out[i] = int(cell)
        else:
            raise LogFormatError(
                f"{rows.path}:{line}: column {index + 1} (sensor): no sensor {cell!r} in rig "
                f"{rig.name!r}; it has {', '.join(names)} (or 0..{len(names) - 1})"
            )
    return out


def _ref(columns: dict[str, ColumnRef | tuple[ColumnRef, ...]], key: str) -> ColumnRef:
    ref = columns[key]
    assert not isinstance(ref, tuple)  # TableSpec allows lists only for "ranges"
    return ref


def read_text_log(spec: LogSpec) -> RobotLog:
    """Read a column log into map-frame readings (SI units).

    Returns
    -------
    RobotLog
        ``readings`` (``sensor`` holds the rig's sensor names; ranges at or above ``no_echo``
        become ``inf``) and a :class:`LogSummary`.

    Raises
    ------
    LogFormatError
        Missing or empty file, missing column, non-number, non-finite pose or time, time going
        backwards, unknown sensor: each names the file, line and column.

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp())
    >>> _ = (d / "run.txt").write_text("0.0 1000 0 90 s3 1500\\n")
    >>> _ = (d / "log.toml").write_text(
    ...     'rig = "p3dx"\\n[units]\\nlength = "mm"\\nangle = "deg"\\n[poses]\\nfile = "run.txt"\\n'
    ...     'columns = { t = 1, x = 2, y = 3, yaw = 4, sensor = 5, range = 6 }\\n')
    >>> log = read_text_log(read_log_spec(d / "log.toml"))
    >>> rd = log.readings
    >>> round(float(rd.x[0]), 3), round(float(rd.y[0]), 3), float(rd.r[0]), str(rd.sensor[0])
    (0.973, 0.166, 1.5, 's3')
    """
    units = spec.units
    assert units.range is not None
    poses_rows = _read_rows(spec.poses)
    pc = spec.poses.columns
    pose_cols = []
    for key in ("x", "y", "yaw"):
        ref = pc[key]
        assert not isinstance(ref, tuple)
        values = _column(poses_rows, ref, key)
        _check_finite(poses_rows, values, ref, key)
        pose_cols.append(values)
    robot = np.column_stack(pose_cols)
    robot[:, :2] *= units.length.metres
    robot[:, 2] *= units.angle.radians
    pose_t: NDArray[np.float64] | None = None
    if "t" in pc:
        ref = pc["t"]
        assert not isinstance(ref, tuple)
        pose_t = _column(poses_rows, ref, "t") * units.time.seconds
        _check_time(poses_rows, pose_t / units.time.seconds, ref)
    table = spec.ranges if spec.ranges is not None else spec.poses
    range_rows = _read_rows(spec.ranges) if spec.ranges is not None else poses_rows
    rc = table.columns
    t_ref = rc.get("t")
    assert not isinstance(t_ref, tuple)
    row_t = None
    if t_ref is not None:
        row_t = _column(range_rows, t_ref, "t")
        _check_time(range_rows, row_t, t_ref)
        row_t = row_t * units.time.seconds
    n_rows = len(range_rows.rows)
    if spec.ranges is None:
        row_pose, row_ok = robot, np.ones(n_rows, dtype=bool)
    else:
        assert pose_t is not None
        assert row_t is not None
        row_pose, row_ok = interpolate_poses(pose_t, robot, row_t, spec.time_tolerance)
    head_ref = rc.get("head")
    row_head = None
    if head_ref is not None:
        assert not isinstance(head_ref, tuple)
        row_head = _column(range_rows, head_ref, "head") * units.angle.radians
        _check_finite(range_rows, row_head, head_ref, "head")
    if "ranges" in rc:
        refs = rc["ranges"]
        refs = refs if isinstance(refs, tuple) else (refs,)
        n_s = len(refs)
        raw = np.column_stack(
            [_column(range_rows, ref, f"range of {spec.rig.sensors[k].name}", empty=math.inf)
             for k, ref in enumerate(refs)]
        ).reshape(-1)  # fmt: skip
        sensor = np.tile(np.arange(n_s), n_rows)
        take = np.repeat(np.arange(n_rows), n_s)
    else:
        ref = rc["range"]
        assert not isinstance(ref, tuple)
        raw = _column(range_rows, ref, "range", empty=math.inf)
        sensor = (
            _sensor_column(range_rows, _ref(rc, "sensor"), spec.rig)
            if "sensor" in rc
            else np.zeros(n_rows, np.int64)
        )
        take = np.arange(n_rows)
    r = raw * units.range.metres
    if spec.no_echo is not None:
        r = np.where(raw >= spec.no_echo, math.inf, r)
    keep = row_ok[take]
    readings = readings_from_robot_poses(
        row_pose[take][keep], sensor[keep], r[keep], spec.rig,
        t=None if row_t is None else row_t[take][keep],
        head_angle=None if row_head is None else row_head[take][keep],
    )  # fmt: skip
    source = (
        str(spec.poses.path) if spec.ranges is None else f"{spec.ranges.path} + {spec.poses.path}"
    )
    return RobotLog(
        readings=readings,
        rig=spec.rig,
        summary=summarise(
            readings,
            source=source,
            kind="text log",
            sensors=tuple(s.name for s in spec.rig.sensors),
            no_pose=int(np.count_nonzero(~keep)),
        ),
    )
