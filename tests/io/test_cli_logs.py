"""The command line on real-robot inputs: build LOG, info, export, rig show, and bad input."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from respgrid.cli import main
from respgrid.io.mapserver import read_map_server
from respgrid.mapping.mapper import ResponseGrid

REPO = Path(__file__).resolve().parents[2]
UDACITY = REPO / ".." / "shared" / "datasets" / "udacity-robond-8sonar"
SPEC_EXAMPLE = REPO / "docs" / "examples" / "udacity-robond-8sonar.toml"


def _corridor_log(tmp_path: Path) -> Path:
    """A robot driving along +x between walls at y = +1 and y = -1, two side sonars (mm, deg)."""
    poses = ["t x_mm y_mm yaw_deg"]
    ranges = ["t left right"]
    for i in range(40):
        t = 0.1 * i
        poses.append(f"{t:.1f} {100 * i} 0 0")
        ranges.append(f"{t:.1f} 900 {5000 if i % 7 == 0 else 900}")
    (tmp_path / "poses.txt").write_text("\n".join(poses) + "\n")
    (tmp_path / "ranges.txt").write_text("\n".join(ranges) + "\n")
    (tmp_path / "rig.toml").write_text(
        "[[sensor]]\nname = 'left'\ny = 0.1\nyaw_deg = 90\nmax_range = 4.0\n"
        "[[sensor]]\nname = 'right'\ny = -0.1\nyaw_deg = -90\nmax_range = 4.0\n"
    )
    spec = tmp_path / "log.toml"
    spec.write_text(
        'rig = "rig.toml"\nno_echo = 5000\n[units]\nlength = "mm"\nangle = "deg"\n'
        '[poses]\nfile = "poses.txt"\ncolumns = { t = 1, x = 2, y = 3, yaw = 4 }\n'
        '[ranges]\nfile = "ranges.txt"\ncolumns = { t = 1, ranges = [2, 3] }\n'
    )
    return spec


def test_build_log_spec_writes_state_picture_and_map(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    spec = _corridor_log(tmp_path)
    prefix = tmp_path / "out" / "corridor"
    assert main(["build", str(spec), "--resolution", "0.05", "--out", str(prefix)]) == 0
    out = capsys.readouterr().out
    assert "readings: 80" in out
    assert "no echo: 6 (7.5 %)" in out
    for suffix in (".npz", ".png", ".yaml", ".pgm"):
        assert (prefix.parent / f"corridor{suffix}").is_file()
    m = read_map_server(prefix.with_suffix(".yaml"))
    row, col = m.spec.to_cell(2.0, 1.0)
    assert m.occupied[row - 1 : row + 2, col].any()  # the left wall
    grid = ResponseGrid.load(prefix.with_suffix(".npz"))
    assert grid.used == 80
    # Refuses to overwrite, and writes nothing new.
    assert main(["build", str(spec), "--out", str(prefix)]) == 1
    assert "exists" in capsys.readouterr().err


def test_build_column_log_by_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _corridor_log(tmp_path)
    args = [
        "build",
        str(tmp_path / "ranges.txt"),
        "--poses",
        str(tmp_path / "poses.txt"),
        "--rig",
        str(tmp_path / "rig.toml"),
        "--length-unit",
        "mm",
        "--angle-unit",
        "deg",
        "--no-echo-value",
        "5000",
        "--out",
        str(tmp_path / "opt"),
    ]
    assert main(args) == 0
    assert "no echo: 6 (7.5 %)" in capsys.readouterr().out


def test_info_and_bad_logs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = _corridor_log(tmp_path)
    assert main(["info", str(spec)]) == 0
    out = capsys.readouterr().out
    assert "sensors: 2 (left, right)" in out
    assert "duration: 3.900 s" in out
    (tmp_path / "ranges.txt").write_text("")
    assert main(["info", str(spec)]) == 1
    assert "ranges.txt: empty log: no data rows" in capsys.readouterr().err
    assert main(["info", str(tmp_path / "poses.txt")]) == 1
    assert "not a log spec (.toml) or bag" in capsys.readouterr().err
    prefix = tmp_path / "x"
    assert main(["build", str(spec), "--out", str(prefix)]) == 1
    assert "empty log" in capsys.readouterr().err
    assert list(tmp_path.glob("x*")) == []


def test_export_every_format(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = _corridor_log(tmp_path)
    prefix = tmp_path / "c"
    assert main(["build", str(spec), "--method", "winner-take-all", "--out", str(prefix)]) == 0
    state = str(prefix) + ".npz"
    assert main(["export", state, "--format", "png", "--out", str(tmp_path / "p")]) == 0
    assert "p-direction.png" in capsys.readouterr().out
    args = ["export", state, "--format", "map-server", "--mode", "scale", "--out"]
    assert main([*args, str(tmp_path / "s"), "--occupied-thresh", "0.3"]) == 0
    assert read_map_server(tmp_path / "s.yaml").mode == "scale"
    assert main(["export", state, "--format", "map-server", "--out", str(prefix)]) == 1
    assert "exists; pass overwrite" in capsys.readouterr().err
    assert (
        main(["export", state, "--format", "map-server", "--out", str(prefix), "--overwrite"]) == 0
    )
    assert (
        main(["export", state, "--format", "map-server", "--free-thresh", "0.9", "--out", "z"]) == 1
    )
    assert "must not exceed occupied" in capsys.readouterr().err
    if pytest.importorskip("rosbags"):
        assert main(["export", state, "--format", "rosbag", "--out", str(tmp_path / "bag")]) == 0
        assert (tmp_path / "bag" / "metadata.yaml").is_file()


def test_build_and_info_on_bags(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("rosbags")
    from _bags import odometry, sonar_range, tf, transform, typestore, write_bag

    ts = typestore("ros1")
    messages = [
        (
            "/tf_static",
            "tf2_msgs/msg/TFMessage",
            0.0,
            tf(ts, [transform(ts, 0.0, "base_link", "sonar", 0.1, 0.0, 0.0)]),
        ),
    ]
    for i in range(20):
        t = 1.0 + 0.1 * i
        messages.append(("/odom", "nav_msgs/msg/Odometry", t, odometry(ts, t, 0.05 * i, 0, 0)))
        messages.append(("/sonar", "sensor_msgs/msg/Range", t, sonar_range(ts, t, "sonar", 2.0)))
    bag = write_bag(tmp_path / "run.bag", "ros1", ts, messages)
    assert main(["info", str(bag)]) == 0
    out = capsys.readouterr().out
    assert "topic /sonar [sensor_msgs/msg/Range]: 20 messages" in out
    assert "readings: 20" in out
    assert main(["build", str(bag), "--out", str(tmp_path / "m")]) == 0
    assert (tmp_path / "m.pgm").is_file()
    capsys.readouterr()
    assert main(["build", str(bag), "--topic", "/nope", "--out", str(tmp_path / "n")]) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: ")
    assert "no topic '/nope'; the bag has: /odom [nav_msgs/msg/Odometry]" in err
    assert list(tmp_path.glob("n*")) == []
    half = tmp_path / "half.bag"
    half.write_bytes(bag.read_bytes()[:900])
    assert main(["info", str(half)]) == 1
    assert "cannot read bag" in capsys.readouterr().err


def test_rig_show(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["rig", "show", "p3dx", "--out", str(tmp_path / "rig.png")]) == 0
    out = capsys.readouterr().out
    assert "s3  x +0.166 m  y +0.027 m  yaw   +10.0 deg  beam 20 deg  0.1..5 m" in out
    assert (tmp_path / "rig.png").is_file()
    assert main(["rig", "show", "nope", "--out", str(tmp_path / "x.png")]) == 1
    assert "no rig 'nope'" in capsys.readouterr().err


@pytest.mark.skipif(not UDACITY.is_dir(), reason="../shared dataset not present")
@pytest.mark.parametrize("method", ["bayes", "dempster-shafer"])
def test_udacity_corridor_walls_are_straight_and_parallel(tmp_path: Path, method: str) -> None:
    spec = tmp_path / "udacity.toml"
    spec.write_text(SPEC_EXAMPLE.read_text().replace('file = "', f'file = "{UDACITY.resolve()}/'))
    prefix = tmp_path / method
    args = ["build", str(spec), "--method", method, "--resolution", "0.05", "--out", str(prefix)]
    assert main(args) == 0
    m = read_map_server(prefix.with_suffix(".yaml"))
    x, y = m.spec.cell_centres()
    # The first leg of the corridor, x 1..10 m: the median y of each wall's occupied cells,
    # metre by metre.
    walls = []
    for lo, hi in ((0.3, 2.0), (-2.0, -0.3)):
        walls.append(
            np.array(
                [
                    np.median(y[m.occupied & (x >= a) & (x < a + 1) & (y > lo) & (y < hi)])
                    for a in range(1, 10)
                ]
            )
        )
    left, right = walls
    assert np.ptp(left) <= 0.2  # straight: within four 5 cm cells over 9 m
    assert np.ptp(right) <= 0.2
    assert np.all((left - right > 2.0) & (left - right < 2.3))  # parallel, about 2.1 m apart
    # The corridor between path and walls is free (the 0.4 m around the path is below the
    # sensors' minimum range, so it is measured only by the cones of other readings).
    for lo, hi, share in ((0.45, 1.0, 0.9), (-0.8, -0.45, 0.75)):
        strip = (x > 1) & (x < 10) & (y > lo) & (y < hi)
        assert m.free[strip].mean() > share
    assert math.isclose(m.spec.resolution, 0.05)


def test_column_log_needs_a_rig_and_a_file(tmp_path: Path) -> None:
    from respgrid.errors import ConfigError, LogFormatError
    from respgrid.io.logs import LogOptions, read_log
    from respgrid.io.rigs import BUILTIN_RIGS

    (tmp_path / "r.txt").write_text("0 0 0 0 1\n")
    with pytest.raises(ConfigError, match=r"r\.txt: a column log needs a rig \(--rig"):
        read_log(tmp_path / "r.txt")
    with pytest.raises(LogFormatError, match=r"gone\.txt: no such log"):
        read_log(tmp_path / "gone.txt", LogOptions(rig=BUILTIN_RIGS["p3dx"]))


def test_build_with_no_usable_reading(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec = _corridor_log(tmp_path)
    # Every range row is 100 s after the poses: none has a pose within the tolerance.
    text = (tmp_path / "ranges.txt").read_text().splitlines()
    shifted = [text[0]] + [f"{float(r.split()[0]) + 100:.1f} 900 900" for r in text[1:]]
    (tmp_path / "ranges.txt").write_text("\n".join(shifted) + "\n")
    assert main(["build", str(spec), "--out", str(tmp_path / "none")]) == 1
    assert "no readings to map" in capsys.readouterr().err
    assert list(tmp_path.glob("none*")) == []
