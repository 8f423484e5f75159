"""Column text logs: units, time matching and interpolation, the spec, bad input, Udacity."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from respgrid.errors import ConfigError, LogFormatError
from respgrid.io.logspec import LogSpec, TableSpec, Units, read_log_spec
from respgrid.io.rigs import BUILTIN_RIGS, Rig, SensorMount
from respgrid.io.robotlog import interpolate_poses
from respgrid.io.textlog import read_text_log

REPO = Path(__file__).resolve().parents[2]
UDACITY = REPO / ".." / "shared" / "datasets" / "udacity-robond-8sonar"
SPEC_EXAMPLE = REPO / "docs" / "examples" / "udacity-robond-8sonar.toml"

TWO = Rig(
    name="two",
    sensors=(
        SensorMount(name="left", x=0.1, yaw=math.pi / 2, max_range=5.0),
        SensorMount(name="right", x=0.1, yaw=-math.pi / 2, max_range=5.0),
    ),
)


def test_interpolation_by_hand() -> None:
    times = [0.0, 1.0, 3.0]
    poses = [[0.0, 0.0, 0.0], [1.0, 2.0, math.radians(350)], [3.0, 2.0, math.radians(10)]]
    out, ok = interpolate_poses(times, poses, [0.5, 2.0, 1.0, -0.05, 3.2, 10.0], 0.1)
    # 0.5 s: halfway between the first two poses, but 0.5 s from both: beyond tolerance.
    assert ok.tolist() == [False, False, True, True, False, False]
    out, ok = interpolate_poses(times, poses, [0.5, 2.0, 1.0, -0.05, 3.2], 1.0)
    assert ok.all()
    np.testing.assert_allclose(out[0], [0.5, 1.0, math.radians(-5)])  # shorter turn: -10 deg
    # 2.0 s: halfway from 350 to 10 deg is 360 deg (through 0, not through 180).
    np.testing.assert_allclose(out[1], [2.0, 2.0, math.radians(360)])
    np.testing.assert_allclose(out[2], poses[1])  # exact time: that pose
    np.testing.assert_allclose(out[3], poses[0])  # before the first: the first
    np.testing.assert_allclose(out[4], poses[2])  # after the last: the last
    empty, none = interpolate_poses([], np.zeros((0, 3)), [1.0], 1.0)
    assert not none.any()
    assert np.isnan(empty).all()


def test_units() -> None:
    u = Units(length="mm", angle="tenth-deg", time="ms")
    assert (u.length.metres, u.range.metres if u.range else None) == (1e-3, 1e-3)
    assert u.angle.radians == pytest.approx(math.pi / 1800)
    assert u.time.seconds == 1e-3
    assert Units(angle="deg", range="m", length="mm").range is not None
    with pytest.raises(
        ConfigError, match=r"angle unit must be one of rad, deg, tenth-deg \(got 'grad'\)"
    ):
        Units(angle="grad")


def test_two_files_matched_by_time_with_units(tmp_path: Path) -> None:
    (tmp_path / "poses.csv").write_text("t,x,y,yaw\n0,0,0,0\n1000,1000,0,900\n")
    # Range rows at 500 ms (interpolated), 1000 ms (exact) and 5000 ms (no pose: skipped).
    (tmp_path / "ranges.tsv").write_text("# comment\n500\t1500\t9999\n1000\t200\t300\n5000\t1\t1\n")
    spec = LogSpec(
        poses=TableSpec(
            path=tmp_path / "poses.csv", columns={"t": "t", "x": "x", "y": "y", "yaw": 4}
        ),
        ranges=TableSpec(path=tmp_path / "ranges.tsv", columns={"t": 1, "ranges": (2, 3)}),
        rig=TWO,
        units=Units(length="mm", angle="tenth-deg", time="ms"),
        no_echo=9999,
        time_tolerance=0.6,
    )
    log = read_text_log(spec)
    rd = log.readings
    assert rd.sensor is not None
    assert rd.t is not None
    assert rd.sensor.tolist() == ["left", "right", "left", "right"]
    np.testing.assert_allclose(rd.t, [0.5, 0.5, 1.0, 1.0])
    np.testing.assert_allclose(rd.r, [1.5, math.inf, 0.2, 0.3])
    # At 0.5 s the robot is at (0.5, 0) heading 45 deg; the mount (0.1, 0) turns with it.
    c = math.cos(math.radians(45))
    np.testing.assert_allclose(rd.x[:2], [0.5 + 0.1 * c] * 2)
    np.testing.assert_allclose(rd.y[:2], [0.1 * c] * 2)
    np.testing.assert_allclose(rd.theta[:2], [math.radians(135), math.radians(-45)])
    # At 1 s: (1, 0) heading 90 deg.
    np.testing.assert_allclose(rd.x[2:], [1.0, 1.0], atol=1e-12)
    np.testing.assert_allclose(rd.y[2:], [0.1, 0.1])
    assert log.path is not None
    np.testing.assert_allclose(log.path, [[0.0, 0.0], [1.0, 0.0]])
    s = log.summary
    assert (s.readings, s.no_echo, s.no_pose) == (4, 1, 2)
    assert (s.start, s.end) == (0.5, 1.0)
    assert any("no echo: 1 (25.0 %)" in line for line in s.lines())


def test_one_file_long_format_with_rotating_head(tmp_path: Path) -> None:
    rig = BUILTIN_RIGS["rotating"]
    (tmp_path / "run.txt").write_text("0.0 1.0 2.0 0.0 head 90 2.5\n0.1 1.0 2.0 0.0 0 180 nan\n")
    spec = LogSpec(
        poses=TableSpec(
            path=tmp_path / "run.txt",
            columns={"t": 1, "x": 2, "y": 3, "yaw": 4, "sensor": 5, "head": 6, "range": 7},
        ),
        rig=rig,
        units=Units(angle="deg"),
    )
    log = read_text_log(spec)
    np.testing.assert_allclose(log.readings.theta, [math.pi / 2, math.pi])
    np.testing.assert_allclose(log.readings.x, [1.0, 1.0])
    assert log.summary.invalid == 1


def test_from_options_layout(tmp_path: Path) -> None:
    (tmp_path / "p.txt").write_text("0 0 0 0\n")
    (tmp_path / "r.txt").write_text("0 1.0 2.0\n")
    spec = LogSpec.from_options(tmp_path / "r.txt", rig=TWO, poses_path=tmp_path / "p.txt")
    assert spec.ranges is not None
    assert spec.ranges.columns == {"t": 1, "ranges": (2, 3)}
    np.testing.assert_allclose(read_text_log(spec).readings.r, [1.0, 2.0])
    one = LogSpec.from_options(tmp_path / "r.txt", rig=BUILTIN_RIGS["p3dx"])
    assert one.poses.columns["ranges"] == tuple(range(5, 21))
    rot = LogSpec.from_options(tmp_path / "r.txt", rig=BUILTIN_RIGS["rotating"], poses_path="p")
    assert rot.ranges is not None
    assert rot.ranges.columns == {"t": 1, "head": 2, "ranges": (3,)}


SPEC = """rig = "p3dx"
no_echo = 5000
[units]
length = "mm"
[poses]
file = "p.txt"
columns = {{ t = 1, x = 2, y = 3, yaw = 4 }}
[ranges]
file = "{ranges}"
columns = {{ t = 1, {range_columns} }}
"""


def _spec(
    tmp_path: Path, ranges: str = "r.txt", range_columns: str = "sensor = 2, range = 3"
) -> Path:
    path = tmp_path / "log.toml"
    path.write_text(SPEC.format(ranges=ranges, range_columns=range_columns))
    return path


def test_spec_file_long_format(tmp_path: Path) -> None:
    (tmp_path / "p.txt").write_text("0 0 0 0\n1 0 0 0\n")
    (tmp_path / "r.txt").write_text("0 s3 1200\n1 4 5000\n")
    log = read_text_log(read_log_spec(_spec(tmp_path)))
    assert log.readings.sensor is not None
    assert log.readings.sensor.tolist() == ["s3", "s4"]
    np.testing.assert_allclose(log.readings.r, [1.2, math.inf])


def test_spec_one_file_and_rig_file(tmp_path: Path) -> None:
    (tmp_path / "rig.toml").write_text("[[sensor]]\nname = 'a'\n")
    (tmp_path / "p.txt").write_text("0,0,0,0,1.5\n")
    path = tmp_path / "log.toml"
    path.write_text(
        'rig = "rig.toml"\n[poses]\nfile = "p.txt"\ncolumns = { t = 1, x = 2, y = 3, yaw = 4 }\n'
        "[ranges]\ncolumns = { ranges = [5] }\n"
    )
    spec = read_log_spec(path)
    assert spec.ranges is None
    assert spec.rig.name == "rig"
    np.testing.assert_allclose(read_text_log(spec).readings.r, [1.5])


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("rig = 'p3dx'\n[poses\n", r"log\.toml:2: not valid TOML"),
        ("rig = 'p3dx'\ncolour = 1\n", r"log\.toml:2: unknown keys \['colour'\]"),
        ("rig = 3\n[poses]\n", r"log\.toml:1: rig must be a built-in name"),
        ("rig = 'nope'\n", r"log\.toml:1: no rig 'nope'"),
        ("[rig]\nname='x'\n", r"log\.toml \[rig\]: expected at least one \[\[sensor\]\]"),
        ("rig = 'p3dx'\nunits = 3\n", r"log\.toml:2: units must be a table"),
        ("rig = 'p3dx'\n[units]\nspeed = 'm'\n", r"log\.toml:3: unknown units \['speed'\]"),
        (
            "rig = 'p3dx'\n[units]\nlength = 'km'\n",
            r"log\.toml:3: length unit must be one of m, mm",
        ),
        ("rig = 'p3dx'\n", r"log\.toml: expected a \[poses\] table"),
        ("rig = 'p3dx'\n[poses]\ncolumns = {x = 1}\n", r"log\.toml:2: \[poses\] needs file"),
        ("rig = 'p3dx'\n[poses]\nfile = 1\n", r"log\.toml:3: file must be a string"),
        (
            "rig = 'p3dx'\n[poses]\nfile = 'p'\nextra = 1\n",
            r"log\.toml:4: unknown keys \['extra'\]",
        ),
        ("rig = 'p3dx'\n[poses]\nfile = 'p'\nheader = 2\n", r"log\.toml:4: header must be true"),
        (
            "rig = 'p3dx'\n[poses]\nfile = 'p'\ncolumns = 1\n",
            r"log\.toml:4: columns must be a table",
        ),
        ("rig = 'p3dx'\n[poses]\nfile = 'p'\ncolumns = {z = 1}\n", r"log\.toml:4: unknown columns"),
        (
            "rig = 'p3dx'\n[poses]\nfile = 'p'\ncolumns = {x = 0}\n",
            r"log\.toml:4: \[poses\] column 'x': numbers start at 1",
        ),
        (
            "rig = 'p3dx'\n[poses]\nfile = 'p'\ndelimiter = ';'\ncolumns = {x = 1}\n",
            r"log\.toml:5: \[poses\] delimiter must be one of",
        ),
        (
            "rig = 'p3dx'\nno_echo = 'x'\n[poses]\nfile = 'p'\ncolumns = {x = 1}\n",
            r"log\.toml:2: no_echo must be a number",
        ),
        (
            "rig = 'p3dx'\n[poses]\nfile = 'p'\ncolumns = {x = 1, y = 2, yaw = 3}\n",
            r"log\.toml: range columns: give either ranges",
        ),
    ],
)
def test_bad_spec_names_file_and_line(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "log.toml"
    path.write_text(text)
    with pytest.raises(LogFormatError, match=message):
        read_log_spec(path)


def test_spec_validation() -> None:
    p = TableSpec(path=Path("p"), columns={"t": 1, "x": 2, "y": 3, "yaw": 4, "ranges": (5,)})
    with pytest.raises(ConfigError, match="time_tolerance must be a finite time >= 0 s"):
        LogSpec(poses=p, rig=TWO, time_tolerance=-1.0)
    with pytest.raises(ConfigError, match="no_echo must be a finite range"):
        LogSpec(poses=p, rig=TWO, no_echo=math.inf)
    with pytest.raises(ConfigError, match=r"poses columns need x, y and yaw \(missing \['yaw'\]\)"):
        LogSpec(poses=TableSpec(path=Path("p"), columns={"x": 1, "y": 2}), rig=TWO)
    with pytest.raises(ConfigError, match="ranges lists 1 columns but rig 'two' has 2 sensors"):
        LogSpec(poses=p, rig=TWO)
    with pytest.raises(ConfigError, match="rotating head: a head column is needed"):
        LogSpec(poses=p, rig=BUILTIN_RIGS["rotating"])
    no_t = TableSpec(path=Path("r"), columns={"ranges": (1, 2)})
    with pytest.raises(ConfigError, match="matched by time: both need a t column"):
        LogSpec(poses=p, ranges=no_t, rig=TWO)
    with pytest.raises(ConfigError, match=r"column 'x' must be one column, not a list"):
        TableSpec(path=Path("p"), columns={"x": (1, 2)})
    with pytest.raises(ConfigError, match=r"column 'x' must be a number or a header name"):
        TableSpec(path=Path("p"), columns={"x": 1.5})  # type: ignore[dict-item]


@pytest.mark.parametrize(
    ("poses", "ranges", "message"),
    [
        ("", "0 s0 1\n", r"p\.txt: empty log: no data rows"),
        ("# only a comment\n\n", "0 s0 1\n", r"p\.txt: empty log"),
        ("0 0 0 0\n", "", r"r\.txt: empty log"),
        ("0 0 x 0\n", "0 s0 1\n", r"p\.txt:1: column 3 \(y\): expected a number, got 'x'"),
        ("0 0 0\n", "0 s0 1\n", r"p\.txt:1: column 4 \(yaw\): the line has only 3 columns"),
        ("0 0 0 0\n1 nan 0 0\n", "0 s0 1\n", r"p\.txt:2: column 2 \(x\): must be finite, got nan"),
        ("0 0 0 0\n1 inf 0 0\n", "0 s0 1\n", r"p\.txt:2: column 2 \(x\): must be finite, got inf"),
        (
            "5 0 0 0\n4 0 0 0\n",
            "0 s0 1\n",
            r"p\.txt:2: column 1 \(t\): time goes backwards \(4 after 5",
        ),
        ("0 0 0 0\n", "3 s0 1\n2 s0 1\n", r"r\.txt:2: column 1 \(t\): time goes backwards"),
        ("0 0 0 0\n", "0 s99 1\n", r"r\.txt:1: column 2 \(sensor\): no sensor 's99' in rig 'p3dx'"),
        ("0 0 0 0\n", "0 s0 far\n", r"r\.txt:1: column 3 \(range\): expected a number, got 'far'"),
    ],
)
def test_bad_log_names_file_line_column(
    tmp_path: Path, poses: str, ranges: str, message: str
) -> None:
    (tmp_path / "p.txt").write_text(poses)
    (tmp_path / "r.txt").write_text(ranges)
    with pytest.raises(LogFormatError, match=message):
        read_text_log(read_log_spec(_spec(tmp_path)))


def test_missing_files(tmp_path: Path) -> None:
    with pytest.raises(LogFormatError, match=r"nope\.toml: no such log spec"):
        read_log_spec(tmp_path / "nope.toml")
    (tmp_path / "bad.toml").write_bytes(b"\xff\xfe")
    with pytest.raises(LogFormatError, match=r"bad\.toml: cannot read log spec"):
        read_log_spec(tmp_path / "bad.toml")
    (tmp_path / "p.txt").write_text("0 0 0 0\n")
    with pytest.raises(LogFormatError, match=r"gone\.txt: no such log file"):
        read_text_log(read_log_spec(_spec(tmp_path, ranges="gone.txt")))
    (tmp_path / "bin.txt").write_bytes(b"\xff\xfe\x00")
    with pytest.raises(LogFormatError, match=r"bin\.txt: cannot read log file"):
        read_text_log(read_log_spec(_spec(tmp_path, ranges="bin.txt")))


def test_header_names(tmp_path: Path) -> None:
    (tmp_path / "p.txt").write_text("0 0 0 0\n")
    (tmp_path / "r.txt").write_text("time,who,dist\n0,s0,1\n")
    spec = read_log_spec(_spec(tmp_path, range_columns="sensor = 'WHO', range = 'dist'"))
    np.testing.assert_allclose(read_text_log(spec).readings.r, [1e-3])
    spec = read_log_spec(_spec(tmp_path, range_columns="sensor = 'who', range = 'far'"))
    with pytest.raises(
        LogFormatError, match=r"r\.txt:1: no column 'far' \(for 'range'\); the header"
    ):
        read_text_log(spec)
    (tmp_path / "r.txt").write_text("0,s0,1\n")
    with pytest.raises(LogFormatError, match=r"column 'range' is named 'far' but the file has no"):
        read_text_log(spec)


# ---------------------------------------------------------------------------- the dataset

needs_udacity = pytest.mark.skipif(not UDACITY.is_dir(), reason="../shared dataset not present")


def _udacity_spec(tmp_path: Path) -> Path:
    text = SPEC_EXAMPLE.read_text().replace('file = "', f'file = "{UDACITY.resolve()}/')
    path = tmp_path / "udacity.toml"
    path.write_text(text)
    return path


@needs_udacity
def test_udacity_log_reads(tmp_path: Path) -> None:
    log = read_text_log(read_log_spec(_udacity_spec(tmp_path)))
    assert log.summary.readings == 413 * 8
    assert log.summary.no_pose == 0
    # The README: 32 % of the readings are 5110 mm (no echo).
    assert log.summary.no_echo / log.summary.readings == pytest.approx(0.32, abs=0.01)
    assert log.summary.duration == pytest.approx(92.837)
    assert np.nanmin(log.readings.r) == pytest.approx(0.4)


@needs_udacity
def test_udacity_handedness_evidence(tmp_path: Path) -> None:
    """The chosen angles give tighter echo points than their mirror image (docs/real-logs.md)."""
    log = read_text_log(read_log_spec(_udacity_spec(tmp_path)))
    rd = log.readings
    assert rd.t is not None
    # Robot heading per reading: theta minus the mount yaw; mirroring negates the mount yaw.
    names = [f"r{i}" for i in range(8)]
    assert rd.sensor is not None
    yaw = np.array([math.radians(a) for a in (-90, -37.5, -22.5, -7.5, 7.5, 22.5, 37.5, 90)])
    mount = yaw[[names.index(str(s)) for s in rd.sensor]]
    heading = rd.theta - mount
    echo = np.isfinite(rd.r)

    def cells(theta: np.ndarray) -> int:
        hx = rd.x[echo] + rd.r[echo] * np.cos(theta[echo])
        hy = rd.y[echo] + rd.r[echo] * np.sin(theta[echo])
        return len(set(zip(np.floor(hx / 0.2).tolist(), np.floor(hy / 0.2).tolist(), strict=True)))

    chosen, mirrored = cells(heading + mount), cells(heading - mount)
    assert chosen < 0.93 * mirrored


def test_empty_range_cell_is_no_echo_and_one_file_head_column(tmp_path: Path) -> None:
    (tmp_path / "run.csv").write_text("0,1,2,0,90,\n0.1,1,2,0,180,2.5\n")
    spec = LogSpec.from_options(
        tmp_path / "run.csv", rig=BUILTIN_RIGS["rotating"], units=Units(angle="deg")
    )
    log = read_text_log(spec)
    np.testing.assert_allclose(log.readings.r, [math.inf, 2.5])
    np.testing.assert_allclose(log.readings.theta, [math.pi / 2, math.pi])


def test_one_file_with_every_column_under_poses(tmp_path: Path) -> None:
    (tmp_path / "run.txt").write_text("0.0 1000 0 90 s3 1500\n")
    (tmp_path / "log.toml").write_text(
        'rig = "p3dx"\n[units]\nlength = "mm"\nangle = "deg"\n[poses]\nfile = "run.txt"\n'
        "columns = { t = 1, x = 2, y = 3, yaw = 4, sensor = 5, range = 6 }\n"
    )
    rd = read_text_log(read_log_spec(tmp_path / "log.toml")).readings
    # Robot at (1, 0) facing +y; p3dx s3 sits at (0.166, 0.027): map (1 - 0.027, 0.166).
    np.testing.assert_allclose([rd.x[0], rd.y[0], rd.r[0]], [0.973, 0.166, 1.5])
