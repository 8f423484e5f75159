"""Sweep poses from the walls' regions of constant range: a small pose graph.

A rotating sonar that sweeps past a smooth wall measures the wall's perpendicular distance for
as long as the wall's normal lies within the visibility angle of the beam axis: a *region of
constant range* (RCD, Leonard and Durrant-Whyte's regions of constant depth). Its range pins
the foot of the wall's normal to about a centimetre (the range noise, averaged over the
region, where the map's cells are 4 cm) and its middle bearing the normal's direction to a few
degrees. The same wall seen from two sweeps is one line in the map frame, which constrains the
two sweeps' relative pose across the wall; odometry constrains it along the path.

:func:`correct_sweep_poses` groups the readings into sweeps (consecutive readings from one
place), finds each sweep's RCDs, matches them into lines (*landmarks*) across sweeps, and
solves for one rigid correction per sweep (a rotation about the sweep's centre and a
translation) by Gauss-Newton on

- **odometry factors** between consecutive sweeps: the logged displacement, turned with the
  earlier sweep's correction, against the corrected one (along and across the motion), and
  the change of heading correction, with standard deviations that grow with the distance
  driven (:class:`PoseGraphOptions`);
- **line factors**, one per RCD: its range against the corrected sensor's distance to its
  line, its middle bearing against the line's normal;

with a Huber loss on every line factor (a corner, an edge or a ghost also makes a region of
constant range; matched to a wall it is an outlier), the first sweep held fixed (the map's
frame is the log's at its start). Lines are re-matched at the corrected poses and the graph
solved again. The correction is applied only when it explains the regions significantly
better than the logged poses (a likelihood-ratio test against what a fit to noise would
gain). ``docs/forward-map.md`` (sections 2 and 5) reports what this gains.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.errors import ConfigError
from respgrid.forward.rcd import Rcd, collect, subset, sweeps, wrap

__all__ = ["PoseCorrection", "PoseGraphOptions", "correct_sweep_poses", "graph_options"]

# Gauss-Newton: iterations per solve, the step (m, rad) below which it stops, its damping.
_GN_ITERATIONS = 15
_GN_STEP = 1e-5
_GN_DAMPING = 1e-6
# The weight of the prior row of a systematic error held at zero (PoseGraphOptions.systematic).
_HELD = 1e9
# Solves per round, each after dropping the landmarks the last one could not explain.
_PRUNE_ROUNDS = 3


@dataclass(frozen=True, slots=True, kw_only=True)
class PoseGraphOptions:
    """Noise model and matching gates of the sweep pose graph (SI units).

    Parameters
    ----------
    along, across : (float, float)
        Odometry: standard deviation (m) of the displacement between two sweeps along and
        across the motion, ``a + b d`` for ``d`` metres driven. Default (0.003, 0.02) and
        (0.002, 0.005).
    heading : (float, float)
        Odometry: standard deviation (rad) of the change of heading between two sweeps,
        ``a + b d``. Default (0.001, 0.006): 0.06 degree plus 0.34 degree per metre.
    range_sigma : (float, float)
        An RCD's range noise (m), ``a + b r``. Default (0.008, 0.005).
    bearing_sigma : float
        An RCD's middle bearing against the wall's normal (rad). Default 3 degrees (a head
        step of 7.5 degrees: the middle of the readings is within half a step of the normal).
    huber : float
        Line factors beyond this many standard deviations count linearly. Default 2.
    heading_turn : float
        Odometry: the change of heading's standard deviation grows by this (rad per rad) with
        the robot's turn over the step, read from the logged path's course (a robot's
        rotation error is proportional to its rotation). Default 0.02.
    gate_range, gate_drift, gate_cap : float
        Matching: an RCD joins a line when its range is within
        ``gate_range + min(gate_drift d, gate_cap)`` (m) of the line's distance, ``d`` the
        distance driven since the sweep that last saw the line. Default 0.04, 0.05 and 0.1:
        a wall seen again after a long drive is matched only when within 14 cm of where it
        was (without the cap, the gate of the office's log grew to a metre after 20 m, and
        other walls of the same direction were taken for it: docs/forward-map.md, 2).
    gate_bearing : float
        Matching: and its bearing within this (rad) of the line's normal. Default 10 degrees.
    rounds : int
        Match and solve this many times (each at the poses of the last), >= 1. Default 2.
    systematic : (float, float)
        Prior standard deviations of the log's systematic odometry errors, solved for with
        the poses: a heading bias (rad per metre driven) and a scale error (a share of the
        distance); 0 holds one at zero. Default (0.003, 0): a heading bias of about 0.17
        degree per metre; the scale is held (freed, it let the positions along a hallway
        wander, where no wall across it holds them: docs/forward-map.md, 5).
    min_sweeps : int
        A landmark enters the graph when this many sweeps saw it, >= 2. Default 2.
    prune : float
        After a solve, a landmark whose RCDs' mean squared whitened residual is above this is
        dropped and the graph solved again (up to three times). Default 2.
    test_level : float
        The correction is kept only when it explains the regions of constant range better
        than a fit of the same graph to noise around the logged poses would, but for this
        false-alarm rate (a likelihood-ratio test, :func:`correct_sweep_poses`); else the
        logged poses are kept. 0 keeps every correction. Default 0.01.
    """

    along: tuple[float, float] = (0.003, 0.02)
    across: tuple[float, float] = (0.002, 0.005)
    heading: tuple[float, float] = (0.001, 0.006)
    range_sigma: tuple[float, float] = (0.008, 0.005)
    bearing_sigma: float = math.radians(3.0)
    huber: float = 2.0
    gate_range: float = 0.04
    gate_drift: float = 0.05
    gate_bearing: float = math.radians(10.0)
    rounds: int = 2
    min_sweeps: int = 2
    systematic: tuple[float, float] = (0.003, 0.0)
    prune: float = 2.0
    gate_cap: float = 0.1
    heading_turn: float = 0.02
    test_level: float = 0.01

    def __post_init__(self) -> None:
        a, b = self.systematic
        if not (math.isfinite(a) and math.isfinite(b) and a >= 0.0 and b >= 0.0):
            raise ConfigError(f"systematic must be (a >= 0, b >= 0) (got {(a, b)!r})")
        for name in ("along", "across", "heading", "range_sigma"):
            a, b = getattr(self, name)
            if not (math.isfinite(a) and math.isfinite(b) and a > 0.0 and b >= 0.0):
                raise ConfigError(f"{name} must be (a > 0, b >= 0) (got {(a, b)!r})")
        for name in ("bearing_sigma", "huber", "gate_range", "gate_bearing", "prune"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f"{name} must be > 0 (got {value!r})")
        if not (math.isfinite(self.gate_drift) and self.gate_drift >= 0.0):
            raise ConfigError(f"gate_drift must be >= 0 (got {self.gate_drift!r})")
        if not (self.gate_cap >= 0.0):  # inf allowed: the gate grows with the whole distance
            raise ConfigError(f"gate_cap must be >= 0 (got {self.gate_cap!r})")
        if not (math.isfinite(self.heading_turn) and self.heading_turn >= 0.0):
            raise ConfigError(f"heading_turn must be >= 0 (got {self.heading_turn!r})")
        if not (math.isfinite(self.test_level) and 0.0 <= self.test_level < 1.0):
            raise ConfigError(f"test_level must be in [0, 1) (got {self.test_level!r})")
        if isinstance(self.min_sweeps, bool) or int(self.min_sweeps) < 2:
            raise ConfigError(f"min_sweeps must be an integer >= 2 (got {self.min_sweeps!r})")
        if isinstance(self.rounds, bool) or int(self.rounds) < 1:
            raise ConfigError(f"rounds must be an integer >= 1 (got {self.rounds!r})")


def graph_options(version: int) -> PoseGraphOptions:
    """The pose graph of ``ForwardOptions.pose_graph``: 2 the default options, 1 the fourth
    version's (a matching gate that grows with the whole distance driven, heading noise
    that ignores the turn, every correction kept)."""
    if version == 1:
        return PoseGraphOptions(gate_cap=math.inf, heading_turn=0.0, test_level=0.0)
    return PoseGraphOptions()


class PoseCorrection(NamedTuple):
    """The corrected sensor poses and what the pose graph did.

    ``x, y, theta``: the readings' sensor poses, corrected (map frame, m and rad);
    ``shift``: per sweep, its correction ``(dx, dy, dtheta)``, ``(S, 3)`` (rotation about the
    sweep's centre, then translation); ``landmarks``: those seen from two sweeps or more
    in the last round (lines and points); ``factors``: the RCDs matched to them; ``gain``: how
    much the correction lowered the objective (half a chi-square: odometry and RCD factors)
    against the logged poses; ``pruned``: the share of the last round's matched RCDs whose
    landmarks were dropped as unexplained; ``noise_gain``: the gain a fit of the graph to
    noise alone would make, on average (half the effective number of pose parameters the
    regions determine); ``kept``: whether the correction passed the likelihood-ratio test
    (if not, the poses are the logged ones and the shifts zero).
    """

    x: NDArray[np.float64]
    y: NDArray[np.float64]
    theta: NDArray[np.float64]
    shift: NDArray[np.float64]
    landmarks: int
    factors: int
    gain: float
    pruned: float
    noise_gain: float = 0.0
    kept: bool = True


def _apply(
    shift: NDArray[np.float64],
    centre: NDArray[np.float64],
    px: NDArray[np.float64],
    py: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points ``(px, py)`` of each row's sweep moved by its shift ``(dx, dy, dtheta)`` about
    its centre (rows of ``shift`` and ``centre`` already per point)."""
    c, s = np.cos(shift[:, 2]), np.sin(shift[:, 2])
    qx, qy = px - centre[:, 0], py - centre[:, 1]
    return centre[:, 0] + c * qx - s * qy + shift[:, 0], centre[:, 1] + s * qx + c * qy + shift[
        :, 1
    ]


def _match(
    rcd: Rcd,
    shift: NDArray[np.float64],
    centre: NDArray[np.float64],
    travelled: NDArray[np.float64],
    options: PoseGraphOptions,
) -> NDArray[np.int64]:
    """Each RCD's line (landmark index; -1 where its line is seen from one sweep only)."""
    sx, sy = _apply(shift[rcd.sweep], centre[rcd.sweep], rcd.sx, rcd.sy)
    phi = rcd.bearing + shift[rcd.sweep, 2]
    # a track: the sum of its RCDs' normals (their mean direction is the line's normal: one
    # RCD's bearing is good to half a head step only), and its last RCD (sensor position,
    # range, sweep), from which the line's offset is taken (the poses drift along the log)
    tracks: list[list[float]] = []
    label = np.full(rcd.r.size, -1, dtype=np.int64)
    for i in range(rcd.r.size):
        best, best_cost = -1, math.inf
        for j, (cs, sn, lx, ly, lr, lsweep) in enumerate(tracks):
            if int(lsweep) == rcd.sweep[i]:
                continue
            lphi = math.atan2(sn, cs)
            dphi = abs(float(wrap(phi[i] - lphi)))
            if dphi > options.gate_bearing:
                continue
            predicted = lr + (lx - sx[i]) * math.cos(lphi) + (ly - sy[i]) * math.sin(lphi)
            gate = options.gate_range + min(
                options.gate_drift * abs(travelled[rcd.sweep[i]] - travelled[int(lsweep)]),
                options.gate_cap,
            )
            miss = abs(predicted - rcd.r[i])
            if miss > gate:
                continue
            cost = (miss / gate) ** 2 + (dphi / options.gate_bearing) ** 2
            if cost < best_cost:
                best, best_cost = j, cost
        here = [math.cos(phi[i]), math.sin(phi[i]), sx[i], sy[i], rcd.r[i], float(rcd.sweep[i])]
        if best < 0:
            tracks.append(here)
            label[i] = len(tracks) - 1
        else:
            cs, sn = tracks[best][:2]
            tracks[best] = [cs + here[0], sn + here[1], *here[2:]]
            label[i] = best
    lines = tracks
    # keep the lines seen from two sweeps or more, numbered 0..L-1
    keep = np.array(
        [np.unique(rcd.sweep[label == j]).size >= options.min_sweeps for j in range(len(lines))],
        dtype=bool,
    )
    renumber = np.cumsum(keep) - 1
    return np.where(keep[label], renumber[label], -1) if lines else label


def _sigma(ab: tuple[float, float], d: NDArray[np.float64]) -> NDArray[np.float64]:
    return ab[0] + ab[1] * d


def _turns(delta: NDArray[np.float64], dist: NDArray[np.float64]) -> NDArray[np.float64]:
    """How far (rad) the robot turned over each step between consecutive sweeps, from the
    course of the logged path: the heading at a sweep is taken halfway between the courses
    in and out of it (a robot that drives forward faces its course), a step's turn is the
    change of that heading; steps too short to have a course take the last one's."""
    course = np.arctan2(delta[:, 1], delta[:, 0])
    for i in range(course.size):
        if dist[i] < 1e-3:
            course[i] = course[i - 1] if i > 0 else 0.0
    if course.size < 2:
        return np.zeros(course.size)
    change = wrap(np.diff(course))
    # the heading at inner sweeps: the course in plus half the change; at the ends, the course
    heading = np.r_[course[0], course[:-1] + 0.5 * change, course[-1]]
    return np.abs(wrap(np.diff(heading)))


class _Graph(NamedTuple):
    """The fixed parts of one pose-graph solve."""

    centre: NDArray[np.float64]  # (S, 2) logged sweep centres
    rcd: Rcd  # the matched RCDs only
    label: NDArray[np.int64]  # their landmarks
    point: NDArray[np.bool_]  # per landmark: a point (corner, edge, pole), else a line
    options: PoseGraphOptions


def _odometry_rows(
    graph: _Graph, shift: NDArray[np.float64], drift: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Whitened odometry residuals ``(3 (S - 1) + 2,)`` and their Jacobian over ``shift[1:]``
    and ``drift`` (the log's heading bias, rad/m, and scale error, the last two columns).

    The corrected motion from sweep ``i - 1`` to ``i`` is the logged one turned by the
    earlier sweep's heading correction and scaled by ``1 - scale``; its heading changes by
    the logged change less ``bias d``. The last two rows are the priors of the two."""
    opt = graph.options
    s_count = shift.shape[0]
    n = 3 * (s_count - 1)
    res = np.zeros(n + 2)
    jac = np.zeros((n + 2, n + 2))
    bias, scale = drift
    delta = np.diff(graph.centre, axis=0)
    dist = np.hypot(delta[:, 0], delta[:, 1])
    s_along, s_across, s_head = (_sigma(ab, dist) for ab in (opt.along, opt.across, opt.heading))
    s_head = s_head + opt.heading_turn * _turns(delta, dist)
    for i in range(1, s_count):
        dx, dy = delta[i - 1]
        d = dist[i - 1]
        a = np.array([dx, dy]) / d if d > 1e-9 else np.array([1.0, 0.0])
        b = np.array([-a[1], a[0]])
        ca, sa = math.cos(shift[i - 1, 2]), math.sin(shift[i - 1, 2])
        turned = np.array([ca * dx - sa * dy, sa * dx + ca * dy])
        dturned = np.array([-sa * dx - ca * dy, ca * dx - sa * dy])
        vec = shift[i, :2] - shift[i - 1, :2] - (1.0 - scale) * turned + np.array([dx, dy])
        row, cur, prev = 3 * (i - 1), 3 * (i - 1), 3 * (i - 2)
        for k, (axis, sig) in enumerate(((a, s_along[i - 1]), (b, s_across[i - 1]))):
            res[row + k] = axis @ vec / sig
            jac[row + k, cur : cur + 2] = axis / sig
            jac[row + k, n + 1] = (axis @ turned) / sig
            if i > 1:
                jac[row + k, prev : prev + 2] = -axis / sig
                jac[row + k, prev + 2] = -(1.0 - scale) * (axis @ dturned) / sig
        res[row + 2] = (shift[i, 2] - shift[i - 1, 2] + bias * d) / s_head[i - 1]
        jac[row + 2, cur + 2] = 1.0 / s_head[i - 1]
        jac[row + 2, n] = d / s_head[i - 1]
        if i > 1:
            jac[row + 2, prev + 2] = -1.0 / s_head[i - 1]
    for k in range(2):
        sigma = opt.systematic[k]
        weight = 1.0 / sigma if sigma > 0.0 else _HELD
        res[n + k] = drift[k] * weight
        jac[n + k, n + k] = weight
    return res, jac


def _landmark_rows(
    graph: _Graph, shift: NDArray[np.float64], marks: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Whitened RCD residuals (ranges, then bearings: ``(2 F,)``), their Jacobian over the
    shifts' ``(S, 3)`` (all sweeps, flattened) and the landmarks' ``(L, 2)`` (flattened)."""
    opt, rcd, label = graph.options, graph.rcd, graph.label
    f_count = label.size
    sw = rcd.sweep
    sx, sy = _apply(shift[sw], graph.centre[sw], rcd.sx, rcd.sy)
    qx, qy = rcd.sx - graph.centre[sw, 0], rcd.sy - graph.centre[sw, 1]
    al = shift[sw, 2]
    rqx = -np.sin(al) * qx - np.cos(al) * qy  # d/dalpha of the sensor's position
    rqy = np.cos(al) * qx - np.sin(al) * qy
    s_r = _sigma(opt.range_sigma, rcd.r)
    s_b = opt.bearing_sigma
    point = graph.point[label]
    m0, m1 = marks[label, 0], marks[label, 1]
    # lines: (phi, c), distance c - u . s; points: (px, py), distance |P - s|
    ux, uy = np.cos(m0), np.sin(m0)
    vx, vy = m0 - sx, m1 - sy
    rho = np.maximum(np.hypot(vx, vy), 1e-6)
    distance = np.where(point, rho, m1 - (ux * sx + uy * sy))
    normal = np.where(point, np.arctan2(vy, vx), m0)
    # d(distance)/d(sensor), d(normal)/d(sensor), and both over the landmark's two parameters
    dd_s = np.where(point, -np.array([vx, vy]) / rho, -np.array([ux, uy]))
    dn_s = np.where(point, np.array([vy, -vx]) / rho**2, 0.0)
    dd_m = np.where(
        point, np.array([vx, vy]) / rho, np.array([-(-uy * sx + ux * sy), np.ones(f_count)])
    )
    dn_m = np.where(
        point, np.array([-vy, vx]) / rho**2, np.array([np.ones(f_count), np.zeros(f_count)])
    )
    e_r = (distance - rcd.r) / s_r
    e_b = wrap(rcd.bearing + al - normal) / s_b
    res = np.r_[e_r, e_b]
    rows = np.arange(f_count)
    j_pose = np.zeros((2 * f_count, 3 * shift.shape[0]))
    j_mark = np.zeros((2 * f_count, 2 * marks.shape[0]))
    for k in range(2):
        j_pose[rows, 3 * sw + k] = dd_s[k] / s_r
        j_pose[f_count + rows, 3 * sw + k] = -dn_s[k] / s_b
        j_mark[rows, 2 * label + k] = dd_m[k] / s_r
        j_mark[f_count + rows, 2 * label + k] = -dn_m[k] / s_b
    j_pose[rows, 3 * sw + 2] = (dd_s[0] * rqx + dd_s[1] * rqy) / s_r
    j_pose[f_count + rows, 3 * sw + 2] = (1.0 - (dn_s[0] * rqx + dn_s[1] * rqy)) / s_b
    return res, j_pose, j_mark


def _huber_step(
    res: NDArray[np.float64], jac: NDArray[np.float64], robust_from: int, k: float
) -> NDArray[np.float64]:
    """One reweighted Gauss-Newton step; rows from ``robust_from`` on take the Huber loss."""
    weight = np.ones(res.size)
    tail = np.abs(res[robust_from:])
    weight[robust_from:] = np.where(tail > k, k / np.maximum(tail, 1e-12), 1.0)
    return _normal_step(jac, res, weight, _GN_DAMPING)


@numba.njit(cache=True, nogil=True)
def _normal_step(
    jac: NDArray[np.float64], res: NDArray[np.float64], weight: NDArray[np.float64], damping: float
) -> NDArray[np.float64]:  # pragma: no cover - compiled
    """Solve ``(J' W J + damping) step = -J' W res`` by Cholesky, on one thread.

    A row of ``J`` touches a handful of columns (a sweep or two, a landmark, the heading
    bias), so the normal matrix is built from each row's nonzeros; BLAS would spread these
    few milliseconds over threads that the EM's kernels and other processes want.
    """
    m, n = jac.shape
    a = np.zeros((n, n))
    g = np.zeros(n)
    idx = np.empty(n, dtype=np.int64)
    for i in range(m):
        count = 0
        for j in range(n):
            if jac[i, j] != 0.0:
                idx[count] = j
                count += 1
        for p in range(count):
            jp = idx[p]
            vp = jac[i, jp] * weight[i]
            g[jp] -= vp * res[i]
            for q in range(count):
                a[jp, idx[q]] += vp * jac[i, idx[q]]
    for j in range(n):
        a[j, j] += damping + 1e-9 * a[j, j]
    low = np.zeros((n, n))
    for j in range(n):
        total = a[j, j]
        for q in range(j):
            total -= low[j, q] * low[j, q]
        low[j, j] = math.sqrt(max(total, 1e-300))
        for i in range(j + 1, n):
            total = a[i, j]
            for q in range(j):
                total -= low[i, q] * low[j, q]
            low[i, j] = total / low[j, j]
    step = np.zeros(n)
    for i in range(n):
        total = g[i]
        for q in range(i):
            total -= low[i, q] * step[q]
        step[i] = total / low[i, i]
    for i in range(n - 1, -1, -1):
        total = step[i]
        for q in range(i + 1, n):
            total -= low[q, i] * step[q]
        step[i] = total / low[i, i]
    return step


def _initial_marks(
    rcd: Rcd,
    label: NDArray[np.int64],
    shift: NDArray[np.float64],
    centre: NDArray[np.float64],
    options: PoseGraphOptions,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Each landmark fitted with the poses held, as a line and as a point; the better fit
    (least squares of its RCDs) decides which it is."""
    count = int(label.max()) + 1
    sx, sy = _apply(shift[rcd.sweep], centre[rcd.sweep], rcd.sx, rcd.sy)
    phi = rcd.bearing + shift[rcd.sweep, 2]
    # the RCDs at the held poses, as seen from one sweep at the origin that does not move
    held = Rcd(np.zeros(rcd.r.size, dtype=np.int64), sx, sy, phi, rcd.r)
    n = np.bincount(label, minlength=count).astype(np.float64)
    lphi = np.arctan2(
        np.bincount(label, np.sin(phi), minlength=count),
        np.bincount(label, np.cos(phi), minlength=count),
    )
    c = np.bincount(
        label, sx * np.cos(lphi[label]) + sy * np.sin(lphi[label]) + rcd.r, minlength=count
    )
    ends = np.column_stack(
        [
            np.bincount(label, sx + rcd.r * np.cos(phi), minlength=count),
            np.bincount(label, sy + rcd.r * np.sin(phi), minlength=count),
        ]
    )
    fits = []
    for is_point, start in ((False, np.column_stack([lphi, c / n])), (True, ends / n[:, None])):
        graph = _Graph(np.zeros((1, 2)), held, label, np.full(count, is_point), options)
        mark = start.copy()
        for _ in range(5):
            res, _, j_mark = _landmark_rows(graph, np.zeros((1, 3)), mark)
            mark += _huber_step(res, j_mark, 0, options.huber).reshape(-1, 2)
        res, _, _ = _landmark_rows(graph, np.zeros((1, 3)), mark)
        f_count = label.size
        sse = np.bincount(label, res[:f_count] ** 2 + res[f_count:] ** 2, minlength=count)
        fits.append((sse, mark))
    point = fits[1][0] < fits[0][0]
    marks = np.where(point[:, None], fits[1][1], fits[0][1])
    return marks, point


def _solve(
    graph: _Graph, shift: NDArray[np.float64], marks: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Gauss-Newton with a Huber loss on the RCD factors (reweighted each iteration); the
    log's heading bias and scale error are solved for with the poses (returned last)."""
    shift, marks = shift.copy(), marks.copy()
    drift = np.zeros(2)
    n_pose = 3 * (shift.shape[0] - 1)
    for _ in range(_GN_ITERATIONS):
        r_odo, j_odo = _odometry_rows(graph, shift, drift)
        r_rcd, j_pose, j_mark = _landmark_rows(graph, shift, marks)
        n_mark = j_mark.shape[1]
        jac = np.zeros((r_odo.size + r_rcd.size, n_pose + n_mark + 2))
        jac[: r_odo.size, :n_pose] = j_odo[:, :n_pose]
        jac[: r_odo.size, n_pose + n_mark :] = j_odo[:, n_pose:]
        jac[r_odo.size :, :n_pose] = j_pose[:, 3:]  # the first sweep is held
        jac[r_odo.size :, n_pose : n_pose + n_mark] = j_mark
        step = _huber_step(np.r_[r_odo, r_rcd], jac, r_odo.size, graph.options.huber)
        shift[1:] += step[:n_pose].reshape(-1, 3)
        marks += step[n_pose : n_pose + n_mark].reshape(-1, 2)
        drift += step[n_pose + n_mark :]
        if np.abs(step).max() < _GN_STEP:
            break
    return shift, marks, drift


def _cost(
    graph: _Graph,
    shift: NDArray[np.float64],
    marks: NDArray[np.float64],
    drift: NDArray[np.float64],
) -> float:
    """The objective: half the squared odometry residuals plus the Huber loss of the RCDs'."""
    r_odo, _ = _odometry_rows(graph, shift, drift)
    r_rcd, _, _ = _landmark_rows(graph, shift, marks)
    k = graph.options.huber
    a = np.abs(r_rcd)
    huber = np.where(a <= k, 0.5 * a**2, k * a - 0.5 * k**2)
    return float(0.5 * (r_odo @ r_odo) + huber.sum())


def _noise_gain(
    graph: _Graph,
    shift: NDArray[np.float64],
    marks: NDArray[np.float64],
    drift: NDArray[np.float64],
) -> tuple[float, float]:
    """The gain a fit to noise alone would make: ``(0.5 tr M, 0.5 tr M^2)``.

    Linearised at the solution, the correction ``c`` has the odometry's prior precision
    ``P`` (the logged poses are its mean) and the regions' information ``D`` (the landmarks
    marginalised out, the Huber weights of the solution). Were the logged poses true, the
    regions' whitened residuals ``e`` would be noise, ``N(0, I)``, and the gain of the fit
    ``0.5 e' J (P + D)^-1 J' e``: twice it is a sum of chi-squares of one degree of freedom
    weighted by the eigenvalues of ``M = (P + D)^-1 D``, of mean ``tr M`` (the effective
    number of parameters the regions determine) and variance ``2 tr M^2``.
    """
    n_pose = 3 * (shift.shape[0] - 1)
    _, j_odo = _odometry_rows(graph, shift, drift)
    r_rcd, j_pose, j_mark = _landmark_rows(graph, shift, marks)
    k = graph.options.huber
    size = np.abs(r_rcd)
    weight = np.where(size > k, k / np.maximum(size, 1e-12), 1.0)
    q = n_pose + 2  # the poses and the systematic errors; the landmarks after them
    j_rcd = np.hstack([j_pose[:, 3:], np.zeros((r_rcd.size, 2)), j_mark])
    a = j_rcd.T @ (weight[:, None] * j_rcd)
    a_mm = a[q:, q:] + _GN_DAMPING * np.eye(a.shape[0] - q)
    try:
        d = a[:q, :q] - a[:q, q:] @ np.linalg.solve(a_mm, a[q:, :q])
        m = np.linalg.solve(j_odo.T @ j_odo + d + _GN_DAMPING * np.eye(q), d)
    except np.linalg.LinAlgError:  # pragma: no cover - damped, so not met in practice
        return math.inf, math.inf  # no test possible: the correction is not kept
    return 0.5 * float(np.trace(m)), 0.5 * float(np.sum(m * m.T))


def _gain_quantile(mean: float, square: float, p: float) -> float:
    """The ``p`` quantile of the noise gain of :func:`_noise_gain` (its mean ``0.5 tr M``
    and ``0.5 tr M^2``): twice it taken as ``c chi2(nu)`` with the same mean and variance
    (Satterthwaite), the chi-square's quantile by Wilson and Hilferty's cube root.

    >>> round(2.0 * _gain_quantile(3.0, 3.0, 0.99), 2)  # c = 1, nu = 6: chi2(6) at 0.99: 16.81
    16.84
    """
    if not (math.isfinite(mean) and math.isfinite(square)):
        return math.inf
    if mean <= 0.0 or square <= 0.0:
        return 0.0
    c = square / mean
    nu = 2.0 * mean * mean / square
    z = NormalDist().inv_cdf(p)
    h = 2.0 / (9.0 * nu)
    return 0.5 * c * nu * max(0.0, 1.0 - h + z * math.sqrt(h)) ** 3


def correct_sweep_poses(
    x: NDArray[np.float64],
    y: NDArray[np.float64],
    theta: NDArray[np.float64],
    r: NDArray[np.float64],
    max_range: float,
    options: PoseGraphOptions | None = None,
) -> PoseCorrection:
    """Sensor poses corrected by the sweep pose graph (module docstring).

    Parameters
    ----------
    x, y, theta : arrays, shape (N,)
        The logged sensor poses (map frame, m, rad).
    r : array, shape (N,)
        Ranges (m; ``inf`` or ``>= max_range``: no echo).
    max_range : float
        Ranges at or beyond this are no echo.
    options : PoseGraphOptions, optional

    Returns
    -------
    PoseCorrection
        The poses unchanged (shifts of zero) where the log has fewer than two sweeps or no
        landmark seen from two of them, or where the correction fails the likelihood-ratio
        test: its gain (how much lower the objective is than at the logged poses) must exceed
        the ``1 - test_level`` quantile of the gain a fit to noise around the logged poses
        would make (:func:`_noise_gain`). A long log whose regions hold its poses only weakly
        fits more free parameters, and its noise gain is larger: the office's perfect log
        (147 sweeps) gains 16-21 where noise would gain 16 on average, a drifting one 360-410.
        A reading outside every sweep takes the shift of the last sweep before it (the first
        sweep's before any).
    """
    options = PoseGraphOptions() if options is None else options
    groups = sweeps(x, y, theta)
    shift = np.zeros((len(groups), 3))
    unchanged = PoseCorrection(x.copy(), y.copy(), theta.copy(), shift, 0, 0, 0.0, 0.0)
    if len(groups) < 2:
        return unchanged
    centre = np.array([[x[g].mean(), y[g].mean()] for g in groups])
    travelled = np.r_[0.0, np.cumsum(np.hypot(*np.diff(centre, axis=0).T))]
    rcd = collect(groups, (x, y, theta), r, max_range)
    seen, factors, matched = 0, 0, 1
    graph, marks, drift = None, np.zeros((0, 2)), np.zeros(2)
    for _ in range(int(options.rounds)):
        label = _match(rcd, shift, centre, travelled, options)
        used = label >= 0
        if not used.any():
            break
        start = shift
        matched = int(used.sum())
        for _ in range(_PRUNE_ROUNDS):
            kept = subset(rcd, used)
            marks, point = _initial_marks(kept, label[used], start, centre, options)
            graph = _Graph(centre=centre, rcd=kept, label=label[used], point=point, options=options)
            shift, marks, drift = _solve(graph, start, marks)
            seen, factors = marks.shape[0], int(used.sum())
            # a landmark whose RCDs the solution cannot explain is not one wall or corner
            res, _, _ = _landmark_rows(graph, shift, marks)
            f_count = graph.label.size
            misfit = np.bincount(graph.label, res[:f_count] ** 2 + res[f_count:] ** 2) / (
                2.0 * np.bincount(graph.label)
            )
            bad = misfit > options.prune
            if not bad.any():
                break
            drop = np.flatnonzero(used)[bad[graph.label]]
            used = used.copy()
            used[drop] = False
            label = label.copy()
            label[drop] = -1
            if not used.any():
                break
            label[used] = np.unique(label[used], return_inverse=True)[1]
    if factors == 0 or graph is None:
        return unchanged
    pruned = 1.0 - factors / matched
    # what the correction explains: the objective at the logged poses (landmarks fitted to
    # them) less the objective at the solution
    zero = np.zeros_like(shift)
    marks0, point0 = _initial_marks(graph.rcd, graph.label, zero, centre, options)
    graph0 = graph._replace(point=point0)
    gain = _cost(graph0, zero, marks0, np.zeros(2)) - _cost(graph, shift, marks, drift)
    noise_mean, noise_square = _noise_gain(graph, shift, marks, drift)
    significant = options.test_level == 0.0 or gain > _gain_quantile(
        noise_mean, noise_square, 1.0 - options.test_level
    )
    if not significant:
        return unchanged._replace(
            landmarks=seen,
            factors=factors,
            gain=gain,
            pruned=pruned,
            noise_gain=noise_mean,
            kept=False,
        )
    # every reading takes its sweep's shift (the last sweep's before it outside sweeps)
    firsts = np.array([g[0] for g in groups])
    owner = np.clip(np.searchsorted(firsts, np.arange(x.size), side="right") - 1, 0, None)
    nx, ny = _apply(shift[owner], centre[owner], x, y)
    return PoseCorrection(
        nx, ny, theta + shift[owner, 2], shift, seen, factors, gain, pruned, noise_mean, True
    )
