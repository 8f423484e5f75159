"""map_server YAML + image: map_server's pixel rules, round trips, malformed input."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.errors import ConfigError, MapFormatError, OutputExistsError
from respgrid.io.mapserver import (
    MapServerMap,
    occupancy_grid_values,
    read_map_server,
    write_map_server,
)

YAML = """image: {image}
resolution: 0.5
origin: [-1.0, 2.0, 0.0]
negate: {negate}
occupied_thresh: 0.65
free_thresh: {free}
{extra}"""


def _pgm(path: Path, rows: list[list[int]]) -> None:
    height, width = len(rows), len(rows[0])
    body = bytes(v for row in rows for v in row)
    path.write_bytes(f"P5\n# a comment\n{width} {height}\n255\n".encode() + body)


def _yaml(path: Path, image: str, *, negate: int = 0, free: float = 0.196, extra: str = "") -> Path:
    path.write_text(YAML.format(image=image, negate=negate, free=free, extra=extra))
    return path


def _sample_map() -> MapServerMap:
    spec = GridSpec(resolution=0.25, shape=(2, 3), origin=(1.5, -0.75))
    occupied = np.array([[True, False, False], [False, False, True]])
    free = np.array([[False, True, False], [False, True, False]])
    return MapServerMap.from_classes(spec, occupied, free)


def test_pixels_follow_map_server_rules(tmp_path: Path) -> None:
    # Top image row is the highest y: it becomes array row 1.
    _pgm(tmp_path / "m.pgm", [[0, 254, 205], [90, 89, 206]])
    m = read_map_server(_yaml(tmp_path / "m.yaml", "m.pgm"))
    assert m.spec == GridSpec(resolution=0.5, shape=(2, 3), origin=(-1.0, 2.0))
    # p = (255 - v) / 255: 90 -> 0.647 (not > 0.65), 89 -> 0.651, 206 -> 0.1922 < 0.196.
    np.testing.assert_allclose(m.probability[0], [165 / 255, 166 / 255, 49 / 255])
    np.testing.assert_allclose(m.probability[1], [1.0, 1 / 255, 50 / 255])
    assert m.occupied.tolist() == [[False, True, False], [True, False, False]]
    assert m.free.tolist() == [[False, False, True], [False, True, False]]
    assert m.unknown.tolist() == [[True, False, False], [False, False, True]]
    assert occupancy_grid_values(m).tolist() == [[-1, 100, 0], [100, 0, -1]]


def test_free_threshold_decides_205(tmp_path: Path) -> None:
    _pgm(tmp_path / "m.pgm", [[205]])
    # 205 gives p = 50/255 = 0.19608: unknown with our 0.196, free under 0.25.
    assert read_map_server(_yaml(tmp_path / "a.yaml", "m.pgm")).unknown.all()
    assert read_map_server(_yaml(tmp_path / "b.yaml", "m.pgm", free=0.25)).free.all()


def test_negate_inverts_the_grey(tmp_path: Path) -> None:
    _pgm(tmp_path / "m.pgm", [[0, 254]])
    m = read_map_server(_yaml(tmp_path / "m.yaml", "m.pgm", negate=1))
    np.testing.assert_allclose(m.probability, [[0.0, 254 / 255]])
    assert m.free.tolist() == [[True, False]]
    assert m.occupied.tolist() == [[False, True]]


def test_ascii_pgm_and_comments_in_yaml(tmp_path: Path) -> None:
    (tmp_path / "m.pgm").write_text("P2\n2 1\n255\n0 254\n")
    path = tmp_path / "m.yaml"
    path.write_text(
        "# a map\nimage: 'm.pgm'  # quoted\nresolution: 0.1\norigin: [0, 0, 0]\n"
        "negate: false\noccupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n"
        "unknown_key: ignored, as map_server does\n"
    )
    m = read_map_server(path)
    assert m.occupied.tolist() == [[True, False]]
    assert m.free.tolist() == [[False, True]]


def test_colour_channels_are_averaged(tmp_path: Path) -> None:
    from PIL import Image

    # RGB (0, 0, 255): average 85, p = 170/255 = 0.667 > 0.65: occupied.
    Image.fromarray(np.array([[[0, 0, 255], [254, 254, 254]]], dtype=np.uint8), "RGB").save(
        tmp_path / "m.png"
    )
    m = read_map_server(_yaml(tmp_path / "m.yaml", "m.png"))
    np.testing.assert_allclose(m.probability, [[170 / 255, 1 / 255]])
    assert m.occupied.tolist() == [[True, False]]


def test_trinary_averages_alpha_scale_uses_it(tmp_path: Path) -> None:
    from PIL import Image

    pixels = np.array([[[254, 0], [120, 255]]], dtype=np.uint8)
    Image.fromarray(pixels, "LA").save(tmp_path / "m.png")
    # Trinary: (254 + 0) / 2 = 127 -> p = 0.502: unknown; (120 + 255) / 2 = 187.5 -> 0.265.
    tri = read_map_server(_yaml(tmp_path / "t.yaml", "m.png"))
    np.testing.assert_allclose(tri.probability, [[128 / 255, 67.5 / 255]])
    assert tri.unknown.all()
    # Scale: the transparent pixel is unknown; 120 -> p = 0.529, between the thresholds.
    scale = read_map_server(_yaml(tmp_path / "s.yaml", "m.png", extra="mode: scale\n"))
    assert scale.unknown.all()
    assert np.isnan(scale.probability[0, 0])
    ratio = (135 / 255 - 0.196) / (0.65 - 0.196)
    assert occupancy_grid_values(scale).tolist() == [[-1, int(1 + 98 * ratio)]]


def test_raw_mode_copies_values(tmp_path: Path) -> None:
    _pgm(tmp_path / "m.pgm", [[0, 100, 255, 50]])
    m = read_map_server(_yaml(tmp_path / "m.yaml", "m.pgm", extra="mode: raw\n"))
    assert m.free.tolist() == [[True, False, False, False]]
    assert m.occupied.tolist() == [[False, True, False, False]]
    assert m.unknown.tolist() == [[False, False, True, True]]


def test_trinary_round_trip(tmp_path: Path) -> None:
    m = _sample_map()
    yaml_path, image_path = write_map_server(tmp_path / "out.yaml", m)
    assert image_path == tmp_path / "out.pgm"
    text = yaml_path.read_text()
    for line in ("mode: trinary", "negate: 0", "occupied_thresh: 0.65", "free_thresh: 0.196"):
        assert line in text.splitlines()
    data = image_path.read_bytes()
    assert data.startswith(b"P5\n3 2\n255\n")
    # Row 1 (higher y) is the image's first row.
    assert list(data[-6:]) == [205, 254, 0, 0, 254, 205]
    back = read_map_server(yaml_path)
    assert back.spec == m.spec
    for name in ("occupied", "free", "unknown", "probability"):
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))


def test_scale_round_trip_keeps_in_between_cells(tmp_path: Path) -> None:
    base = _sample_map()
    probability = base.probability.copy()
    probability[0, 2] = (255 - 150) / 255  # an in-between cell
    probability[1, 0] = np.nan  # never measured: transparent
    m = MapServerMap(
        spec=base.spec,
        occupied=base.occupied,
        free=base.free,
        unknown=base.unknown,
        probability=probability,
        mode="scale",
    )
    yaml_path, image_path = write_map_server(tmp_path / "s.yaml", m, mode="scale")
    assert image_path.suffix == ".png"
    back = read_map_server(yaml_path)
    assert back.mode == "scale"
    for name in ("occupied", "free", "unknown", "probability"):
        np.testing.assert_array_equal(getattr(back, name), getattr(m, name))
    assert occupancy_grid_values(back)[1, 0] == -1
    assert 1 <= occupancy_grid_values(back)[0, 2] <= 99


def test_writer_refuses_to_overwrite_and_leaves_nothing(tmp_path: Path) -> None:
    m = _sample_map()
    (tmp_path / "out.pgm").write_bytes(b"precious")
    with pytest.raises(OutputExistsError, match=r"out\.pgm exists"):
        write_map_server(tmp_path / "out.yaml", m)
    assert not (tmp_path / "out.yaml").exists()
    assert (tmp_path / "out.pgm").read_bytes() == b"precious"
    write_map_server(tmp_path / "out.yaml", m, overwrite=True)
    assert read_map_server(tmp_path / "out.yaml").occupied.sum() == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.pgm", "out.yaml"]


def test_writer_rejects_unknown_mode(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="'trinary' or 'scale'"):
        write_map_server(tmp_path / "x.yaml", _sample_map(), mode="raw")


def test_map_validation() -> None:
    spec = GridSpec(resolution=1.0, shape=(1, 2))
    yes = np.array([[True, True]])
    no = np.array([[False, False]])
    with pytest.raises(ConfigError, match=r"free must be an array of shape \(1, 2\)"):
        MapServerMap(
            spec=spec,
            occupied=yes,
            free=np.zeros(3, bool),
            unknown=no,
            probability=np.zeros((1, 2)),
        )
    with pytest.raises(ConfigError, match=r"exactly one of occupied, free, unknown \(2 are not\)"):
        MapServerMap(spec=spec, occupied=yes, free=yes, unknown=no, probability=np.zeros((1, 2)))
    with pytest.raises(ConfigError, match="mode must be one of"):
        MapServerMap(
            spec=spec, occupied=yes, free=no, unknown=no, probability=np.zeros((1, 2)), mode="fancy"
        )
    with pytest.raises(ConfigError, match="free_thresh <= occupied_thresh"):
        MapServerMap(
            spec=spec,
            occupied=yes,
            free=no,
            unknown=no,
            probability=np.zeros((1, 2)),
            free_thresh=0.9,
            occupied_thresh=0.1,
        )


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("image: m.pgm\n  nested: 1\n", r"m\.yaml:2: expected a top-level 'key: value'"),
        ("image: m.pgm\nimage: n.pgm\n", r"m\.yaml:2: key 'image' repeated \(first on line 1\)"),
        ("image:\n", r"m\.yaml:1: expected a value"),
        ("image: 'm.pgm\n", r"m\.yaml:1: unterminated quoted string"),
        ("origin: [1, 2\n", r"m\.yaml:1: expected a one-line list"),
        ("origin: [a, b, c]\n", r"m\.yaml:1: expected a list of numbers"),
        ("image: m.pgm\n", r"missing keys \['resolution', 'origin', 'negate'"),
    ],
)
def test_bad_yaml_names_file_and_line(tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "m.yaml").write_text(text)
    with pytest.raises(MapFormatError, match=message):
        read_map_server(tmp_path / "m.yaml")


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("resolution: 0.5", "resolution: fine", r"m\.yaml:2: resolution must be a finite number"),
        ("resolution: 0.5", "resolution: -1", r"m\.yaml:2: resolution must be a finite length"),
        ("origin: [-1.0, 2.0, 0.0]", "origin: [1, 2]", r"m\.yaml:3: origin must be \[x, y, yaw\]"),
        ("origin: [-1.0, 2.0, 0.0]", "origin: [1, 2, 0.5]", r"m\.yaml:3: origin yaw must be 0"),
        ("negate: 0", "negate: 2", r"m\.yaml:4: negate must be 0 or 1, got 2\.0"),
        ("negate: 0", "negate: [1, 2]", r"m\.yaml:4: negate must be 0 or 1"),
        ("image: m.pgm", "image: 3", r"m\.yaml:1: image must be a file name"),
        ("image: m.pgm", "image: gone.pgm", r"gone\.pgm: map image not found"),
    ],
)
def test_bad_values_name_file_and_line(tmp_path: Path, old: str, new: str, message: str) -> None:
    _pgm(tmp_path / "m.pgm", [[0]])
    path = _yaml(tmp_path / "m.yaml", "m.pgm")
    path.write_text(path.read_text().replace(old, new))
    with pytest.raises(MapFormatError, match=message):
        read_map_server(path)


def test_bad_mode(tmp_path: Path) -> None:
    _pgm(tmp_path / "m.pgm", [[0]])
    path = _yaml(tmp_path / "m.yaml", "m.pgm", extra="mode: fancy\n")
    with pytest.raises(MapFormatError, match=r"m\.yaml:7: mode must be one of trinary"):
        read_map_server(path)


def test_missing_yaml(tmp_path: Path) -> None:
    with pytest.raises(MapFormatError, match=r"nope\.yaml: no such map YAML"):
        read_map_server(tmp_path / "nope.yaml")


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"P5\n3 2\n255\n\x00\x00", r"truncated PGM: expected 6 pixels, got 2"),
        (b"P5\n3", r"truncated PGM header"),
        (b"P5\n3 2\n65535\n", r"expected an 8-bit PGM"),
        (b"P5\nx y\n255\n", r"bad PGM header"),
        (b"P2\n2 1\n255\n0 x\n", r"PGM pixels must be integers"),
        (b"P2\n2 1\n255\n0\n", r"expected 2 pixels in 0\.\.255, got 1"),
        (b"not an image at all", r"not a readable image"),
    ],
)
def test_bad_images(tmp_path: Path, data: bytes, message: str) -> None:
    (tmp_path / "m.pgm").write_bytes(data)
    with pytest.raises(MapFormatError, match=message):
        read_map_server(_yaml(tmp_path / "m.yaml", "m.pgm"))


def test_sixteen_bit_png_is_refused(tmp_path: Path) -> None:
    from PIL import Image

    Image.fromarray(np.array([[1000, 2]], dtype=np.uint16)).save(tmp_path / "m.png")
    with pytest.raises(MapFormatError, match="expected an 8-bit grey"):
        read_map_server(_yaml(tmp_path / "m.yaml", "m.png"))


def test_inverted_thresholds_in_yaml(tmp_path: Path) -> None:
    _pgm(tmp_path / "m.pgm", [[0]])
    with pytest.raises(MapFormatError, match=r"m\.yaml: map: need 0 <= free_thresh"):
        read_map_server(_yaml(tmp_path / "m.yaml", "m.pgm", free=0.9))


def test_without_pillow(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    (tmp_path / "m.png").write_bytes(b"\x89PNG not really")
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(MapFormatError, match=r"reading non-PGM images needs Pillow"):
        read_map_server(_yaml(tmp_path / "m.yaml", "m.png"))
    with pytest.raises(ConfigError, match=r"scale-mode PNG needs Pillow"):
        write_map_server(tmp_path / "s.yaml", _sample_map(), mode="scale")
    assert not (tmp_path / "s.yaml").exists()
    # PGM maps need no Pillow at all.
    write_map_server(tmp_path / "t.yaml", _sample_map())
    assert read_map_server(tmp_path / "t.yaml").occupied.sum() == 2


def test_unreadable_yaml_and_image(tmp_path: Path) -> None:
    (tmp_path / "bad.yaml").write_bytes(b"\xff\xfe image")
    with pytest.raises(MapFormatError, match=r"bad\.yaml: cannot read map YAML"):
        read_map_server(tmp_path / "bad.yaml")
    (tmp_path / "dir.pgm").mkdir()
    with pytest.raises(MapFormatError, match=r"dir\.pgm: cannot read map image"):
        read_map_server(_yaml(tmp_path / "m.yaml", "dir.pgm"))


def test_palette_and_bilevel_images(tmp_path: Path) -> None:
    from PIL import Image

    palette = Image.fromarray(np.array([[0, 1]], dtype=np.uint8)).convert("P")
    palette.putpalette([0, 0, 0, 254, 254, 254])
    palette.save(tmp_path / "p.png")
    assert read_map_server(_yaml(tmp_path / "p.yaml", "p.png")).occupied.tolist() == [[True, False]]
    Image.fromarray(np.array([[0, 255]], dtype=np.uint8)).convert("1").save(tmp_path / "b.png")
    assert read_map_server(_yaml(tmp_path / "b.yaml", "b.png")).free.tolist() == [[False, True]]


def test_failed_yaml_write_removes_the_image(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import respgrid.io.mapserver as mapserver

    def fail(*args: object, **kwargs: object) -> Path:
        raise OSError("disk full")

    monkeypatch.setattr(mapserver, "atomic_write_text", fail)
    with pytest.raises(OSError, match="disk full"):
        write_map_server(tmp_path / "m.yaml", _sample_map())
    assert list(tmp_path.iterdir()) == []
