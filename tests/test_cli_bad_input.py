"""Issue 15, through the command line as a careless user runs it: every case of the issue's
"Found" list that ends in an error or a warning, and a property test over argument lists
and small hostile files (exit status in {0, 1, 2, 130}, never a traceback)."""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from respgrid.cli import main
from respgrid.io.robotlog import LogSummary

HEADER = "t,x,y,theta,range"
WORLD = Path(__file__).resolve().parents[1] / "src" / "respgrid" / "sim" / "worlds"


def _csv(path: Path, rows: list[tuple[float, float, float, float]], count: int = 1) -> Path:
    lines = [HEADER]
    lines += [f"{i},{x},{y},{th},{r}" for i, (x, y, th, r) in enumerate(rows * count)]
    path.write_text("\n".join(lines) + "\n")
    return path


def _room(
    tmp_path: Path, name: str = "run.csv", *, theta_scale: float = 1.0, range_scale: float = 1.0
) -> Path:
    rows = []
    for i in range(48):
        theta = 2 * math.pi * i / 48
        rows.append((1.5, 1.5, theta * theta_scale, 1.4 * range_scale))
    return _csv(tmp_path / name, rows)


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        status = main(argv)
    except SystemExit as exc:  # argparse
        status = int(exc.code or 0)
    out, err = capsys.readouterr()
    assert "Traceback" not in err
    return status, out, err


def _error(argv: list[str], capsys: pytest.CaptureFixture[str], match: str) -> str:
    status, _, err = _run(argv, capsys)
    assert status == 1, err
    assert err.startswith("error: "), err
    assert re.search(match, err), err
    return err


# ------------------------------------------------------------------------- tracebacks


def test_x_1e308_is_an_error_naming_both_lines(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _csv(tmp_path / "run.csv", [(1, 1, 0, 2), (1e308, 1, 1.57, 2)])
    _error(
        ["build", str(csv), "--out", str(tmp_path / "m")],
        capsys,
        r"run\.csv:2 \(x = 1 m\) and .*run\.csv:3 \(x = 1e\+308 m\) are 1e\+308 m apart",
    )
    assert not list(tmp_path.glob("m.*"))


@pytest.mark.parametrize("margin", ["0.5", "1e4"])
def test_readings_100_km_apart(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], margin: str
) -> None:
    csv = _csv(tmp_path / "run.csv", [(0, 0, 0, 2), (1e5, 0, 1.57, 2)])
    _error(
        ["build", str(csv), "--out", str(tmp_path / "m"), "--margin", margin],
        capsys,
        r"are 1e\+05 m apart: the map over them and .* m around .* needs .* GB, more than "
        r"the .* GB of memory "
        r"available; check the units of x and y, use coarser cells \(--resolution\)",
    )


def test_out_under_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "afile").write_text("x")
    csv = _room(tmp_path)
    _error(["build", str(csv), "--out", str(tmp_path / "afile" / "m")], capsys, r"is a file")
    _error(["build", str(csv), "--out", "/proc/respgrid-m"], capsys, r"cannot write /proc/")


@pytest.mark.parametrize(
    ("edit", "extra", "match"),
    [
        (
            ("sweeps = 18", "sweeps = 1000000000"),
            [],
            r"1000000000 sweeps of .* readings needs "
            r".* GB, more than .*; use fewer sweeps",
        ),
        (
            ("[8.0, 1.8]]", "[1e308, 1.8]]"),
            [],
            r"w\.toml:\d+: polyline 'north-wall': points must "
            r"lie within 1e\+06 m of the origin",
        ),
        (
            None,
            ["--resolution", "1e-7"],
            r"truth grid of 1e-07 m cells needs .*; use coarser "
            r"cells \(--resolution",
        ),
        (None, ["--sweeps", "1000000000"], r"1000000000 sweeps of"),
    ],
)
def test_simulate_refuses_before_work(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    edit: tuple[str, str] | None,
    extra: list[str],
    match: str,
) -> None:
    world = tmp_path / "w.toml"
    text = (WORLD / "mirror-hallway.toml").read_text()
    world.write_text(text.replace(*edit) if edit else text)
    _error(["simulate", str(world), "--out", str(tmp_path / "run"), *extra], capsys, match)
    assert not (tmp_path / "run").exists()


def test_simulate_out_an_existing_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "afile").write_text("x")
    _error(
        ["simulate", "mirror-hallway", "--out", str(tmp_path / "afile")],
        capsys,
        r"cannot write .*afile/readings\.csv: .*afile is a file, not a folder",
    )


# ------------------------------------------------------------------------- silent wrong results


def test_degrees_warn_and_build(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _room(tmp_path, theta_scale=180 / math.pi)
    status, _out, err = _run(["build", str(csv), "--out", str(tmp_path / "m")], capsys)
    assert status == 0
    assert re.search(
        r"^warning: .*run\.csv: theta is beyond \+-2 pi in 4\d of 48 readings .*did "
        r"you pass degrees\?",
        err,
        re.M,
    ), err
    assert (tmp_path / "m.npz").exists()


@pytest.mark.parametrize("scale", [100.0, 1000.0])
def test_ranges_in_cm_or_mm_warn(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], scale: float
) -> None:
    csv = _room(tmp_path, range_scale=scale)
    status, _, err = _run(["build", str(csv), "--out", str(tmp_path / "m")], capsys)
    assert status == 0
    assert "warning: " in err
    assert "48 of 48 readings are no echo" in err
    assert "ranges in mm or cm, or max range too small?" in err


def test_every_reading_outside_bounds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _room(tmp_path)
    _error(
        ["build", str(csv), "--out", str(tmp_path / "m"), "--bounds", "100,100,110,110"],
        capsys,
        r"every one of the 48 readings is more than the max range 10 m outside "
        r"--bounds 100,100,110,110",
    )


def test_theta_1e308(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _csv(tmp_path / "run.csv", [(1, 1, 0, 2), (1, 1, 1e308, 2)])
    _error(
        ["build", str(csv), "--out", str(tmp_path / "m")],
        capsys,
        r"run\.csv:3: theta = 1e\+308 is no angle in radians",
    )


def test_negative_or_nan_range_names_the_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _csv(tmp_path / "run.csv", [(1, 1, 0, 2), (1, 1, 1, -2), (1, 1, 2, math.nan)])
    status, _, err = _run(["build", str(csv), "--out", str(tmp_path / "m")], capsys)
    assert status == 0
    assert re.search(
        r"warning: 2 readings with a negative or NaN range are skipped: "
        r".*run\.csv:3, .*run\.csv:4",
        err,
    ), err


def test_export_thresholds_outside_range(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    csv = _room(tmp_path)
    assert _run(["build", str(csv), "--out", str(tmp_path / "m")], capsys)[0] == 0
    state = str(tmp_path / "m.npz")
    _error(
        [
            "export",
            state,
            "--format",
            "map-server",
            "--out",
            str(tmp_path / "e"),
            "--occupied-thresh",
            "2",
        ],
        capsys,
        r"occupied threshold 2 is outside \[0, 1\]",
    )
    assert not list(tmp_path.glob("e.*"))


def test_merge_a_map_with_itself(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _room(tmp_path)
    assert _run(["build", str(csv), "--out", str(tmp_path / "a")], capsys)[0] == 0
    a = str(tmp_path / "a.npz")
    copy = tmp_path / "copy.npz"
    copy.write_bytes(Path(a).read_bytes())
    for states in ([a, a], [a, str(copy)]):
        _error(
            ["merge", *states, "--out", str(tmp_path / "m.npz")],
            capsys,
            r"holds the same map as .*a\.npz \(same state checksum\).*--allow-duplicates",
        )
    status, _, _ = _run(
        ["merge", a, a, "--out", str(tmp_path / "m.npz"), "--allow-duplicates"], capsys
    )
    assert status == 0


def test_same_input_twice_warns(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = str(_room(tmp_path))
    status, _, err = _run(["build", csv, csv, "--out", str(tmp_path / "m")], capsys)
    assert status == 0
    assert "is the same input as" in err


def test_export_lab_2_reads_back(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from respgrid.io.mapserver import read_map_server

    csv = _room(tmp_path)
    assert _run(["build", str(csv), "--out", str(tmp_path / "m")], capsys)[0] == 0
    status, _, _ = _run(
        [
            "export",
            str(tmp_path / "m.npz"),
            "--format",
            "map-server",
            "--out",
            str(tmp_path / "lab #2"),
        ],
        capsys,
    )
    assert status == 0
    text = (tmp_path / "lab #2.yaml").read_text()
    assert yaml.safe_load(text)["image"] == "lab #2.pgm"
    origin = yaml.safe_load(text)["origin"]
    assert all(len(repr(v)) < 12 for v in origin)  # no float noise
    assert read_map_server(tmp_path / "lab #2.yaml").occupied.any()


def test_summary_counts_like_export(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from respgrid import ResponseGrid
    from respgrid.mapping.freespace import FreeSpaceThresholds

    csv = _room(tmp_path)
    status, out, _ = _run(["build", str(csv), "--out", str(tmp_path / "m")], capsys)
    assert status == 0
    grid = ResponseGrid.load(tmp_path / "m.npz")
    count = int(np.count_nonzero(grid.occupancy() > FreeSpaceThresholds().occupied))
    assert f"occupancy  {count} cells above 0.65 (the occupied threshold of export)" in out


def test_huge_cells(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    csv = _room(tmp_path)
    _error(
        ["build", str(csv), "--out", str(tmp_path / "m"), "--resolution", "1e6"],
        capsys,
        r"--resolution 1e\+06 m is larger than the max range 10 m",
    )


def test_names_from_bags_are_printed_escaped() -> None:
    summary = LogSummary(
        source="a.bag",
        kind="ROS 1 bag",
        sensors=("s\x1b[2J",),
        start=0.0,
        end=1.0,
        readings=1,
        no_echo=0,
        topics=(("/sonar\x1b]0;x\x07\nerror: fake", "sensor_msgs/msg/Range", 1),),
    )
    text = "\n".join(summary.lines())
    assert "\x1b" not in text
    assert "\x07" not in text
    assert "\\x1b[2J" in text
    assert "\nerror: fake" not in text


def test_in_a_subprocess_no_traceback(tmp_path: Path) -> None:
    """The whole command as a user runs it: the message, exit 1, no traceback."""
    csv = _csv(tmp_path / "run.csv", [(1, 1, 0, 2), (1e308, 1, 1.57, 2)])
    done = subprocess.run(
        [sys.executable, "-m", "respgrid.cli", "build", str(csv), "--out", str(tmp_path / "m")],
        capture_output=True,
        text=True,
        check=False,
        timeout=300,
    )
    assert done.returncode == 1
    assert done.stderr.startswith("error: ")
    assert "Traceback" not in done.stderr
    assert "Warning" not in done.stderr  # no RuntimeWarning from numpy either


# ------------------------------------------------------------------------- property test

_NUMBERS = st.sampled_from(
    ["0", "-1", "1e308", "-1e308", "nan", "inf", "1e-7", "0.04", "1e6", "2", "abc", "", "1,2"]
)
_CELLS = st.sampled_from(["0", "1", "-1", "1e308", "nan", "inf", "", "x", "90", "1e4", "2.5"])


@st.composite
def _hostile_csv(draw: st.DrawFn) -> str:
    header = draw(st.sampled_from([HEADER, "t,x,y,theta,range,sensor", "x,y,theta", "", "#"]))
    rows = draw(st.lists(st.lists(_CELLS, min_size=3, max_size=6), min_size=0, max_size=6))
    return "\n".join([header, *(",".join(r) for r in rows)]) + "\n"


@st.composite
def _command(draw: st.DrawFn) -> list[str]:
    command = draw(
        st.sampled_from(["build", "info", "export", "merge", "rig", "world", "simulate", "x"])
    )
    options = {
        "build": [
            "--resolution",
            "--margin",
            "--max-range",
            "--min-range",
            "--directions",
            "--bounds",
            "--beam-width-deg",
            "--tile-cells",
            "--method",
            "--half-life",
        ],
        "export": ["--occupied-thresh", "--free-thresh", "--coverage", "--pool", "--mode"],
        "merge": ["--transform"],
        "simulate": ["--resolution", "--margin-db", "--multipath-order", "--seed"],
    }.get(command, [])
    argv = [command]
    if command == "build":
        argv += ["{csv}", "--out", draw(st.sampled_from(["{out}/m", "{out}/sub/m", "{csv}"]))]
    elif command == "info":
        argv += [draw(st.sampled_from(["{csv}", "{out}/none.bag", "{out}"]))]
    elif command == "export":
        fmt = draw(st.sampled_from(["map-server", "png", "rosbag", "diagnostics", "jpeg"]))
        argv += ["{state}", "--format", fmt, "--out", "{out}/e"]
    elif command == "merge":
        argv += ["{state}", draw(st.sampled_from(["{state}", "{csv}"])), "--out", "{out}/mm.npz"]
    elif command == "rig":
        argv += ["show", draw(st.sampled_from(["p3dx", "nope", "{csv}"])), "--out", "{out}/r.png"]
    elif command == "simulate":
        world = draw(st.sampled_from(["mirror-hallway", "{csv}", "nope"]))
        sweeps = draw(st.sampled_from(["1", "0", "-1", "1000000000", "x"]))
        argv += [world, "--out", "{out}/sim", "--sweeps", sweeps, "--no-picture"]
    elif command == "world":
        argv += [
            "show",
            draw(st.sampled_from(["paper-lab", "{csv}", "nope"])),
            "--out",
            "{out}/w.png",
        ]
    chosen = draw(st.lists(st.sampled_from(options), max_size=3, unique=True)) if options else []
    for option in chosen:
        argv += [option, draw(_NUMBERS)]
    return argv


@pytest.fixture(scope="module")
def state(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("state")
    csv = _room(folder)
    assert main(["build", str(csv), "--out", str(folder / "m"), "--resolution", "0.1"]) == 0
    return folder / "m.npz"


@settings(
    max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(argv=_command(), text=_hostile_csv())
def test_any_command_line_ends_cleanly(
    tmp_path_factory: pytest.TempPathFactory,
    capsys: pytest.CaptureFixture[str],
    state: Path,
    argv: list[str],
    text: str,
) -> None:
    folder = tmp_path_factory.mktemp("run")
    csv = folder / "in.csv"
    csv.write_text(text)
    out = folder / "out"
    out.mkdir()
    filled = [a.format(csv=csv, out=out, state=state) for a in argv]
    status, _, err = _run(filled, capsys)
    assert status in (0, 1, 2, 130), (filled, err)
    if status == 1:
        assert err.startswith(("error: ", "warning: ")), (filled, err)
        assert re.search(r"^error: ", err, re.M), (filled, err)
        assert not any(out.rglob("*")), (filled, sorted(out.rglob("*")))  # no partial output


def test_an_unforeseen_memory_error_is_still_an_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    import respgrid.cli.build as build

    def no_memory(*args: object, **kwargs: object) -> None:
        raise MemoryError("Unable to allocate 7.45 GiB for an array")

    monkeypatch.setattr(build, "build", no_memory)  # the pipeline's build, as the CLI calls it
    csv = _room(tmp_path)
    _error(
        ["build", str(csv), "--out", str(tmp_path / "m")],
        capsys,
        r"^error: out of memory \(Unable to allocate 7\.45 GiB for an array\); use coarser cells",
    )
