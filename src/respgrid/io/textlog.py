"""Column text logs (CSV, TSV or whitespace): robot poses and ranges to map-frame readings.

The layout, units and rig come from a :class:`respgrid.io.logspec.LogSpec` (a TOML log spec,
or :meth:`LogSpec.from_options`). With two files, each range row gets the robot pose at its
time, interpolated linearly between the poses around it (yaw along the shorter turn); a row
whose nearest pose is further than ``time_tolerance`` away is skipped and counted. Times must
not decrease within a file; poses must be finite. Errors name the file, the line and the
column.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from respgrid.errors import LogFormatError
from respgrid.io.logspec import DELIMITERS, ColumnRef, LogSpec, TableSpec
from respgrid.io.rigs import Rig, readings_from_robot_poses
from respgrid.io.robotlog import RobotLog, interpolate_poses, summarise

__all__ = ["read_text_log"]

_NUMBER = re.compile(r"^[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf)$", re.IGNORECASE)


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
    delimiter = DELIMITERS[table.delimiter]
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
    >>> from respgrid.io.logspec import read_log_spec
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
            [
                _column(range_rows, ref, f"range of {spec.rig.sensors[k].name}", empty=math.inf)
                for k, ref in enumerate(refs)
            ]
        ).reshape(-1)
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
        row_pose[take][keep],
        sensor[keep],
        r[keep],
        spec.rig,
        t=None if row_t is None else row_t[take][keep],
        head_angle=None if row_head is None else row_head[take][keep],
    )
    source = (
        str(spec.poses.path) if spec.ranges is None else f"{spec.ranges.path} + {spec.poses.path}"
    )
    return RobotLog(
        readings=readings,
        rig=spec.rig,
        path=robot[:, :2].copy(),
        summary=summarise(
            readings,
            source=source,
            kind="text log",
            sensors=tuple(s.name for s in spec.rig.sensors),
            no_pose=int(np.count_nonzero(~keep)),
        ),
    )
