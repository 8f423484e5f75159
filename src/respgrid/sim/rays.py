"""Geometric and level primitives (numba) shared by the echo kernel and the truth kernel.

Segments are rows ``(ax, ay, bx, by)``; angles are radians in the map frame; levels are dB
over the detection threshold (see :mod:`respgrid.sim.physics`). ``p`` is the packed
:meth:`EchoModel.kernel_params` array, indexed by the ``P_*`` constants of
:mod:`respgrid.sim.physics` (re-exported here).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.sim.geometry import CORNER, EDGE, HashIndex, Points, SpatialHash
from respgrid.sim.physics import (
    P_ABS,
    P_BLANK,
    P_CONE,
    P_DIFFUSE,
    P_EDGE,
    P_K,
    P_KA,
    P_LAMBDA,
    P_LREF,
    P_MARGIN,
    P_MAXR,
    P_ORDER,
    P_RISE,
    P_SIDE,
    P_TVG,
    P_XFILL,
    one_way_pattern,
)

__all__ = [
    "P_ABS",
    "P_BLANK",
    "P_CONE",
    "P_DIFFUSE",
    "P_EDGE",
    "P_K",
    "P_KA",
    "P_LAMBDA",
    "P_LREF",
    "P_MARGIN",
    "P_MAXR",
    "P_ORDER",
    "P_RISE",
    "P_SIDE",
    "P_TVG",
    "P_XFILL",
    "Blockers",
    "Ends",
    "Reach",
    "Solids",
    "beam",
    "coherent",
    "cross_seg",
    "gather",
    "in_cone",
    "in_wedge",
    "leg_clear",
    "level",
    "mirror",
    "off_axis",
    "point_amp",
    "through",
]


class Reach(NamedTuple):
    """Where a reading can reach: the sensor at ``(x, y)`` and its range limit ``rmax`` (m)."""

    x: float
    y: float
    rmax: float


class Blockers(NamedTuple):
    """What may block a leg: ``segs[:nseg]`` index walls and ``poles[:npole]`` poles of
    :class:`Solids`."""

    segs: NDArray[np.int64]
    nseg: int
    poles: NDArray[np.int64]
    npole: int


class Ends(NamedTuple):
    """The walls ``seg (2,)`` and points ``pt (2,)`` at a leg's two ends (-1: none): the leg
    touches them, they do not block it."""

    seg: NDArray[np.int64]
    pt: NDArray[np.int64]


class Solids(NamedTuple):
    """The shapes a leg can hit: wall segments ``seg (S, 4)``, point ``xy (P, 2)`` and
    ``radius`` (m; poles)."""

    seg: NDArray[np.float64]
    xy: NDArray[np.float64]
    radius: NDArray[np.float64]


_EPS = 1e-7  # metres: a leg touching an obstacle closer than this to its ends is clear


@numba.njit(cache=True, nogil=True)
def level(amp: float, b1: float, b2: float, path: float, p: NDArray[np.float64]) -> float:
    if amp <= 0.0 or b1 <= 0.0 or b2 <= 0.0:
        return -1e300
    raw = 20.0 * math.log10(path / p[P_LREF]) + p[P_ABS] * (path - p[P_LREF])
    return float(p[P_MARGIN] + 20.0 * math.log10(amp * b1 * b2) - (1.0 - p[P_TVG]) * raw)


@numba.njit(cache=True, nogil=True)
def off_axis(dx: float, dy: float, theta: float) -> float:
    a = math.atan2(dy, dx) - theta
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@numba.njit(cache=True, nogil=True)
def mirror(px: float, py: float, s: NDArray[np.float64]) -> tuple[float, float]:
    dx, dy = s[2] - s[0], s[3] - s[1]
    t = ((px - s[0]) * dx + (py - s[1]) * dy) / (dx * dx + dy * dy)
    fx, fy = s[0] + t * dx, s[1] + t * dy
    return 2.0 * fx - px, 2.0 * fy - py


@numba.njit(cache=True, nogil=True)
def cross_seg(
    ox: float, oy: float, tx: float, ty: float, s: NDArray[np.float64]
) -> tuple[float, float]:
    """Parameters ``(t, u)`` where line o->t meets segment s (t along o->t, u along s)."""
    rx, ry = tx - ox, ty - oy
    sx, sy = s[2] - s[0], s[3] - s[1]
    den = rx * sy - ry * sx
    if abs(den) < 1e-15:
        return -1.0, -1.0
    qx, qy = s[0] - ox, s[1] - oy
    return (qx * sy - qy * sx) / den, (qx * ry - qy * rx) / den


@numba.njit(cache=True, nogil=True)
def coherent(rough: float, k: float) -> float:
    # Coherent (specular) reflection left by an rms roughness at normal incidence (Kirchhoff).
    return math.exp(-2.0 * (k * rough) ** 2)


@numba.njit(cache=True, nogil=True)
def leg_clear(
    a: tuple[float, float],
    b: tuple[float, float],
    ends: Ends,
    blockers: Blockers,
    solids: Solids,
) -> bool:
    """Whether the leg ``a -> b`` (points ``(x, y)``) misses every blocker; the walls and
    points at its own ``ends`` do not count."""
    ax, ay = a
    bx, by = b
    ex_seg, ex_pt = ends.seg, ends.pt
    segs, nseg, poles, npole = blockers.segs, blockers.nseg, blockers.poles, blockers.npole
    seg, pt_xy, pt_radius = solids.seg, solids.xy, solids.radius
    length = math.hypot(bx - ax, by - ay)
    if length < _EPS:
        return True
    tol = _EPS / length
    for q in range(nseg):
        k = segs[q]
        if k == ex_seg[0] or k == ex_seg[1]:
            continue
        t, u = cross_seg(ax, ay, bx, by, seg[k])
        if tol < t < 1.0 - tol and -1e-12 <= u <= 1.0 + 1e-12:
            return False
    dx, dy = (bx - ax) / length, (by - ay) / length
    for q in range(npole):
        k = poles[q]
        if k == ex_pt[0] or k == ex_pt[1]:
            continue
        cx, cy, r = pt_xy[k, 0] - ax, pt_xy[k, 1] - ay, pt_radius[k]
        along = cx * dx + cy * dy
        if along < -r or along > length + r:
            continue
        across2 = cx * cx + cy * cy - along * along
        if across2 < r * r:
            half = math.sqrt(r * r - across2)
            if along - half < length - _EPS and along + half > _EPS:
                return False
    return True


@numba.njit(cache=True, nogil=True)
def in_wedge(wx: float, wy: float, w: NDArray[np.float64]) -> bool:
    return bool(w[0] * wy - w[1] * wx > 0.0 and wx * w[3] - wy * w[2] > 0.0)


@numba.njit(cache=True, nogil=True)
def point_amp(
    k: int, v: tuple[float, float], r: float, mixed: bool, points: Points, p: NDArray[np.float64]
) -> float:
    """Amplitude of point target ``k`` seen from ``v = (vx, vy)`` at range ``r`` (0: not
    visible); ``mixed``: out and back by different routes, which a retro-reflector never sends."""
    kind = points.kind[k]
    vx, vy = v
    pt_xy, pt_radius, pt_reflect, pt_wedge = points.xy, points.radius, points.reflect, points.wedge
    wx, wy = vx - pt_xy[k, 0], vy - pt_xy[k, 1]
    if kind == CORNER:
        if mixed or not in_wedge(wx, wy, pt_wedge[k]):
            return 0.0  # a retro-reflector sends its echo back only towards its source
        return float(pt_reflect[k])
    if kind == EDGE:
        if in_wedge(wx, wy, pt_wedge[k]):
            return 0.0
        return float(p[P_EDGE] * pt_reflect[k] * math.sqrt(p[P_LAMBDA] / (2.0 * max(r, 1e-6))))
    a = pt_radius[k]
    return float(pt_reflect[k] * math.sqrt(a / (a + 2.0 * max(r, 0.0))))


@numba.njit(cache=True, nogil=True)
def beam(phi: float, p: NDArray[np.float64]) -> float:
    return one_way_pattern(phi, p[P_KA], int(p[P_SIDE]), p[P_XFILL])


@numba.njit(cache=True, nogil=True)
def in_cone(
    sx: float, sy: float, theta: float, s: NDArray[np.float64], cone: float, rmax: float
) -> bool:
    dx, dy = s[2] - s[0], s[3] - s[1]
    t = ((sx - s[0]) * dx + (sy - s[1]) * dy) / (dx * dx + dy * dy)
    t = min(1.0, max(0.0, t))
    if math.hypot(s[0] + t * dx - sx, s[1] + t * dy - sy) > rmax:
        return False
    a1 = off_axis(s[0] - sx, s[1] - sy, theta)
    a2 = off_axis(s[2] - sx, s[3] - sy, theta)
    if abs(a1) <= cone or abs(a2) <= cone:
        return True
    span = (a2 - a1 + math.pi) % (2.0 * math.pi) - math.pi
    # The segment's angular span (the short way round) straddles the axis.
    return a1 * (a1 + span) < 0.0 and abs(span) < math.pi and abs(a1) + abs(a1 + span) < math.pi


@numba.njit(cache=True, nogil=True)
def gather(at: Reach, hashed: SpatialHash, index: HashIndex, out: NDArray[np.int64]) -> int:
    """The items of ``index`` (one list of ``hashed``) within ``at.rmax`` (as a box) of the
    sensor, each once, into ``out``; return their count."""
    sx, sy, rmax = at.x, at.y, at.rmax
    origin, cell, ny, nx = hashed.origin, hashed.cell, hashed.ny, hashed.nx
    start, items, cells = index.start, index.items, index.cells
    c0 = max(0, int((sx - rmax - origin[0]) // cell))
    c1 = min(nx - 1, int((sx + rmax - origin[0]) // cell))
    r0 = max(0, int((sy - rmax - origin[1]) // cell))
    r1 = min(ny - 1, int((sy + rmax - origin[1]) // cell))
    n = 0
    for r in range(r0, r1 + 1):
        for c in range(c0, c1 + 1):
            cid = r * nx + c
            for q in range(start[cid], start[cid + 1]):
                k = items[q]
                # Take an item only at the first cell where its box and the query overlap.
                if r == max(r0, cells[k, 0]) and c == max(c0, cells[k, 1]):
                    out[n] = k
                    n += 1
    return n


@numba.njit(cache=True, nogil=True)
def through(ix: float, iy: float, via: NDArray[np.float64], nxt: NDArray[np.float64]) -> bool:
    """Can a ray from image ``(ix, iy)`` through wall ``via`` reach wall ``nxt``?

    Beam-tracing prune, conservative: False only when ``nxt`` lies wholly outside the wedge
    from the image through ``via``, or wholly on the image's side of ``via``.
    """
    ax, ay = via[0] - ix, via[1] - iy
    bx, by = via[2] - ix, via[3] - iy
    if ax * by - ay * bx < 0.0:
        ax, ay, bx, by = bx, by, ax, ay
    cx, cy = nxt[0] - ix, nxt[1] - iy
    dx, dy = nxt[2] - ix, nxt[3] - iy
    if ax * cy - ay * cx < -1e-12 and ax * dy - ay * dx < -1e-12:
        return False
    if cx * by - cy * bx < -1e-12 and dx * by - dy * bx < -1e-12:
        return False
    # The far side of via's line, seen from the image.
    vx, vy = via[2] - via[0], via[3] - via[1]
    side_i = vx * (iy - via[1]) - vy * (ix - via[0])
    side_c = vx * (nxt[1] - via[1]) - vy * (nxt[0] - via[0])
    side_d = vx * (nxt[3] - via[1]) - vy * (nxt[2] - via[0])
    return not (side_c * side_i > 1e-12 and side_d * side_i > 1e-12)
