"""Sanity checks on readings before a map is built from them: wrong units, wrong bounds, no map.

A readings file in degrees or millimetres parses, and builds a confident, wrong map. These
checks look at a whole input and return warnings (``did you pass degrees?``) that the command
line prints as ``warning: ...`` before it builds anyway, or raise where nothing sensible can
be built (an angle of 1e308 rad, an extent no raster can hold, every reading outside the
bounds). Messages name the file and line of the readings concerned (``run.csv:41``), or the
reading's index for inputs without lines (bags).

They are free functions over :class:`~respgrid.io.readings.Readings`; nothing here changes a
reading or a map.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import GridSpec
from respgrid.core.memory import require_memory
from respgrid.core.sonar import SonarModel
from respgrid.core.text import printable
from respgrid.errors import ConfigError, ReadingError
from respgrid.io.readings import Readings
from respgrid.mapping.mapper import ResponseGrid
from respgrid.mapping.tiles.recipe import GridRecipe

__all__ = [
    "MapPlan",
    "check_angles",
    "check_bounds",
    "check_extent",
    "check_ranges",
    "check_readings",
    "check_resolution",
    "duplicate_inputs",
    "duplicate_maps",
    "locate",
    "plan_for",
    "raster_bytes_per_cell",
    "state_digest",
]

# An angle this large is no angle: float64 wrapping of it is off by more than 1e-13 rad per
# unit of magnitude, and nothing writes headings this way; see docs/reliability.md.
MAX_ANGLE = 1e3
# A share of readings beyond +-2 pi above which the angles are probably degrees.
DEGREES_SHARE = 0.5
# A share of no-echo readings at or above which the ranges are probably in mm or cm.
NO_ECHO_SHARE = 0.9
# docs/performance.md: the cone geometry's float64 rounding is below 1e-9 columns for maps
# within 1e5 m of the origin; farther out the exact fallback does more of the work.
PRECISION_BOUND = 1e5
# How many lines a message names before it says "and N more".
_NAMED = 5


@dataclass(frozen=True, slots=True, kw_only=True)
class MapPlan:
    """What the readings will be mapped into, as far as the checks need it.

    Parameters
    ----------
    resolution : float
        Cell side in metres.
    max_range : float
        The largest max range of the sensor models, metres (a cone's farthest reach).
    bytes_per_cell : int
        Peak bytes per cell of the final raster (see :func:`raster_bytes_per_cell`).
    bounds : tuple of float or None
        ``(xmin, ymin, xmax, ymax)`` of a fixed grid, metres; None for an unbounded one.
    margin : float
        Unbounded maps: the border added around the explored extent, metres.
    """

    resolution: float
    max_range: float
    bytes_per_cell: int
    bounds: tuple[float, float, float, float] | None = None
    margin: float = 0.0


def raster_bytes_per_cell(grid: ResponseGrid) -> int:
    """Peak bytes per cell of turning a map like ``grid`` into its final raster and picture.

    The state layers and their copy (a tiled map's :meth:`~TiledGrid.to_grid`), the
    occupancy and about 16 bytes per cell for the picture (normalised and coloured).
    """
    return 2 * (grid.state_bytes_per_cell + grid.extra_bytes_per_cell) + 4 + 16


def plan_for(
    recipe: GridRecipe, models: Sequence[SonarModel] | None = None, margin: float = 0.0
) -> MapPlan:
    """The :class:`MapPlan` of a build from ``recipe`` with per-reading ``models`` (or none)."""
    template = ResponseGrid(
        GridSpec(resolution=recipe.resolution, shape=(1, 1)),
        recipe.sonar,
        recipe.method,
        recipe.directions,
        coverage=recipe.coverage,
        hits=recipe.hits,
        half_life=recipe.half_life,
    )
    distinct = {id(m): m for m in models} if models is not None else {}
    max_range = max([recipe.sonar.max_range, *(m.max_range for m in distinct.values())])
    bounds = recipe.bounds.bounds if recipe.bounds is not None else None
    return MapPlan(
        resolution=recipe.resolution,
        max_range=max_range,
        bytes_per_cell=raster_bytes_per_cell(template),
        bounds=bounds,
        margin=margin if math.isfinite(margin) else 0.0,
    )


def locate(readings: Readings, source: str, index: int) -> str:
    """Where reading ``index`` came from: ``file:line`` when lines are known, else its index."""
    if readings.line is not None:
        return f"{printable(source)}:{int(readings.line[index])}"
    return f"{printable(source)}: reading {index + 1}"


def _name_some(readings: Readings, source: str, where: NDArray[np.bool_]) -> str:
    hits = np.flatnonzero(where)
    named = ", ".join(locate(readings, source, int(i)) for i in hits[:_NAMED])
    more = len(hits) - _NAMED
    return named + (f" and {more} more" if more > 0 else "")


def check_angles(readings: Readings, source: str) -> list[str]:
    """Angles beyond ``MAX_ANGLE`` rad are an error; most rows beyond +-2 pi, a warning.

    Raises
    ------
    ReadingError
        A theta beyond 1e3 rad, naming the first such line.
    """
    theta = readings.theta
    huge = ~(np.abs(theta) <= MAX_ANGLE)
    if huge.any():
        i = int(np.argmax(huge))
        raise ReadingError(
            f"{locate(readings, source, i)}: theta = {theta[i]:g} is no angle in radians "
            f"(beyond {MAX_ANGLE:g} rad, where wrapping loses it); theta is the beam axis "
            "in radians"
        )
    wide = np.abs(theta) > 2 * math.pi
    if len(theta) and np.count_nonzero(wide) > DEGREES_SHARE * len(theta):
        return [
            f"{printable(source)}: theta is beyond +-2 pi in {np.count_nonzero(wide)} of "
            f"{len(theta)} readings (up to {np.abs(theta).max():g}): did you pass degrees? "
            "theta is in radians"
        ]
    return []


def check_ranges(readings: Readings, source: str, max_range: float) -> list[str]:
    """Warnings for ranges: negative or NaN ones (skipped; lines named) and mostly no echo.

    ``max_range`` is the model's: a range at or above it means no echo.
    """
    r = readings.r
    warnings = []
    invalid = np.isnan(r) | (r < 0.0)
    if invalid.any():
        warnings.append(
            f"{np.count_nonzero(invalid)} readings with a negative or NaN range are skipped: "
            + _name_some(readings, source, invalid)
        )
    no_echo = r >= max_range
    valid = np.count_nonzero(~invalid)
    if valid and np.count_nonzero(no_echo) >= NO_ECHO_SHARE * valid:
        echoed = r[~invalid & ~no_echo & np.isfinite(r)]
        finite = r[~invalid & np.isfinite(r)]
        typical = f" (median finite range {np.median(finite):g})" if finite.size else ""
        warnings.append(
            f"{printable(source)}: {np.count_nonzero(no_echo)} of {valid} readings are no echo "
            f"(range >= the max range {max_range:g} m){typical}, {echoed.size} echoes: "
            "ranges in mm or cm, or max range too small?"
        )
    return warnings


def check_bounds(readings: Readings, source: str, plan: MapPlan) -> None:
    """Refuse a fixed grid that no reading can reach (every sensor farther than its max range).

    Raises
    ------
    ConfigError
        No reading's cone can touch the bounds.
    """
    if plan.bounds is None:
        return
    xmin, ymin, xmax, ymax = plan.bounds
    dx = np.maximum(np.maximum(xmin - readings.x, readings.x - xmax), 0.0)
    dy = np.maximum(np.maximum(ymin - readings.y, readings.y - ymax), 0.0)
    reach = np.hypot(dx, dy) < plan.max_range
    if not reach.any():
        xs, ys = readings.x, readings.y
        raise ConfigError(
            f"{printable(source)}: every one of the {len(xs)} readings is more than the max "
            f"range {plan.max_range:g} m outside --bounds {xmin:g},{ymin:g},{xmax:g},{ymax:g} "
            f"(the readings span x {xs.min():g}..{xs.max():g} m, y {ys.min():g}..{ys.max():g} m)"
            "; the map would be empty"
        )


def check_resolution(plan: MapPlan) -> None:
    """Refuse cells so large that no cone holds a cell centre (the map would be empty).

    Raises
    ------
    ConfigError
        The cell side is beyond the max range.
    """
    if plan.resolution > plan.max_range:
        raise ConfigError(
            f"--resolution {plan.resolution:g} m is larger than the max range "
            f"{plan.max_range:g} m: no cone would hold a cell and the map would be empty; "
            "use cells of a few centimetres (default 0.04)"
        )


def check_extent(readings: Readings, source: str, plan: MapPlan) -> list[str]:
    """Refuse an unbounded map whose raster no memory can hold; warn far from the origin.

    Judged by the extent of the readings (plus the max range and the margin), not by the
    size of the coordinates: UTM northings of 5e6 m are fine, two readings 100 km apart at
    4 cm are not.

    Raises
    ------
    ConfigError
        The raster over the readings does not fit in memory; names the two farthest lines.
    """
    warnings: list[str] = []
    x, y = readings.x, readings.y
    if not len(x):
        return warnings
    far = np.maximum(np.abs(x), np.abs(y))
    if far.max() > PRECISION_BOUND:
        i = int(np.argmax(far))
        warnings.append(
            f"{locate(readings, source, i)}: coordinates reach {far[i]:.3g} m, beyond the "
            f"{PRECISION_BOUND:g} m within which the cone geometry is documented exact to 1e-9 "
            "cells (docs/performance.md): subtract an origin"
        )
    if plan.bounds is not None:
        return warnings
    pad = 2.0 * (plan.max_range + plan.margin)
    with np.errstate(over="ignore", invalid="ignore"):
        span_x = float(x.max()) - float(x.min())
        span_y = float(y.max()) - float(y.min())
    cols = (span_x + pad) / plan.resolution + 1.0
    rows = (span_y + pad) / plan.resolution + 1.0
    along = x if not span_y > span_x else y
    a, b = int(np.argmin(along)), int(np.argmax(along))
    axis = "x" if along is x else "y"
    require_memory(
        rows * cols * plan.bytes_per_cell,
        f"{locate(readings, source, a)} ({axis} = {along[a]:g} m) and "
        f"{locate(readings, source, b)} ({axis} = {along[b]:g} m) are "
        f"{max(span_x, span_y):.3g} m apart: the map over them and {pad / 2:.3g} m around "
        f"(the max range {plan.max_range:g} m and the margin {plan.margin:g} m), "
        f"{rows:.3g} x {cols:.3g} cells of {plan.resolution:g} m,",
        "check the units of x and y, use coarser cells (--resolution), a smaller max range or "
        "margin, or map a part (--bounds)",
        elements=rows * cols,
    )
    return warnings


def check_readings(readings: Readings, source: str, plan: MapPlan) -> list[str]:
    """Every check above on one input; returns the warnings, raises where no map can be built.

    Examples
    --------
    >>> import numpy as np
    >>> rd = Readings(x=np.zeros(3), y=np.zeros(3), theta=np.array([0.0, 90.0, 180.0]),
    ...               r=np.ones(3), line=np.array([2, 3, 4]))
    >>> plan = MapPlan(resolution=0.04, max_range=10.0, bytes_per_cell=100)
    >>> check_readings(rd, "run.csv", plan)  # doctest: +ELLIPSIS
    ['run.csv: theta is beyond +-2 pi in 2 of 3 readings (up to 180): did you pass degrees? ...']
    """
    check_resolution(plan)
    warnings = check_angles(readings, source)
    warnings += check_ranges(readings, source, plan.max_range)
    check_bounds(readings, source, plan)
    warnings += check_extent(readings, source, plan)
    return warnings


def _digest(path: Path) -> str | None:
    if not path.is_file():
        return None
    h = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def duplicate_inputs(names: Sequence[str]) -> list[str]:
    """Warnings for inputs given twice: the same file (by path or by content), mapped twice.

    Contents are compared (SHA-256) only between files of the same size, so a large bag is
    read here only when another input has exactly its size.
    """
    paths = [Path(name) for name in names]
    file_sizes: list[int] = []
    sizes: dict[int, int] = {}
    for path in paths:
        try:
            size = path.stat().st_size if path.is_file() else -1
        except OSError:
            size = -1
        file_sizes.append(size)
        if size >= 0:
            sizes[size] = sizes.get(size, 0) + 1
    seen: dict[object, str] = {}
    warnings = []
    for name, path, size in zip(names, paths, file_sizes, strict=True):
        try:
            same_size = sizes.get(size, 0) > 1
            key: object = (_digest(path) if same_size else None) or path.resolve()
        except OSError:
            continue  # the reader names what is wrong with it
        if key in seen:
            warnings.append(
                f"{printable(name)} is the same input as {printable(seen[key])}: its readings "
                "are mapped twice (their evidence counted twice)"
            )
        else:
            seen[key] = name
    return warnings


def state_digest(grid: ResponseGrid) -> str:
    """A SHA-256 over a map's grid, method, bins and state arrays (not its file's bytes)."""
    h = hashlib.sha256()
    spec: GridSpec = grid.spec
    h.update(repr((spec.resolution, spec.shape, spec.origin)).encode())
    h.update(repr((grid.method.value, grid.directions, grid.used, grid.time)).encode())
    for name, array in sorted(grid.state_arrays().items()):
        h.update(name.encode())
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()


def duplicate_maps(grids: Sequence[ResponseGrid], names: Sequence[str], *, allow: bool) -> None:
    """Refuse to merge a map with itself (the same state, by checksum) unless ``allow``.

    Raises
    ------
    ConfigError
        Two of the maps hold the same state: merging would count its evidence twice.
    """
    if allow:
        return
    seen: dict[str, str] = {}
    for grid, name in zip(grids, names, strict=True):
        key = state_digest(grid)
        if key in seen:
            raise ConfigError(
                f"{printable(name)} holds the same map as {printable(seen[key])} (same state "
                "checksum): merging it with itself counts its evidence twice; pass "
                "--allow-duplicates if that is meant"
            )
        seen[key] = name
