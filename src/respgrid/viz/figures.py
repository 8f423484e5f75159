"""Figures of the paper reproduction: Figure 2 as a methods x n panel, and the ground truth.

matplotlib is imported inside the functions.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from respgrid.core.grid import GridSpec
from respgrid.viz import pyplot
from respgrid.viz.maps import draw_map, figure_to_png

__all__ = ["CAUSE_COLOURS", "PanelMap", "write_figure2", "write_map_panel", "write_truth_figure"]

CAUSE_COLOURS = {
    "plane": "tab:blue",
    "corner": "tab:green",
    "edge": "tab:olive",
    "pole": "tab:cyan",
    "ghost": "tab:red",
    "spurious": "tab:purple",
}


def _outline(ax: Any, mask: NDArray[np.bool_], spec: GridSpec) -> None:
    xmin, ymin, xmax, ymax = spec.bounds
    ax.contour(
        mask.astype(float),
        levels=[0.5],
        origin="lower",
        extent=(xmin, xmax, ymin, ymax),
        colors="tab:orange",
        linewidths=0.5,
        alpha=0.8,
    )


def write_figure2(
    path: str | Path,
    maps: Mapping[tuple[str, int], NDArray[np.float64]],
    spec: GridSpec,
    *,
    methods: Sequence[str],
    directions: Sequence[int],
    path_xy: tuple[NDArray[np.float64], NDArray[np.float64]],
    truth: NDArray[np.bool_] | None = None,
    title: str | None = None,
    overwrite: bool = True,
) -> Path:
    """The paper's Figure 2: rows are methods, columns ``n``; darker = occupied.

    Unknown cells are grey for Bayes (p(O) = 0.5) and white for the others (no support or
    belief), as the paper shows them; the robot path is dotted and the truth outlined.
    """
    plt = pyplot()

    xmin, ymin, xmax, ymax = spec.bounds
    aspect = (ymax - ymin) / (xmax - xmin)
    cell_w = 3.6
    fig, axes = plt.subplots(
        len(methods),
        len(directions),
        figsize=(cell_w * len(directions), (max(cell_w * aspect, 1.2) + 0.55) * len(methods) + 0.6),
        squeeze=False,
    )
    for i, method in enumerate(methods):
        for j, n in enumerate(directions):
            ax = axes[i][j]
            draw_map(ax, maps[(method, n)], spec, method, path_xy)
            if truth is not None:
                _outline(ax, truth, spec)
            ax.set_title(f"{method}, n = {n}", fontsize=9)
            ax.tick_params(labelsize=7)
            ax.set_xlabel("")
            ax.set_ylabel("")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return figure_to_png(fig, path, overwrite=overwrite, dpi=120)


@dataclass(frozen=True, slots=True, kw_only=True, eq=False)
class PanelMap:
    """One map of a panel: its ``(rows, cols)`` values, the method that says how to draw
    them (:func:`respgrid.viz.maps.display_values`) and its title."""

    values: NDArray[np.float64]
    method: str
    title: str


def write_map_panel(
    path: str | Path,
    panels: Sequence[Sequence[PanelMap]],
    spec: GridSpec,
    *,
    path_xy: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None,
    truth: NDArray[np.bool_] | None = None,
    title: str | None = None,
    overwrite: bool = True,
) -> Path:
    """Maps of one grid in rows and columns, drawn as :func:`write_figure2` draws them."""
    plt = pyplot()

    rows, cols = len(panels), max(len(row) for row in panels)
    xmin, ymin, xmax, ymax = spec.bounds
    aspect = (ymax - ymin) / (xmax - xmin)
    cell_w = 3.6
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(cell_w * cols, (max(cell_w * aspect, 1.2) + 0.55) * rows + 0.6),
        squeeze=False,
    )
    for i, row in enumerate(panels):
        for j in range(cols):
            ax = axes[i][j]
            if j >= len(row):
                ax.axis("off")
                continue
            draw_map(ax, row[j].values, spec, row[j].method, path_xy)
            if truth is not None:
                _outline(ax, truth, spec)
            ax.set_title(row[j].title, fontsize=8)
            ax.tick_params(labelsize=7)
            ax.set_xlabel("")
            ax.set_ylabel("")
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return figure_to_png(fig, path, overwrite=overwrite, dpi=120)


def write_truth_figure(
    path: str | Path,
    spec: GridSpec,
    occupied: NDArray[np.bool_],
    *,
    true_path: tuple[NDArray[np.float64], NDArray[np.float64]],
    echo_xy: tuple[NDArray[np.float64], NDArray[np.float64]],
    causes: NDArray[np.str_],
    specular_hard: NDArray[np.bool_] | None = None,
    title: str | None = None,
    overwrite: bool = True,
) -> Path:
    """Ground truth with the echo point of every reading coloured by its cause (ghosts red)."""
    plt = pyplot()

    xmin, ymin, xmax, ymax = spec.bounds
    aspect = (ymax - ymin) / (xmax - xmin)
    fig, ax = plt.subplots(figsize=(8.0, 8.0 * aspect + 1.2))
    image = np.where(occupied, 0.8, 0.0)
    if specular_hard is not None:
        image = np.where(specular_hard, 0.45, image)
    ax.imshow(
        image,
        origin="lower",
        extent=(xmin, xmax, ymin, ymax),
        cmap="gray_r",
        vmin=0,
        vmax=1,
        interpolation="nearest",
    )
    ax.plot(true_path[0], true_path[1], ":", color="black", linewidth=1.0, label="true path")
    for cause, colour in CAUSE_COLOURS.items():
        sel = causes == cause
        if sel.any():
            ax.scatter(
                echo_xy[0][sel],
                echo_xy[1][sel],
                s=5,
                color=colour,
                label=f"{cause} ({int(sel.sum())})",
                alpha=0.8,
                linewidths=0,
            )
    no_echo = int((causes == "no-echo").sum())
    ax.plot([], [], " ", label=f"no-echo ({no_echo})")
    ax.set_xlim(xmin, xmax)
    ax.set_ylim(ymin, ymax)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.legend(
        loc="upper left",
        bbox_to_anchor=(1.01, 1.0),
        fontsize=8,
        title="echo points (true pose + range\non the beam axis) by cause",
    )
    ax.set_title(title or "ground truth (grey: specular-hard) and the causes of the readings")
    return figure_to_png(fig, path, overwrite=overwrite, dpi=110)
