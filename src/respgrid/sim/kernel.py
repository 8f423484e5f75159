"""The echo kernel (numba): every path a reading's pulse can return by, and the first one heard.

For each reading the kernel gathers the walls and point targets within range (spatial
hash), keeps those the beam can reach (within :func:`respgrid.sim.physics.cone_limit` of
its axis), and lists candidate echoes with their path length and level:

- direct: the foot of the perpendicular on each wall (specular), sampled rays on rough
  walls (diffuse), corners, edges and poles;
- ``multipath_order >= 1``: two-wall image paths, and corners, edges and poles seen in a
  mirror (out and back by the mirror, or out direct and back by the mirror);
- ``multipath_order >= 2``: three-wall image paths.

A candidate is heard if its level is over the threshold and its apparent range (half the
path plus the late threshold crossing) lies between blanking and maximum range. Candidates
are then taken in order of apparent range and the first whose every leg is unobstructed is
the reading. The kernel is deterministic; noise is added afterwards by the caller.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.sim.geometry import POLE, Geometry, HashIndex, Points, SpatialHash, Walls
from respgrid.sim.rays import (
    P_CONE,
    P_DIFFUSE,
    P_K,
    P_ORDER,
    P_RISE,
    Blockers,
    Ends,
    Reach,
    Solids,
    beam,
    coherent,
    cross_seg,
    gather,
    in_cone,
    leg_clear,
    level,
    mirror,
    off_axis,
    point_amp,
    through,
)

__all__ = ["CAUSES", "all_paths", "trace_readings"]

CAUSES = ("plane", "corner", "edge", "pole", "ghost", "spurious", "no-echo")
PLANE, CORNER_C, EDGE_C, POLE_C, GHOST, SPURIOUS, NO_ECHO = range(7)
_CAP = 2048  # candidate echoes per reading (far more than any real scene produces)
_NODES = 3  # nodes per path besides the sensor (three-wall paths, mirrored points)
_DIFFUSE_RAYS = 9

# The slots of the candidate arrays (Candidates). ``ev``: half the path length (m), level (dB
# over threshold) and apparent range (m, with the late threshold crossing); ``ev_int``: cause
# (index into CAUSES, -1 once found blocked), nodes on the path besides the sensor, and the
# last target (wall or point index). ``node_id``: the wall and the point at each node (-1: none).
EV_HALF, EV_LEVEL, EV_RANGE = range(3)
EV_CAUSE, EV_NODES, EV_TARGET = range(3)
NODE_SEG, NODE_PT = range(2)
_EV_SLOTS = _EV_INT_SLOTS = 3


class Reading(NamedTuple):
    """One reading: sensor pose ``(sx, sy, theta)`` (map frame) and its range window (m)."""

    sx: float
    sy: float
    theta: float
    blank: float
    rmax: float


class ReadingBatch(NamedTuple):
    """Many readings, as :class:`Reading` but one array ``(N,)`` per field."""

    sx: NDArray[np.float64]
    sy: NDArray[np.float64]
    theta: NDArray[np.float64]
    blank: NDArray[np.float64]
    rmax: NDArray[np.float64]


class Traced(NamedTuple):
    """The first echo of each reading ``(N,)``: apparent ``range`` (m, inf: none), ``level``
    (dB), ``cause``, ``target`` (wall or point index, -1) and ``order`` (nodes on the path)."""

    range: NDArray[np.float64]
    level: NDArray[np.float64]
    cause: NDArray[np.int64]
    target: NDArray[np.int64]
    order: NDArray[np.int64]


class Candidates(NamedTuple):
    """Scratch of one reading's candidate echoes, slots ``EV_*`` and ``NODE_*``: ``ev
    (CAP, 3)``, ``ev_int (CAP, 3)``, node positions ``nodes (CAP, NODES, 2)`` and ``node_id
    (CAP, NODES, 2)``."""

    ev: NDArray[np.float64]
    ev_int: NDArray[np.int64]
    nodes: NDArray[np.float64]
    node_id: NDArray[np.int64]


class Near(NamedTuple):
    """What the hash gave for one reading: walls ``near_seg[:n_near]`` and points
    ``near_pt[:n_npt]``; scratch for the walls in the beam (``cone_seg``) and the poles."""

    near_seg: NDArray[np.int64]
    n_near: int
    cone_seg: NDArray[np.int64]
    near_pt: NDArray[np.int64]
    n_npt: int
    poles: NDArray[np.int64]


@numba.njit(cache=True, nogil=True)
def _collect(
    reading: Reading,
    p: NDArray[np.float64],
    walls: Walls,
    points: Points,
    near: Near,
    cand: Candidates,
) -> tuple[int, int]:
    """Fill the candidate arrays for one reading; return ``(candidates, poles near)``
    (``near.cone_seg`` and ``near.poles`` are filled here)."""
    sx, sy, theta, blank, rmax = reading.sx, reading.sy, reading.theta, reading.blank, reading.rmax
    seg, seg_reflect, seg_rough = walls.seg, walls.reflect, walls.rough
    seg_pair, seg_pair_kind = walls.pair, walls.pair_kind
    pt_xy, pt_kind, pt_radius = points.xy, points.kind, points.radius
    near_seg, n_near, cone_seg = near.near_seg, near.n_near, near.cone_seg
    near_pt, n_npt, poles = near.near_pt, near.n_npt, near.poles
    ev, ev_int, nodes, node_id = cand.ev, cand.ev_int, cand.nodes, cand.node_id
    cone = p[P_CONE]
    order = int(p[P_ORDER])
    k_wave = p[P_K]
    n_cone = 0
    for q in range(n_near):
        if in_cone(sx, sy, theta, seg[near_seg[q]], cone, rmax):
            cone_seg[n_cone] = near_seg[q]
            n_cone += 1
    n_pole = 0
    for q in range(n_npt):
        if pt_kind[near_pt[q]] == POLE:
            poles[n_pole] = near_pt[q]
            n_pole += 1
    n_ev = 0
    # ---- direct echoes from walls: specular foot of the perpendicular, diffuse rays
    for q in range(n_cone):
        w = cone_seg[q]
        s = seg[w]
        dx, dy = s[2] - s[0], s[3] - s[1]
        t = ((sx - s[0]) * dx + (sy - s[1]) * dy) / (dx * dx + dy * dy)
        if 0.0 <= t <= 1.0 and n_ev < _CAP:
            fx, fy = s[0] + t * dx, s[1] + t * dy
            d = math.hypot(fx - sx, fy - sy)
            if d > 1e-6:
                b = beam(off_axis(fx - sx, fy - sy, theta), p)
                amp = seg_reflect[w] * coherent(seg_rough[w], k_wave)
                lev = level(amp, b, b, 2.0 * d, p)
                if lev > 0.0:
                    ev[n_ev, EV_HALF], ev[n_ev, EV_LEVEL] = d, lev
                    ev_int[n_ev, EV_CAUSE] = PLANE
                    ev_int[n_ev, EV_NODES] = 1
                    ev_int[n_ev, EV_TARGET] = w
                    nodes[n_ev, 0, 0], nodes[n_ev, 0, 1] = fx, fy
                    node_id[n_ev, 0, NODE_SEG], node_id[n_ev, 0, NODE_PT] = w, -1
                    n_ev += 1
        rough = seg_rough[w]
        if rough > 0.0 and p[P_DIFFUSE] > 0.0:
            share = math.sqrt(1.0 - math.exp(-((2.0 * k_wave * rough) ** 2)))
            length = math.hypot(dx, dy)
            for j in range(_DIFFUSE_RAYS):
                phi = -cone + 2.0 * cone * j / (_DIFFUSE_RAYS - 1)
                ux, uy = math.cos(theta + phi), math.sin(theta + phi)
                tt, uu = cross_seg(sx, sy, sx + ux, sy + uy, s)
                if tt <= 1e-6 or tt > rmax or uu < 0.0 or uu > 1.0 or n_ev >= _CAP:
                    continue
                cos_inc = abs(ux * dy - uy * dx) / length
                b = beam(phi, p)
                lev = level(seg_reflect[w] * p[P_DIFFUSE] * share * cos_inc, b, b, 2.0 * tt, p)
                if lev > 0.0:
                    ev[n_ev, EV_HALF], ev[n_ev, EV_LEVEL] = tt, lev
                    ev_int[n_ev, EV_CAUSE] = PLANE
                    ev_int[n_ev, EV_NODES] = 1
                    ev_int[n_ev, EV_TARGET] = w
                    nodes[n_ev, 0, 0], nodes[n_ev, 0, 1] = sx + tt * ux, sy + tt * uy
                    node_id[n_ev, 0, NODE_SEG], node_id[n_ev, 0, NODE_PT] = w, -1
                    n_ev += 1
    # ---- direct echoes from corners, edges and poles
    for q in range(n_npt):
        k = near_pt[q]
        kind = pt_kind[k]
        cx, cy = pt_xy[k, 0], pt_xy[k, 1]
        dist = math.hypot(cx - sx, cy - sy)
        r = dist - pt_radius[k]
        if r <= 1e-6 or r > rmax:
            continue
        b = beam(off_axis(cx - sx, cy - sy, theta), p)
        if b <= 0.0:
            continue
        amp = point_amp(k, (sx, sy), r, False, points, p)
        lev = level(amp, b, b, 2.0 * r, p)
        if lev > 0.0 and n_ev < _CAP:
            ev[n_ev, EV_HALF], ev[n_ev, EV_LEVEL] = r, lev
            ev_int[n_ev, EV_CAUSE] = kind + 1
            ev_int[n_ev, EV_NODES] = 1
            ev_int[n_ev, EV_TARGET] = k
            nodes[n_ev, 0, 0] = cx - pt_radius[k] * (cx - sx) / dist
            nodes[n_ev, 0, 1] = cy - pt_radius[k] * (cy - sy) / dist
            node_id[n_ev, 0, NODE_SEG], node_id[n_ev, 0, NODE_PT] = -1, k
            n_ev += 1
    if order >= 1:
        # ---- two-wall paths S -> P1 (w1) -> P2 (w2) -> S
        for q1 in range(n_cone):
            w1 = cone_seg[q1]
            i1x, i1y = mirror(sx, sy, seg[w1])
            r1 = seg_reflect[w1] * coherent(seg_rough[w1], k_wave)
            for q2 in range(n_cone):
                w2 = cone_seg[q2]
                if w2 == w1:
                    continue
                cause = GHOST
                for j in range(4):
                    if seg_pair[w1, j] == w2:
                        cause = -1 if seg_pair_kind[w1, j] == 1 else CORNER_C
                if cause < 0:
                    continue  # a right-angle corner: its point target stands for this path
                if not through(i1x, i1y, seg[w1], seg[w2]):
                    continue
                i2x, i2y = mirror(i1x, i1y, seg[w2])
                path = math.hypot(i2x - sx, i2y - sy)
                if path > 2.0 * rmax or path < 2.0 * blank:
                    continue
                t2, u2 = cross_seg(sx, sy, i2x, i2y, seg[w2])
                if not (0.0 < t2 < 1.0 and 0.0 <= u2 <= 1.0):
                    continue
                p2x, p2y = sx + t2 * (i2x - sx), sy + t2 * (i2y - sy)
                t1, u1 = cross_seg(p2x, p2y, i1x, i1y, seg[w1])
                if not (0.0 < t1 < 1.0 and 0.0 <= u1 <= 1.0):
                    continue
                p1x, p1y = p2x + t1 * (i1x - p2x), p2y + t1 * (i1y - p2y)
                b1 = beam(off_axis(p1x - sx, p1y - sy, theta), p)
                b2 = beam(off_axis(p2x - sx, p2y - sy, theta), p)
                amp = r1 * seg_reflect[w2] * coherent(seg_rough[w2], k_wave)
                lev = level(amp, b1, b2, path, p)
                if lev > 0.0 and n_ev < _CAP:
                    ev[n_ev, EV_HALF], ev[n_ev, EV_LEVEL] = 0.5 * path, lev
                    ev_int[n_ev, EV_CAUSE] = cause
                    ev_int[n_ev, EV_NODES] = 2
                    ev_int[n_ev, EV_TARGET] = w2
                    nodes[n_ev, 0, 0], nodes[n_ev, 0, 1] = p1x, p1y
                    nodes[n_ev, 1, 0], nodes[n_ev, 1, 1] = p2x, p2y
                    node_id[n_ev, 0, NODE_SEG], node_id[n_ev, 0, NODE_PT] = w1, -1
                    node_id[n_ev, 1, NODE_SEG], node_id[n_ev, 1, NODE_PT] = w2, -1
                    n_ev += 1
        # ---- corners, edges and poles seen in a mirror
        for q1 in range(n_cone):
            w = cone_seg[q1]
            ix, iy = mirror(sx, sy, seg[w])
            rw = seg_reflect[w] * coherent(seg_rough[w], k_wave)
            for q in range(n_npt):
                k = near_pt[q]
                kind = pt_kind[k]
                cx, cy = pt_xy[k, 0], pt_xy[k, 1]
                a = pt_radius[k]
                sw = seg[w]
                wdx, wdy = sw[2] - sw[0], sw[3] - sw[1]
                if abs(wdx * (cy - sw[1]) - wdy * (cx - sw[0])) < 1e-9 * math.hypot(wdx, wdy):
                    continue  # a vertex of the mirror itself: the path would graze along it
                tm, um = cross_seg(ix, iy, cx, cy, sw)
                if not (0.0 < tm < 1.0 and 0.0 <= um <= 1.0):
                    continue
                mx, my = ix + tm * (cx - ix), iy + tm * (cy - iy)
                di = math.hypot(cx - ix, cy - iy)
                bm = beam(off_axis(mx - sx, my - sy, theta), p)
                if bm <= 0.0:
                    continue
                # out and back by the mirror
                r = di - a
                amp = point_amp(k, (ix, iy), r, False, points, p)
                lev = level(amp * rw * rw, bm, bm, 2.0 * r, p)
                qx, qy = cx - a * (cx - ix) / di, cy - a * (cy - iy) / di
                if lev > 0.0 and r < rmax and n_ev < _CAP:
                    ev[n_ev, EV_HALF], ev[n_ev, EV_LEVEL] = r, lev
                    ev_int[n_ev, EV_CAUSE] = GHOST
                    ev_int[n_ev, EV_NODES] = 3
                    ev_int[n_ev, EV_TARGET] = k
                    nodes[n_ev, 0, 0], nodes[n_ev, 0, 1] = mx, my
                    nodes[n_ev, 1, 0], nodes[n_ev, 1, 1] = qx, qy
                    nodes[n_ev, 2, 0], nodes[n_ev, 2, 1] = mx, my
                    node_id[n_ev, 0, NODE_SEG], node_id[n_ev, 0, NODE_PT] = w, -1
                    node_id[n_ev, 1, NODE_SEG], node_id[n_ev, 1, NODE_PT] = -1, k
                    node_id[n_ev, 2, NODE_SEG], node_id[n_ev, 2, NODE_PT] = w, -1
                    n_ev += 1
                # out direct, back by the mirror (and its reverse, which arrives together)
                if kind == 0:
                    continue
                ds = math.hypot(cx - sx, cy - sy)
                bd = beam(off_axis(cx - sx, cy - sy, theta), p)
                if bd <= 0.0 or ds <= a:
                    continue
                cos_half = 1.0
                if a > 0.0:
                    cos_b = ((sx - cx) * (ix - cx) + (sy - cy) * (iy - cy)) / (ds * di)
                    cos_half = math.sqrt(max(0.0, 0.5 * (1.0 + cos_b)))
                path = ds + di - 2.0 * a * cos_half
                if not point_amp(k, (sx, sy), 0.5 * path, True, points, p) > 0.0:
                    continue
                amp = point_amp(k, (ix, iy), 0.5 * path, True, points, p)
                lev = level(2.0 * amp * rw, bd, bm, path, p)
                if lev > 0.0 and 0.5 * path < rmax and n_ev < _CAP:
                    ev[n_ev, EV_HALF], ev[n_ev, EV_LEVEL] = 0.5 * path, lev
                    ev_int[n_ev, EV_CAUSE] = GHOST
                    ev_int[n_ev, EV_NODES] = 2
                    ev_int[n_ev, EV_TARGET] = k
                    nodes[n_ev, 0, 0], nodes[n_ev, 0, 1] = (
                        cx - a * (cx - sx) / ds,
                        cy - a * (cy - sy) / ds,
                    )
                    nodes[n_ev, 1, 0], nodes[n_ev, 1, 1] = mx, my
                    node_id[n_ev, 0, NODE_SEG], node_id[n_ev, 0, NODE_PT] = -1, k
                    node_id[n_ev, 1, NODE_SEG], node_id[n_ev, 1, NODE_PT] = w, -1
                    n_ev += 1
    if order >= 2:
        # ---- three-wall paths S -> P1 (w1) -> P2 (w2) -> P3 (w3) -> S; w2 need not be in the beam
        for q1 in range(n_cone):
            w1 = cone_seg[q1]
            i1x, i1y = mirror(sx, sy, seg[w1])
            for q2 in range(n_near):
                w2 = near_seg[q2]
                if w2 == w1 or not through(i1x, i1y, seg[w1], seg[w2]):
                    continue
                i2x, i2y = mirror(i1x, i1y, seg[w2])
                for q3 in range(n_cone):
                    w3 = cone_seg[q3]
                    if w3 == w2 or not through(i2x, i2y, seg[w2], seg[w3]):
                        continue
                    i3x, i3y = mirror(i2x, i2y, seg[w3])
                    path = math.hypot(i3x - sx, i3y - sy)
                    if path > 2.0 * rmax or path < 2.0 * blank:
                        continue
                    t3, u3 = cross_seg(sx, sy, i3x, i3y, seg[w3])
                    if not (0.0 < t3 < 1.0 and 0.0 <= u3 <= 1.0):
                        continue
                    p3x, p3y = sx + t3 * (i3x - sx), sy + t3 * (i3y - sy)
                    t2, u2 = cross_seg(p3x, p3y, i2x, i2y, seg[w2])
                    if not (0.0 < t2 < 1.0 and 0.0 <= u2 <= 1.0):
                        continue
                    p2x, p2y = p3x + t2 * (i2x - p3x), p3y + t2 * (i2y - p3y)
                    t1, u1 = cross_seg(p2x, p2y, i1x, i1y, seg[w1])
                    if not (0.0 < t1 < 1.0 and 0.0 <= u1 <= 1.0):
                        continue
                    p1x, p1y = p2x + t1 * (i1x - p2x), p2y + t1 * (i1y - p2y)
                    b1 = beam(off_axis(p1x - sx, p1y - sy, theta), p)
                    b3 = beam(off_axis(p3x - sx, p3y - sy, theta), p)
                    amp = (
                        seg_reflect[w1]
                        * seg_reflect[w2]
                        * seg_reflect[w3]
                        * coherent(seg_rough[w1], k_wave)
                        * coherent(seg_rough[w2], k_wave)
                        * coherent(seg_rough[w3], k_wave)
                    )
                    lev = level(amp, b1, b3, path, p)
                    if lev > 0.0 and n_ev < _CAP:
                        ev[n_ev, EV_HALF], ev[n_ev, EV_LEVEL] = 0.5 * path, lev
                        ev_int[n_ev, EV_CAUSE] = GHOST
                        ev_int[n_ev, EV_NODES] = 3
                        ev_int[n_ev, EV_TARGET] = w3
                        nodes[n_ev, 0, 0], nodes[n_ev, 0, 1] = p1x, p1y
                        nodes[n_ev, 1, 0], nodes[n_ev, 1, 1] = p2x, p2y
                        nodes[n_ev, 2, 0], nodes[n_ev, 2, 1] = p3x, p3y
                        node_id[n_ev, 0, NODE_SEG], node_id[n_ev, 0, NODE_PT] = w1, -1
                        node_id[n_ev, 1, NODE_SEG], node_id[n_ev, 1, NODE_PT] = w2, -1
                        node_id[n_ev, 2, NODE_SEG], node_id[n_ev, 2, NODE_PT] = w3, -1
                        n_ev += 1
    for q in range(n_ev):
        ev[q, EV_RANGE] = ev[q, EV_HALF] + p[P_RISE] * 10.0 ** (-ev[q, EV_LEVEL] / 20.0)
    return n_ev, n_pole


@numba.njit(cache=True, nogil=True)
def _path_clear(
    q: int, at: tuple[float, float], cand: Candidates, blockers: Blockers, solids: Solids
) -> bool:
    """Whether every leg of candidate ``q`` (from and back to the sensor at ``at = (x, y)``)
    is unobstructed."""
    sx, sy = at
    ev_int, nodes, node_id = cand.ev_int, cand.nodes, cand.node_id
    ex_s = np.empty(2, dtype=np.int64)
    ex_p = np.empty(2, dtype=np.int64)
    ax, ay = sx, sy
    aseg, apt = -1, -1
    m = ev_int[q, EV_NODES]
    for j in range(m + 1):
        if j < m:
            bx, by = nodes[q, j, 0], nodes[q, j, 1]
            bseg, bpt = node_id[q, j, NODE_SEG], node_id[q, j, NODE_PT]
        else:
            bx, by, bseg, bpt = sx, sy, -1, -1
        ex_s[0], ex_s[1], ex_p[0], ex_p[1] = aseg, bseg, apt, bpt
        if not leg_clear((ax, ay), (bx, by), Ends(ex_s, ex_p), blockers, solids):
            return False
        ax, ay, aseg, apt = bx, by, bseg, bpt
    return True


@numba.njit(cache=True, nogil=True)
def _first(
    n_ev: int, reading: Reading, cand: Candidates, blockers: Blockers, solids: Solids
) -> tuple[float, float, int, int, int]:
    """The first candidate heard, in order of apparent range, whose legs are all clear:
    ``(range, level, cause, target, nodes)``."""
    sx, sy, blank, rmax = reading.sx, reading.sy, reading.blank, reading.rmax
    ev, ev_int = cand.ev, cand.ev_int
    while True:
        # Not the literal -1: numba would compile _path_clear once for Literal[int](-1) and
        # again for int64 (about 1 s of a cold start).
        best = int(np.int64(-1))
        best_r = math.inf
        for q in range(n_ev):
            r = ev[q, EV_RANGE]
            if ev_int[q, EV_CAUSE] >= 0 and blank <= r <= rmax and r < best_r:
                best, best_r = q, r
        if best < 0:
            return math.inf, -math.inf, NO_ECHO, -1, 0
        if _path_clear(best, (sx, sy), cand, blockers, solids):
            row = ev_int[best]
            return best_r, ev[best, EV_LEVEL], row[EV_CAUSE], row[EV_TARGET], row[EV_NODES]
        ev_int[best, EV_CAUSE] = -1


@numba.njit(cache=True, nogil=True)
def _scratch(walls: Walls, points: Points) -> tuple[Near, Candidates]:
    """Empty scratch for one reading's search (filled by :func:`_near` and :func:`_collect`)."""
    near = Near(
        np.empty(walls.seg.shape[0] + 1, dtype=np.int64),
        0,
        np.empty(walls.seg.shape[0] + 1, dtype=np.int64),
        np.empty(points.xy.shape[0] + 1, dtype=np.int64),
        0,
        np.empty(points.xy.shape[0] + 1, dtype=np.int64),
    )
    cand = Candidates(
        np.empty((_CAP, _EV_SLOTS), dtype=np.float64),
        np.empty((_CAP, _EV_INT_SLOTS), dtype=np.int64),
        np.empty((_CAP, _NODES, 2), dtype=np.float64),
        np.empty((_CAP, _NODES, 2), dtype=np.int64),
    )
    return near, cand


@numba.njit(cache=True, nogil=True)
def _near(reading: Reading, hashed: SpatialHash, near: Near) -> Near:
    """The walls and points the hash gives within the reading's range, into ``near``."""
    at = Reach(reading.sx, reading.sy, reading.rmax)
    seg_index = HashIndex(hashed.seg_start, hashed.seg_items, hashed.seg_cells)
    pt_index = HashIndex(hashed.pt_start, hashed.pt_items, hashed.pt_cells)
    n_near = gather(at, hashed, seg_index, near.near_seg)
    n_npt = gather(at, hashed, pt_index, near.near_pt)
    return Near(near.near_seg, n_near, near.cone_seg, near.near_pt, n_npt, near.poles)


@numba.njit(cache=True, parallel=True)
def _trace_chunk(
    batch: ReadingBatch,
    p: NDArray[np.float64],
    walls: Walls,
    points: Points,
    hashed: SpatialHash,
    out: Traced,
) -> None:
    # Numba's parallel loop loses writes made through a named-tuple argument: the loop sees
    # only local arrays, and the groups the helpers take are rebuilt from them.
    sx, sy, theta, blank, rmax = batch.sx, batch.sy, batch.theta, batch.blank, batch.rmax
    out_r, out_level, out_cause = out.range, out.level, out.cause
    out_target, out_order = out.target, out.order
    seg, pt_xy, pt_radius = walls.seg, points.xy, points.radius
    walls_ = Walls(seg, walls.reflect, walls.rough, walls.pair, walls.pair_kind)
    points_ = Points(pt_xy, points.kind, pt_radius, points.reflect, points.wedge)
    hashed_ = SpatialHash(
        hashed.origin,
        hashed.cell,
        hashed.ny,
        hashed.nx,
        hashed.seg_start,
        hashed.seg_items,
        hashed.seg_cells,
        hashed.pt_start,
        hashed.pt_items,
        hashed.pt_cells,
    )
    solids = Solids(seg, pt_xy, pt_radius)
    n = sx.shape[0]
    blocks = max(1, min(n, 64))
    for b in numba.prange(blocks):
        empty, cand = _scratch(walls_, points_)
        for i in range(b * n // blocks, (b + 1) * n // blocks):
            reading = Reading(sx[i], sy[i], theta[i], blank[i], rmax[i])
            near = _near(reading, hashed_, empty)
            n_ev, n_pole = _collect(reading, p, walls_, points_, near, cand)
            blockers = Blockers(near.near_seg, near.n_near, near.poles, n_pole)
            r, lev, cause, target, order = _first(n_ev, reading, cand, blockers, solids)
            out_r[i], out_level[i], out_cause[i] = r, lev, cause
            out_target[i], out_order[i] = target, order


def trace_readings(
    geometry: Geometry,
    params: NDArray[np.float64],
    poses: NDArray[np.float64],
    limits: NDArray[np.float64],
) -> dict[str, NDArray[np.generic]]:
    """Noise-free first echoes of readings taken from sensor poses ``(N, 3)`` (map frame).

    ``limits`` is ``(N, 2)``: blanking and maximum range of each reading (metres). Returns
    ``range`` (m, ``inf`` for no echo), ``level`` (dB over threshold), ``cause`` (index into
    :data:`CAUSES`), ``target`` (wall segment or point index) and ``order`` (path legs).
    """
    n = poses.shape[0]
    out = Traced(
        range=np.empty(n, dtype=np.float64),
        level=np.empty(n, dtype=np.float64),
        cause=np.empty(n, dtype=np.int64),
        target=np.empty(n, dtype=np.int64),
        order=np.empty(n, dtype=np.int64),
    )
    if n > 0:
        batch = ReadingBatch(
            sx=np.ascontiguousarray(poses[:, 0]),
            sy=np.ascontiguousarray(poses[:, 1]),
            theta=np.ascontiguousarray(poses[:, 2]),
            blank=np.ascontiguousarray(limits[:, 0]),
            rmax=np.ascontiguousarray(limits[:, 1]),
        )
        g = geometry
        _trace_chunk(batch, params, g.walls(), g.points(), g.hashed(), out)
    return dict(out._asdict())


@numba.njit(cache=True)
def _all_paths(
    reading: Reading, p: NDArray[np.float64], walls: Walls, points: Points, hashed: SpatialHash
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.bool_]]:
    empty, cand = _scratch(walls, points)
    near = _near(reading, hashed, empty)
    n_ev, n_pole = _collect(reading, p, walls, points, near, cand)
    blockers = Blockers(near.near_seg, near.n_near, near.poles, n_pole)
    solids = Solids(walls.seg, points.xy, points.radius)
    clear = np.zeros(n_ev, dtype=np.bool_)
    for q in range(n_ev):
        clear[q] = _path_clear(q, (reading.sx, reading.sy), cand, blockers, solids)
    return cand.ev[:n_ev].copy(), cand.ev_int[:n_ev].copy(), clear


def all_paths(
    geometry: Geometry,
    params: NDArray[np.float64],
    pose: tuple[float, float, float],
    limits: tuple[float, float],
) -> dict[str, NDArray[np.generic]]:
    """Every candidate echo of one reading, heard or not, with whether its legs are clear.

    Returns ``half_path`` (m, half the path length), ``range`` (apparent, with the late
    crossing), ``level`` (dB over threshold), ``cause`` and ``legs`` arrays and a ``clear``
    mask; the reading itself is the clear, heard candidate of smallest ``range`` between the
    ``limits`` (blanking, maximum range).
    """
    x, y, theta = pose
    reading = Reading(float(x), float(y), float(theta), float(limits[0]), float(limits[1]))
    g = geometry
    ev, ev_int, clear = _all_paths(reading, params, g.walls(), g.points(), g.hashed())
    return {
        "half_path": ev[:, EV_HALF],
        "range": ev[:, EV_RANGE],
        "level": ev[:, EV_LEVEL],
        "cause": ev_int[:, EV_CAUSE],
        "legs": ev_int[:, EV_NODES],
        "clear": clear,
    }
