"""Robot poses through a chain of transforms, as tf composes them: ``map -> odom -> base_link``.

A SLAM node corrects odometry by publishing ``map -> odom`` beside the driver's
``odom -> base_link``; the robot's pose in the map frame is the composition of the chain.
Here the chain is planar (x, y, yaw) and made of *links*, each the transform of a child frame
in its parent (``child2parent``): a fixed one (``/tf_static``) or a series of stamped samples
(``/tf``, or ``nav_msgs/Odometry`` for the lowest link).

The composed poses are given at the stamps of the lowest link (the robot's own transform,
the fastest one). Every upper link that moves is interpolated at those stamps between its
samples before and after, as tf does (no tolerance); a stamp outside an upper link's samples
has no composed pose (tf would refuse to extrapolate). Both the bag reader
(:mod:`respgrid.io.rosbag`) and the live node (:mod:`respgrid.live`) compose through
:func:`compose_chain`, so they give the same poses, bit for bit.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from respgrid.io.robotlog import interpolate_poses

__all__ = [
    "ChainLink",
    "PoseSeries",
    "compose_chain",
    "compose_poses",
    "find_chain",
    "record_transform",
]

Planar = tuple[float, float, float]  # (x, y, yaw): metres, radians
# Longer chains than this are a loop in the frames, not a robot.
_MAX_LINKS = 64


@dataclass(slots=True)
class PoseSeries:
    """Stamped samples of one transform, in time order; bad samples are refused and counted.

    ``t`` in seconds, ``poses`` the ``(x, y, yaw)`` of the child in the parent frame.
    """

    parent: str
    child: str
    t: list[float] = field(default_factory=list)
    poses: list[Planar] = field(default_factory=list)
    skipped: dict[str, int] = field(default_factory=dict)

    def add(self, t: float, x: float, y: float, yaw: float) -> bool:
        """Append a sample unless it is non-finite or older than the last; True if kept."""
        reason = None
        if not all(math.isfinite(v) for v in (t, x, y, yaw)):
            reason = "non-finite pose"
        elif self.t and t < self.t[-1]:
            reason = "pose time going backwards"
        if reason is not None:
            self.skipped[reason] = self.skipped.get(reason, 0) + 1
            return False
        self.t.append(t)
        self.poses.append((x, y, yaw))
        return True

    def drop_before(self, t: float) -> None:
        """Forget samples no interpolation at or after ``t`` needs (keeps the one before)."""
        keep = max(int(np.searchsorted(np.asarray(self.t), t, side="left")) - 1, 0)
        if keep:
            del self.t[:keep]
            del self.poses[:keep]


def record_transform(
    links: dict[str, PoseSeries], parent: str, child: str, pose: tuple[float, Planar]
) -> None:
    """Add the sample ``pose = (t, (x, y, yaw))`` of ``child2parent`` to ``links`` (by child).

    A frame has one parent, the first one seen: samples from another parent are ignored.
    """
    series = links.setdefault(child, PoseSeries(parent, child))
    if series.parent == parent:
        t, (x, y, yaw) = pose
        series.add(t, x, y, yaw)


@dataclass(frozen=True, slots=True)
class ChainLink:
    """One link of a chain: ``child2parent``, fixed (``fixed``) or sampled (``series``)."""

    parent: str
    child: str
    fixed: Planar | None = None
    series: PoseSeries | None = None


def find_chain(
    start: str,
    target: str,
    static: Mapping[str, tuple[str, float, float, float]],
    dynamic: Mapping[str, PoseSeries],
) -> list[ChainLink] | None:
    """The links from frame ``start`` up to frame ``target``, lowest first; None if none.

    ``static`` maps a child frame to ``(parent, x, y, yaw)``; ``dynamic`` a child frame to the
    series of its transform. A static link is preferred where a frame has both.

    Examples
    --------
    >>> links = find_chain("odom", "map", {}, {"odom": PoseSeries("map", "odom")})
    >>> [(link.parent, link.child) for link in links]
    [('map', 'odom')]
    >>> find_chain("odom", "world", {}, {}) is None
    True
    """
    links: list[ChainLink] = []
    current = start
    for _ in range(_MAX_LINKS):
        if current == target:
            return links
        if current in static:
            parent, x, y, yaw = static[current]
            links.append(ChainLink(parent, current, fixed=(x, y, yaw)))
        elif current in dynamic:
            series = dynamic[current]
            links.append(ChainLink(series.parent, current, series=series))
        else:
            return None
        current = links[-1].parent
    return None


def compose_poses(outer: NDArray[np.float64], inner: NDArray[np.float64]) -> NDArray[np.float64]:
    """``outer ∘ inner`` of planar poses: the inner frame's pose in the outer's parent.

    Both ``(N, 3)`` arrays of ``(x, y, yaw)`` (``outer`` may be ``(1, 3)``); yaw is not wrapped.

    Examples
    --------
    >>> compose_poses(np.array([[1.0, 0.0, np.pi / 2]]), np.array([[2.0, 0.0, 0.0]])).round(6)
    array([[1.      , 2.      , 1.570796]])
    """
    yaw = np.ascontiguousarray(outer[:, 2])
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.empty(np.broadcast_shapes(outer.shape, inner.shape), dtype=np.float64)
    out[:, 0] = outer[:, 0] + c * inner[:, 0] - s * inner[:, 1]
    out[:, 1] = outer[:, 1] + s * inner[:, 0] + c * inner[:, 1]
    out[:, 2] = outer[:, 2] + inner[:, 2]
    return out


def compose_chain(
    t: NDArray[np.float64], robot2frame: NDArray[np.float64], links: list[ChainLink]
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Poses ``robot2frame`` at stamps ``t`` carried up ``links`` (lowest first) to the top.

    Parameters
    ----------
    t : array, shape (N,)
        Stamps of the poses, seconds.
    robot2frame : array, shape (N, 3)
        The robot in the lowest link's child frame.
    links : list of ChainLink
        From :func:`find_chain`.

    Returns
    -------
    poses : array, shape (N, 3)
        The robot in the top frame (NaN where ``ok`` is false).
    ok : bool array, shape (N,)
        Where every sampled link has samples at or around the stamp.

    Examples
    --------
    >>> odom = PoseSeries("map", "odom", [0.0, 2.0], [(0.0, 0.0, 0.0), (2.0, 0.0, 0.0)])
    >>> poses, ok = compose_chain(np.array([1.0, 3.0]), np.zeros((2, 3)), [ChainLink("map", "odom",
    ...                           series=odom)])
    >>> poses[0].tolist(), ok.tolist()
    ([1.0, 0.0, 0.0], [True, False])
    """
    poses = np.asarray(robot2frame, dtype=np.float64).reshape(-1, 3)
    stamps = np.asarray(t, dtype=np.float64).reshape(-1)
    ok = np.ones(stamps.shape, dtype=bool)
    for link in links:
        if link.fixed is not None:
            outer = np.array([link.fixed], dtype=np.float64)
        else:
            assert link.series is not None
            series_t = np.asarray(link.series.t, dtype=np.float64)
            outer, _ = interpolate_poses(series_t, link.series.poses, stamps, math.inf)
            if series_t.size:
                ok &= (stamps >= series_t[0]) & (stamps <= series_t[-1])
            else:
                ok[:] = False
        poses = compose_poses(outer, poses)
    poses[~ok] = np.nan
    return poses, ok
