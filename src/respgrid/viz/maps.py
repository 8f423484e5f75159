"""Pictures of maps as the paper draws them: darker = occupied, the sensor path dotted.

Values shown per method (documented normalisation):

- Bayes ``p(O)`` in [0, 1], grey where unknown (0.5), as in the paper's Figure 2;
- Dempster-Shafer ``Sup(O)`` in [0, 1], white where there is no support;
- winner-take-all ``Bel(O)`` in 1/m, divided by its 99.5th percentile over the cells that
  have any belief (and clipped to 1), white where there is none.

Images are drawn with row 0 (lowest y) at the bottom; matplotlib is imported inside the
functions.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from respgrid.core.atomic import atomic_write_bytes
from respgrid.core.grid import GridSpec
from respgrid.fusion import FusionRule, Method, rule_for
from respgrid.viz import pyplot

__all__ = [
    "DrawablePath",
    "display_values",
    "drawable_path",
    "figure_to_png",
    "map_figure",
    "write_map_png",
]

# A drawn path keeps at most this many vertices (or points): more add nothing at the
# picture's ~800 pixels, and a long jumping path overflows Agg's cell blocks.
MAX_PATH_VERTICES = 20_000
# Pixels of the picture's longer side that a path is simplified to (one vertex per pixel).
PATH_PIXELS = 1000
# A step longer than this many pixels is a jump (a relocalisation, another robot): not drawn.
JUMP_PIXELS = 40


class DrawablePath(NamedTuple):
    """A sensor path ready to draw: NaN-separated line segments, or points when it jumps."""

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    as_points: bool


def drawable_path(x: NDArray[np.float64], y: NDArray[np.float64], spec: GridSpec) -> DrawablePath:
    """The path ``(x, y)`` simplified to what a picture of ``spec`` can show.

    A path of at most ``MAX_PATH_VERTICES`` that does not mostly jump is kept as it is.
    Otherwise consecutive positions within one picture pixel (``PATH_PIXELS`` along the
    longer side) are merged, steps longer than ``JUMP_PIXELS`` pixels break the line (NaN)
    instead of crossing the map, and a path that is mostly jumps (random poses, several robots) is
    drawn as its distinct pixels. At most ``MAX_PATH_VERTICES`` remain, so no path can
    overflow the renderer.

    Examples
    --------
    >>> spec = GridSpec(resolution=0.1, shape=(100, 100))
    >>> p = drawable_path(np.linspace(0, 10, 100_000), np.full(100_000, 5.0), spec)
    >>> len(p.x) <= PATH_PIXELS + 1, p.as_points
    (True, False)
    """
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    raw_x, raw_y = x, y
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    xmin, ymin, xmax, ymax = spec.bounds
    pixel = max(xmax - xmin, ymax - ymin) / PATH_PIXELS
    if x.size == 0:
        return DrawablePath(x=x, y=y, as_points=False)
    if raw_x.size <= MAX_PATH_VERTICES:
        raw_jumps = np.count_nonzero(np.hypot(np.diff(x), np.diff(y)) > JUMP_PIXELS * pixel)
        if raw_jumps <= max(100, x.size // 10):  # draws as it is: keep the picture unchanged
            return DrawablePath(x=raw_x, y=raw_y, as_points=False)
    qx = np.floor((x - xmin) / pixel)
    qy = np.floor((y - ymin) / pixel)
    moved = np.r_[True, (qx[1:] != qx[:-1]) | (qy[1:] != qy[:-1])]
    x, y, qx, qy = x[moved], y[moved], qx[moved], qy[moved]
    jump = np.hypot(np.diff(x), np.diff(y)) > JUMP_PIXELS * pixel
    if np.count_nonzero(jump) > max(100, x.size // 10):
        cells = np.unique(np.stack([qx, qy], axis=1), axis=0)
        step = max(1, len(cells) // MAX_PATH_VERTICES + (len(cells) % MAX_PATH_VERTICES > 0))
        cells = cells[::step]
        return DrawablePath(
            x=xmin + (cells[:, 0] + 0.5) * pixel,
            y=ymin + (cells[:, 1] + 0.5) * pixel,
            as_points=True,
        )
    if x.size > MAX_PATH_VERTICES:
        keep = np.linspace(0, x.size - 1, MAX_PATH_VERTICES).astype(np.intp)
        x, y = x[keep], y[keep]
        jump = np.hypot(np.diff(x), np.diff(y)) > JUMP_PIXELS * pixel
    breaks = np.flatnonzero(jump) + 1
    return DrawablePath(
        x=np.insert(x, breaks, np.nan), y=np.insert(y, breaks, np.nan), as_points=False
    )


# The forward map (respgrid.forward) is no fusion method: its p(occupied) is a probability,
# drawn as a Bayesian map's p(O) is.
FORWARD = "forward"


def _rule(method: str) -> FusionRule:
    return rule_for(Method.BAYES if method == FORWARD else method)


def display_values(occupancy: NDArray[np.float64], method: str) -> NDArray[np.float64]:
    """Occupancy mapped to [0, 1] for display (1 = occupied), by the rules above."""
    return _rule(method).display_values(occupancy)


def figure_to_png(fig: Any, path: str | Path, *, overwrite: bool = False, dpi: int = 110) -> Path:
    """Render a matplotlib figure to PNG and write it atomically."""
    plt = pyplot()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue(), overwrite=overwrite)


def draw_map(
    ax: Any,
    occupancy: NDArray[np.float64],
    spec: GridSpec,
    method: str,
    path_xy: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> Any:
    """Draw one map into a matplotlib axes; return the image artist."""
    xmin, ymin, xmax, ymax = spec.bounds
    values = display_values(occupancy, method)
    image = ax.imshow(
        values,
        origin="lower",
        extent=(xmin, xmax, ymin, ymax),
        cmap="gray_r",
        vmin=0.0,
        vmax=1.0,
        interpolation="nearest",
    )
    if path_xy is not None and len(path_xy[0]):
        path = drawable_path(path_xy[0], path_xy[1], spec)
        if path.as_points:
            ax.plot(path.x, path.y, linestyle="none", marker=",", color="tab:red")
        else:
            ax.plot(path.x, path.y, linestyle=":", color="tab:red", linewidth=1.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return image


def map_figure(
    occupancy: NDArray[np.float64],
    spec: GridSpec,
    method: str,
    *,
    path_xy: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    title: str | None = None,
) -> Any:
    """A figure of one map with a colour bar."""
    plt = pyplot()

    xmin, ymin, xmax, ymax = spec.bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    width = 7.0
    fig, ax = plt.subplots(figsize=(width, max(2.5, min(12.0, width * aspect + 0.8))))
    image = draw_map(ax, occupancy, spec, method, path_xy)
    label = "p(occupied)" if method == FORWARD else _rule(method).label
    fig.colorbar(image, ax=ax, label=label + " (darker = occupied)", shrink=0.8)
    if title:
        ax.set_title(title)
    return fig


def write_map_png(
    path: str | Path,
    occupancy: NDArray[np.float64],
    spec: GridSpec,
    method: str,
    *,
    path_xy: Sequence[NDArray[np.float64]] | None = None,
    title: str | None = None,
    overwrite: bool = False,
) -> Path:
    """Write the picture of one map to ``path`` (PNG)."""
    xy = None if path_xy is None else (np.asarray(path_xy[0]), np.asarray(path_xy[1]))
    fig = map_figure(occupancy, spec, method, path_xy=xy, title=title)
    return figure_to_png(fig, path, overwrite=overwrite)
