"""Generated worlds: an office of rooms along corridors, at any scale.

:func:`office_world` lays out ``bands`` horizontal corridors, each with a row of rooms
above and below it, ``columns`` rooms wide. Every room has a doorway onto its corridor
(some with a glass door, ajar along the wall), a desk (a box) and a chair (four legs);
corridors open at both ends into side corridors. The bundled ``office`` world
is ``office_world(columns=5, bands=1)``; ``columns=16, bands=5`` is a ~100 x 100 m floor
for W3-scale runs.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from respgrid.errors import ConfigError
from respgrid.sim.world import Circle, Material, Polyline, RobotPath, World

__all__ = ["office_world"]

ROOM_WIDTH = 6.0
ROOM_DEPTH = 9.0
CORRIDOR = 2.0
DOOR = 0.9


def _line(
    *,
    name: str,
    points: ArrayLike,
    material: str = "plaster",
    closed: bool = False,
    solid: bool = False,
) -> Polyline:
    array = np.asarray(points, dtype=np.float64)
    return Polyline(name=name, points=array, material=material, closed=closed, solid=solid)


def _room_furniture(
    x0: float, y0: float, facing_up: bool, k: int, rng: np.random.Generator
) -> tuple[list[Polyline], list[Circle]]:
    """A desk against the back wall and a chair in front of it, jittered per room."""
    dx = float(rng.uniform(1.0, ROOM_WIDTH - 2.8))
    back = y0 + ROOM_DEPTH - 1.3 if facing_up else y0 + 0.5
    desk = np.array(
        [[x0 + dx, back], [x0 + dx + 1.6, back], [x0 + dx + 1.6, back + 0.8], [x0 + dx, back + 0.8]]
    )
    chair_y = back - 0.7 if facing_up else back + 1.2
    cx = x0 + dx + 0.6
    legs = [
        Circle(
            name=f"chair-{k}-leg-{j}",
            centre=(cx + 0.4 * (j % 2), chair_y + 0.4 * (j // 2)),
            radius=0.015,
            material="metal",
        )
        for j in range(4)
    ]
    return [_line(name=f"desk-{k}", points=desk, closed=True, solid=True, material="wood")], legs


def office_world(columns: int = 5, bands: int = 1, *, seed: int = 0) -> World:
    """An office floor: ``bands`` corridors with ``columns`` rooms on each side.

    Walls are painted plaster, doors glass; the rooms cover ``columns * 6`` by ``bands * 20``
    m, with a 2 m corridor down each side joining the bands' corridors. The robot path runs
    along every corridor, looks into the first room of each band, and stops every 0.25 m.

    Examples
    --------
    >>> w = office_world(columns=2, bands=1)
    >>> w.bounds
    (-2.0, 0.0, 14.0, 20.0)
    """
    if columns < 1 or bands < 1:
        raise ConfigError(f"office: need columns >= 1 and bands >= 1 (got {columns}, {bands})")
    rng = np.random.default_rng(seed)
    width = columns * ROOM_WIDTH
    band = 2 * ROOM_DEPTH + CORRIDOR
    lines: list[Polyline] = []
    circles: list[Circle] = []
    path: list[tuple[float, float]] = []
    for b in range(bands):
        y0 = b * band
        c_lo, c_hi = y0 + ROOM_DEPTH, y0 + ROOM_DEPTH + CORRIDOR
        for side, wall_y in (("south", c_lo), ("north", c_hi)):
            # The corridor wall, cut at every doorway; the building's ends are open doorways.
            xs = [0.0]
            for c in range(columns):
                door = c * ROOM_WIDTH + 1.0
                xs += [door, door + DOOR]
            xs.append(width)
            for k in range(0, len(xs), 2):
                lines.append(
                    _line(
                        name=f"b{b}-{side}-wall-{k // 2}",
                        points=[[xs[k], wall_y], [xs[k + 1], wall_y]],
                    )
                )
            for c in range(columns):
                if (c + b + (side == "north")) % 3 == 0:
                    # A glass door standing open, along the wall inside the room.
                    hinge = c * ROOM_WIDTH + 1.0 + DOOR
                    inward = -1.0 if side == "south" else 1.0
                    lines.append(
                        _line(
                            name=f"b{b}-{side}-door-{c}",
                            material="glass",
                            points=[[hinge, wall_y], [hinge, wall_y + inward * DOOR]],
                        )
                    )
        for c in range(1, columns):
            x = c * ROOM_WIDTH
            lines.append(_line(name=f"b{b}-south-partition-{c}", points=[[x, y0], [x, c_lo]]))
            lines.append(
                _line(name=f"b{b}-north-partition-{c}", points=[[x, c_hi], [x, y0 + band]])
            )
        for c in range(columns):
            for facing_up, yy in ((False, y0), (True, c_hi)):
                k = len(circles) // 4
                boxes, legs = _room_furniture(c * ROOM_WIDTH, yy, facing_up, k, rng)
                lines += boxes
                circles += legs
        mid = 0.5 * (c_lo + c_hi)
        door_x = 1.0 + 0.5 * DOOR
        leg = [(0.6, mid), (door_x, mid), (door_x, c_lo - 3.0), (door_x, mid), (width - 0.6, mid)]
        if b % 2 == 1:
            leg = leg[::-1]
        if b > 0:
            # Up the side corridor that joins this band's corridor to the last one's.
            x_side = width + 0.5 * CORRIDOR if b % 2 == 1 else -0.5 * CORRIDOR
            path += [(x_side, mid - band), (x_side, mid)]
        path += leg
    depth = bands * band
    # Interior band boundaries span the rooms; side corridors run the building's height.
    for y in range(1, bands):
        lines.append(_line(name=f"band-wall-{y}", points=[[0.0, y * band], [width, y * band]]))
    outer = [
        [-CORRIDOR, 0.0],
        [width + CORRIDOR, 0.0],
        [width + CORRIDOR, depth],
        [-CORRIDOR, depth],
    ]
    lines.append(_line(name="outer", points=outer, closed=True))
    for b in range(bands):
        y0 = b * band
        for x, name in ((0.0, "west"), (width, "east")):
            lines.append(_line(name=f"b{b}-{name}-south", points=[[x, y0], [x, y0 + ROOM_DEPTH]]))
            lines.append(
                _line(
                    name=f"b{b}-{name}-north",
                    points=[[x, y0 + ROOM_DEPTH + CORRIDOR], [x, y0 + band]],
                )
            )
    pts = np.array(path)
    keep = np.concatenate([[True], np.hypot(*np.diff(pts, axis=0).T) > 1e-9])
    pts = pts[keep]
    length = float(np.hypot(*np.diff(pts, axis=0).T).sum())
    robot = RobotPath(waypoints=pts, sweeps=max(2, int(length / 0.25)), speed=0.4, rig="p3dx")
    materials = {"plaster": Material(name="plaster", reflection=0.95, roughness=0.0001)}
    return World(
        name="office",
        materials=materials,
        polylines=tuple(lines),
        circles=tuple(circles),
        path=robot,
    )
