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
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.atomic import atomic_write_bytes
from respgrid.fusion import winner_take_all as wta
from respgrid.grid import GridSpec
from respgrid.viz import pyplot

__all__ = ["display_values", "figure_to_png", "map_figure", "write_map_png"]


def display_values(occupancy: NDArray[np.float64], method: str) -> NDArray[np.float64]:
    """Occupancy mapped to [0, 1] for display (1 = occupied), by the rules above."""
    if method == "winner-take-all":
        return wta.normalised(occupancy)
    return np.clip(occupancy, 0.0, 1.0)


def figure_to_png(fig: Any, path: str | Path, *, overwrite: bool = False, dpi: int = 110) -> Path:
    """Render a matplotlib figure to PNG and write it atomically."""
    plt = pyplot()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buffer.getvalue(), overwrite=overwrite)


def draw_map(
    ax: Any, occupancy: NDArray[np.float64], spec: GridSpec, method: str,
    path_xy: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
) -> Any:  # fmt: skip
    """Draw one map into a matplotlib axes; return the image artist."""
    xmin, ymin, xmax, ymax = spec.bounds
    values = display_values(occupancy, method)
    image = ax.imshow(
        values, origin="lower", extent=(xmin, xmax, ymin, ymax), cmap="gray_r",
        vmin=0.0, vmax=1.0, interpolation="nearest",
    )  # fmt: skip
    if path_xy is not None and len(path_xy[0]):
        ax.plot(path_xy[0], path_xy[1], linestyle=":", color="tab:red", linewidth=1.2)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    return image


def map_figure(
    occupancy: NDArray[np.float64], spec: GridSpec, method: str, *,
    path_xy: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    title: str | None = None,
) -> Any:  # fmt: skip
    """A figure of one map with a colour bar."""
    plt = pyplot()

    xmin, ymin, xmax, ymax = spec.bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    width = 7.0
    fig, ax = plt.subplots(figsize=(width, max(2.5, min(12.0, width * aspect + 0.8))))
    image = draw_map(ax, occupancy, spec, method, path_xy)
    label = {"bayes": "p(O)", "dempster-shafer": "Sup(O)", "forward": "p(occupied)"}.get(
        method, "Bel(O) / p99.5"
    )
    fig.colorbar(image, ax=ax, label=label + " (darker = occupied)", shrink=0.8)
    if title:
        ax.set_title(title)
    return fig


def write_map_png(
    path: str | Path, occupancy: NDArray[np.float64], spec: GridSpec, method: str, *,
    path_xy: Sequence[NDArray[np.float64]] | None = None, title: str | None = None,
    overwrite: bool = False,
) -> Path:  # fmt: skip
    """Write the picture of one map to ``path`` (PNG)."""
    xy = None if path_xy is None else (np.asarray(path_xy[0]), np.asarray(path_xy[1]))
    fig = map_figure(occupancy, spec, method, path_xy=xy, title=title)
    return figure_to_png(fig, path, overwrite=overwrite)
