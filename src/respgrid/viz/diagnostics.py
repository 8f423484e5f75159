"""Pictures of the diagnostic layers (:mod:`respgrid.mapping.diagnostics`).

Two kinds:

- :func:`write_diagnostic_pngs`: one pixel per cell, row 0 (lowest y) at the bottom, one
  file per layer ``PREFIX-<layer>.png`` (what ``respgrid export --format diagnostics``
  writes): ``coverage`` (viridis, 0..1), ``direction`` (hue = direction of the strongest
  response counter-clockwise from +x, red = +x, saturation = its strength; white where no
  bin answers), ``specularity`` (plasma, 0 = answers from every measured direction, 1 = from
  one; grey where undefined), ``conflict`` (Dempster-Shafer: the weight of conflict
  ``-ln(1 - kappa)``, magma reversed, 0..max),
  ``hits`` (viridis on a log scale) and ``age`` (forgetting: cividis, 0..max seconds).
- :func:`diagnostics_figure`: the layers as panels with colour bars, and polar plots of the
  per-direction responses of chosen cells.

matplotlib and Pillow are imported inside the functions.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.core.atomic import atomic_write_bytes, check_writable
from respgrid.core.grid import bin_centres
from respgrid.errors import MissingDependencyError
from respgrid.fusion import rule_for
from respgrid.mapping.diagnostics import Diagnostics, diagnose
from respgrid.mapping.mapper import ResponseGrid
from respgrid.viz import pyplot
from respgrid.viz.maps import draw_map, figure_to_png

__all__ = [
    "DIAGNOSTIC_LAYERS",
    "diagnostic_images",
    "diagnostic_outputs",
    "diagnostics_figure",
    "write_diagnostic_pngs",
]

DIAGNOSTIC_LAYERS = ("coverage", "direction", "specularity", "conflict", "hits", "age")
_UNDEFINED = np.array([205, 205, 205], dtype=np.uint8)  # map_server's unknown grey


def _colormap(name: str, values: NDArray[np.float64], vmax: float) -> NDArray[np.uint8]:
    plt = pyplot()
    scaled = np.clip(values / vmax if vmax > 0 else values * 0.0, 0.0, 1.0)
    rgba = np.asarray(plt.get_cmap(name)(np.nan_to_num(scaled)), dtype=np.float64)
    rgb = np.rint(255.0 * rgba[..., :3]).astype(np.uint8)
    rgb[~np.isfinite(values)] = _UNDEFINED
    return rgb


def _direction_rgb(d: Diagnostics) -> NDArray[np.float64]:
    """Hue = direction, saturation = strength (0..1), value 1; white where nothing answers."""
    pyplot()  # matplotlib present, or a clear error
    from matplotlib.colors import hsv_to_rgb

    hue = np.nan_to_num(d.direction / (2.0 * math.pi)) % 1.0
    sat = np.clip(d.strength / rule_for(d.method).strength_scale(d.strength), 0.0, 1.0)
    sat = np.where(np.isfinite(d.direction), sat, 0.0)
    hsv = np.stack([hue, sat, np.ones_like(hue)], axis=-1)
    return np.asarray(hsv_to_rgb(hsv), dtype=np.float64)


def diagnostic_images(d: Diagnostics) -> dict[str, NDArray[np.uint8]]:
    """Each defined layer as an RGB image ``(rows, cols, 3)`` uint8, row 0 the lowest y."""
    out = {
        "coverage": _colormap("viridis", d.coverage, 1.0),
        "direction": np.rint(255.0 * _direction_rgb(d)).astype(np.uint8),
        "specularity": _colormap("plasma", d.specularity, 1.0),
    }
    if d.conflict is not None:
        # kappa saturates near 1 wherever a bin has evidence both ways; its weight
        # -ln(1 - kappa) (about min(w_R, w_N) when both are large) keeps the differences.
        weight = -np.log1p(-np.minimum(d.conflict, 1.0 - 1e-12))
        top = float(weight.max())
        out["conflict"] = _colormap("magma_r", weight, top if top > 0 else 1.0)
    if d.hits is not None:
        counts = np.log1p(d.hits.astype(np.float64))
        out["hits"] = _colormap("viridis", counts, max(float(counts.max()), 1e-9))
    if d.age is not None:
        finite = d.age[np.isfinite(d.age)]
        out["age"] = _colormap("cividis", d.age, float(finite.max()) if finite.size else 1.0)
    return out


def diagnostic_outputs(grid: ResponseGrid, prefix: str | Path) -> list[Path]:
    """The files :func:`write_diagnostic_pngs` writes for ``grid``: ``PREFIX-<layer>.png``."""
    base = Path(prefix)
    names = ["coverage", "direction", "specularity"]
    names += ["conflict"] if grid.rule.has_conflict else []
    names += ["hits"] if grid.has_hits else []
    names += ["age"] if grid.half_life is not None else []
    return [base.with_name(f"{base.name}-{name}.png") for name in names]


def write_diagnostic_pngs(
    grid: ResponseGrid, prefix: str | Path, *, pool: int = 1, overwrite: bool = False
) -> list[Path]:
    """Write each diagnostic layer of ``grid`` as ``PREFIX-<layer>.png`` (a pixel per cell).

    Raises
    ------
    OutputExistsError
        An output exists and ``overwrite`` is false (checked before anything is written).
    MissingDependencyError
        Pillow or matplotlib is missing.
    """
    outputs = diagnostic_outputs(grid, prefix)
    for path in outputs:
        check_writable(path, overwrite=overwrite)
    try:
        from PIL import Image
    except ImportError:
        raise MissingDependencyError(
            "writing PNG images needs Pillow: pip install 'respgrid[viz]'"
        ) from None
    images = diagnostic_images(diagnose(grid, pool=pool))
    written = []
    for path in outputs:
        layer = path.stem.rsplit("-", 1)[1]
        buffer = io.BytesIO()
        Image.fromarray(np.ascontiguousarray(np.flipud(images[layer]))).save(buffer, format="PNG")
        written.append(atomic_write_bytes(path, buffer.getvalue(), overwrite=overwrite))
    return written


def _panel(ax: Any, image: NDArray[Any], grid: ResponseGrid, title: str, **kw: Any) -> Any:
    xmin, ymin, xmax, ymax = grid.spec.bounds
    artist = ax.imshow(
        image, origin="lower", extent=(xmin, xmax, ymin, ymax), interpolation="nearest", **kw
    )
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    ax.tick_params(labelsize=7)
    return artist


def _polar(ax: Any, grid: ResponseGrid, name: str, xy: tuple[float, float]) -> None:
    row, col = grid.spec.to_cell(*xy)
    n = grid.directions
    responses = grid.responses()[:, row, col]
    measured = grid.coverage_bits()[:, row, col] if grid.has_coverage else np.ones(n, bool)
    width = 2.0 * math.pi / n
    centres = bin_centres(n)
    ax.bar(
        centres,
        np.where(measured, 1.0, 0.0),
        width=width,
        color="0.88",
        edgecolor="0.7",
        linewidth=0.5,
        label="measured",
    )
    ax.bar(centres, responses, width=width * 0.8, color="tab:red", label="response")
    ax.set_ylim(0.0, max(1.0, float(responses.max())))
    ax.set_yticklabels([])
    ax.tick_params(labelsize=6)
    ax.set_title(f"{name}\n({xy[0]:.2f}, {xy[1]:.2f}) m", fontsize=8)


def diagnostics_figure(
    grid: ResponseGrid,
    path: str | Path,
    *,
    cells: Mapping[str, tuple[float, float]] | None = None,
    title: str | None = None,
    pool: int = 1,
    overwrite: bool = False,
) -> Path:
    """A figure of the occupancy and every diagnostic layer, plus polar plots of ``cells``.

    ``cells`` maps a label to a world point ``(x, y)``; its cell's per-direction responses
    are drawn as red bars over grey bars for the measured bins (bins counter-clockwise from
    +x, as in the map).
    """
    plt = pyplot()
    d = diagnose(grid, pool=pool)
    images = diagnostic_images(d)
    panels = ["occupancy", *images]
    cells = dict(cells or {})
    ncols = 3
    nrows = math.ceil(len(panels) / ncols) + (1 if cells else 0)
    xmin, ymin, xmax, ymax = grid.spec.bounds
    aspect = (ymax - ymin) / (xmax - xmin)
    fig = plt.figure(
        figsize=(4.2 * ncols, 4.2 * aspect * (nrows - bool(cells)) + 3.0 * bool(cells) + 0.8)
    )
    heights = [aspect] * (nrows - bool(cells)) + ([0.75] if cells else [])
    gs = fig.add_gridspec(nrows, max(ncols, len(cells)), height_ratios=heights)
    labels = {
        "coverage": "coverage (share of bins measured)",
        "direction": "strongest direction (hue) and strength",
        "specularity": "specularity (1 = answers one way)",
        "conflict": "conflict weight -ln(1 - kappa), max over bins",
        "hits": "readings touching the cell (log)",
        "age": "seconds since last update",
    }
    for k, name in enumerate(panels):
        ax = fig.add_subplot(gs[k // ncols, k % ncols])
        if name == "occupancy":
            draw_map(ax, grid.occupancy(), grid.spec, grid.method.value)
            ax.set_title(f"occupancy ({grid.method.value}, n = {grid.directions})", fontsize=9)
            ax.tick_params(labelsize=7)
            ax.set_xlabel("")
            ax.set_ylabel("")
        else:
            _panel(ax, images[name], grid, labels[name])
        for label, (x, y) in cells.items():
            ax.plot(
                [x],
                [y],
                marker="o",
                markersize=7,
                markerfacecolor="none",
                markeredgecolor="black",
                markeredgewidth=1.0,
            )
            ax.annotate(label, (x, y), xytext=(4, 4), textcoords="offset points", fontsize=7)
    for k, (label, xy) in enumerate(cells.items()):
        ax = fig.add_subplot(gs[nrows - 1, k], projection="polar")
        _polar(ax, grid, label, xy)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return figure_to_png(fig, path, overwrite=overwrite, dpi=110)
