"""Forgetting's cell updates: one reading's decay and rule on a bin, on a fast row, and on the
bins a fast row leaves (the walk and the public API: :mod:`respgrid.fusion.forgetting`).

A bin last updated at ``t_last`` decays to a later reading's time ``t`` by
``f = 2 ** (-(t - t_last) / h)``. Rather than an ``exp2`` per bin, each bin also keeps its
*time scale* ``g = 2 ** ((t_last - E) / h)``, with ``E`` the start of ``t_last``'s epoch
(epochs are :data:`EPOCH_HALF_LIVES` half-lives long, counted from time 0), and each reading
computes ``2 ** ((E - t) / h)`` for its own epoch and the one before (two scalars), so a bin's
factor is one multiply, ``g * 2 ** ((E - t) / h)``. ``g`` is a function of ``t_last`` alone
(:func:`time_scales`), so it is never saved: a loaded, merged or tiled grid computes it from
its times and decays as the grid that wrote them would. Both exponents lie within two epochs
of 0, so both powers are normal float64 and the factor is within a few float64 ulps of
``exp2(-(t - t_last) / h)`` (``tests/fusion/test_decay_rows.py`` measures it); the decayed
float32 value within 1 float32 ulp of the reference kernel's (the same test).

The bins the multiply does not serve keep the reference's exact factor, ``2 ** x`` (on fast
rows by a second loop with the vectorised :func:`respgrid.fusion.exp2.exp2`, the C library's
value bit for bit on glibc; cell by cell in :func:`cell`): a bin whose ``t_last`` lies
before the epoch before the reading's (it has not been updated for at least
:data:`EPOCH_HALF_LIVES` half-lives, so its evidence is below ``2 ** -32`` of what it was),
and a reading older than the bin (readings out of time order: its evidence is discounted to
the bin's time). A bin never updated (``t_last =
-inf``, ``g = 0``) holds the prior and keeps it, as before.

Each fast row's first loop (in :func:`bayes_rows`, :func:`ds_rows`, :func:`wta_rows`, which
run it on every fast row of a row block in one call) is, as in the plain kernels
(:mod:`respgrid.fusion.kernels`), one loop of selects that the compiler vectorises, run to a
multiple of 8 cells where the row allows; the unseen cells, those past the row's end and the
bins of the exact factor keep their values; a second loop (:func:`bayes_exact_row`, ...)
then applies those, and :func:`far_cells` with :func:`cell` the few beyond 928
half-lives, where the vectorised exp2 does not hold. Each loop uses the very operations of
:func:`cell`, so either path gives the same bits (``tests/fusion/test_decay_rows.py``).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.core.cone import ROW_INTERVAL
from respgrid.fusion import kernels
from respgrid.fusion.exp2 import EXP2_MIN, exp2
from respgrid.fusion.kernels import Cells
from respgrid.fusion.prefetch import prefetch

__all__ = [
    "EPOCH_HALF_LIVES",
    "Block",
    "Flat",
    "Now",
    "Offsets",
    "bayes_exact_row",
    "bayes_rows",
    "cell",
    "ds_exact_row",
    "ds_rows",
    "far_cells",
    "padded_end",
    "prefetch_bins",
    "prefetch_block",
    "reading_now",
    "time_scale",
    "time_scales",
    "wta_exact_row",
    "wta_rows",
]

# An epoch's length in half-lives. The exponents of g and of the reading's scalars lie in
# [0, 32] and [-64, 0]: normal float64 powers of two, whose rounding (a float64 ulp of the
# exponent, 2 ** -48 here) keeps the factor within a few ulps; a longer epoch would serve
# older bins by the multiply at the price of a larger rounding.
EPOCH_HALF_LIVES = 32.0
# Epoch numbers up to 2 ** 50 are exact float64 integers whose starts are 32 half-lives
# apart in float64; a time beyond them (1e15 half-lives from 0) has no epoch (every bin
# then takes :func:`cell`'s exact factor).
_EPOCH_MAX = 2.0**50


class Flat(NamedTuple):
    """The flat views of the layers ``a`` and ``b``, of ``t_last`` and of the time scales."""

    a: NDArray[np.float32]
    b: NDArray[np.float32]
    t: NDArray[np.float64]
    g: NDArray[np.float64]


class Now(NamedTuple):
    """One reading as the cell updates take it: its time, the half-life, the value ``a``
    decays toward, the reading's front and arc deltas (float64, as packed), and its epoch:
    the start of its epoch ``e_cur`` and of the one before ``e_prev`` (both ``t`` for a time
    without one), ``2 ** ((e - t) / h)`` for each (``p_cur``, ``p_prev``) and the reading's
    own time scale ``g`` (what a bin it updates keeps)."""

    t: float
    half_life: float
    prior: float
    d_front: float
    d_arc: float
    e_cur: float
    e_prev: float
    p_cur: float
    p_prev: float
    g: float


class Block(NamedTuple):
    """A row block's fast rows as the block loops take them: ``rows`` the
    :func:`respgrid.core.cone.row_block` output (int32 ``(ROW_FIELDS, BLOCK_ROWS)``), the
    first ``n_rows`` of its rows in use, the first row ``first`` and its column 0 in the flat
    layers ``base``, the columns ``cols``, and ``left`` (int64 ``(BLOCK_ROWS,)``) that each
    row's count of bins left is written to."""

    rows: NDArray[np.int32]
    n_rows: int
    first: int
    base: int
    cols: int
    left: NDArray[np.int64]


class Offsets(NamedTuple):
    """Winner-take-all's distances on one row (metres): cell ``c`` is
    ``dx = ox + (c + 0.5) res - sx`` and ``dy`` from the sensor."""

    ox: float
    res: float
    sx: float
    dy: float


@numba.njit(cache=True, inline="always", error_model="numpy")
def _epoch(t: float, half_life: float) -> tuple[float, float]:
    """``(k, start)``: the epoch ``k`` (a float64 integer) whose span ``[k L, (k + 1) L)``
    holds ``t``, with ``L = EPOCH_HALF_LIVES * half_life`` rounded as float64 and each start
    ``k * L`` rounded as float64 (so the epochs tile the line without gaps); ``(nan, inf)``
    for a time without one (not finite, or beyond ``2 ** 50`` epochs)."""
    span = EPOCH_HALF_LIVES * half_life
    k = float(np.floor(t / span))
    if not (abs(k) < _EPOCH_MAX and math.isfinite(span)):  # NaN compares False
        return math.nan, math.inf
    # t / span is rounded: the quotient's floor can be one epoch off at an epoch's start.
    if k * span > t:
        k -= 1.0
    elif (k + 1.0) * span <= t:
        k += 1.0
    return k, k * span


@numba.njit(cache=True, inline="always", error_model="numpy")
def time_scale(t: float, half_life: float) -> float:
    """``g = 2 ** ((t - E) / h)`` of a bin last updated at ``t``, ``E`` the start of its
    epoch; 0 for a time without an epoch (``-inf`` for a bin never updated)."""
    k, start = _epoch(t, half_life)
    if math.isnan(k):
        return 0.0
    return float(2.0 ** ((t - start) / half_life))


@numba.njit(cache=True, error_model="numpy")
def time_scales(t_last: NDArray[np.float64], half_life: float) -> NDArray[np.float64]:
    """The time scale of every bin of ``t_last`` (any shape): a new array.

    Examples
    --------
    >>> time_scales(np.array([-np.inf, 0.0, 5.0, 320.0]), 10.0).tolist()
    [0.0, 1.0, 1.4142135623730951, 1.0]
    """
    flat = t_last.reshape(t_last.size)
    out = np.empty(flat.size, dtype=np.float64)
    for i in range(flat.size):
        out[i] = time_scale(flat[i], half_life)
    return out.reshape(t_last.shape)


@numba.njit(cache=True, inline="always", error_model="numpy")
def reading_now(t: float, half_life: float, prior: float, deltas: tuple[float, float]) -> Now:
    """The :class:`Now` of a reading at time ``t`` with front and arc ``deltas``."""
    k, start = _epoch(t, half_life)
    if math.isnan(k):
        # No epoch: every bin updated before t takes cell's exact factor (t_last < e_prev);
        # one never updated gets g = 0, as time_scale gives.
        return Now(t, half_life, prior, deltas[0], deltas[1], t, t, 0.0, 0.0, 0.0)
    before = (k - 1.0) * (EPOCH_HALF_LIVES * half_life)
    return Now(
        t,
        half_life,
        prior,
        deltas[0],
        deltas[1],
        start,
        before,
        2.0 ** ((start - t) / half_life),
        2.0 ** ((before - t) / half_life),
        2.0 ** ((t - start) / half_life),
    )


@numba.njit(cache=True, inline="always", error_model="numpy")
def _by_scale(tl: float, g: float, now: Now) -> float:
    """The factor of a bin by its time scale ``g`` (``t_last = tl``, in the reading's epoch or
    the one before, or never updated: then ``g = 0`` and so is the factor); at most 1 (the
    rounding of a tiny age must not add evidence)."""
    return min(g * (now.p_cur if tl >= now.e_cur else now.p_prev), 1.0)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _exact(tl: float, now: Now) -> bool:
    """Whether :func:`cell` gives this bin the exact factor: a reading older than the bin, or
    a bin updated before the epoch before the reading's (not never)."""
    return tl > now.t or (tl < now.e_prev and tl != -math.inf)


@numba.njit(cache=True, inline="always", error_model="numpy")
def _decay(v: np.float32, f: float, prior: float) -> np.float32:
    """``prior + (v - prior) f`` in float64, stored as float32."""
    return np.float32(prior + (np.float64(v) - prior) * f)


@numba.njit(cache=True, inline="always", error_model="numpy")
def cell(method: int, flat: Flat, j: tuple[int, int], arc: bool, now: Now, s: float) -> None:
    """One bin of one reading, one cell at a time: the exact rows' path, and the bins a fast
    row leaves. ``j``: the bin's index in ``a``, ``t_last`` and the scales, and in ``b``;
    ``s``: the cell's distance to the sensor (read by winner-take-all only)."""
    fa, fb, ft, fg = flat
    ja, jb = j
    tl = ft[ja]
    t, half_life = now.t, now.half_life
    scale = 1.0
    if t >= tl:
        if t > tl:
            exact = _exact(tl, now)
            f = 2.0 ** (-(t - tl) / half_life) if exact else _by_scale(tl, fg[ja], now)
            fa[ja] = _decay(fa[ja], f, now.prior)
            if method != kernels.BAYES:
                fb[jb] = np.float32(np.float64(fb[jb]) * f)
            ft[ja] = t
            fg[ja] = now.g
    else:
        # An older reading: its evidence, discounted to the bin's time.
        scale = 2.0 ** (-(tl - t) / half_life)
    if method == kernels.BAYES:
        fa[ja] += np.float32(scale * (now.d_arc if arc else now.d_front))
    elif method == kernels.DEMPSTER_SHAFER:
        if arc:
            fa[ja] += np.float32(scale * now.d_arc)
        else:
            fb[jb] += np.float32(scale * now.d_front)
    else:
        ev = np.float32(scale / s)
        if arc:
            fa[ja] = max(fa[ja], ev)
        else:
            fb[jb] = max(fb[jb], ev)


@numba.njit(cache=True, inline="always", error_model="numpy")
def prefetch_bins(flat: Flat, base: int, lo: int, hi: int, two: bool) -> None:
    """Prefetch the lines of bins ``base + lo .. base + hi`` in every array of ``flat``
    (``b`` when ``two``): one prefetch per 16 float32 or 8 float64 bins, and the last bin's.
    Values do not change (:mod:`respgrid.fusion.prefetch`)."""
    if hi < lo:
        return
    for c in range(lo, hi + 16, 16):
        j = base + min(c, hi)
        prefetch(flat.a, j)
        if two:
            prefetch(flat.b, j)
    for c in range(lo, hi + 8, 8):
        j = base + min(c, hi)
        prefetch(flat.t, j)
        prefetch(flat.g, j)


@numba.njit(cache=True, error_model="numpy")
def prefetch_block(flat: Flat, block: Block, two: bool) -> None:
    """:func:`prefetch_bins` of every fast row of ``block``, in one call (a call per row
    cost about as much as the prefetches: docs/performance.md)."""
    blk, cols = block.rows, block.cols
    for k in range(block.n_rows):
        if blk[0, k] == ROW_INTERVAL:
            prefetch_bins(flat, block.base + k * cols, int(blk[1, k]), int(blk[2, k]), two)


@numba.njit(cache=True, inline="always", error_model="numpy")
def padded_end(first: int, last: int, cols: int) -> int:
    """The last column a loop over ``first..last`` runs to: a multiple of 8 cells in all."""
    top = first + ((last - first) | 7)
    return top if top < cols else last


# In the row loops a bin is "left" when cell() gives it the exact factor; its value, t_last
# and scale stay as they are until far_cells applies it. For the others the reading is as new
# as the bin or newer, so its evidence counts in full (cell's scale is 1). The first loops are
# calls of their own: inlined into the walk, the arrays unpacked from ``flat`` cost an atomic
# reference-count update each per row, before and after the loop; and one call per row block
# rather than per row, so that a row pays no call (about 45 arguments: the arrays' fields,
# the reading, the row) nor the loop's set-up of its constants (docs/performance.md).


@numba.njit(cache=True, error_model="numpy")
def bayes_rows(flat: Flat, block: Block, now: Now) -> int:
    """Bayes, the first loop of every fast row of ``block``: every bin decayed, then
    ``log_odds += delta``; each row's count of bins left in ``block.left``, their sum
    returned."""
    fa, _, ft, fg = flat
    blk, count, base0, cols = block.rows, block.n_rows, block.base, block.cols
    total = 0
    for k in range(count):
        if blk[0, k] != ROW_INTERVAL:  # empty, or the exact rows' path
            block.left[k] = 0
            continue
        lo, hi, f_lo, f_hi = int(blk[1, k]), int(blk[2, k]), int(blk[3, k]), int(blk[4, k])
        m_lo, m_hi = int(blk[5, k]), int(blk[6, k])
        base = np.uint64(base0 + k * cols)
        left = 0
        for c in range(lo, padded_end(lo, hi, cols) + 1):
            j = base + np.uint64(c)
            tl = ft[j]
            g = fg[j]
            v = fa[j]
            exact = _exact(tl, now)
            newer = now.t > tl
            masked = (c >= m_lo and c <= m_hi) or c > hi
            skip = masked or exact
            d = now.d_front if (c >= f_lo and c <= f_hi) else now.d_arc
            kept = _decay(v, _by_scale(tl, g, now), now.prior) if newer else v
            moved = newer and not skip
            fa[j] = v if skip else kept + np.float32(d)
            ft[j] = now.t if moved else tl
            fg[j] = now.g if moved else g
            left += 1 if (exact and not masked) else 0
        block.left[k] = left
        total += left
    return total


@numba.njit(cache=True, error_model="numpy")
def ds_rows(flat: Flat, block: Block, now: Now) -> int:
    """Dempster-Shafer, the first loop of every fast row of ``block``: both layers decayed,
    then the weight added to ``w_no_response`` in front or ``w_response`` on the arc; the bins
    left as for :func:`bayes_rows`."""
    fa, fb, ft, fg = flat
    blk, count, base0, cols = block.rows, block.n_rows, block.base, block.cols
    total = 0
    for k in range(count):
        if blk[0, k] != ROW_INTERVAL:  # empty, or the exact rows' path
            block.left[k] = 0
            continue
        lo, hi, f_lo, f_hi = int(blk[1, k]), int(blk[2, k]), int(blk[3, k]), int(blk[4, k])
        m_lo, m_hi = int(blk[5, k]), int(blk[6, k])
        base = np.uint64(base0 + k * cols)
        left = 0
        for c in range(lo, padded_end(lo, hi, cols) + 1):
            j = base + np.uint64(c)
            tl = ft[j]
            g = fg[j]
            va = fa[j]
            vb = fb[j]
            exact = _exact(tl, now)
            newer = now.t > tl
            masked = (c >= m_lo and c <= m_hi) or c > hi
            skip = masked or exact
            front = c >= f_lo and c <= f_hi
            add = np.float32(now.d_front if front else now.d_arc)
            f = _by_scale(tl, g, now)
            ka = _decay(va, f, now.prior) if newer else va
            kb = np.float32(np.float64(vb) * f) if newer else vb
            moved = newer and not skip
            fa[j] = va if skip else (ka if front else ka + add)
            fb[j] = vb if skip else (kb + add if front else kb)
            ft[j] = now.t if moved else tl
            fg[j] = now.g if moved else g
            left += 1 if (exact and not masked) else 0
        block.left[k] = left
        total += left
    return total


@numba.njit(cache=True, error_model="numpy")
def wta_rows(
    flat: Flat, block: Block, now: Now, where: tuple[float, float, float, float, float]
) -> int:
    """Winner-take-all, the first loop of every fast row of ``block``: both layers decayed,
    then ``max`` with ``1 / s`` (float64 distance, as :func:`cell`), in ``ev_no_response`` in
    front, ``ev_response`` on the arc; the bins left as for :func:`bayes_rows`. ``where``:
    ``ox, res, sx, oy, sy`` (metres), so that cell ``c`` of row ``r`` lies at
    ``dx = ox + (c + 0.5) res - sx``, ``dy = oy + (r + 0.5) res - sy`` from the sensor."""
    fa, fb, ft, fg = flat
    ox, res, sx, oy, sy = where
    blk, count, base0, cols, q = block.rows, block.n_rows, block.base, block.cols, block.first
    total = 0
    for k in range(count):
        if blk[0, k] != ROW_INTERVAL:  # empty, or the exact rows' path
            block.left[k] = 0
            continue
        lo, hi, f_lo, f_hi = int(blk[1, k]), int(blk[2, k]), int(blk[3, k]), int(blk[4, k])
        m_lo, m_hi = int(blk[5, k]), int(blk[6, k])
        base = np.uint64(base0 + k * cols)
        dy = oy + (q + k + 0.5) * res - sy
        left = 0
        for c in range(lo, padded_end(lo, hi, cols) + 1):
            j = base + np.uint64(c)
            tl = ft[j]
            g = fg[j]
            va = fa[j]
            vb = fb[j]
            exact = _exact(tl, now)
            newer = now.t > tl
            masked = (c >= m_lo and c <= m_hi) or c > hi
            skip = masked or exact
            front = c >= f_lo and c <= f_hi
            dx = ox + (c + 0.5) * res - sx
            ev = np.float32(1.0 / math.sqrt(dx * dx + dy * dy))
            f = _by_scale(tl, g, now)
            ka = _decay(va, f, now.prior) if newer else va
            kb = np.float32(np.float64(vb) * f) if newer else vb
            moved = newer and not skip
            fa[j] = va if skip else (ka if front else (ev if ev > ka else ka))
            fb[j] = vb if skip else ((ev if ev > kb else kb) if front else kb)
            ft[j] = now.t if moved else tl
            fg[j] = now.g if moved else g
            left += 1 if (exact and not masked) else 0
        block.left[k] = left
        total += left
    return total


@numba.njit(cache=True, error_model="numpy")
def far_cells(method: int, flat: Flat, base: int, cells: Cells, now: Now, where: Offsets) -> None:
    """The bins of a fast row that both its loops left (ages beyond 928 half-lives), by
    :func:`cell`."""
    lo, hi, f_lo, f_hi, m_lo, m_hi, _ = cells
    ox, res, sx, dy = where
    for c in range(lo, hi + 1):
        j = base + c
        tl = flat.t[j]
        if (c >= m_lo and c <= m_hi) or not (_exact(tl, now) and _exact_factors(tl, now)[3]):
            continue
        dx = ox + (c + 0.5) * res - sx
        jb = j if method != kernels.BAYES else 0
        cell(
            method, flat, (j, jb), not (c >= f_lo and c <= f_hi), now, math.sqrt(dx * dx + dy * dy)
        )


# The second loop of a row whose first left bins (left > 0): those bins with the exact factor,
# exp2(-|t - t_last| / h) by the vectorised exp2 (:mod:`respgrid.fusion.exp2`, the C
# library's exp2 bit for bit on glibc, so the same bits as cell's ``2 ** x``); the other bins
# keep what the first loop gave them. Ages beyond 928 half-lives, where that exp2 does not
# hold, are left again, for far_cells. Out-of-order logs take this loop for most bins.


@numba.njit(cache=True, inline="always", error_model="numpy")
def _exact_factors(tl: float, now: Now) -> tuple[float, float, bool, bool]:
    """``(f, scale, newer, far)`` by the exact factor: ``newer``, the reading is later than
    ``tl`` and the bin decays by ``f``; else its evidence counts with ``scale`` (discounted to
    the bin's time). ``far``: the exponent lies below :data:`EXP2_MIN` (not never)."""
    # t - tl is exact in sign and tl - t is its negation bit for bit (round to nearest is
    # symmetric), so |t - tl| is the age either way.
    d = now.t - tl
    x = -abs(d) / now.half_life
    e = exp2(x)
    never = d == math.inf
    f = 0.0 if never else e
    scale = e if d < 0.0 else 1.0
    return f, scale, d > 0.0, (x < EXP2_MIN) and not never


@numba.njit(cache=True, error_model="numpy")
def bayes_exact_row(flat: Flat, base: np.uint64, cells: Cells, now: Now) -> int:
    """Bayes, the bins :func:`bayes_rows` left in one row; the bins left again."""
    fa, _, ft, fg = flat
    lo, hi, f_lo, f_hi, m_lo, m_hi, cols = cells
    left = 0
    for c in range(lo, padded_end(lo, hi, cols) + 1):
        j = base + np.uint64(c)
        tl = ft[j]
        g = fg[j]
        v = fa[j]
        f, scale, newer, far = _exact_factors(tl, now)
        masked = (c >= m_lo and c <= m_hi) or c > hi or not _exact(tl, now)
        skip = masked or far
        d = now.d_front if (c >= f_lo and c <= f_hi) else now.d_arc
        kept = _decay(v, f, now.prior) if newer else v
        moved = newer and not skip
        fa[j] = v if skip else kept + np.float32(scale * d)
        ft[j] = now.t if moved else tl
        fg[j] = now.g if moved else g
        left += 1 if (far and not masked) else 0
    return left


@numba.njit(cache=True, error_model="numpy")
def ds_exact_row(flat: Flat, base: np.uint64, cells: Cells, now: Now) -> int:
    """Dempster-Shafer, the bins :func:`ds_rows` left in one row; the bins left again."""
    fa, fb, ft, fg = flat
    lo, hi, f_lo, f_hi, m_lo, m_hi, cols = cells
    left = 0
    for c in range(lo, padded_end(lo, hi, cols) + 1):
        j = base + np.uint64(c)
        tl = ft[j]
        g = fg[j]
        va = fa[j]
        vb = fb[j]
        f, scale, newer, far = _exact_factors(tl, now)
        masked = (c >= m_lo and c <= m_hi) or c > hi or not _exact(tl, now)
        skip = masked or far
        front = c >= f_lo and c <= f_hi
        add = np.float32(scale * (now.d_front if front else now.d_arc))
        ka = _decay(va, f, now.prior) if newer else va
        kb = np.float32(np.float64(vb) * f) if newer else vb
        moved = newer and not skip
        fa[j] = va if skip else (ka if front else ka + add)
        fb[j] = vb if skip else (kb + add if front else kb)
        ft[j] = now.t if moved else tl
        fg[j] = now.g if moved else g
        left += 1 if (far and not masked) else 0
    return left


@numba.njit(cache=True, error_model="numpy")
def wta_exact_row(flat: Flat, base: np.uint64, cells: Cells, now: Now, where: Offsets) -> int:
    """Winner-take-all, the bins :func:`wta_rows` left in one row; the bins left again."""
    fa, fb, ft, fg = flat
    lo, hi, f_lo, f_hi, m_lo, m_hi, cols = cells
    ox, res, sx, dy = where
    left = 0
    for c in range(lo, padded_end(lo, hi, cols) + 1):
        j = base + np.uint64(c)
        tl = ft[j]
        g = fg[j]
        va = fa[j]
        vb = fb[j]
        f, scale, newer, far = _exact_factors(tl, now)
        masked = (c >= m_lo and c <= m_hi) or c > hi or not _exact(tl, now)
        skip = masked or far
        front = c >= f_lo and c <= f_hi
        dx = ox + (c + 0.5) * res - sx
        ev = np.float32(scale / math.sqrt(dx * dx + dy * dy))
        ka = _decay(va, f, now.prior) if newer else va
        kb = np.float32(np.float64(vb) * f) if newer else vb
        moved = newer and not skip
        fa[j] = va if skip else (ka if front else (ev if ev > ka else ka))
        fb[j] = vb if skip else ((ev if ev > kb else kb) if front else kb)
        ft[j] = now.t if moved else tl
        fg[j] = now.g if moved else g
        left += 1 if (far and not masked) else 0
    return left
