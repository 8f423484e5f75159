"""Rigs: TOML format, built-in profiles, sensor_poses by hand, and the drawing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from respgrid.core.sonar import SonarModel
from respgrid.errors import ConfigError, OutputExistsError, RigFormatError
from respgrid.io.rigs import (
    BUILTIN_RIGS,
    Rig,
    SensorMount,
    load_rig,
    rig_from_toml,
    rig_to_toml,
    sensor_poses,
)


def test_p3dx_matches_aria_profile() -> None:
    rig = BUILTIN_RIGS["p3dx"]
    assert len(rig.sensors) == 16
    s3 = rig.sensors[3]
    assert (s3.x, s3.y, round(math.degrees(s3.yaw), 9)) == (0.166, 0.027, 10.0)
    s12 = rig.sensors[12]
    assert (s12.x, s12.y, round(math.degrees(s12.yaw), 9)) == (-0.255, 0.027, 170.0)
    assert {s.max_range for s in rig.sensors} == {5.0}
    # The ring is left-right symmetric: sensor i mirrors sensor 7 - i (front ring).
    for i in range(8):
        a, b = rig.sensors[i], rig.sensors[7 - i]
        assert (a.x, a.y, a.yaw) == pytest.approx((b.x, -b.y, -b.yaw))


def test_rotating_is_the_papers_head() -> None:
    (head,) = BUILTIN_RIGS["rotating"].sensors
    assert head.rotating
    assert head.steps == 48  # 360 / 7.5
    assert (head.x, head.y, head.yaw) == (0.0, 0.0, 0.0)


def test_sensor_poses_by_hand() -> None:
    rig = Rig(
        name="t",
        sensors=(
            SensorMount(name="a", x=0.2, y=0.1, yaw=math.pi / 2),
            SensorMount(name="b", x=-0.5, y=0.0, yaw=math.pi),
        ),
    )
    # Robot at (1, 2) facing +y: sensor a's (0.2, 0.1) becomes (1 - 0.1, 2 + 0.2), axis pi.
    # Robot at (0, 0) facing -x: b's (-0.5, 0) becomes (0.5, 0), axis 2pi (not wrapped).
    x, y, th = sensor_poses([[1.0, 2.0, math.pi / 2], [0.0, 0.0, math.pi]], [0, 1], rig)
    np.testing.assert_allclose(x, [0.9, 0.5], atol=1e-12)
    np.testing.assert_allclose(y, [2.2, 0.0], atol=1e-12)
    np.testing.assert_allclose(th, [math.pi, 2 * math.pi])


def test_sensor_poses_rotating_head_adds_head_angle() -> None:
    rig = Rig(
        name="mix",
        sensors=(
            SensorMount(name="fixed", x=1.0, yaw=0.1),
            SensorMount(name="head", rotating=True, steps=4, yaw=0.5),
        ),
    )
    x, y, th = sensor_poses([[0, 0, 1.0], [0, 0, 1.0]], [0, 1], rig, head_angle=[9.0, 0.25])
    np.testing.assert_allclose(th, [1.1, 1.75])  # the fixed sensor ignores its head angle
    np.testing.assert_allclose(x, [math.cos(1.0), 0.0])
    np.testing.assert_allclose(y, [math.sin(1.0), 0.0])


def test_sensor_poses_errors() -> None:
    rig = BUILTIN_RIGS["p3dx"]
    with pytest.raises(RigFormatError, match="got 2 robot poses but 1 sensor indices"):
        sensor_poses(np.zeros((2, 3)), [0], rig)
    with pytest.raises(RigFormatError, match="sensor index out of range for rig 'p3dx' with 16"):
        sensor_poses(np.zeros((1, 3)), [16], rig)
    rot = BUILTIN_RIGS["rotating"]
    with pytest.raises(RigFormatError, match="rotating head: head_angle is required"):
        sensor_poses(np.zeros((1, 3)), [0], rot)
    with pytest.raises(RigFormatError, match="got 1 poses but 2 head angles"):
        sensor_poses(np.zeros((1, 3)), [0], rot, head_angle=[0.0, 1.0])


def test_toml_round_trip_of_builtins() -> None:
    for rig in BUILTIN_RIGS.values():
        back = rig_from_toml(rig_to_toml(rig), source="x.toml")
        assert back.name == rig.name
        for a, b in zip(back.sensors, rig.sensors, strict=True):
            assert a.name == b.name
            assert (a.x, a.y, a.yaw, a.beam_width) == pytest.approx((b.x, b.y, b.yaw, b.beam_width))
            assert (a.min_range, a.max_range, a.rotating, a.steps) == (
                b.min_range,
                b.max_range,
                b.rotating,
                b.steps,
            )


def test_defaults_and_file_loading(tmp_path: Path) -> None:
    path = tmp_path / "front.toml"
    path.write_text("[[sensor]]\nyaw_deg = -90\n[[sensor]]\nname = 'b'\nrotating = true\n")
    rig = load_rig(path)
    assert rig.name == "front"
    assert [s.name for s in rig.sensors] == ["s0", "b"]
    assert rig.sensors[0].yaw == pytest.approx(-math.pi / 2)
    assert rig.sensors[0].beam_width == pytest.approx(math.radians(20))
    assert (rig.sensors[0].min_range, rig.sensors[0].max_range) == (0.1, 10.0)
    assert rig.sensors[1].steps == 48
    assert rig.index("b") == 1
    assert load_rig("p3dx") is BUILTIN_RIGS["p3dx"]


def test_sonar_model_takes_beam_and_ranges() -> None:
    mount = SensorMount(name="a", beam_width=0.3, min_range=0.2, max_range=4.0)
    model = mount.sonar_model(SonarModel(echo_cap=0.9))
    assert (model.beam_width, model.min_range, model.max_range, model.echo_cap) == (
        0.3,
        0.2,
        4.0,
        0.9,
    )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[[sensor]]\nx = = 1\n", r"r\.toml:2: not valid TOML: Invalid value \(column 5\)"),
        ("colour = 'red'\n[[sensor]]\n", r"r\.toml: unknown keys \['colour'\]"),
        ("name = 'x'\n", r"r\.toml: expected at least one \[\[sensor\]\] table"),
        ("sensor = [1]\n", r"r\.toml: sensor 0 must be a table \(got 1\)"),
        ("[[sensor]]\nheight = 1\n", r"r\.toml: sensor 0 \('s0'\): unknown keys \['height'\]"),
        ("[[sensor]]\nrotating = 1\n", r"sensor 0 \('s0'\): rotating must be true or false"),
        ("[[sensor]]\nsteps = 2.5\n", r"sensor 0 \('s0'\): steps must be an integer"),
        ("[[sensor]]\nname = 3\n", r"sensor 0 \(3\): name must be a string \(got 3\)"),
        ("[[sensor]]\nx = 'near'\n", r"sensor 0 \('s0'\): x must be a number \(got 'near'\)"),
        ("[[sensor]]\nx = true\n", r"x must be a number \(got True\)"),
        ("[[sensor]]\nbeam_width_deg = 200\n", r"r\.toml: sensor 's0': beam width must be in"),
        ("[[sensor]]\nx = nan\n", r"sensor 's0': x must be finite \(got nan\)"),
        ("[[sensor]]\nmin_range = 3\nmax_range = 2\n", r"need 0 <= min_range < max_range"),
        ("[[sensor]]\nsteps = 4\n", r"steps must be 0 for a fixed sensor \(got 4\)"),
        ("[[sensor]]\nrotating = true\nsteps = 0\n", r"a rotating head needs steps >= 1"),
        ("[[sensor]]\nname='a'\n[[sensor]]\nname='a'\n", r"r\.toml: rig 'r': duplicate sensor"),
    ],
)
def test_bad_rig_toml(text: str, message: str) -> None:
    with pytest.raises(RigFormatError, match=message):
        rig_from_toml(text, source="r.toml")


def test_direct_construction_errors() -> None:
    with pytest.raises(RigFormatError, match="sensor name must not be empty"):
        SensorMount(name="")
    with pytest.raises(RigFormatError, match="rig 'e' has no sensors"):
        Rig(name="e", sensors=())
    with pytest.raises(RigFormatError, match="rig 'p3dx' has no sensor 'zz'; it has: s0, s1"):
        BUILTIN_RIGS["p3dx"].index("zz")


def test_load_rig_errors(tmp_path: Path) -> None:
    with pytest.raises(RigFormatError, match=r"no rig 'nope': not a built-in rig \(p3dx, rotating"):
        load_rig("nope")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe[[sensor]]")
    with pytest.raises(RigFormatError, match=r"bad\.toml: cannot read rig file"):
        load_rig(bad)


def test_draw_rig(tmp_path: Path) -> None:
    from PIL import Image

    from respgrid.viz.rigs import draw_rig

    out = draw_rig(BUILTIN_RIGS["rotating"], tmp_path / "rig.png")
    with Image.open(out) as img:
        assert img.size == (600, 600)
        # Something was drawn: the image is not a single colour.
        assert len(img.getcolors(maxcolors=100_000) or []) > 10
    with pytest.raises(OutputExistsError, match=r"rig\.png exists"):
        draw_rig(BUILTIN_RIGS["p3dx"], out)
    with pytest.raises(ConfigError, match=r"beam_length must be a finite length > 0 m \(got 0"):
        draw_rig(BUILTIN_RIGS["p3dx"], tmp_path / "x.png", beam_length=0.0)


def test_readings_from_robot_poses_checks_lengths() -> None:
    from respgrid.io.rigs import readings_from_robot_poses

    with pytest.raises(RigFormatError, match="got 1 robot poses but 2 ranges"):
        readings_from_robot_poses([[0.0, 0.0, 0.0]], [0], [1.0, 2.0], BUILTIN_RIGS["p3dx"])
    rd = readings_from_robot_poses([[0.0, 0.0, 0.0]], [1], [1.0], BUILTIN_RIGS["p3dx"], t=[3.0])
    assert rd.t is not None
    assert (rd.t.tolist(), str(rd.sensor[0]) if rd.sensor is not None else "") == ([3.0], "s1")
