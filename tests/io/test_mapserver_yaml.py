"""The map_server YAML is written by a real YAML emitter: hostile names round-trip, the
origin carries no float noise, and PyYAML (as ROS's loaders would) reads what we write."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yaml

from respgrid.core.grid import GridSpec
from respgrid.errors import MapFormatError
from respgrid.io.mapserver import MapServerMap, read_map_server, write_map_server

HOSTILE = [
    "lab #2",
    "it's",
    'say "hi"',
    "key: value",
    "- dash",
    "[list]",
    "{map}",
    "& anchor",
    "* alias",
    "! tag",
    "%percent",
    "@at",
    "`tick",
    "| pipe",
    "> fold",
    "123",
    "true",
    "null",
    "~",
    " leading space",
    "trailing space ",
    "tab\there",
    "esc\x1b[2Jclear",
    "bell\x07",
    "ünïcødé 地図",
    "back\\slash",
    "new\nline",
]


def _map(origin: tuple[float, float] = (1.5, -0.75)) -> MapServerMap:
    spec = GridSpec(resolution=0.25, shape=(2, 3), origin=origin)
    occupied = np.array([[True, False, False], [False, False, True]])
    free = np.array([[False, True, False], [False, True, False]])
    return MapServerMap.from_classes(spec, occupied, free)


@pytest.mark.parametrize("name", HOSTILE)
@pytest.mark.parametrize("mode", ["trinary", "scale"])
def test_hostile_names_round_trip(tmp_path: Path, name: str, mode: str) -> None:
    m = _map()
    yaml_path, image_path = write_map_server(tmp_path / f"{name}.yaml", m, mode=mode)
    document = yaml.safe_load(yaml_path.read_text(encoding="utf-8"))
    assert document["image"] == image_path.name  # what ROS's loaders read
    back = read_map_server(yaml_path)
    assert back.spec == m.spec
    for attr in ("occupied", "free", "unknown"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(m, attr))


def test_image_name_with_hash_is_quoted(tmp_path: Path) -> None:
    yaml_path, _ = write_map_server(tmp_path / "lab #2.yaml", _map())
    assert "image: 'lab #2.pgm'" in yaml_path.read_text().splitlines()


def test_origin_has_no_float_noise(tmp_path: Path) -> None:
    m = _map(origin=(0.1 + 0.2, -1.2000000000000002))
    yaml_path, _ = write_map_server(tmp_path / "m.yaml", m)
    assert "origin: [0.3, -1.2, 0.0]" in yaml_path.read_text().splitlines()
    back = read_map_server(yaml_path)
    assert back.spec.origin == (0.3, -1.2)


def test_utm_origin_keeps_its_centimetres(tmp_path: Path) -> None:
    m = _map(origin=(512345.67, 5412345.89))
    yaml_path, _ = write_map_server(tmp_path / "m.yaml", m)
    assert read_map_server(yaml_path).spec.origin == (512345.67, 5412345.89)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("- a\n- b\n", r"m\.yaml:1: expected a top-level 'key: value' line"),
        ("image: m.pgm\n---\nimage: n.pgm\n", r"m\.yaml:\d: expected a top-level 'key: value'"),
        ("[a]: 1\n", r"m\.yaml:1: expected a 'key: value' line, got a complex key"),
        ("origin: [[1], 2, 3]\n", r"m\.yaml:1: expected a list of numbers, got a nested value"),
        ("origin: {a: 1}\n", r"m\.yaml:1: expected a value, got a mapping"),
        ("origin: " + "[" * 5000 + "]" * 5000 + "\n", r"m\.yaml(:1)?: "),
    ],
)
def test_yaml_that_is_no_map_server_yaml(tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(MapFormatError, match=message):
        read_map_server(tmp_path / "m.yaml")


def test_numbers_in_exponent_form_are_numbers(tmp_path: Path) -> None:
    """YAML 1.1 reads ``5e-1`` as a string; map_server's loaders (and ours) read a number."""
    write_map_server(tmp_path / "m.yaml", _map())
    text = (tmp_path / "m.yaml").read_text().replace("resolution: 0.25", "resolution: 25e-2")
    (tmp_path / "m.yaml").write_text(text)
    assert read_map_server(tmp_path / "m.yaml").spec.resolution == 0.25
