"""A rotating sonar's sweeps and their regions of constant range (RCDs).

A sweep is a rotating head's turn from one place; a region of constant range is a run of its
readings that measured the same range, as a smooth wall does while its normal is within the
visibility angle of the beam axis (Leonard and Durrant-Whyte's regions of constant depth).
:mod:`respgrid.forward.poses` matches them across sweeps to correct the sweeps' poses.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numpy.typing import NDArray

__all__ = ["Rcd", "collect", "find_rcds", "subset", "sweeps", "wrap"]

# A sweep: consecutive readings from positions within this distance (m) of its first one.
_SWEEP_MOVE = 0.05
# Fewest readings of a sweep, and how far (rad) its bearings must turn on, net (a rotating head).
_SWEEP_MIN = 8
_SWEEP_TURN = math.pi
# The largest step (rad) between a sweep's consecutive bearings, either way.
_SWEEP_STEP = 0.3


class Rcd(NamedTuple):
    """The RCDs of a log, one entry per region (arrays of equal length)."""

    sweep: NDArray[np.int64]  # index of the sweep it belongs to
    sx: NDArray[np.float64]  # mean sensor position of its readings (m, logged poses)
    sy: NDArray[np.float64]
    bearing: NDArray[np.float64]  # middle bearing (rad, logged poses)
    r: NDArray[np.float64]  # range (m)


def subset(rcd: Rcd, keep: NDArray[np.bool_]) -> Rcd:
    """The regions where ``keep``."""
    return Rcd(rcd.sweep[keep], rcd.sx[keep], rcd.sy[keep], rcd.bearing[keep], rcd.r[keep])


def wrap(a: NDArray[np.float64] | float) -> NDArray[np.float64]:
    """Angles (rad) wrapped to ``[-pi, pi)``."""
    return np.asarray((np.asarray(a) + math.pi) % (2.0 * math.pi) - math.pi)


def sweeps(
    x: NDArray[np.float64], y: NDArray[np.float64], theta: NDArray[np.float64]
) -> list[NDArray[np.int64]]:
    """The readings of each sweep, as index arrays in log order.

    A sweep is a run of consecutive readings from sensor positions within 5 cm of its first
    one, with at least 8 readings whose bearings turn on by half a turn or more in all, in
    steps of at most 0.3 rad either way (a rotating head; not a fixed sonar on a driving
    robot, nor a ring of fixed sonars fired in turn, whose bearings jump between sonars and
    back at the end of each cycle).

    Examples
    --------
    >>> th = np.radians(np.arange(0.0, 360.0, 15.0))
    >>> x = np.r_[np.zeros(24), np.ones(24)]
    >>> [s.tolist()[:2] for s in sweeps(x, np.zeros(48), np.r_[th, th])]
    [[0, 1], [24, 25]]
    """
    out: list[NDArray[np.int64]] = []
    start = 0
    n = x.size
    for i in range(1, n + 1):
        if i < n and math.hypot(x[i] - x[start], y[i] - y[start]) < _SWEEP_MOVE:
            continue
        if i - start >= _SWEEP_MIN:
            # a head's steps: small, and one way round (a ring of fixed sonars fired in turn,
            # the Udacity log's eight, jumps by 52.5 degrees and steps back at each cycle)
            steps = wrap(np.diff(theta[start:i]))
            if abs(float(steps.sum())) >= _SWEEP_TURN and float(np.abs(steps).max()) <= _SWEEP_STEP:
                out.append(np.arange(start, i, dtype=np.int64))
        start = i
    return out


def find_rcds(
    theta: NDArray[np.float64], r: NDArray[np.float64], max_range: float
) -> list[tuple[NDArray[np.int64], float, float]]:
    """The regions of constant range of one sweep: ``(readings, bearing, range)`` each.

    A region is a run of at least two consecutive readings (in the sweep's order, wrapping
    round a full turn) with echoes below ``max_range``, ranges within 2 cm of the previous one
    and bearings 1 degree to 0.3 rad apart. Its bearing is the middle of its first and last
    bearings, its range the mean of the ranges within 1.5 cm of its shortest (the echoes
    beside the normal come back later and weaker).

    Examples
    --------
    >>> th = np.radians(np.arange(0.0, 360.0, 7.5))
    >>> r = np.full(48, np.inf)
    >>> r[9:15] = [1.2, 0.915, 0.90, 0.90, 0.91, 1.0]
    >>> [(s.tolist(), round(math.degrees(b), 2), round(d, 3)) for s, b, d in find_rcds(th, r, 5.0)]
    [([10, 11, 12, 13], 86.25, 0.906)]
    """
    n = theta.size
    if n < 2:
        return []
    with np.errstate(invalid="ignore"):
        echo = np.isfinite(r) & (r < max_range)
    nxt = np.roll(np.arange(n), -1)
    turn = np.abs(wrap(theta[nxt] - theta))
    with np.errstate(invalid="ignore"):
        joined = (
            echo
            & echo[nxt]
            & (np.abs(r[nxt] - r) < 0.02)
            & (turn < 0.3)
            & (turn > math.radians(1.0))
        )
    # the link from the last reading back to the first only where the sweep is a full turn
    if abs(wrap(theta[0] - theta[-1])) > 0.3 or np.abs(wrap(np.diff(theta))).sum() < 1.5 * math.pi:
        joined[-1] = False
    if joined.all():
        return []
    # start the walk just after a break, so that a region across the wrap stays whole
    first = (int(np.flatnonzero(~joined)[0]) + 1) % n
    order = np.roll(np.arange(n), -first)
    out: list[tuple[NDArray[np.int64], float, float]] = []
    run = [int(order[0])]
    for i in [*order[1:].tolist(), None]:
        prev = run[-1]
        if i is not None and joined[prev]:
            run.append(i)
            continue
        if len(run) >= 2:
            idx = np.array(run, dtype=np.int64)
            ranges = r[idx]
            near = ranges <= ranges.min() + 0.015
            rng = float(ranges[near].mean())
            steps = wrap(np.diff(theta[idx]))
            middle = float(wrap(theta[idx[0]] + 0.5 * steps.sum()))
            out.append((idx, middle, rng))
        if i is not None:
            run = [i]
    return out


def collect(
    groups: list[NDArray[np.int64]],
    poses: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]],
    r: NDArray[np.float64],
    max_range: float,
) -> Rcd:
    """The RCDs of every sweep (``groups``: their readings' indices), each with the mean
    sensor position of its readings, its bearing and range (:func:`find_rcds`)."""
    x, y, theta = poses
    rows: list[tuple[int, float, float, float, float]] = []
    for s, idx in enumerate(groups):
        for sub, bearing, rng in find_rcds(theta[idx], r[idx], max_range):
            members = idx[sub]
            rows.append((s, float(x[members].mean()), float(y[members].mean()), bearing, rng))
    if not rows:
        empty = np.zeros(0)
        return Rcd(np.zeros(0, dtype=np.int64), empty, empty, empty, empty)
    arr = np.array(rows)
    return Rcd(arr[:, 0].astype(np.int64), arr[:, 1], arr[:, 2], arr[:, 3], arr[:, 4])
