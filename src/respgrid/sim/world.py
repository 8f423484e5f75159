"""Simulator worlds: materials, polylines, polygons and circles, read from TOML.

A world file (all lengths in metres, map frame)::

    name = "my-room"                     # optional, defaults to the file's stem

    [[material]]
    name = "plaster"
    reflection = 0.95                    # amplitude reflection coefficient, (0, 1]
    roughness = 0.0                      # rms surface roughness, metres (0 = mirror-smooth)

    [[polyline]]                         # thin walls: both sides reflect
    name = "walls"
    material = "plaster"
    closed = true                        # optional, default false
    points = [[0, 0], [6, 0], [6, 4], [0, 4]]

    [[polygon]]                          # a solid obstacle (a box): its inside is occupied
    name = "box-1"
    material = "cardboard"
    points = [[1, 1], [1.5, 1], [1.5, 1.4], [1, 1.4]]

    [[circle]]                           # a pole, a chair or table leg
    name = "hat-stand"
    material = "wood"
    centre = [4.0, 2.5]
    radius = 0.02

    [robot]                              # optional: the default run in this world
    path = [[0.8, 2.0], [5.2, 2.1]]      # waypoints
    sweeps = 30                          # stops along the path with one sweep each
    speed = 0.2                          # m/s
    rig = "rotating"                     # a built-in rig name or a rig file
    mode = "stops"                       # or "continuous": fire while moving (sweeps = cycles)
    reading_interval = 0.05              # seconds between readings

Built-in materials (usable without a ``[[material]]`` table): ``plaster``, ``glass``,
``mirror``, ``wood``, ``cardboard``, ``metal``, ``brick``, ``fabric``. Concave vertices
become corner reflectors and convex ones diffracting edges, found from the geometry
(:mod:`respgrid.sim.geometry`, which compiles :attr:`World.geometry`); a door is a polyline
that shares its end points with the walls around it.
"""

from __future__ import annotations

import math
import re
import tomllib
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.errors import WorldFormatError

__all__ = [
    "BUILTIN_MATERIALS",
    "BUNDLED_WORLDS",
    "Circle",
    "Material",
    "Polyline",
    "RobotPath",
    "World",
    "check_crossings",
    "load_world",
    "register_geometry_compiler",
    "register_world_reader",
    "wall_segments",
    "world_from_toml",
    "world_to_toml",
]

BUNDLED_WORLDS = ("mirror-hallway", "office", "paper-lab")


@dataclass(frozen=True, slots=True, kw_only=True)
class Material:
    """How a surface reflects: amplitude coefficient and rms roughness (metres)."""

    name: str
    reflection: float = 0.95
    roughness: float = 0.0

    def __post_init__(self) -> None:
        if not self.name:
            raise WorldFormatError("material name must not be empty")
        if not (math.isfinite(self.reflection) and 0.0 < self.reflection <= 1.0):
            raise WorldFormatError(
                f"material {self.name!r}: reflection must be in (0, 1] (got {self.reflection})"
            )
        if not (math.isfinite(self.roughness) and self.roughness >= 0.0):
            raise WorldFormatError(
                f"material {self.name!r}: roughness must be >= 0 m (got {self.roughness})"
            )


BUILTIN_MATERIALS: dict[str, Material] = {
    m.name: m
    for m in (
        Material(name="plaster", reflection=0.95, roughness=0.0001),
        Material(name="glass", reflection=0.99, roughness=0.0),
        Material(name="mirror", reflection=0.99, roughness=0.0),
        Material(name="wood", reflection=0.9, roughness=0.0002),
        Material(name="cardboard", reflection=0.8, roughness=0.0003),
        Material(name="metal", reflection=0.99, roughness=0.0),
        Material(name="brick", reflection=0.9, roughness=0.002),
        Material(name="fabric", reflection=0.4, roughness=0.003),
    )
}


# A simulator world is a building, not a continent: coordinates beyond this (metres) are
# a unit error, and their squares overflow the ray geometry.
MAX_COORDINATE = 1e6


def _points(name: str, points: Any, minimum: int) -> NDArray[np.float64]:
    array = np.asarray(points, dtype=np.float64)
    if array.ndim != 2 or array.shape[1] != 2 or array.shape[0] < minimum:
        raise WorldFormatError(
            f"{name}: points must be a list of at least {minimum} [x, y] pairs "
            f"(got shape {array.shape})"
        )
    if not np.isfinite(array).all():
        raise WorldFormatError(f"{name}: points must be finite")
    if np.abs(array).max() > MAX_COORDINATE:
        raise WorldFormatError(
            f"{name}: points must lie within {MAX_COORDINATE:g} m of the origin (got "
            f"{np.abs(array).max():g} m); is the unit metres?"
        )
    steps = np.diff(np.vstack([array, array[:1]]) if minimum >= 3 else array, axis=0)
    if (np.hypot(steps[:, 0], steps[:, 1]) < 1e-6).any():
        raise WorldFormatError(f"{name}: two consecutive points coincide (zero-length side)")
    array.setflags(write=False)
    return array


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class Polyline:
    """A chain of straight walls; ``solid`` (closed chains only) makes the inside occupied.

    Parameters
    ----------
    name : str
        Identifier used in error messages and in the truth's surface list.
    points : array, shape (n, 2)
        Vertices, metres, map frame.
    material : str
        Name of a material of the world.
    closed : bool
        Join the last point to the first.
    solid : bool
        A solid obstacle (a polygon of the world file); implies ``closed``.
    """

    name: str
    points: NDArray[np.float64]
    material: str = "plaster"
    closed: bool = False
    solid: bool = False

    def __post_init__(self) -> None:
        if self.solid and not self.closed:
            raise WorldFormatError(f"{self.name}: a solid polygon must be closed")
        minimum = 3 if self.closed else 2
        object.__setattr__(self, "points", _points(self.name, self.points, minimum))

    @property
    def segments(self) -> NDArray[np.float64]:
        """``(n_segments, 4)`` rows ``(ax, ay, bx, by)``."""
        p = self.points
        ends = np.vstack([p, p[:1]]) if self.closed else p
        return np.hstack([ends[:-1], ends[1:]])


@dataclass(frozen=True, slots=True, kw_only=True)
class Circle:
    """A round solid: a pole, a chair or table leg (centre and radius in metres)."""

    name: str
    centre: tuple[float, float]
    radius: float
    material: str = "wood"

    def __post_init__(self) -> None:
        if len(self.centre) != 2 or not all(
            math.isfinite(v) and abs(v) <= MAX_COORDINATE for v in self.centre
        ):
            raise WorldFormatError(
                f"{self.name}: centre must be a finite [x, y] within {MAX_COORDINATE:g} m of the "
                f"origin (got {self.centre})"
            )
        if not (math.isfinite(self.radius) and self.radius > 0.0):
            raise WorldFormatError(f"{self.name}: radius must be > 0 m (got {self.radius})")
        if self.radius > MAX_COORDINATE:
            raise WorldFormatError(
                f"{self.name}: radius must be at most {MAX_COORDINATE:g} m (got {self.radius})"
            )
        object.__setattr__(self, "centre", (float(self.centre[0]), float(self.centre[1])))


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class RobotPath:
    """A world's default run: waypoints (m), sweeps, speed (m/s), rig and motion.

    ``mode`` is ``"stops"`` (``sweeps`` stops, one rig cycle each) or ``"continuous"`` (the
    rig cycles while the robot moves, a reading every ``reading_interval`` seconds;
    ``sweeps`` then counts rig cycles), as in :class:`respgrid.sim.motion.Trajectory`.
    """

    waypoints: NDArray[np.float64]
    sweeps: int = 30
    speed: float = 0.2
    rig: str = "rotating"
    mode: str = "stops"
    reading_interval: float = 0.05

    def __post_init__(self) -> None:
        object.__setattr__(self, "waypoints", _points("robot path", self.waypoints, 2))
        if isinstance(self.sweeps, bool) or not isinstance(self.sweeps, int) or self.sweeps < 1:
            raise WorldFormatError(
                f"robot path: sweeps must be an integer >= 1 (got {self.sweeps!r})"
            )
        if not (math.isfinite(self.speed) and self.speed > 0.0):
            raise WorldFormatError(f"robot path: speed must be > 0 m/s (got {self.speed})")
        if self.mode not in ("stops", "continuous"):
            raise WorldFormatError(
                f"robot path: mode must be 'stops' or 'continuous' (got {self.mode!r})"
            )
        if not (math.isfinite(self.reading_interval) and self.reading_interval > 0.0):
            raise WorldFormatError(
                f"robot path: reading_interval must be > 0 s (got {self.reading_interval})"
            )


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class World:
    """Surfaces, materials and (optionally) a default robot path.

    Use :func:`load_world` to read one; :attr:`geometry` is the compiled form the kernels use.
    """

    name: str
    materials: dict[str, Material] = field(default_factory=dict)
    polylines: tuple[Polyline, ...] = ()
    circles: tuple[Circle, ...] = ()
    path: RobotPath | None = None
    source: str = "<world>"
    _geometry: Any = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        merged = dict(BUILTIN_MATERIALS)
        merged.update(self.materials)
        object.__setattr__(self, "materials", merged)
        if not self.polylines and not self.circles:
            raise WorldFormatError(f"{self.source}: the world has no surfaces")
        names = [s.name for s in self.polylines] + [c.name for c in self.circles]
        duplicated = sorted({n for n in names if names.count(n) > 1})
        if duplicated:
            raise WorldFormatError(f"{self.source}: duplicate surface names {duplicated}")
        shapes: list[Polyline | Circle] = [*self.polylines, *self.circles]
        for shape in shapes:
            if shape.material not in merged:
                raise WorldFormatError(
                    f"{self.source}: {shape.name}: unknown material {shape.material!r}; "
                    f"known: {', '.join(sorted(merged))}"
                )

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(xmin, ymin, xmax, ymax)`` of all surfaces, metres."""
        xs: list[float] = []
        ys: list[float] = []
        for line in self.polylines:
            xs += [float(line.points[:, 0].min()), float(line.points[:, 0].max())]
            ys += [float(line.points[:, 1].min()), float(line.points[:, 1].max())]
        for c in self.circles:
            xs += [c.centre[0] - c.radius, c.centre[0] + c.radius]
            ys += [c.centre[1] - c.radius, c.centre[1] + c.radius]
        return (min(xs), min(ys), max(xs), max(ys))

    @property
    def geometry(self) -> Any:
        """The compiled :class:`respgrid.sim.geometry.Geometry` (built once, then cached).

        The same as :func:`respgrid.sim.geometry.compile_world` of this world, which is
        handed to this module by :func:`register_geometry_compiler` rather than imported.
        """
        if self._geometry is None:
            if _geometry_compiler is None:
                raise RuntimeError(
                    "World.geometry: no geometry compiler registered (import respgrid.sim)"
                )
            # Worlds are immutable, so compiling once is safe.
            object.__setattr__(self, "_geometry", _geometry_compiler(self))
        return self._geometry


# This module, the bottom of the simulator, imports nothing from the modules above it; the
# two things it needs from them are handed down when the package respgrid.sim is imported
# (which happens before any of its modules can be used): the compiler behind World.geometry
# (respgrid.sim.geometry) and the readers of other map formats behind load_world
# (respgrid.sim.mapworld).
_geometry_compiler: Callable[[World], Any] | None = None
_world_readers: dict[str, Callable[[Path], World]] = {}


def register_geometry_compiler(compiler: Callable[[World], Any]) -> None:
    """Set the function behind :attr:`World.geometry` (respgrid.sim does, once)."""
    global _geometry_compiler
    _geometry_compiler = compiler


def register_world_reader(suffixes: tuple[str, ...], reader: Callable[[Path], World]) -> None:
    """Let :func:`load_world` read files ending in ``suffixes`` (lower case) with ``reader``."""
    for suffix in suffixes:
        _world_readers[suffix] = reader


def wall_segments(world: World) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """All walls as ``(S, 4)`` rows ``(ax, ay, bx, by)``, and the polyline each belongs to."""
    parts = [line.segments for line in world.polylines]
    owners = [np.full(len(p), i, dtype=np.int64) for i, p in enumerate(parts)]
    if not parts:
        return np.zeros((0, 4)), np.zeros(0, dtype=np.int64)
    return np.vstack(parts), np.concatenate(owners)


def check_crossings(world: World) -> None:
    """Raise :class:`WorldFormatError` if two walls cross (they must meet at end points)."""
    seg, owner = wall_segments(world)
    n = seg.shape[0]
    if n < 2 or n > 20000:
        return  # generated worlds (map_server) are crossing-free by construction
    a, b = seg[:, None, :], seg[None, :, :]

    def orient(
        px: NDArray[np.float64],
        py: NDArray[np.float64],
        qx: NDArray[np.float64],
        qy: NDArray[np.float64],
        rx: NDArray[np.float64],
        ry: NDArray[np.float64],
    ) -> NDArray[np.float64]:
        return (qx - px) * (ry - py) - (qy - py) * (rx - px)

    o1 = orient(a[..., 0], a[..., 1], a[..., 2], a[..., 3], b[..., 0], b[..., 1])
    o2 = orient(a[..., 0], a[..., 1], a[..., 2], a[..., 3], b[..., 2], b[..., 3])
    o3 = orient(b[..., 0], b[..., 1], b[..., 2], b[..., 3], a[..., 0], a[..., 1])
    o4 = orient(b[..., 0], b[..., 1], b[..., 2], b[..., 3], a[..., 2], a[..., 3])
    eps = 1e-12
    cross = (o1 * o2 < -eps) & (o3 * o4 < -eps)
    i, j = np.nonzero(np.triu(cross, 1))
    if i.size:
        names = [line.name for line in world.polylines]
        k, m = int(i[0]), int(j[0])
        ax, ay, bx, by = seg[k]
        t = o3[k, m] / (o3[k, m] - o4[k, m])
        x, y = ax + t * (bx - ax), ay + t * (by - ay)
        raise WorldFormatError(
            f"{world.source}: {names[owner[k]]!r} crosses {names[owner[m]]!r} at "
            f"({x:.3f}, {y:.3f}); walls must meet at end points, not cross"
        )


def _header_lines(text: str, table: str) -> list[int]:
    """Line numbers (1-based) of each ``[[table]]`` header, for error messages."""
    pattern = re.compile(rf"^\s*\[\[\s*{re.escape(table)}\s*\]\]")
    return [i for i, line in enumerate(text.splitlines(), start=1) if pattern.match(line)]


_KEYS = {
    "material": {"name", "reflection", "roughness"},
    "polyline": {"name", "material", "closed", "points"},
    "polygon": {"name", "material", "points"},
    "circle": {"name", "material", "centre", "radius"},
}


def _number(where: str, table: dict[str, Any], key: str, default: float | None = None) -> float:
    if key not in table:
        if default is None:
            raise WorldFormatError(f"{where}: missing key {key!r}")
        return default
    value = table[key]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise WorldFormatError(f"{where}: {key} must be a number (got {value!r})")
    return float(value)


def _entries(
    data: dict[str, Any], key: str, source: str, text: str
) -> list[tuple[str, dict[str, Any]]]:
    tables = data.get(key, [])
    if not isinstance(tables, list):
        raise WorldFormatError(f"{source}: {key} must be an array of tables [[{key}]]")
    lines = _header_lines(text, key)
    out = []
    for i, table in enumerate(tables):
        line = f":{lines[i]}" if i < len(lines) else ""
        label = table.get("name", f"{key}-{i}") if isinstance(table, dict) else f"{key}-{i}"
        where = f"{source}{line}: {key} {label!r}"
        if not isinstance(table, dict):
            raise WorldFormatError(f"{where}: expected a table")
        unknown = sorted(set(table) - _KEYS[key])
        if unknown:
            raise WorldFormatError(f"{where}: unknown keys {unknown}; valid: {sorted(_KEYS[key])}")
        name = table.get("name", f"{key}-{i}")
        if not isinstance(name, str) or not name:
            raise WorldFormatError(f"{where}: name must be a non-empty string (got {name!r})")
        out.append((where, table))
    return out


def _rewrap(where: str, exc: WorldFormatError) -> WorldFormatError:
    message = str(exc)
    # The shape's own message starts with its name; keep the file:line prefix in front.
    return WorldFormatError(f"{where}: {message.split(': ', 1)[-1]}")


def world_from_toml(text: str, *, source: str = "<world>") -> World:
    """Parse a world from TOML text; errors name ``source``, the line and the shape."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise WorldFormatError(f"{source}: not valid TOML: {exc}") from None
    unknown = sorted(set(data) - {"name", "robot", *_KEYS})
    if unknown:
        raise WorldFormatError(
            f"{source}: unknown keys {unknown}; expected name, [robot], [[material]], "
            "[[polyline]], [[polygon]], [[circle]]"
        )
    materials: dict[str, Material] = {}
    for where, table in _entries(data, "material", source, text):
        try:
            m = Material(
                name=table.get("name", ""),
                reflection=_number(where, table, "reflection", 0.95),
                roughness=_number(where, table, "roughness", 0.0),
            )
        except WorldFormatError as exc:
            raise _rewrap(where, exc) from None
        materials[m.name] = m
    polylines: list[Polyline] = []
    for key in ("polyline", "polygon"):
        for i, (where, table) in enumerate(_entries(data, key, source, text)):
            closed = table.get("closed", key == "polygon")
            if not isinstance(closed, bool):
                raise WorldFormatError(f"{where}: closed must be true or false (got {closed!r})")
            if "points" not in table:
                raise WorldFormatError(f"{where}: missing key 'points'")
            try:
                polylines.append(
                    Polyline(
                        name=table.get("name", f"{key}-{i}"),
                        points=table["points"],
                        material=str(table.get("material", "plaster")),
                        closed=closed,
                        solid=key == "polygon",
                    )
                )
            except (WorldFormatError, ValueError, TypeError) as exc:
                if isinstance(exc, WorldFormatError):
                    raise _rewrap(where, exc) from None
                raise WorldFormatError(f"{where}: points must be [x, y] number pairs") from None
    circles: list[Circle] = []
    for i, (where, table) in enumerate(_entries(data, "circle", source, text)):
        centre = table.get("centre")
        if not (isinstance(centre, list) and len(centre) == 2):
            raise WorldFormatError(f"{where}: centre must be [x, y] (got {centre!r})")
        try:
            circles.append(
                Circle(
                    name=table.get("name", f"circle-{i}"),
                    centre=(float(centre[0]), float(centre[1])),
                    radius=_number(where, table, "radius"),
                    material=str(table.get("material", "wood")),
                )
            )
        except WorldFormatError as exc:
            raise _rewrap(where, exc) from None
        except (TypeError, ValueError):
            raise WorldFormatError(
                f"{where}: centre must be two numbers (got {centre!r})"
            ) from None
    path = _robot(data.get("robot"), source)
    name = data.get("name", Path(source).stem)
    world = World(
        name=str(name),
        materials=materials,
        polylines=tuple(polylines),
        circles=tuple(circles),
        path=path,
        source=source,
    )
    check_crossings(world)
    return world


def _robot(table: Any, source: str) -> RobotPath | None:
    if table is None:
        return None
    where = f"{source}: [robot]"
    if not isinstance(table, dict):
        raise WorldFormatError(f"{where}: expected a table")
    valid = {"path", "sweeps", "speed", "rig", "mode", "reading_interval"}
    unknown = sorted(set(table) - valid)
    if unknown:
        raise WorldFormatError(f"{where}: unknown keys {unknown}; valid: {sorted(valid)}")
    if "path" not in table:
        raise WorldFormatError(f"{where}: missing key 'path' (a list of [x, y] waypoints)")
    try:
        return RobotPath(
            waypoints=np.asarray(table["path"], dtype=np.float64),
            sweeps=table.get("sweeps", 30),
            speed=_number(where, table, "speed", 0.2),
            rig=str(table.get("rig", "rotating")),
            mode=str(table.get("mode", "stops")),
            reading_interval=_number(where, table, "reading_interval", 0.05),
        )
    except (ValueError, TypeError):
        raise WorldFormatError(f"{where}: path must be a list of [x, y] number pairs") from None
    except WorldFormatError as exc:
        raise WorldFormatError(f"{where}: {exc}") from None


def _fmt_points(points: NDArray[np.float64]) -> str:
    return "[" + ", ".join(f"[{x!r}, {y!r}]" for x, y in points.tolist()) + "]"


def world_to_toml(world: World) -> str:
    """TOML text that :func:`world_from_toml` reads back to the same world."""
    lines = [f'name = "{world.name}"', ""]
    for m in world.materials.values():
        if BUILTIN_MATERIALS.get(m.name) == m:
            continue
        lines += [
            "[[material]]",
            f'name = "{m.name}"',
            f"reflection = {m.reflection!r}",
            f"roughness = {m.roughness!r}",
            "",
        ]
    for line in world.polylines:
        lines += [
            "[[polygon]]" if line.solid else "[[polyline]]",
            f'name = "{line.name}"',
            f'material = "{line.material}"',
        ]
        if not line.solid:
            lines.append(f"closed = {'true' if line.closed else 'false'}")
        lines += [f"points = {_fmt_points(line.points)}", ""]
    for c in world.circles:
        lines += [
            "[[circle]]",
            f'name = "{c.name}"',
            f'material = "{c.material}"',
            f"centre = [{c.centre[0]!r}, {c.centre[1]!r}]",
            f"radius = {c.radius!r}",
            "",
        ]
    if world.path is not None:
        p = world.path
        lines += [
            "[robot]",
            f"path = {_fmt_points(p.waypoints)}",
            f"sweeps = {p.sweeps}",
            f"speed = {p.speed!r}",
            f'rig = "{p.rig}"',
            f'mode = "{p.mode}"',
            f"reading_interval = {p.reading_interval!r}",
            "",
        ]
    return "\n".join(lines)


def load_world(name_or_path: str | Path) -> World:
    """A bundled world by name, a world TOML file, or a ROS map_server ``.yaml`` map.

    Bundled worlds: ``paper-lab`` (the paper's test room, section 5), ``mirror-hallway`` and
    ``office``.

    Examples
    --------
    >>> world = load_world("paper-lab")
    >>> world.path.sweeps
    30
    """
    key = str(name_or_path)
    if key in BUNDLED_WORLDS:
        text = resources.files("respgrid.sim.worlds").joinpath(f"{key}.toml").read_text("utf-8")
        return world_from_toml(text, source=f"{key}.toml")
    path = Path(name_or_path)
    if not path.is_file():
        raise WorldFormatError(
            f"no world {key!r}: not a bundled world ({', '.join(BUNDLED_WORLDS)}) nor a file"
        )
    reader = _world_readers.get(path.suffix.lower())
    if reader is not None:
        return reader(path)  # a ROS map_server map (.yaml, .yml): respgrid.sim.mapworld
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise WorldFormatError(f"{path}: cannot read world file: {exc}") from None
    return world_from_toml(text, source=str(path))
