"""Drawing simulator worlds, runs and their ground truth (matplotlib, imported lazily)."""

from __future__ import annotations

import io
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from respgrid.core.atomic import atomic_write_bytes

if TYPE_CHECKING:
    from respgrid.sim.simulate import SimRun
    from respgrid.sim.truth import Truth
    from respgrid.sim.world import World

__all__ = ["CAUSE_COLOURS", "draw_world", "save_truth_png", "save_world_png"]

CAUSE_COLOURS = {
    "plane": "#1f77b4",
    "corner": "#2ca02c",
    "edge": "#9467bd",
    "pole": "#ff7f0e",
    "ghost": "#d62728",
    "spurious": "#8c564b",
    "no-echo": "#7f7f7f",
}
_MAX_POINTS = 100_000
_MATERIAL_COLOURS = {"glass": "#17becf", "mirror": "#17becf", "metal": "#555555"}


def draw_world(ax: Any, world: World, *, path: bool = True, targets: bool = True) -> None:
    """Draw a world on matplotlib axes: walls, solids, poles, corners, edges, robot path.

    Corners (retro-reflectors) are green triangles, convex edges purple dots, the default
    robot path a dashed line.
    """
    from matplotlib.patches import Circle as CirclePatch
    from matplotlib.patches import PathPatch
    from matplotlib.patches import Polygon as PolygonPatch
    from matplotlib.path import Path as MplPath

    solids = [line.points for line in world.polylines if line.solid]
    if solids:
        # One compound path, so that loops inside loops (a map's rooms) stay unfilled.
        vertices = np.vstack([np.vstack([p, p[:1]]) for p in solids])
        codes = np.concatenate(
            [
                [MplPath.MOVETO] + [MplPath.LINETO] * (len(p) - 1) + [MplPath.CLOSEPOLY]
                for p in solids
            ]
        )
        ax.add_patch(PathPatch(MplPath(vertices, codes), facecolor="#d9c7a7", edgecolor="none"))
    for line in world.polylines:
        colour = _MATERIAL_COLOURS.get(line.material, "black")
        if "glass" in line.material or "mirror" in line.material:
            colour = _MATERIAL_COLOURS["glass"]
        if line.solid:
            ax.add_patch(
                PolygonPatch(
                    line.points, closed=True, facecolor="none", edgecolor=colour, linewidth=1.2
                )
            )
        else:
            pts = np.vstack([line.points, line.points[:1]]) if line.closed else line.points
            ax.plot(pts[:, 0], pts[:, 1], color=colour, linewidth=2.0, solid_capstyle="butt")
    for c in world.circles:
        ax.add_patch(CirclePatch(c.centre, max(c.radius, 0.02), facecolor="#444444"))
    if targets:
        g = world.geometry
        for kind, marker, colour in (
            (0, "^", CAUSE_COLOURS["corner"]),
            (1, ".", CAUSE_COLOURS["edge"]),
        ):
            sel = g.pt_kind == kind
            ax.plot(
                g.pt_xy[sel, 0],
                g.pt_xy[sel, 1],
                marker,
                color=colour,
                markersize=5,
                linestyle="none",
            )
    if path and world.path is not None:
        wp = world.path.waypoints
        ax.plot(wp[:, 0], wp[:, 1], "--", color="#555555", linewidth=1.0)
    xmin, ymin, xmax, ymax = world.bounds
    pad = 0.05 * max(xmax - xmin, ymax - ymin)
    ax.set_xlim(xmin - pad, xmax + pad)
    ax.set_ylim(ymin - pad, ymax + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def _png(fig: Any) -> bytes:
    buffer = io.BytesIO()
    # No "Software" stamp: the same figure gives the same bytes on every run.
    fig.savefig(buffer, format="png", dpi=110, metadata={"Software": None})
    return buffer.getvalue()


def save_world_png(world: World, path: str | Path, *, overwrite: bool = False) -> Path:
    """Draw ``world`` (with its robot path) into a PNG, atomically."""
    from matplotlib.figure import Figure

    xmin, ymin, xmax, ymax = world.bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    fig = Figure(figsize=(8.0, max(3.0, min(12.0, 8.0 * aspect + 1.0))))
    ax = fig.add_subplot()
    draw_world(ax, world)
    ax.set_title(f"world {world.name}: corners (green), edges (purple), path (dashed)")
    fig.tight_layout()
    return atomic_write_bytes(path, _png(fig), overwrite=overwrite)


def save_truth_png(run: SimRun, truth: Truth, path: str | Path, *, overwrite: bool = False) -> Path:
    """Two panels: the readings' echo points coloured by cause, and the truth grid.

    Left: the world, and for each reading the point at its range along its true beam axis,
    coloured by cause (no-echo readings are not drawn; at most 100,000 points, evenly
    subsampled). Right: occupied cells seen at least
    once within the critical angle (black), specular-hard ones (red), occupied but never seen
    (grey), free cells some cone saw (light blue).
    """
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    world = run.world
    xmin, ymin, xmax, ymax = truth.spec.bounds
    aspect = (ymax - ymin) / max(xmax - xmin, 1e-9)
    fig = Figure(figsize=(13.0, max(3.5, min(10.0, 6.2 * aspect + 1.2))))
    left, right = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
    draw_world(left, world, targets=False)
    tr = run.true_readings
    causes = tr.cause if tr.cause is not None else np.array(["plane"] * len(tr))
    finite = np.isfinite(tr.r)
    if len(tr) > _MAX_POINTS:
        # Large runs: draw every k-th reading (the legend still counts them all).
        finite &= np.arange(len(tr)) % -(-len(tr) // _MAX_POINTS) == 0
    ex = tr.x + np.where(finite, tr.r, 0.0) * np.cos(tr.theta)
    ey = tr.y + np.where(finite, tr.r, 0.0) * np.sin(tr.theta)
    handles = []
    counts = run.cause_counts()
    for cause, colour in CAUSE_COLOURS.items():
        sel = (causes == cause) & finite
        if sel.any():
            left.plot(ex[sel], ey[sel], ".", color=colour, markersize=3)
        handles.append(
            Line2D(
                [],
                [],
                marker="o",
                linestyle="none",
                color=colour,
                label=f"{cause} ({counts.get(cause, 0)})",
            )
        )
    left.plot(truth.robot_true[:, 0], truth.robot_true[:, 1], "k-", linewidth=0.8)
    left.plot(truth.robot_odom[:, 0], truth.robot_odom[:, 1], ":", color="#d62728", linewidth=0.8)
    left.legend(handles=handles, loc="upper left", fontsize=7, framealpha=0.8)
    left.set_title("echo points by cause; true path (black), odometry (red dotted)")
    image = np.ones((*truth.spec.shape, 3))
    image[truth.seen] = (0.85, 0.92, 1.0)
    image[truth.interior] = (0.85, 0.78, 0.66)
    image[truth.occupied] = (0.7, 0.7, 0.7)
    image[truth.hit & ~truth.specular_hard] = (0.0, 0.0, 0.0)
    image[truth.specular_hard] = (0.85, 0.1, 0.1)
    right.imshow(image, origin="lower", extent=(xmin, xmax, ymin, ymax), interpolation="nearest")
    right.set_title("truth: seen (black), specular-hard (red), unseen (grey)")
    right.set_xlabel("x (m)")
    right.set_ylabel("y (m)")
    fig.tight_layout()
    return atomic_write_bytes(path, _png(fig), overwrite=overwrite)
