"""Drawing a rig: the robot, each transducer, its beam cone and range limits (top view)."""

from __future__ import annotations

import math
from pathlib import Path

from respgrid.core.atomic import atomic_write_with
from respgrid.errors import ConfigError
from respgrid.io.rigs import Rig

__all__ = ["draw_rig"]


def draw_rig(
    rig: Rig, path: str | Path, *, beam_length: float = 0.5, overwrite: bool = False
) -> Path:
    """Draw ``rig`` seen from above (robot frame: x forward, right; y left, up) into a PNG.

    Each sensor is a dot at its mounting position with its name, and a wedge of its beam
    width, ``beam_length`` metres long, along its beam axis (rotating heads: a dashed circle
    and a tick per step). The robot's x axis is an arrow from the origin.

    Parameters
    ----------
    rig : Rig
        The rig to draw.
    path : path
        The PNG to write (atomically; refuses to overwrite unless ``overwrite``).
    beam_length : float
        Drawn length of each beam wedge, metres (> 0). The ranges are given in the legend.

    Returns
    -------
    Path
        ``path``.
    """
    if not (math.isfinite(beam_length) and beam_length > 0.0):
        raise ConfigError(f"beam_length must be a finite length > 0 m (got {beam_length})")
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle, Wedge

    fig = Figure(figsize=(6.0, 6.0), dpi=100)
    ax = fig.add_subplot()
    reach = max([math.hypot(s.x, s.y) for s in rig.sensors] + [0.0]) + beam_length
    body = max([math.hypot(s.x, s.y) for s in rig.sensors] + [0.1])
    ax.add_patch(Circle((0.0, 0.0), body, facecolor="#eeeeee", edgecolor="#888888"))
    ax.annotate(
        "",
        xy=(0.6 * body, 0.0),
        xytext=(0.0, 0.0),
        arrowprops={"arrowstyle": "->", "color": "black"},
    )
    ax.text(0.62 * body, 0.0, "x", va="center")
    for sensor in rig.sensors:
        half = math.degrees(sensor.beam_width) / 2.0
        yaw = math.degrees(sensor.yaw)
        if sensor.rotating:
            ax.add_patch(
                Circle((sensor.x, sensor.y), beam_length, fill=False, linestyle="--", color="C0")
            )
            for k in range(sensor.steps):
                a = sensor.yaw + 2.0 * math.pi * k / sensor.steps
                c, s = math.cos(a) * beam_length, math.sin(a) * beam_length
                ax.plot(
                    [sensor.x + 0.9 * c, sensor.x + c],
                    [sensor.y + 0.9 * s, sensor.y + s],
                    color="C0",
                    linewidth=0.8,
                )
        ax.add_patch(
            Wedge((sensor.x, sensor.y), beam_length, yaw - half, yaw + half, alpha=0.25, color="C0")
        )
        ax.plot([sensor.x], [sensor.y], "o", color="C3", markersize=4)
        label_x = sensor.x + 1.08 * beam_length * math.cos(sensor.yaw)
        label_y = sensor.y + 1.08 * beam_length * math.sin(sensor.yaw)
        ax.text(label_x, label_y, sensor.name, ha="center", va="center", fontsize=8)
    ranges = sorted({(s.min_range, s.max_range) for s in rig.sensors})
    widths = sorted({round(math.degrees(s.beam_width), 3) for s in rig.sensors})
    beams = ", ".join(f"{w:g}" for w in widths)
    limits = ", ".join(f"{a:g}-{b:g} m" for a, b in ranges)
    ax.set_title(
        f"rig {rig.name!r}: {len(rig.sensors)} sensor(s), beam {beams} deg, ranges {limits}",
        fontsize=9,
    )
    ax.set_xlim(-1.2 * reach, 1.2 * reach)
    ax.set_ylim(-1.2 * reach, 1.2 * reach)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m, robot frame, forward)")
    ax.set_ylabel("y (m, robot frame, left)")
    ax.grid(True, linewidth=0.3)
    return atomic_write_with(
        path, lambda handle: fig.savefig(handle, format="png"), overwrite=overwrite
    )
