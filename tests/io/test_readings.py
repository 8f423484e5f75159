from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from respgrid import LogFormatError, OutputExistsError
from respgrid.io.readings import Readings, read_readings_csv, write_readings_csv


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "run.csv"
    path.write_text(text, encoding="utf-8")
    return path


def test_reads_columns_by_name_and_ignores_extras(tmp_path: Path) -> None:
    path = _write(
        tmp_path,
        "# a comment\nrange,theta,extra,x,y,t,sensor\n2.5,0.1,zz,1.0,2.0,0.5,front\n"
        ",0.2,zz,1.1,2.1,0.6,rear\ninf,0,zz,0,0,0.7,rear\n",
    )
    readings = read_readings_csv(path)
    assert len(readings) == 3
    assert readings.r[0] == 2.5
    assert math.isinf(readings.r[1])  # empty range = no echo
    assert math.isinf(readings.r[2])
    assert readings.x.tolist() == [1.0, 1.1, 0.0]
    assert readings.t is not None
    assert readings.t.tolist() == [0.5, 0.6, 0.7]
    assert readings.sensor is not None
    assert readings.sensor.tolist() == ["front", "rear", "rear"]
    assert readings.cause is None


def test_nan_and_negative_ranges_are_kept_for_the_mapper_to_skip(tmp_path: Path) -> None:
    readings = read_readings_csv(_write(tmp_path, "x,y,theta,range\n0,0,0,nan\n0,0,0,-1\n"))
    assert math.isnan(readings.r[0])
    assert readings.r[1] == -1.0
    assert readings.t is None


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("", r"run.csv: empty file; expected a header t,x,y,theta,range"),
        ("t,x,y,range\n0,1,2,3\n", r"run.csv:1: missing columns \['theta'\]"),
        ("x,y,theta,range\n", "run.csv: no readings after the header"),
        ("x,y,theta,range\n1,2,3\n", r"run.csv:2: expected 4 columns \(x,y,theta,range\), got 3"),
        ("x,y,theta,range\n1,abc,3,4\n", r"run.csv:2: column 'y': expected a number, got 'abc'"),
        (
            "x,y,theta,range\n1,2,3,4\nnan,2,3,4\n",
            r"run.csv:3: column 'x': pose must be finite, got nan",
        ),
        ("x,y,theta,range\n1,2,inf,4\n", r"run.csv:2: column 'theta': pose must be finite"),
        ("t,x,y,theta,range\ninf,1,2,3,4\n", r"run.csv:2: column 't': time must be finite"),
        ("t,x,y,theta,range\n0,1,2,3,4\n,1,2,3,4\n", r"column 't' is empty on 1 of 2 lines"),
        (
            "x,y,theta,range\n1,2,3,four\n",
            r"run.csv:2: column 'range': expected a number, got 'four'",
        ),
    ],
)
def test_malformed_files(tmp_path: Path, text: str, match: str) -> None:
    with pytest.raises(LogFormatError, match=match):
        read_readings_csv(_write(tmp_path, text))


def test_missing_and_binary_files(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match="no such file"):
        read_readings_csv(tmp_path / "nope.csv")
    bad = tmp_path / "bin.csv"
    bad.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(LogFormatError, match="cannot read"):
        read_readings_csv(bad)


def test_round_trip_is_exact(tmp_path: Path) -> None:
    rng = np.random.default_rng(0)
    n = 50
    r = rng.uniform(0.1, 5.0, n)
    r[::5] = math.inf
    original = Readings(
        x=rng.normal(size=n),
        y=rng.normal(size=n),
        theta=rng.uniform(-3, 3, n),
        r=r,
        t=np.arange(n) * 0.1,
        sensor=np.array(["head"] * n),
        cause=np.array(["plane"] * n),
    )
    path = write_readings_csv(tmp_path / "out.csv", original)
    back = read_readings_csv(path)
    for name in ("x", "y", "theta", "r", "t"):
        np.testing.assert_array_equal(getattr(back, name), getattr(original, name))
    assert back.sensor is not None
    assert back.sensor.tolist() == original.sensor.tolist()  # type: ignore[union-attr]
    with pytest.raises(OutputExistsError, match="exists"):
        write_readings_csv(path, original)
    write_readings_csv(path, original, overwrite=True)
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_select_and_length_check() -> None:
    readings = Readings(x=np.arange(4.0), y=np.zeros(4), theta=np.zeros(4), r=np.ones(4))
    assert readings.select(readings.x > 1).x.tolist() == [2.0, 3.0]
    with pytest.raises(LogFormatError, match="readings: y has 3 values, x has 4"):
        Readings(x=np.arange(4.0), y=np.zeros(3), theta=np.zeros(4), r=np.ones(4))


def test_written_files_get_the_ordinary_mode(tmp_path: Path) -> None:
    import os

    readings = Readings(x=np.zeros(1), y=np.zeros(1), theta=np.zeros(1), r=np.ones(1))
    path = write_readings_csv(tmp_path / "r.csv", readings)
    mask = os.umask(0o022)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask
