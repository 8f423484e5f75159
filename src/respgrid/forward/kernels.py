"""The E-step of the forward map in numba: every reading's likelihood under the current map
and, for every cell of its cone, what the reading says about that cell's state.

For one reading the cone is walked three times (cost: readings x cone cells, no storage in
proportion to them):

1. occlusion: per range bin (one cell) and sector, ``sum log(1 - tau p)`` of the cells;
2. answers: each cell's expected answer ``a = T_sector * p * E[answer | bearing]`` (the
   table ``answer_table``), summed per range bin as ``L_b = sum log(1 - a)``;
3. evidence: with ``T_b`` (nothing answered before bin ``b``), ``F_b`` (the echo explained
   before ``b``) and ``G_b`` (explained at or after ``b``, given nothing before), the
   reading's likelihood is linear in the no-answer probability ``u`` of one cell's bin, so
   switching a cell from free to "occupied and answering with probability ``alpha``" changes
   the log-likelihood by ``log(1 - alpha v)`` with one number ``v`` per cell and reading.
   The evidence for the three answer rates of the answer model is added to the cell.

Readings are split into :data:`CHUNKS` fixed, contiguous chunks, each with its own
accumulators, summed in chunk order: the result does not depend on the number of threads.
"""

from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from typing import NamedTuple

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.forward.model import (
    C_HALF,
    C_NO_ECHO,
    C_R,
    C_RMAX,
    C_RMIN,
    C_THETA,
    C_X,
    C_Y,
    COVERAGE_BINS,
    SECTORS,
    AnswerModel,
    Physics,
    incidence_bins,
)

__all__ = ["CHUNKS", "Accumulators", "answer_table", "e_step"]

CHUNKS = 2
_PI = math.pi
_TWO_PI = 2.0 * math.pi
_SQRT_2PI = math.sqrt(2.0 * math.pi)


class Accumulators(NamedTuple):
    """Per chunk: the expected counts and the answer statistics of one E-step.

    ``causes``, ``passes``: ``(chunks, K, rows, cols)``, per bearing bin of the ray (over
    ``[0, pi)``), the expected number of readings the cell answered (and so caused) and of
    readings that reached it and that it did not answer; ``stats``: ``(chunks, 2, K // 2 +
    2)`` expected answers and exposures per incidence bin of the likely occupied cells (the
    last column: omni cells); ``seen``: ``(chunks, rows, cols)`` coverage bits; ``loglik``:
    ``(chunks,)``.
    """

    causes: NDArray[np.float64]
    passes: NDArray[np.float64]
    omni: NDArray[np.float64]
    stats: NDArray[np.float64]
    seen: NDArray[np.uint8]
    loglik: NDArray[np.float64]


class CellState(NamedTuple):
    """The current map, as the kernels read it."""

    p: NDArray[np.float64]  # (rows, cols) p(occupied)
    table: NDArray[np.float64]  # (K, rows, cols) expected answer per bearing bin over [0, pi)
    kmap: NDArray[np.int64]  # (rows, cols) most likely orientation bin, K for omni


@numba.njit(cache=True, nogil=True)
def _wrap(a: float) -> float:
    """Angle in [-pi, pi)."""
    return (a + _PI) % _TWO_PI - _PI


@numba.njit(cache=True, nogil=True)
def _bearing_bin(beta: float, k: int) -> int:
    m = int((beta % _PI) * (k / _PI))
    return m if m < k else k - 1


@numba.njit(cache=True, nogil=True)
def _box(
    row: NDArray[np.float64], reach: float, grid: NDArray[np.float64], shape: tuple[int, int]
) -> tuple[int, int, int, int]:
    """Rows and columns ``[r0, r1) x [c0, c1)`` of the cone's bounding box, on the grid."""
    sx, sy, th, half = row[C_X], row[C_Y], row[C_THETA], row[C_HALF]
    xmin = xmax = sx
    ymin = ymax = sy
    for a in (th - half, th + half, 0.0, 0.5 * _PI, _PI, 1.5 * _PI):
        if abs(_wrap(a - th)) <= half + 1e-12:
            px, py = sx + reach * math.cos(a), sy + reach * math.sin(a)
            xmin, xmax = min(xmin, px), max(xmax, px)
            ymin, ymax = min(ymin, py), max(ymax, py)
    ox, oy, res = grid[0], grid[1], grid[2]
    c0 = max(int(math.floor((xmin - ox) / res)), 0)
    c1 = min(int(math.floor((xmax - ox) / res)) + 1, shape[1])
    r0 = max(int(math.floor((ymin - oy) / res)), 0)
    r1 = min(int(math.floor((ymax - oy) / res)) + 1, shape[0])
    return r0, r1, c0, c1


@numba.njit(cache=True, nogil=True)
def _sigma(r: float, res: float, phys: Physics) -> float:
    return math.sqrt(res * res + (phys.sigma0 + phys.sigma_rel * r) ** 2)


@numba.njit(cache=True, nogil=True)
def _mirror_answer(
    row: NDArray[np.float64], wall: tuple[int, int, int], state: CellState,
    grid: NDArray[np.float64],
) -> float:  # fmt: skip
    """Probability that the sensor's image in the wall cell ``wall`` (row, col, normal bin)
    sees an answering surface at the measured range: a single-bounce multipath path."""
    k = state.table.shape[0]
    rows, cols = state.p.shape
    ox, oy, res = grid[0], grid[1], grid[2]
    wx = ox + (wall[1] + 0.5) * res
    wy = oy + (wall[0] + 0.5) * res
    nu = (wall[2] + 0.5) * (_PI / k)
    nx, ny = math.cos(nu), math.sin(nu)
    sx, sy, th, z, half = row[C_X], row[C_Y], row[C_THETA], row[C_R], row[C_HALF]
    side = (sx - wx) * nx + (sy - wy) * ny
    mx, my = sx - 2.0 * side * nx, sy - 2.0 * side * ny
    dx, dy = math.cos(th), math.sin(th)
    dn = dx * nx + dy * ny
    mth = math.atan2(dy - 2.0 * dn * ny, dx - 2.0 * dn * nx)
    samples = min(max(int(2.0 * half * z / res) + 1, 3), 64)
    miss = 1.0
    for j in range(samples):
        phi = mth + half * (2.0 * j / (samples - 1) - 1.0)
        px, py = mx + z * math.cos(phi), my + z * math.sin(phi)
        if ((px - wx) * nx + (py - wy) * ny) * side <= 0.0:
            continue  # behind the mirror: not a path that came back into the room
        c = int(math.floor((px - ox) / res))
        r = int(math.floor((py - oy) / res))
        if 0 <= r < rows and 0 <= c < cols:
            miss *= 1.0 - state.table[_bearing_bin(phi, k), r, c]
    return 1.0 - miss


@numba.njit(cache=True, nogil=True)
def _in_cone(
    dx: float, dy: float, geometry: tuple[float, float, float, float, float, float]
) -> tuple[float, int, int]:
    """``(s, bin, sector)`` of a cell centre ``(dx, dy)`` from the sensor, ``bin < 0`` if
    outside the cone (``geometry``: cos and sin of the axis, cos and size of the half-angle,
    ``rmin``, the cone's reach, in metres) or on the sensor."""
    cos_t, sin_t, half, rmin, reach, res = geometry
    s = math.sqrt(dx * dx + dy * dy)
    along = dx * cos_t + dy * sin_t
    if s < rmin or s > reach or s <= 0.0 or along < s * math.cos(half):
        return s, -1, 0
    off = math.atan2(dx * sin_t - dy * cos_t, along)
    sec = min(max(int((off + half) / (2.0 * half) * SECTORS), 0), SECTORS - 1)
    return s, int(s / res), sec


@numba.njit(cache=True, nogil=True)
def _blocking(p: float, tau: float) -> float:
    """``log(1 - tau w(p))``: only cells more likely occupied than not block the sound
    (``w = 2p - 1`` above one half), so cells the log left near the prior are not a fog."""
    w = 2.0 * p - 1.0
    return math.log1p(-tau * w) if w > 0.0 else 0.0


@numba.njit(cache=True, nogil=True)
def _reading(
    row: NDArray[np.float64], state: CellState, grid: NDArray[np.float64],
    model: tuple[AnswerModel, Physics], scratch: NDArray[np.float64], out: tuple,  # type: ignore[type-arg]
) -> float:  # fmt: skip
    """One reading's E-step; returns its log-likelihood."""
    answer, phys = model
    causes, passes, omni, stats, seen = out
    k = state.table.shape[0]
    rows, cols = state.p.shape
    ox, oy, res = grid[0], grid[1], grid[2]
    sx, sy, th, z = row[C_X], row[C_Y], row[C_THETA], row[C_R]
    half, rmin, rmax = row[C_HALF], row[C_RMIN], row[C_RMAX]
    no_echo = row[C_NO_ECHO] > 0.5
    sigma = _sigma(0.0 if no_echo else z, res, phys)
    reach = rmax if no_echo else min(rmax, z + 3.0 * sigma)
    nb = int(reach / res) + 1
    blk = scratch[0]  # (bins * SECTORS) occlusion log-sums, then transmissions
    lsum = scratch[1]  # (bins) log no-answer per bin
    tb = scratch[2]  # (bins + 1) nothing answered before bin b
    gb = scratch[4]  # (bins + 1) the reading's likelihood given nothing answered before b
    wall_p = scratch[5]  # (bins) the most likely occupied cell of each bin
    wall_i = scratch[6]
    for b in range(nb):
        lsum[b] = 0.0
        wall_p[b] = 0.0
        wall_i[b] = -1.0
        for s in range(SECTORS):
            blk[b * SECTORS + s] = 0.0
    r0, r1, c0, c1 = _box(row, reach, grid, (rows, cols))
    geometry = (math.cos(th), math.sin(th), half, rmin, reach, res)
    # Pass 1: occlusion per bin and sector; the first surfaces.
    for r in range(r0, r1):
        dy = oy + (r + 0.5) * res - sy
        for c in range(c0, c1):
            dx = ox + (c + 0.5) * res - sx
            _, b, sec = _in_cone(dx, dy, geometry)
            if b < 0:
                continue
            pc = state.p[r, c]
            blk[b * SECTORS + sec] += _blocking(pc, phys.tau)
            if pc > wall_p[b]:
                wall_p[b] = pc
                wall_i[b] = r * cols + c
            beta = math.atan2(dy, dx)
            seen[r, c] |= np.uint8(1 << (int((beta % _TWO_PI) * (COVERAGE_BINS / _TWO_PI)) % 8))
    # Exclusive prefix over bins: the transmission into bin b of each sector.
    for s in range(SECTORS):
        acc = 0.0
        for b in range(nb):
            here = blk[b * SECTORS + s]
            blk[b * SECTORS + s] = math.exp(acc)
            acc += here
    # Pass 2: expected answers per bin.
    for r in range(r0, r1):
        dy = oy + (r + 0.5) * res - sy
        for c in range(c0, c1):
            dx = ox + (c + 0.5) * res - sx
            _, b, sec = _in_cone(dx, dy, geometry)
            if b < 0:
                continue
            a = blk[b * SECTORS + sec] * state.table[_bearing_bin(math.atan2(dy, dx), k), r, c]
            lsum[b] += math.log1p(-min(a, 0.999999))
    # The reading's likelihood: T forward; G backward (nothing before b, then this reading).
    u_spur = 1.0 / rmax
    h0 = 1.0 / (sigma * _SQRT_2PI)
    fb = scratch[3]  # (bins + 1) the echo explained before bin b
    tb[0] = 1.0
    fb[0] = 0.0
    for b in range(nb):
        hb = 0.0 if no_echo else h0 * math.exp(-0.5 * (((b + 0.5) * res - z) / sigma) ** 2)
        fb[b + 1] = fb[b] + tb[b] * (1.0 - math.exp(lsum[b])) * hb
        tb[b + 1] = tb[b] * math.exp(lsum[b])
    mp = u_spur
    if no_echo:
        like = tb[nb] + phys.eps_drop * (1.0 - tb[nb])
    else:
        # Multipath: the first bin where the cone is mostly blocked is the mirror.
        for b in range(nb - 1):
            if (b + 1) * res > z - 2.0 * sigma:
                break
            blocked = 0.0
            for s in range(SECTORS):
                blocked += 1.0 - blk[(b + 1) * SECTORS + s]
            if blocked > 0.5 * SECTORS and wall_i[b] >= 0.0:
                wi = int(wall_i[b])
                wr, wc = wi // cols, wi % cols
                kw = state.kmap[wr, wc]
                if kw < k:
                    m_a = _mirror_answer(row, (wr, wc, kw), state, grid)
                    mp = m_a * h0 + (1.0 - m_a) * u_spur
                break
        # Nothing answered up to the end of the cone: multipath, or a spurious echo.
        gb[nb] = phys.w_mp * mp + phys.eps * u_spur
        for b in range(nb - 1, -1, -1):
            u = math.exp(lsum[b])
            hb = h0 * math.exp(-0.5 * (((b + 0.5) * res - z) / sigma) ** 2)
            gb[b] = (1.0 - u) * hb + u * gb[b + 1]
        like = gb[0]
    # Pass 3: each reached cell's expected causes and passes (EM's E-step).
    for r in range(r0, r1):
        dy = oy + (r + 0.5) * res - sy
        for c in range(c0, c1):
            dx = ox + (c + 0.5) * res - sx
            _, b, sec = _in_cone(dx, dy, geometry)
            if b < 0:
                continue
            trans = blk[b * SECTORS + sec]
            if trans < 1e-6:
                continue
            m = _bearing_bin(math.atan2(dy, dx), k)
            alpha = state.table[m, r, c]  # answer if reached
            a = trans * alpha
            u_b = math.exp(lsum[b])
            u_rest = min(u_b / max(1.0 - min(a, 0.999999), 1e-12), 1.0)  # the bin without it
            hb = 0.0
            if no_echo:
                after = tb[nb] / max(tb[b + 1], 1e-300)
                silent = u_rest * after
                cause = trans * tb[b] * alpha * phys.eps_drop / like
                passed = trans * tb[b] * (1.0 - alpha) * silent * (1.0 - phys.eps_drop) / like
            else:
                hb = h0 * math.exp(-0.5 * (((b + 0.5) * res - z) / sigma) ** 2)
                cause = trans * tb[b] * alpha * hb / like
                # A pass counts only where an answer would have changed the reading: not
                # where the bin's other cells answered, nor at the echo's own range.
                passed = trans * tb[b] * (1.0 - alpha) * u_rest * gb[b + 1] * (1.0 - hb / h0)
                passed /= like
            if phys.exact > 0.5:
                if no_echo:
                    t_rest = tb[nb] / max(u_b, 1e-300) * u_rest
                    base = (1.0 - phys.eps_drop) * t_rest
                    v = trans * base / (phys.eps_drop + base)
                else:
                    a0 = fb[b] + tb[b] * hb
                    b0 = tb[b] * (gb[b + 1] - hb) * u_rest
                    v = trans * b0 / max(a0 + b0, 1e-300)
                lo_v = math.log1p(-min(answer.rho_lo * v, 0.999999))
                passes[m, r, c] += lo_v
                causes[m, r, c] += math.log1p(-min(answer.rho_hi * v, 0.999999)) - lo_v
                omni[r, c] += math.log1p(-min(answer.rho_omni * v, 0.999999))
            else:
                causes[m, r, c] += cause
                passes[m, r, c] += passed
            # Answer statistics of the cells that are most likely occupied (the M-step).
            pc = state.p[r, c]
            if pc > 0.8:
                kc = state.kmap[r, c]
                col = stats.shape[1] - 1 if kc >= k else incidence_bins(m, kc, k)
                stats[0, col] += cause
                stats[1, col] += cause + passed
    return math.log(max(like, 1e-300))


@numba.njit(cache=True, nogil=True)
def _chunk(
    params: NDArray[np.float64], state: CellState, grid: NDArray[np.float64],
    model: tuple[AnswerModel, Physics], scratch: NDArray[np.float64], out: tuple,  # type: ignore[type-arg]
) -> float:  # fmt: skip
    total = 0.0
    for j in range(params.shape[0]):
        total += _reading(params[j], state, grid, model, scratch, out)
    return total


def e_step(
    params: NDArray[np.float64], state: CellState, grid: NDArray[np.float64],
    model: tuple[AnswerModel, Physics], acc: Accumulators,
) -> None:  # fmt: skip
    """Run the E-step of every reading (rows of ``params``) into ``acc`` (zeroed here)."""
    for name in ("causes", "passes", "omni", "stats", "loglik"):
        getattr(acc, name)[...] = 0.0
    count = params.shape[0]
    bounds = np.array([count * q // CHUNKS for q in range(CHUNKS + 1)], dtype=np.int64)
    reach = float(params[:, C_RMAX].max()) if count else 1.0
    bins = int(reach / grid[2]) + 2
    scratch = np.zeros((CHUNKS, 7, bins * SECTORS + 1), dtype=np.float64)

    def run(q: int) -> None:
        out = (acc.causes[q], acc.passes[q], acc.omni[q], acc.stats[q], acc.seen[q])
        part = params[bounds[q] : bounds[q + 1]]
        acc.loglik[q] = _chunk(part, state, grid, model, scratch[q], out)

    # The chunks run on threads (the kernel releases the GIL); each owns its accumulators.
    workers = min(CHUNKS, numba.get_num_threads())
    if workers > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, range(CHUNKS)))
    else:
        for q in range(CHUNKS):
            run(q)


@numba.njit(cache=True, nogil=True)
def answer_table(
    p: NDArray[np.float64], orient: NDArray[np.float64], answer: AnswerModel,
    out: NDArray[np.float64],
) -> None:  # fmt: skip
    """``out[m, r, c]``: expected answer of cell ``(r, c)`` to a ray of bearing bin ``m``,
    ``p * (sum_k q_k rho(incidence(m, k)) + q_omni rho_omni)``; ``orient`` is ``(K + 1, rows,
    cols)``, the orientation posterior given occupied."""
    k = out.shape[0]
    rows, cols = p.shape
    for r in range(rows):
        for c in range(cols):
            pc = p[r, c]
            base = orient[k, r, c] * answer.rho_omni
            for m in range(k):
                acc = base
                for kk in range(k):
                    w = orient[kk, r, c]
                    if w > 0.0:
                        rate = (
                            answer.rho_hi if incidence_bins(m, kk, k) < answer.gamma_bins
                            else answer.rho_lo
                        )  # fmt: skip
                        acc += w * rate
                out[m, r, c] = pc * acc
