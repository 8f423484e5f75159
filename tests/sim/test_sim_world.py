"""World files: the TOML format, its validation errors, vertex classification, map_server maps."""

from __future__ import annotations

import ast
import inspect
from pathlib import Path

import numpy as np
import pytest

from respgrid.core.grid import GridSpec
from respgrid.errors import WorldFormatError
from respgrid.io.mapserver import MapServerMap, write_map_server
from respgrid.sim import (
    BUNDLED_WORLDS,
    Polyline,
    World,
    geometry,
    load_world,
    rays,
    world_from_toml,
    world_to_toml,
)
from respgrid.sim import world as world_module
from respgrid.sim.geometry import CORNER, EDGE, POLE, compile_world
from respgrid.sim.world import Circle, Material, RobotPath


def kinds(world: World) -> dict[str, int]:
    k = world.geometry.pt_kind
    return {
        "corner": int((k == CORNER).sum()),
        "edge": int((k == EDGE).sum()),
        "pole": int((k == POLE).sum()),
    }


@pytest.mark.parametrize("name", BUNDLED_WORLDS)
def test_bundled_worlds_load_with_a_path(name: str) -> None:
    world = load_world(name)
    assert world.name == name
    assert world.path is not None
    assert len(world.geometry.seg) > 0


def test_paper_lab_is_the_papers_room() -> None:
    world = load_world("paper-lab")
    xmin, ymin, xmax, ymax = world.bounds
    assert (xmax - xmin, round(ymax - ymin, 2)) == (6.0, 4.1)  # about 6 x 4 m, door recess
    assert world.path is not None
    assert (world.path.sweeps, world.path.rig) == (30, "rotating")
    assert "glass-door" in [line.name for line in world.polylines]
    assert {c.name for c in world.circles} >= {"hat-stand", "chair-leg-1"}
    assert sum(line.solid for line in world.polylines) == 5  # boxes


def test_closed_thin_square_has_corners_inside_and_edges_outside() -> None:
    room = Polyline(name="room", points=[[0, 0], [4, 0], [4, 3], [0, 3]], closed=True)
    assert kinds(World(name="r", polylines=(room,))) == {"corner": 4, "edge": 4, "pole": 0}


def test_solid_box_has_only_edges_and_an_l_shape_one_corner() -> None:
    box = Polyline(name="box", points=[[0, 0], [1, 0], [1, 1], [0, 1]], closed=True, solid=True)
    assert kinds(World(name="b", polylines=(box,))) == {"corner": 0, "edge": 4, "pole": 0}
    ell = Polyline(
        name="L", points=[[0, 0], [2, 0], [2, 1], [1, 1], [1, 2], [0, 2]], closed=True, solid=True
    )
    assert kinds(World(name="l", polylines=(ell,))) == {"corner": 1, "edge": 5, "pole": 0}


def test_free_wall_ends_are_edges_and_t_junctions_are_two_corners() -> None:
    wall = Polyline(name="wall", points=[[0, 0], [4, 0]])
    stem = Polyline(name="stem", points=[[2, 0], [2, 2]])  # ends on the wall's middle
    world = World(name="t", polylines=(wall, stem))
    assert len(world.geometry.seg) == 3  # the wall is split at the junction
    assert kinds(world) == {"corner": 2, "edge": 3, "pole": 0}
    corners = world.geometry.pt_xy[world.geometry.pt_kind == CORNER]
    np.testing.assert_allclose(corners, [[2.0, 0.0], [2.0, 0.0]])


def test_non_right_corner_is_left_to_the_image_geometry() -> None:
    v = Polyline(name="v", points=[[3, 0], [0, 0], [3, 2]])  # 33.7 degrees
    world = World(name="v", polylines=(v,))
    assert kinds(world)["corner"] == 0
    assert (world.geometry.seg_pair_kind == 2).sum() == 2  # the pair, both ways


def test_round_trip_through_toml() -> None:
    world = load_world("paper-lab")
    again = world_from_toml(world_to_toml(world), source="again.toml")
    assert [line.name for line in again.polylines] == [line.name for line in world.polylines]
    for a, b in zip(again.polylines, world.polylines, strict=True):
        np.testing.assert_array_equal(a.points, b.points)
        assert (a.material, a.closed, a.solid) == (b.material, b.closed, b.solid)
    assert again.circles == world.circles
    assert again.materials == world.materials
    assert again.path is not None
    assert world.path is not None
    np.testing.assert_array_equal(again.path.waypoints, world.path.waypoints)


GOOD = """name = "t"
[[material]]
name = "m"
reflection = 0.5

[[polyline]]
name = "w"
material = "m"
points = [[0, 0], [1, 0]]
"""


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("x = [", r"t\.toml: not valid TOML"),
        ("colour = 1\n" + GOOD, r"t\.toml: unknown keys \['colour'\]"),
        (
            GOOD + '\n[[polygon]]\nname = "box"\npoints = [[0, 1], [1, 1]]\n',
            r"t\.toml:11: polygon 'box': points must be a list of at least 3 \[x, y\] pairs",
        ),
        (
            GOOD + '\n[[polyline]]\nname = "v"\nmaterial = "steel"\npoints = [[0, 2], [1, 2]]\n',
            r"t\.toml: v: unknown material 'steel'",
        ),
        (
            GOOD + '\n[[polyline]]\nname = "x"\npoints = [[0.5, -1], [0.5, 1]]\n',
            r"t\.toml: 'w' crosses 'x' at \(0\.500, 0\.000\); walls must meet at end points",
        ),
        (
            GOOD + '\n[[polyline]]\nname = "w"\npoints = [[0, 2], [1, 2]]\n',
            r"duplicate surface names \['w'\]",
        ),
        (
            GOOD + '\n[[circle]]\nname = "pole"\ncentre = [1, 1]\nradius = -0.1\n',
            r"t\.toml:11: circle 'pole': radius must be > 0 m \(got -0\.1\)",
        ),
        (
            GOOD + '\n[[circle]]\nname = "pole"\ncentre = [1]\nradius = 0.1\n',
            r"t\.toml:11: circle 'pole': centre must be \[x, y\]",
        ),
        (
            GOOD.replace("0.5", "1.5"),
            r"t\.toml:2: material 'm': reflection must be in \(0, 1\] \(got 1\.5\)",
        ),
        (GOOD + "\n[robot]\nsweeps = 3\n", r"\[robot\]: missing key 'path'"),
        (
            GOOD + "\n[robot]\npath = [[0, 0], [1, 1]]\nsweeps = 0\n",
            r"sweeps must be an integer >= 1 \(got 0\)",
        ),
        (
            GOOD + "\n[robot]\npath = [[0, 0], [1, 1]]\nlegs = 3\n",
            r"\[robot\]: unknown keys \['legs'\]",
        ),
        ('name = "empty"\n', r"t\.toml: the world has no surfaces"),
        (
            GOOD + '\n[[polyline]]\nname = "z"\npoints = [[0, 3], [0, 3], [1, 3]]\n',
            r"t\.toml:11: polyline 'z': two consecutive points coincide",
        ),
        (
            GOOD + '\n[[polyline]]\nname = "q"\nclosed = 1\npoints = [[0, 3], [1, 3]]\n',
            r"closed must be true or false \(got 1\)",
        ),
        (
            GOOD + '\n[[polyline]]\nname = "q"\npoints = [[0, 3], ["a", 3]]\n',
            r"polyline 'q': points must be \[x, y\] number pairs",
        ),
        (GOOD + '\n[[polyline]]\nname = "q"\n', r"polyline 'q': missing key 'points'"),
    ],
)
def test_world_file_errors_name_file_line_and_shape(text: str, match: str) -> None:
    with pytest.raises(WorldFormatError, match=match):
        world_from_toml(text, source="t.toml")


def test_load_world_errors(tmp_path: Path) -> None:
    with pytest.raises(
        WorldFormatError, match=r"no world 'atlantis': not a bundled world \(mirror-hallway"
    ):
        load_world("atlantis")
    bad = tmp_path / "bad.toml"
    bad.write_bytes(b"\xff\xfe")
    with pytest.raises(WorldFormatError, match=r"bad\.toml: cannot read world file"):
        load_world(bad)


def test_model_constructors_validate() -> None:
    with pytest.raises(WorldFormatError, match=r"material name must not be empty"):
        Material(name="")
    with pytest.raises(WorldFormatError, match=r"roughness must be >= 0 m \(got -1\.0\)"):
        Material(name="m", roughness=-1.0)
    with pytest.raises(WorldFormatError, match=r"p: a solid polygon must be closed"):
        Polyline(name="p", points=[[0, 0], [1, 0], [1, 1]], solid=True)
    with pytest.raises(WorldFormatError, match=r"c: centre must be a finite \[x, y\]"):
        Circle(name="c", centre=(float("nan"), 0.0), radius=1.0)
    with pytest.raises(WorldFormatError, match=r"robot path: speed must be > 0 m/s \(got 0\.0\)"):
        RobotPath(waypoints=np.array([[0.0, 0.0], [1.0, 0.0]]), speed=0.0)
    with pytest.raises(WorldFormatError, match=r"w: points must be finite"):
        Polyline(name="w", points=[[0, 0], [np.inf, 0]])


def ring_map(tmp_path: Path) -> Path:
    spec = GridSpec(resolution=0.05, shape=(60, 80), origin=(-1.0, -1.0))
    occ = np.zeros(spec.shape, dtype=bool)
    occ[:2, :] = occ[-2:, :] = occ[:, :2] = occ[:, -2:] = True
    occ[20:30, 30:40] = True  # a 0.5 x 0.5 m box
    yaml_path, _ = write_map_server(
        tmp_path / "ring.yaml", MapServerMap.from_classes(spec, occ, ~occ)
    )
    return yaml_path


def test_map_server_map_becomes_walls(tmp_path: Path) -> None:
    world = load_world(ring_map(tmp_path))
    assert world.name == "ring"
    assert all(line.solid for line in world.polylines)
    # Outer and inner boundary of the ring, and the box: 4 + 4 + 4 corners.
    assert sum(len(line.points) for line in world.polylines) == 12
    # Inside the ring: 4 corners; outside the ring and round the box: 8 edges.
    assert kinds(world) == {"corner": 4, "edge": 8, "pole": 0}
    box = [line for line in world.polylines if line.points[:, 0].min() > 0.0]
    assert len(box) == 1
    np.testing.assert_allclose(np.sort(np.unique(box[0].points[:, 0])), [0.5, 1.0])
    np.testing.assert_allclose(np.sort(np.unique(box[0].points[:, 1])), [0.0, 0.5])


def test_map_server_errors(tmp_path: Path) -> None:
    spec = GridSpec(resolution=0.1, shape=(5, 5))
    empty = np.zeros(spec.shape, dtype=bool)
    yaml_path, _ = write_map_server(
        tmp_path / "empty.yaml", MapServerMap.from_classes(spec, empty, ~empty)
    )
    with pytest.raises(WorldFormatError, match=r"empty\.yaml: the map has no occupied cells"):
        load_world(yaml_path)
    broken = tmp_path / "broken.yaml"
    broken.write_text("image: nowhere.pgm\nresolution: 0.1\norigin: [0, 0, 0]\n")
    with pytest.raises(WorldFormatError, match=r"cannot use .*broken\.yaml as a world"):
        load_world(broken)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("polyline = 3\n", r"t\.toml: polyline must be an array of tables \[\[polyline\]\]"),
        ("polyline = [3]\n", r"t\.toml: polyline 'polyline-0': expected a table"),
        (
            GOOD + '\n[[polyline]]\nname = "q"\nheight = 2\npoints = [[0, 3], [1, 3]]\n',
            r"t\.toml:11: polyline 'q': unknown keys \['height'\]",
        ),
        (
            GOOD + '\n[[polyline]]\nname = ""\npoints = [[0, 3], [1, 3]]\n',
            r"name must be a non-empty string \(got ''\)",
        ),
        (
            GOOD + '\n[[circle]]\nname = "pole"\ncentre = [1, 1]\n',
            r"circle 'pole': missing key 'radius'",
        ),
        (
            GOOD + '\n[[circle]]\nname = "pole"\ncentre = [1, 1]\nradius = "big"\n',
            r"circle 'pole': radius must be a number \(got 'big'\)",
        ),
        (
            GOOD + '\n[[circle]]\nname = "pole"\ncentre = ["a", 1]\nradius = 0.1\n',
            r"circle 'pole': centre must be two numbers",
        ),
        ("robot = 3\n" + GOOD, r"t\.toml: \[robot\]: expected a table"),
        (
            GOOD + '\n[robot]\npath = [[0, 0], [1, 1]]\nmode = "fly"\n',
            r"\[robot\]: robot path: mode must be 'stops' or 'continuous' \(got 'fly'\)",
        ),
        (
            GOOD + "\n[robot]\npath = [[0, 0], [1, 1]]\nreading_interval = 0\n",
            r"reading_interval must be > 0 s \(got 0\.0\)",
        ),
        (
            GOOD + '\n[robot]\npath = [[0, "a"], [1, 1]]\n',
            r"\[robot\]: path must be a list of \[x, y\] number pairs",
        ),
    ],
)
def test_more_world_file_errors(text: str, match: str) -> None:
    with pytest.raises(WorldFormatError, match=match):
        world_from_toml(text, source="t.toml")


def test_office_generator_validates_and_scales() -> None:
    from respgrid.errors import ConfigError
    from respgrid.sim.generate import office_world

    with pytest.raises(ConfigError, match=r"office: need columns >= 1 and bands >= 1 \(got 0, 1\)"):
        office_world(columns=0)
    big = office_world(columns=3, bands=2)
    assert big.bounds == (-2.0, 0.0, 20.0, 40.0)
    assert big.path is not None
    assert big.path.rig == "p3dx"


def test_continuous_robot_path_round_trips_and_plans() -> None:
    from respgrid.io.rigs import BUILTIN_RIGS
    from respgrid.sim import Trajectory

    text = (
        GOOD + '\n[robot]\npath = [[0, 0], [2, 0]]\nmode = "continuous"\nsweeps = 2\nrig = "p3dx"\n'
    )
    world = world_from_toml(text, source="t.toml")
    again = world_from_toml(world_to_toml(world), source="again.toml")
    assert again.path is not None
    assert (again.path.mode, again.path.sweeps, again.path.reading_interval) == (
        "continuous",
        2,
        0.05,
    )
    plan = Trajectory.from_path(again.path).plan(BUILTIN_RIGS["p3dx"])
    assert len(plan) == 32
    assert plan.robot2map[31, 0] > 0.0  # moving while firing


def test_world_module_imports_nothing_of_the_simulator() -> None:
    # World is the bottom of sim/: its geometry and the map_server reader are handed down.
    tree = ast.parse(inspect.getsource(world_module))
    modules = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    modules |= {n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
    assert {m for m in modules if m.startswith("respgrid.sim")} == set()


def test_world_geometry_is_the_compiled_world() -> None:
    world = load_world("paper-lab")
    assert world.geometry is world.geometry  # compiled once
    fresh = compile_world(world)
    assert np.array_equal(world.geometry.seg, fresh.seg)
    assert np.array_equal(world.geometry.pt_wedge, fresh.pt_wedge)


def test_world_geometry_without_a_compiler_says_so(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(world_module, "_geometry_compiler", None)
    wall = World(name="wall", polylines=(Polyline(name="w", points=[[0, 0], [1, 0]]),))
    with pytest.raises(RuntimeError, match=r"World\.geometry: no geometry compiler registered"):
        _ = wall.geometry


def test_old_module_paths_still_export_moved_names() -> None:
    assert geometry.check_crossings is world_module.check_crossings
    assert rays.P_K == 11
    assert rays.P_DIFFUSE == 13
