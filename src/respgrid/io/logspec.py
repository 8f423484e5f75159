"""Log specs: how a column text log is laid out, in which units, taken by which rig.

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

:func:`read_log_spec` reads one (errors name the file and line);
:meth:`LogSpec.from_options` makes one for the default column layout; the reader is
:func:`respgrid.io.textlog.read_text_log`.
"""

from __future__ import annotations

import enum
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from respgrid.errors import ConfigError, LogFormatError, RespgridError
from respgrid.io.rigs import Rig, load_rig, parse_toml, rig_from_dict

__all__ = [
    "DELIMITERS",
    "AngleUnit",
    "ColumnRef",
    "LengthUnit",
    "LogSpec",
    "TableSpec",
    "TimeUnit",
    "Units",
    "read_log_spec",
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

DELIMITERS = {"auto": None, ",": ",", "\t": "\t", "whitespace": " "}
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
        if self.delimiter not in DELIMITERS:
            valid = ", ".join(repr(d) for d in DELIMITERS)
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
            poses=poses,
            ranges=ranges,
            rig=rig,
            units=units or Units(),
            no_echo=no_echo,
            time_tolerance=time_tolerance,
        )


# ---------------------------------------------------------------------------- the spec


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
            path=path,
            columns=converted,
            delimiter=raw.get("delimiter", "auto"),
            header=None if header == "auto" else bool(header),
        )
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
            poses=poses,
            ranges=ranges,
            rig=rig,
            units=units,
            no_echo=None if data.get("no_echo") is None else float(data["no_echo"]),
            time_tolerance=float(data.get("time_tolerance", 0.1)),
        )
    except ConfigError as exc:
        raise LogFormatError(f"{source}: {exc}") from None
