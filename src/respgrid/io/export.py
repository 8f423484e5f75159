"""Maps out: a response grid (or its saved ``.npz`` state) to map_server, PNG or a ROS 2 bag.

Formats (``PREFIX`` is the output prefix):

- ``map-server``: ``PREFIX.yaml`` + ``PREFIX.pgm`` (trinary: 254 free, 0 occupied, 205
  unknown) or, with ``mode="scale"``, ``PREFIX.yaml`` + ``PREFIX.png`` whose alpha marks the
  never-measured cells and whose grey carries the occupancy of the measured but undecided ones;
- ``png``: one pixel per cell, row 0 (lowest y) at the bottom: ``PREFIX-occupancy.png`` (dark =
  occupied), ``PREFIX-coverage.png`` (white = measured in every direction bin),
  ``PREFIX-direction.png`` (occupied cells coloured by the direction of their strongest
  response, hue = angle counter-clockwise from +x; free white, unknown grey) and
  ``PREFIX-classes.png`` (free / occupied / unknown in map_server's greys);
- ``rosbag``: ``PREFIX/``, a ROS 2 bag holding one ``nav_msgs/OccupancyGrid`` on ``/map``
  (-1 unknown, 0 free, 100 occupied; scale mode: 1..99 for undecided measured cells).

Cells are classified by :func:`respgrid.mapping.freespace.classify` with the method's default
thresholds unless others are given. Every file is written atomically; existing outputs are
refused unless ``overwrite``, and are checked before anything is written.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from respgrid.core.atomic import atomic_write_bytes, check_writable
from respgrid.core.grid import GridSpec, bin_centres
from respgrid.errors import ConfigError
from respgrid.forward import ForwardMap
from respgrid.fusion import FusionRule, Method, rule_for
from respgrid.io.mapserver import (
    FREE_PIXEL,
    OCCUPIED_PIXEL,
    UNKNOWN_PIXEL,
    WRITE_OCCUPIED_THRESH,
    MapServerMap,
    occupancy_grid_values,
    write_map_server,
)
from respgrid.mapping.freespace import FreeSpaceThresholds, check_threshold_range, classify
from respgrid.mapping.mapper import ResponseGrid
from respgrid.store.state import FORWARD_KIND, KIND_KEY, read_state

__all__ = [
    "EXPORT_FORMATS",
    "ExportOptions",
    "export_grid",
    "export_outputs",
    "export_state",
    "free_space_from",
    "free_space_map",
    "load_any",
    "map_method",
]

EXPORT_FORMATS = ("map-server", "png", "rosbag")
PNG_LAYERS = ("occupancy", "coverage", "direction", "classes")


@dataclass(frozen=True, slots=True, kw_only=True)
class ExportOptions:
    """How to export.

    Parameters
    ----------
    occupied, free, coverage : float or None
        Classification thresholds (:class:`FreeSpaceThresholds`); ``None``: the default of the
        grid's method.
    mode : str
        ``"trinary"`` (default) or ``"scale"``, for ``map-server`` and ``rosbag``.
    storage : str
        ROS 2 bag storage for ``rosbag``: ``"sqlite3"`` (default) or ``"mcap"``.
    overwrite : bool
        Replace existing outputs.
    """

    occupied: float | None = None
    free: float | None = None
    coverage: float | None = None
    mode: str = "trinary"
    storage: str = "sqlite3"
    overwrite: bool = False

    def __post_init__(self) -> None:
        if self.mode not in ("trinary", "scale"):
            raise ConfigError(f"export mode must be 'trinary' or 'scale' (got {self.mode!r})")
        if self.storage not in ("sqlite3", "mcap"):
            raise ConfigError(f"bag storage must be 'sqlite3' or 'mcap' (got {self.storage!r})")


def map_method(grid: ResponseGrid | ForwardMap) -> str:
    """The name whose thresholds and display rules apply: the fusion method, or ``forward``."""
    return "forward" if isinstance(grid, ForwardMap) else grid.method.value


def _image_rule(grid: ResponseGrid | ForwardMap) -> FusionRule:
    """The rule scaling ``grid``'s exported image: its own, or Bayes's for a forward map (whose
    p(occupied) is a probability too)."""
    return rule_for(Method.BAYES) if isinstance(grid, ForwardMap) else grid.rule


def free_space_map(
    grid: ResponseGrid | ForwardMap,
    thresholds: FreeSpaceThresholds | None = None,
    *,
    mode: str = "trinary",
) -> MapServerMap:
    """The free / occupied / unknown map of ``grid`` as a :class:`MapServerMap`.

    In ``"scale"`` mode, an unknown cell that was measured (coverage > 0) keeps its occupancy
    as probability, scaled so that the method's occupied threshold lands on map_server's 0.65;
    a never-measured one gets NaN (written transparent).

    Examples
    --------
    >>> from respgrid.core.grid import GridSpec
    >>> grid = ResponseGrid(GridSpec(resolution=0.1, shape=(20, 40)), directions=8)
    >>> grid.update(0.2, 1.0, 0.0, 3.0)
    >>> m = free_space_map(grid)
    >>> bool(m.occupied.any()), bool(m.unknown[0, 0])
    (True, True)
    """
    th = thresholds or FreeSpaceThresholds.for_method(map_method(grid))
    return free_space_from(grid.spec, grid.occupancy(), grid.coverage(), th, mode=mode)


def free_space_from(
    spec: GridSpec,
    occupancy: NDArray[np.float64],
    coverage: NDArray[np.float64],
    thresholds: FreeSpaceThresholds,
    *,
    mode: str = "trinary",
) -> MapServerMap:
    """:func:`free_space_map` of a grid's ``occupancy`` and ``coverage`` arrays over ``spec``
    (e.g. a tiled grid's, assembled from the tiles)."""
    th = thresholds
    classes = classify(occupancy, coverage, th)
    if mode == "scale":
        scaled = np.clip(occupancy * (WRITE_OCCUPIED_THRESH / th.occupied), 0.0, 1.0)
        probability = np.where(coverage > 0.0, scaled, np.nan)
        return MapServerMap(
            spec=spec,
            occupied=classes.occupied,
            free=classes.free,
            unknown=classes.unknown,
            probability=probability,
            mode="scale",
        )
    if mode != "trinary":
        raise ConfigError(f"mode must be 'trinary' or 'scale' (got {mode!r})")
    return MapServerMap.from_classes(spec, classes.occupied, classes.free)


def export_outputs(fmt: str, prefix: str | Path, mode: str = "trinary") -> list[Path]:
    """The paths :func:`export_grid` writes for ``fmt`` and ``prefix``."""
    base = Path(prefix)

    def named(suffix: str) -> Path:
        return base.with_name(base.name + suffix)

    if fmt == "map-server":
        return [named(".yaml"), named(".pgm" if mode == "trinary" else ".png")]
    if fmt == "png":
        return [named(f"-{layer}.png") for layer in PNG_LAYERS]
    if fmt == "rosbag":
        return [base]
    raise ConfigError(f"export format must be one of {', '.join(EXPORT_FORMATS)} (got {fmt!r})")


def _png(image: NDArray[np.uint8]) -> bytes:
    try:
        from PIL import Image
    except ImportError:
        raise ConfigError("writing PNG images needs Pillow (pip install 'respgrid[viz]')") from None
    out = io.BytesIO()
    Image.fromarray(np.ascontiguousarray(np.flipud(image))).save(out, format="PNG")
    return out.getvalue()


def _hsv_to_rgb(hue: NDArray[np.float64], value: NDArray[np.float64]) -> NDArray[np.uint8]:
    """Full-saturation HSV to RGB, hue in [0, 1), value in [0, 1]; shape (..., 3)."""
    h6 = (hue % 1.0) * 6.0
    sector = np.floor(h6).astype(np.int64) % 6
    f = h6 - np.floor(h6)
    v = value
    p = np.zeros_like(v)
    q = v * (1.0 - f)
    t = v * f
    table = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)]
    rgb = np.zeros((*v.shape, 3))
    for k, (r, g, b) in enumerate(table):
        mask = sector == k
        rgb[mask] = np.stack([r[mask], g[mask], b[mask]], axis=-1)
    return np.clip(np.rint(255.0 * rgb), 0, 255).astype(np.uint8)


def _layers(
    grid: ResponseGrid | ForwardMap, th: FreeSpaceThresholds
) -> dict[str, NDArray[np.uint8]]:
    occupancy = grid.occupancy()
    coverage = grid.coverage()
    classes = classify(occupancy, coverage, th)
    shown = _image_rule(grid).image_values(occupancy)
    grey = np.clip(np.rint(255.0 * (1.0 - np.clip(shown, 0.0, 1.0))), 0, 255).astype(np.uint8)
    responses = grid.responses()
    strongest = np.argmax(responses, axis=0)
    hue = bin_centres(grid.directions)[strongest] / (2.0 * np.pi)
    colour = _hsv_to_rgb(hue, np.full(hue.shape, 0.9))
    direction = np.full((*grid.spec.shape, 3), UNKNOWN_PIXEL, dtype=np.uint8)
    direction[classes.free] = 255
    direction[classes.occupied] = colour[classes.occupied]
    classes_img = np.full(grid.spec.shape, UNKNOWN_PIXEL, dtype=np.uint8)
    classes_img[classes.free] = FREE_PIXEL
    classes_img[classes.occupied] = OCCUPIED_PIXEL
    return {
        "occupancy": grey,
        "coverage": np.clip(np.rint(255.0 * coverage), 0, 255).astype(np.uint8),
        "direction": direction,
        "classes": classes_img,
    }


def export_grid(
    grid: ResponseGrid | ForwardMap,
    fmt: str,
    prefix: str | Path,
    options: ExportOptions | None = None,
) -> list[Path]:
    """Export ``grid`` as ``fmt`` (``map-server``, ``png`` or ``rosbag``) under ``prefix``.

    Returns
    -------
    list of Path
        The files (or, for ``rosbag``, the bag directory) written.

    Raises
    ------
    ConfigError
        Unknown format, or a missing optional dependency.
    OutputExistsError
        An output exists and ``options.overwrite`` is false (nothing is written).

    Examples
    --------
    >>> import tempfile
    >>> from respgrid.core.grid import GridSpec
    >>> grid = ResponseGrid(GridSpec(resolution=0.1, shape=(20, 40)), directions=8)
    >>> grid.update(0.2, 1.0, 0.0, 3.0)
    >>> d = Path(tempfile.mkdtemp())
    >>> [p.name for p in export_grid(grid, "map-server", d / "room")]
    ['room.yaml', 'room.pgm']
    """
    opts = ExportOptions() if options is None else options
    outputs = export_outputs(fmt, prefix, opts.mode)
    for path in outputs:
        if fmt != "rosbag":
            check_writable(path, overwrite=opts.overwrite)
    th = FreeSpaceThresholds.for_method(
        map_method(grid), occupied=opts.occupied, free=opts.free, coverage=opts.coverage
    )
    check_threshold_range(map_method(grid), th, grid.sonar.min_range)
    if fmt == "map-server":
        m = free_space_map(grid, th, mode=opts.mode)
        yaml_path, image_path = write_map_server(
            outputs[0], m, mode=opts.mode, overwrite=opts.overwrite
        )
        return [yaml_path, image_path]
    if fmt == "rosbag":
        from respgrid.io.mapbag import write_occupancy_grid_bag

        m = free_space_map(grid, th, mode=opts.mode)
        values = occupancy_grid_values(m)
        path = write_occupancy_grid_bag(
            outputs[0], grid.spec, values, storage=opts.storage, overwrite=opts.overwrite
        )
        return [path]
    images = {name: _png(layer) for name, layer in _layers(grid, th).items()}
    written: list[Path] = []
    try:
        for name, path in zip(PNG_LAYERS, outputs, strict=True):
            written.append(atomic_write_bytes(path, images[name], overwrite=opts.overwrite))
    except BaseException:
        if not opts.overwrite:
            for path in written:
                path.unlink(missing_ok=True)
        raise
    return written


def export_state(
    state: str | Path, fmt: str, prefix: str | Path, options: ExportOptions | None = None
) -> list[Path]:
    """Load a saved state (``.npz`` from :meth:`ResponseGrid.save` or :meth:`ForwardMap.save`)
    and export it.

    Raises
    ------
    StateFormatError
        The state is missing, corrupt, foreign or of another version.
    """
    export_outputs(fmt, prefix)  # an unknown format fails before the state is read
    return export_grid(load_any(state), fmt, prefix, options)


def load_any(state: str | Path) -> ResponseGrid | ForwardMap:
    """A state file as the map it holds: a :class:`ForwardMap` for kind ``forward-map``, else a
    :class:`ResponseGrid`."""
    meta, _ = read_state(state)
    if meta.get(KIND_KEY) == FORWARD_KIND:
        return ForwardMap.load(state)
    return ResponseGrid.load(state)
