"""The readings CSV: one sonar reading per line, sensor poses in the map frame.

Format (a header line is required; columns are matched by name, in any order; extra
columns are ignored)::

    t,x,y,theta,range[,sensor][,cause]
    0.00,1.20,0.85,0.0000,2.315,head,plane

- ``t``: log time in seconds (optional column; empty cells are allowed only if the whole
  column is empty);
- ``x``, ``y``: transducer position in metres, map frame; ``theta``: beam axis in radians,
  map frame (the sensor's pose, not the robot's);
- ``range``: metres; ``inf`` or an empty cell means no echo; ``nan`` or a negative value is an
  invalid reading, kept here and skipped (and counted) by the mapper;
- ``sensor`` (optional): a sensor name; ``cause`` (optional): what produced the reading
  (written by the simulator).
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from respgrid.core.atomic import atomic_write_text
from respgrid.errors import LogFormatError

__all__ = ["REQUIRED_COLUMNS", "Readings", "read_readings_csv", "write_readings_csv"]

REQUIRED_COLUMNS = ("x", "y", "theta", "range")


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Readings:
    """A batch of readings as equal-length arrays (map frame, SI units).

    ``t``, ``sensor`` and ``cause`` are optional (``None`` when the source has none);
    ``line`` is each reading's line number in the file it was read from (``None`` when it
    came from no text file), for messages that name a line.
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    theta: NDArray[np.float64]
    r: NDArray[np.float64]
    t: NDArray[np.float64] | None = None
    sensor: NDArray[np.str_] | None = None
    cause: NDArray[np.str_] | None = None
    line: NDArray[np.int64] | None = None

    def __post_init__(self) -> None:
        n = len(self.x)
        for name in ("y", "theta", "r", "t", "sensor", "cause", "line"):
            value = getattr(self, name)
            if value is not None and len(value) != n:
                raise LogFormatError(f"readings: {name} has {len(value)} values, x has {n}")

    def __len__(self) -> int:
        return len(self.x)

    def select(self, mask: NDArray[np.bool_] | slice) -> Readings:
        """The readings where ``mask`` holds (or a slice of them)."""

        def pick(a: NDArray[np.generic] | None) -> NDArray[np.generic] | None:
            return None if a is None else a[mask]

        return Readings(
            x=self.x[mask],
            y=self.y[mask],
            theta=self.theta[mask],
            r=self.r[mask],
            t=pick(self.t),  # type: ignore[arg-type]
            sensor=pick(self.sensor),  # type: ignore[arg-type]
            cause=pick(self.cause),  # type: ignore[arg-type]
            line=pick(self.line),  # type: ignore[arg-type]
        )


def _parse_float(text: str, where: str, column: str) -> float:
    try:
        return float(text)
    except ValueError:
        raise LogFormatError(
            f"{where}: column {column!r}: expected a number, got {text!r}"
        ) from None


def read_readings_csv(path: str | Path) -> Readings:
    """Read a readings CSV (see the module docstring for the format).

    Raises
    ------
    LogFormatError
        Missing file or columns, a non-number, a non-finite pose or time; the message
        names the file, line and column.
    """
    source = Path(path)
    try:
        text = source.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise LogFormatError(f"{source}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise LogFormatError(f"{source}: cannot read: {exc}") from None
    rows = csv.reader(io.StringIO(text))
    header: list[str] | None = None
    header_line = 0
    for header_line, row in enumerate(rows, start=1):  # noqa: B007 - line number used below
        if row and any(cell.strip() for cell in row) and not row[0].lstrip().startswith("#"):
            header = [cell.strip().lower() for cell in row]
            break
    if header is None:
        raise LogFormatError(f"{source}: empty file; expected a header t,x,y,theta,range")
    missing = [c for c in REQUIRED_COLUMNS if c not in header]
    if missing:
        raise LogFormatError(
            f"{source}:{header_line}: missing columns {missing}; expected a header with "
            f"t,x,y,theta,range (got {','.join(header)})"
        )
    index = {name: header.index(name) for name in header}
    width = len(header)
    values: dict[str, list[float]] = {c: [] for c in ("t", "x", "y", "theta", "range")}
    texts: dict[str, list[str]] = {"sensor": [], "cause": []}
    has_t = "t" in index
    t_empty = 0
    lines: list[int] = []
    for line, row in enumerate(rows, start=header_line + 1):
        if not row or not any(cell.strip() for cell in row) or row[0].lstrip().startswith("#"):
            continue
        where = f"{source}:{line}"
        lines.append(line)
        if len(row) != width:
            raise LogFormatError(
                f"{where}: expected {width} columns ({','.join(header)}), got {len(row)}"
            )
        for column in ("x", "y", "theta"):
            value = _parse_float(row[index[column]].strip(), where, column)
            if not math.isfinite(value):
                raise LogFormatError(
                    f"{where}: column {column!r}: pose must be finite, got {value}"
                )
            values[column].append(value)
        cell = row[index["range"]].strip()
        values["range"].append(math.inf if cell == "" else _parse_float(cell, where, "range"))
        if has_t:
            cell = row[index["t"]].strip()
            if cell == "":
                t_empty += 1
                values["t"].append(math.nan)
            else:
                t = _parse_float(cell, where, "t")
                if not math.isfinite(t):
                    raise LogFormatError(f"{where}: column 't': time must be finite, got {t}")
                values["t"].append(t)
        for column in ("sensor", "cause"):
            if column in index:
                texts[column].append(row[index[column]].strip())
    n = len(values["x"])
    if n == 0:
        raise LogFormatError(f"{source}: no readings after the header")
    if has_t and 0 < t_empty < n:
        raise LogFormatError(
            f"{source}: column 't' is empty on {t_empty} of {n} lines; fill all or none"
        )
    t_array = np.array(values["t"]) if has_t and t_empty == 0 else None
    return Readings(
        x=np.array(values["x"]),
        y=np.array(values["y"]),
        theta=np.array(values["theta"]),
        r=np.array(values["range"]),
        t=t_array,
        sensor=np.array(texts["sensor"]) if "sensor" in index else None,
        cause=np.array(texts["cause"]) if "cause" in index else None,
        line=np.array(lines, dtype=np.int64),
    )


def write_readings_csv(path: str | Path, readings: Readings, *, overwrite: bool = False) -> Path:
    """Write ``readings`` as a readings CSV, atomically; refuses to overwrite unless told.

    Floats are written with ``repr`` so that reading the file back gives the same values.
    """
    columns = ["t", "x", "y", "theta", "range"]
    if readings.sensor is not None:
        columns.append("sensor")
    if readings.cause is not None:
        columns.append("cause")
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(columns)
    n = len(readings)
    t = readings.t if readings.t is not None else [None] * n
    for i in range(n):
        row: list[str] = [
            "" if t[i] is None else repr(float(t[i])),  # type: ignore[arg-type]
            repr(float(readings.x[i])),
            repr(float(readings.y[i])),
            repr(float(readings.theta[i])),
            repr(float(readings.r[i])),
        ]
        if readings.sensor is not None:
            row.append(str(readings.sensor[i]))
        if readings.cause is not None:
            row.append(str(readings.cause[i]))
        writer.writerow(row)
    return atomic_write_text(path, out.getvalue(), overwrite=overwrite)
