"""The E-step of the forward map in numba: every reading's likelihood under the current map
and, for every cell of its cone, its expected causes and passes (Thrun's EM).

For one reading the cone is listed once (bounding box, cell-centre test) and walked three
times; the cost is readings x cone cells, and nothing is stored in proportion to them:

1. occlusion: per range bin (one cell) and sector, ``sum log(1 - tau w(p))`` of the cells
   (``w = max(0, 2p - 1)``), then the transmission into each bin of each sector;
2. answers: each cell's expected answer ``a = T_sector * table[bearing]`` (``answer_table``:
   p(occupied) times the answer rate averaged over the orientation posterior), summed per
   range bin as ``L_b = sum log(1 - a)``;
3. evidence: with ``T_b`` (nothing answered before bin ``b``) and ``G_b`` (the reading's
   likelihood given nothing answered before ``b``; multipath and spurious echoes in its tail),
   each reached cell gets its expected causes ``T_b a h_i / p(z)`` (``h_i``: the range
   likelihood at the cell's own distance; ``h_b``, of the bin, is the answer-weighted mean of
   its cells') and its informative passes
   (``docs/forward-map.md``, section 2), per bearing bin of the ray; cells reached by less
   than ``_HIDDEN`` of the sound are hidden from the reading and get neither.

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
    GROUP_MOVE,
    SECTORS,
    AnswerModel,
    Physics,
    facing_rate,
    incidence_bins,
)

__all__ = [
    "CHUNKS",
    "Accumulators",
    "answer_table",
    "cell_state",
    "e_step",
    "empty_accumulators",
    "face_table",
    "group_ends",
]

CHUNKS = 2
# A cell that less than this share of a reading's sound reaches (one confident surface in
# front, with tau = 0.95, lets 5 % through) is hidden from it: no evidence, no coverage.
_HIDDEN = 0.1
# The slots of a listed cone cell (pass 1 lists them, passes 2 and 3 read them).
CELL_SLOTS = ("cell", "slot", "bearing", "direction", "outer", "off")
S_CELL, S_SLOT, S_BEARING, S_DIRECTION, S_OUTER, S_OFF = range(len(CELL_SLOTS))
# Angular width of an occlusion sector; a cone has at least SECTORS of them, and at most
# MAX_SECTORS (a cone widened to the visibility angle is cut as finely as the beam's).
SECTOR_WIDTH = math.radians(1.25)
MAX_SECTORS = 160
# The visibility model walks the cone this far beyond the fitted visibility angle, so that
# the answer model's M-step sees the exposures on both sides of its step.
_FIT_MARGIN = math.radians(10.0)
_MAX_WALK = 0.45 * math.pi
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
    stats: NDArray[np.float64]
    seen: NDArray[np.uint8]
    loglik: NDArray[np.float64]
    grouped: NDArray[np.float64]
    facing: NDArray[np.float64]


def empty_accumulators(
    k: int, shape: tuple[int, int], *, grouped: bool = False, facing: bool = False
) -> Accumulators:
    """Zeroed :class:`Accumulators` for ``CHUNKS`` chunks, ``k`` bearing bins, a grid of
    ``shape``; ``grouped``: with the passes of each group of readings counted once
    (``(chunks, K + 1, rows, cols)``, else a placeholder); ``facing``: with the facing
    gains of the answer rate by off-axis angle (``(chunks, K, rows, cols)``, else a
    placeholder)."""
    return Accumulators(
        causes=np.zeros((CHUNKS, k + 1, *shape)),
        passes=np.zeros((CHUNKS, k + 1, *shape)),
        stats=np.zeros((CHUNKS, 2, k // 2 + 2)),
        seen=np.zeros((CHUNKS, *shape), dtype=np.uint8),
        loglik=np.zeros(CHUNKS),
        grouped=np.zeros((CHUNKS, k + 1, *shape) if grouped else (CHUNKS, 1, 1, 1)),
        facing=np.zeros((CHUNKS, k, *shape) if facing else (CHUNKS, 1, 1, 1)),
    )


class CellState(NamedTuple):
    """The current map, as the kernels read it."""

    p: NDArray[np.float64]  # (rows, cols) p(occupied)
    table: NDArray[np.float64]  # (K, rows, cols) expected answer per bearing bin over [0, pi)
    face: NDArray[np.float64]  # (K, rows, cols) p(occupied, a normal facing the bearing bin)
    kmap: NDArray[np.int64]  # (rows, cols) most likely orientation bin, K for omni


def cell_state(
    p: NDArray[np.float64],
    orient: NDArray[np.float64],
    answer: AnswerModel,
    kmap: NDArray[np.int64],
    reuse: CellState | None = None,
) -> CellState:
    """The map ``p``, ``orient`` (``(K + 1, rows, cols)``, omni last) as the kernels read it
    under ``answer``: its answer table and, where the model has a facing window, its facing
    table (else zeros), written into ``reuse``'s arrays when given (an EM iteration's)."""
    shape = (orient.shape[0] - 1, *p.shape)
    table = np.zeros(shape) if reuse is None else reuse.table
    face = np.zeros(shape) if reuse is None else reuse.face
    answer_table(p, orient, answer, table)
    if answer.facing_bins > 0:
        face_table(p, orient, answer.facing_bins, face)
    return CellState(p=p, table=table, face=face, kmap=kmap)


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
    row: NDArray[np.float64],
    cone: tuple[float, float],
    grid: NDArray[np.float64],
    shape: tuple[int, int],
) -> tuple[int, int, int, int]:
    """Rows and columns ``[r0, r1) x [c0, c1)`` of the bounding box of the cone of half-angle
    and reach ``cone``, on the grid."""
    sx, sy, th = row[C_X], row[C_Y], row[C_THETA]
    half, reach = cone
    xmin = xmax = sx
    ymin = ymax = sy
    for a in (th - half, th + half, 0.0, 0.5 * _PI, _PI, 1.5 * _PI):
        if abs(_wrap(a - th)) <= half + 1e-12:
            px, py = sx + reach * math.cos(a), sy + reach * math.sin(a)
            xmin, xmax = min(xmin, px), max(xmax, px)
            ymin, ymax = min(ymin, py), max(ymax, py)
    ox, oy, res = grid[0], grid[1], grid[2]
    c0 = max(math.floor((xmin - ox) / res), 0)
    c1 = min(math.floor((xmax - ox) / res) + 1, shape[1])
    r0 = max(math.floor((ymin - oy) / res), 0)
    r1 = min(math.floor((ymax - oy) / res) + 1, shape[0])
    return r0, r1, c0, c1


@numba.njit(cache=True, nogil=True)
def _sigma(r: float, res: float, phys: Physics) -> float:
    q = phys.cell_noise * res
    return math.sqrt(q * q + (phys.sigma0 + phys.sigma_rel * r) ** 2)


@numba.njit(cache=True, nogil=True)
def _cell_range(i: int, row: NDArray[np.float64], grid: NDArray[np.float64], cols: int) -> float:
    """Distance (m) from the reading's sensor to the centre of flat cell ``i``."""
    res = grid[2]
    dx = grid[0] + (i % cols + 0.5) * res - row[C_X]
    dy = grid[1] + (i // cols + 0.5) * res - row[C_Y]
    return math.sqrt(dx * dx + dy * dy)


@numba.njit(cache=True, nogil=True)
def _mirror_answer(
    row: NDArray[np.float64],
    wall: tuple[int, int, int],
    state: CellState,
    grid: NDArray[np.float64],
) -> float:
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
        c = math.floor((px - ox) / res)
        r = math.floor((py - oy) / res)
        if 0 <= r < rows and 0 <= c < cols:
            miss *= 1.0 - state.table[_bearing_bin(phi, k), r, c]
    return 1.0 - miss


@numba.njit(cache=True, nogil=True)
def _blocking(p: float, tau: float) -> float:
    """``log(1 - tau w(p))``: only cells more likely occupied than not block the sound
    (``w = 2p - 1`` above one half), so cells the log left near the prior are not a fog."""
    w = 2.0 * p - 1.0
    return math.log1p(-tau * w) if w > 0.0 else 0.0


@numba.njit(cache=True, nogil=True)
def _cone_cells(
    row: NDArray[np.float64],
    cone: tuple[float, float],
    state: CellState,
    grid: NDArray[np.float64],
    cells: NDArray[np.int64],
    sectors: int,
) -> int:
    """List the cells of the widened cone (half-angle, reach: ``cone``) into ``cells``
    (``CELL_SLOTS`` per cell, ``S_OUTER`` 1 beyond the beam's own half-angle, ``S_OFF`` the
    off-axis angle in orientation bins); return their number."""
    k = state.table.shape[0]
    rows, cols = state.p.shape
    ox, oy, res = grid[0], grid[1], grid[2]
    sx, sy, th = row[C_X], row[C_Y], row[C_THETA]
    rmin, beam = row[C_RMIN], row[C_HALF]
    half, reach = cone
    r0, r1, c0, c1 = _box(row, cone, grid, (rows, cols))
    cos_t, sin_t, cos_h = math.cos(th), math.sin(th), math.cos(half)
    n = 0
    for r in range(r0, r1):
        dy = oy + (r + 0.5) * res - sy
        for c in range(c0, c1):
            dx = ox + (c + 0.5) * res - sx
            s = math.sqrt(dx * dx + dy * dy)
            along = dx * cos_t + dy * sin_t
            if s < rmin or s > reach or s <= 0.0 or along < s * cos_h:
                continue
            off = math.atan2(dx * sin_t - dy * cos_t, along)
            sec = min(max(int((off + half) / (2.0 * half) * sectors), 0), sectors - 1)
            beta = math.atan2(dy, dx)
            cells[n, S_CELL] = r * cols + c
            cells[n, S_SLOT] = int(s / res) * sectors + sec
            cells[n, S_BEARING] = _bearing_bin(beta, k)
            cells[n, S_DIRECTION] = int((beta % _TWO_PI) * (COVERAGE_BINS / _TWO_PI)) % 8
            cells[n, S_OUTER] = 1 if abs(off) > beam else 0
            cells[n, S_OFF] = int(abs(off) * (k / _PI))
            n += 1
    return n


@numba.njit(cache=True, nogil=True)
def _answer(
    cell: NDArray[np.int64],
    flat_table: NDArray[np.float64],
    flat_face: NDArray[np.float64],
    answer: AnswerModel,
    phys: Physics,
    lift: float,
) -> float:
    """The expected answer of a listed cone cell if the sound reaches it (see _reading)."""
    i, m = cell[S_CELL], cell[S_BEARING]
    if answer.facing_bins > 0:
        within = cell[S_OFF] < answer.gamma_bins
        if cell[S_OUTER]:
            rate = facing_rate(answer, cell[S_OFF], flat_table.shape[0])
            return float(flat_face[m, i] * (rate if within else answer.rho_lo))
        a = float(flat_table[m, i])
        if within and answer.falloff > 0.0:
            rate = facing_rate(answer, cell[S_OFF], flat_table.shape[0])
            return a + (rate - answer.rho_hi) * float(flat_face[m, i])
        return a if within else a - lift * float(flat_face[m, i])
    a = float(flat_table[m, i])
    return a * phys.side_answer if cell[S_OUTER] else a


# The slots of a group's evidence of one cell (scratch ``(GROUP_SLOTS, cells)``): for the
# bearing bin's hypotheses and the beam cone's (omni), the sum and the largest of the
# passes and of the causes of the group's readings, and how many of them reached the cell.
GROUP_SLOTS = 10
G_PASS, G_PASS_MAX, G_PASS_OMNI, G_PASS_OMNI_MAX = 0, 1, 2, 3
G_CAUSE, G_CAUSE_MAX, G_CAUSE_OMNI, G_CAUSE_OMNI_MAX = 4, 5, 6, 7
G_COUNT, G_COUNT_OMNI = 8, 9


@numba.njit(cache=True, nogil=True)
def _group_add(
    group: tuple,  # type: ignore[type-arg]
    where: tuple[int, int, bool],
    cause: float,
    passed: float,
) -> None:
    """Add one reading's evidence of flat cell ``i`` (bearing bin ``m``) to its group's."""
    acc, bearing, touched = group
    i, m, omni = where
    if acc[G_COUNT, i] == 0.0:
        touched[touched[-1]] = i
        touched[-1] += 1
        bearing[i] = m
    acc[G_COUNT, i] += 1.0
    acc[G_PASS, i] += passed
    acc[G_PASS_MAX, i] = max(acc[G_PASS_MAX, i], passed)
    acc[G_CAUSE, i] += cause
    acc[G_CAUSE_MAX, i] = max(acc[G_CAUSE_MAX, i], cause)
    if omni:
        acc[G_COUNT_OMNI, i] += 1.0
        acc[G_PASS_OMNI, i] += passed
        acc[G_PASS_OMNI_MAX, i] = max(acc[G_PASS_OMNI_MAX, i], passed)
        acc[G_CAUSE_OMNI, i] += cause
        acc[G_CAUSE_OMNI_MAX, i] = max(acc[G_CAUSE_OMNI_MAX, i], cause)


@numba.njit(cache=True, nogil=True)
def _reduced(
    acc: NDArray[np.float64], slots: tuple[int, int], i: int, mode: int, power: float
) -> float:
    """A group's evidence of cell ``i`` counted once: the sum over its ``n`` readings that
    reached the cell divided by ``n ** power`` (mode 1; power 1: the mean) or the largest
    (mode 2)."""
    slot, count = slots
    if acc[count, i] == 0.0:
        return 0.0
    if mode == 1:
        return float(acc[slot, i] / acc[count, i] ** power)
    return float(acc[slot + 1, i])


@numba.njit(cache=True, nogil=True)
def _group_flush(
    group: tuple,  # type: ignore[type-arg]
    out: tuple,  # type: ignore[type-arg]
    phys: Physics,
) -> None:
    """Add the group's evidence, each cell counted once (:func:`_reduced`), to the
    accumulators, and clear the group."""
    acc, bearing, touched = group
    causes, passes = out[0], out[4]
    k = causes.shape[0] - 1
    cols = causes.shape[2]
    mode, power = phys.redundancy, phys.redundancy_power
    for t in range(touched[-1]):
        i = touched[t]
        r, c, m = i // cols, i % cols, bearing[i]
        passes[m, r, c] += _reduced(acc, (G_PASS, G_COUNT), i, mode, power)
        passes[k, r, c] += _reduced(acc, (G_PASS_OMNI, G_COUNT_OMNI), i, mode, power)
        if phys.redundancy_causes:
            causes[m, r, c] += _reduced(acc, (G_CAUSE, G_COUNT), i, mode, power)
            causes[k, r, c] += _reduced(acc, (G_CAUSE_OMNI, G_COUNT_OMNI), i, mode, power)
        for g in range(GROUP_SLOTS):
            acc[g, i] = 0.0
    touched[-1] = 0


@numba.njit(cache=True, nogil=True)
def _reading(
    row: NDArray[np.float64],
    state: CellState,
    grid: NDArray[np.float64],
    model: tuple[AnswerModel, Physics],
    scratch: tuple,  # type: ignore[type-arg]
    out: tuple,  # type: ignore[type-arg]
) -> float:
    """One reading's E-step; returns its log-likelihood.

    With ``answer.facing_bins > 0`` (the visibility model), a specular cell answers when its
    normal faces the sensor (within ``facing_bins``) and it lies within the visibility angle
    ``gamma`` of the beam axis, inside the beam's own cone or not (``rho_hi``; beyond ``gamma``
    ``rho_lo``): the echo of a smooth wall comes from the foot of the normal, which a strong
    beam finds through its side lobes. Omni and turned-away cells answer inside the beam's own
    cone only. Without it (the narrow-cone model), every answer comes from the beam's cone and
    the critical angle is one of incidence there.
    """
    answer, phys = model
    causes, passes, stats, seen = out[0], out[1], out[2], out[3]
    bins_f, cells, h_cell, group = scratch
    k = state.table.shape[0]
    rows, cols = state.p.shape
    res = grid[2]
    z, rmax, beam = row[C_R], row[C_RMAX], row[C_HALF]
    no_echo = row[C_NO_ECHO] > 0.5
    sigma = _sigma(0.0 if no_echo else z, res, phys)
    reach = rmax if no_echo else min(rmax, z + 3.0 * sigma)
    nb = int(reach / res) + 1
    wide = answer.facing_bins > 0
    gamma = answer.gamma_bins
    lift = answer.rho_hi - answer.rho_lo
    if wide:
        half = max(phys.side * beam, min(gamma * (_PI / k) + _FIT_MARGIN, _MAX_WALK))
    else:
        half = phys.side * beam
    half = min(half, _MAX_WALK)
    nsec = min(max(SECTORS, math.ceil(2.0 * half / SECTOR_WIDTH)), MAX_SECTORS)
    blk = bins_f[0]  # (bins * sectors) occlusion log-sums, then transmissions
    lsum = bins_f[1]  # (bins) log no-answer per bin
    tb = bins_f[2]  # (bins + 1) nothing answered before bin b
    gb = bins_f[3]  # (bins + 1) the reading's likelihood given nothing answered before b
    hb = bins_f[4]  # (bins) range likelihood of an answer from bin b
    wall_p = bins_f[5]  # (bins) the most likely occupied cell of each bin
    wall_i = bins_f[6]
    # (bins) per-cell range model: the answer-weighted sum of the cells' range likelihoods
    hsum = bins_f[7]
    per_cell = phys.range_per_cell and not no_echo
    for b in range(nb):
        lsum[b] = 0.0
        hsum[b] = 0.0
        wall_p[b] = 0.0
        wall_i[b] = -1.0
        for s in range(nsec):
            blk[b * nsec + s] = 0.0
    n = _cone_cells(row, (half, reach), state, grid, cells, nsec)
    flat_p = state.p.ravel()
    flat_table = state.table.reshape(k, rows * cols)
    flat_face = state.face.reshape(k, rows * cols)
    seen_flat = seen.ravel()
    # Pass 1: occlusion per bin and sector; the first surfaces (of the beam's own cone).
    for j in range(n):
        i, slot = cells[j, S_CELL], cells[j, S_SLOT]
        b = slot // nsec
        pc = flat_p[i]
        blk[slot] += _blocking(pc, phys.tau)
        if pc > wall_p[b] and not cells[j, S_OUTER]:
            wall_p[b] = pc
            wall_i[b] = i
    # Exclusive prefix over bins: the transmission into bin b of each sector.
    for s in range(nsec):
        acc = 0.0
        for b in range(nb):
            here = blk[b * nsec + s]
            blk[b * nsec + s] = math.exp(acc)
            acc += here
    # Pass 2: expected answers per bin (each cell's answer if reached: _answer).
    u_spur = 1.0 / rmax
    h0 = 1.0 / (sigma * _SQRT_2PI)
    for j in range(n):
        i, slot = cells[j, S_CELL], cells[j, S_SLOT]
        a = blk[slot] * _answer(cells[j], flat_table, flat_face, answer, phys, lift)
        la = math.log1p(-min(a, 0.999999))
        lsum[slot // nsec] += la
        if per_cell:
            hc = h0 * math.exp(-0.5 * ((_cell_range(i, row, grid, cols) - z) / sigma) ** 2)
            h_cell[j] = hc  # pass 3 reads it
            hsum[slot // nsec] -= la * hc
    # The reading's likelihood: T forward; G backward (nothing before b, then this reading).
    # Per cell, the range likelihood of "an answer from bin b" is the mean of its cells' own,
    # weighted by their share -log(1 - a) of the bin's answer (exact for one answering cell).
    tb[0] = 1.0
    for b in range(nb):
        if no_echo:
            hb[b] = 0.0
        elif per_cell and lsum[b] < -1e-12:
            hb[b] = hsum[b] / -lsum[b]
        else:  # the bin's centre distance (also where no cell of the bin can answer)
            hb[b] = h0 * math.exp(-0.5 * (((b + 0.5) * res - z) / sigma) ** 2)
        tb[b + 1] = tb[b] * math.exp(lsum[b])
    if no_echo:
        like = tb[nb] + phys.eps_drop * (1.0 - tb[nb])
    else:
        mp = u_spur
        # Multipath: the first bin after which the cone is mostly blocked is the mirror.
        for b in range(nb - 1):
            if (b + 1) * res > z - 2.0 * sigma:
                break
            blocked = 0.0
            for s in range(nsec):
                blocked += 1.0 - blk[(b + 1) * nsec + s]
            if blocked > 0.5 * nsec and wall_i[b] >= 0.0:
                wi = int(wall_i[b])
                kw = state.kmap[wi // cols, wi % cols]
                if 0 <= kw < k:
                    m_a = _mirror_answer(row, (wi // cols, wi % cols, kw), state, grid)
                    mp = m_a * h0 + (1.0 - m_a) * u_spur
                break
        # Nothing answered up to the end of the cone: multipath, or a spurious echo.
        gb[nb] = phys.w_mp * mp + phys.eps * u_spur
        for b in range(nb - 1, -1, -1):
            u = math.exp(lsum[b])
            gb[b] = (1.0 - u) * hb[b] + u * gb[b + 1]
        # (a floor the EM's own readings never reach; a reading held out of the map can meet
        # surfaces it makes certain short of its echo: ForwardOptions.pose_choice="held-out")
        like = max(gb[0], 1e-300)
    # Pass 3: each reached cell's expected causes and passes (EM's E-step).
    stat_omni = stats.shape[1] - 1
    window = answer.facing_bins if wide else gamma
    for j in range(n):
        i, slot, m = cells[j, S_CELL], cells[j, S_SLOT], cells[j, S_BEARING]
        outer = cells[j, S_OUTER] == 1
        off = cells[j, S_OFF]
        # Where the evidence says something of the surface hypotheses: inside the beam's cone,
        # and (visibility model) within gamma of the axis, where a facing surface answers.
        evidence = (not outer) or (wide and off < gamma) or (not wide)
        trans = blk[slot]
        if trans < _HIDDEN:
            continue  # hidden behind surfaces: this reading does not observe the cell
        if evidence:
            seen_flat[i] |= np.uint8(1 << cells[j, S_DIRECTION])
        b = slot // nsec
        h_own = h_cell[j] if per_cell else hb[b]
        alpha = _answer(cells[j], flat_table, flat_face, answer, phys, lift)
        weight = phys.side_answer if (outer and not wide) else 1.0
        a = trans * alpha
        u_b = math.exp(lsum[b])
        u_rest = min(u_b / max(1.0 - min(a, 0.999999), 1e-12), 1.0)  # the bin without it
        if no_echo:
            silent = u_rest * tb[nb] / max(tb[b + 1], 1e-300)
            # An answer lost to dropout is no evidence of a surface: no cause counted.
            cause = 0.0
            passed = trans * tb[b] * (1.0 - alpha) * silent * (1.0 - phys.eps_drop) / like
        else:
            cause = trans * tb[b] * alpha * h_own / like
            # A pass counts only where an answer would have changed the reading: not where
            # the bin's other cells answered, nor at the echo's own range.
            passed = trans * tb[b] * (1.0 - alpha) * u_rest * gb[b + 1] * (1.0 - h_own / h0)
            passed /= like
        r, c = i // cols, i % cols
        # What omni and turned-away surfaces answer to: the beam's own cone.
        omni = not (wide and outer)
        if evidence and wide and off < gamma and out[5].shape[0] == k:
            rate = facing_rate(answer, off, k)
            out[5][m, r, c] += cause * math.log(rate / answer.rho_lo) + weight * passed * (
                math.log1p(-rate) - math.log1p(-answer.rho_lo)
            )
        if evidence:
            grouping = phys.redundancy > 0 and (no_echo or not phys.redundancy_silent)
            grouping = grouping and (omni or not phys.redundancy_nominal)
            if grouping:
                _group_add(group, (i, m, omni), cause, weight * passed)
            elif phys.redundancy > 0:  # not grouped: each reading on its own
                out[4][m, r, c] += weight * passed
                if omni:
                    out[4][k, r, c] += weight * passed
            per_reading = not (grouping and phys.redundancy_causes)
            if per_reading:
                causes[m, r, c] += cause
            passes[m, r, c] += weight * passed
            if omni:
                if per_reading:
                    causes[k, r, c] += cause
                passes[k, r, c] += weight * passed
        # Answer statistics of the cells that are most likely occupied (the M-step): by
        # incidence (narrow-cone model) or, for facing surfaces, by off-axis angle.
        pc = flat_p[i]
        kc = state.kmap[r, c]
        if pc > 0.8 and kc >= 0:
            if kc >= k:
                if outer:
                    continue
                col = stat_omni
            elif wide:
                if incidence_bins(m, kc, k) >= window:
                    continue
                col = min(off, stat_omni - 1)
            else:
                col = incidence_bins(m, kc, k)
            stats[0, col] += cause
            stats[1, col] += cause + passed
    return math.log(max(like, 1e-300))


@numba.njit(cache=True, nogil=True)
def _chunk(
    params: NDArray[np.float64],
    state: CellState,
    grid: NDArray[np.float64],
    model: tuple[AnswerModel, Physics],
    scratch: tuple,  # type: ignore[type-arg]
    out: tuple,  # type: ignore[type-arg]
) -> float:
    total = 0.0
    last = scratch[4]
    grouped = model[1].redundancy > 0
    for j in range(params.shape[0]):
        total += _reading(params[j], state, grid, model, scratch[:4], out)
        if grouped and last[j]:
            _group_flush(scratch[3], out, model[1])
    return total


def group_ends(params: NDArray[np.float64]) -> NDArray[np.uint8]:
    """1 for the last reading of each group: a run of consecutive readings (rows of
    ``params``) whose sensor lies within ``GROUP_MOVE`` of the run's first (a sweep of a
    rotating head, or a stopped robot's ring of sonars)."""
    count = params.shape[0]
    last = np.zeros(count, dtype=np.uint8)
    if count == 0:
        return last
    x, y = params[:, C_X], params[:, C_Y]
    first = 0
    for j in range(1, count):
        if math.hypot(x[j] - x[first], y[j] - y[first]) > GROUP_MOVE:
            last[j - 1] = 1
            first = j
    last[count - 1] = 1
    return last


def e_step(
    params: NDArray[np.float64],
    state: CellState,
    grid: NDArray[np.float64],
    model: tuple[AnswerModel, Physics],
    acc: Accumulators,
) -> None:
    """Run the E-step of every reading (rows of ``params``) into ``acc`` (zeroed here)."""
    for name in ("causes", "passes", "stats", "seen", "loglik", "grouped", "facing"):
        getattr(acc, name)[...] = 0.0
    count = params.shape[0]
    bounds = np.array([count * q // CHUNKS for q in range(CHUNKS + 1)], dtype=np.int64)
    grouped = model[1].redundancy > 0
    last = group_ends(params) if grouped else np.zeros(count, dtype=np.uint8)
    if grouped:
        # A group is reduced within its chunk: the chunks start where groups start.
        starts = np.flatnonzero(np.concatenate(([1], last[:-1]))) if count else np.zeros(1)
        for q in range(1, CHUNKS):
            after = starts[starts >= bounds[q]]
            bounds[q] = after[0] if after.size else count
    reach = float(params[:, C_RMAX].max()) if count else 1.0
    bins = int(reach / grid[2]) + 2
    size = state.p.size
    gsize = size if grouped else 1

    def run(q: int) -> None:
        group = (
            np.zeros((GROUP_SLOTS, gsize)),
            np.zeros(gsize, dtype=np.int64),  # per touched cell: its bearing bin
            np.zeros(gsize + 1, dtype=np.int64),  # the touched cells, their number last
        )
        part = params[bounds[q] : bounds[q + 1]]
        scratch = (
            np.zeros((8, bins * MAX_SECTORS + 1)),
            np.zeros((size, len(CELL_SLOTS)), dtype=np.int64),
            np.zeros(size),  # per listed cone cell: its range likelihood
            group,
            last[bounds[q] : bounds[q + 1]],
        )
        sums = (acc.causes[q], acc.passes[q], acc.stats[q], acc.seen[q])
        out = (*sums, acc.grouped[q], acc.facing[q])
        acc.loglik[q] = _chunk(part, state, grid, model, scratch, out)

    # The chunks run on threads (the kernel releases the GIL); each owns its accumulators.
    workers = min(CHUNKS, numba.get_num_threads())
    if workers > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            list(pool.map(run, range(CHUNKS)))
    else:
        for q in range(CHUNKS):
            run(q)


@numba.njit(cache=True, nogil=True)
def _window_sums(values: NDArray[np.float64], gamma_bins: int, out: NDArray[np.float64]) -> None:
    """``out[k] = sum of values[m]`` over the bins ``m`` within ``gamma_bins`` of ``k``
    (circular, a box of ``2 gamma_bins - 1`` bins)."""
    k = values.shape[0]
    width = min(2 * gamma_bins - 1, k)
    acc = 0.0
    for d in range(width):
        acc += values[(d - (gamma_bins - 1)) % k]
    for m in range(k):
        out[m] = acc
        acc += values[(m + gamma_bins) % k] - values[(m - (gamma_bins - 1)) % k]


@numba.njit(cache=True, nogil=True)
def answer_table(
    p: NDArray[np.float64],
    orient: NDArray[np.float64],
    answer: AnswerModel,
    out: NDArray[np.float64],
) -> None:
    """``out[m, r, c]``: expected answer of cell ``(r, c)`` to a ray of bearing bin ``m``,
    ``p * (sum_k q_k rho(incidence(m, k)) + q_omni rho_omni)``; ``orient`` is ``(K + 1, rows,
    cols)``, the orientation posterior given occupied."""
    k = out.shape[0]
    rows, cols = p.shape
    q = np.empty(k)
    w = np.empty(k)
    for r in range(rows):
        for c in range(cols):
            total = 0.0
            for kk in range(k):
                q[kk] = orient[kk, r, c]
                total += q[kk]
            _window_sums(q, answer.facing_bins if answer.facing_bins > 0 else answer.gamma_bins, w)
            base = orient[k, r, c] * answer.rho_omni
            for m in range(k):
                rate = answer.rho_hi * w[m] + answer.rho_lo * (total - w[m])
                out[m, r, c] = p[r, c] * (base + rate)


@numba.njit(cache=True, nogil=True)
def face_table(
    p: NDArray[np.float64], orient: NDArray[np.float64], window: int, out: NDArray[np.float64]
) -> None:
    """``out[m, r, c]``: p(occupied, a specular surface whose normal faces bearing bin ``m``
    within ``window`` bins), ``p * sum_k q_k`` over those normal bins."""
    k = out.shape[0]
    rows, cols = p.shape
    q = np.empty(k)
    w = np.empty(k)
    for r in range(rows):
        for c in range(cols):
            for kk in range(k):
                q[kk] = orient[kk, r, c]
            _window_sums(q, window, w)
            for m in range(k):
                out[m, r, c] = p[r, c] * w[m]


@numba.njit(cache=True, nogil=True)
def posterior(
    causes: tuple,  # type: ignore[type-arg]
    passes: tuple,  # type: ignore[type-arg]
    gains: NDArray[np.float64],
    priors: tuple[NDArray[np.float64], float],
    gamma_bins: int,
    out: tuple,  # type: ignore[type-arg]
) -> None:
    """The map's M-step per cell (see :func:`respgrid.forward.inference.forward_map`).

    ``causes``: ``(K + 1, rows, cols)``, per bearing bin, then the evidence of the beam's own
    cone (what omni surfaces answer to), and the facing gains (``Accumulators.facing``, or
    a placeholder: then from ``gains``); ``passes``: three such arrays, the passes that a
    facing surface pays for, those a turned-away surface pays for, and those of omni (the
    same array three times, or the passes of each group of readings counted once for some:
    ``ForwardOptions.redundancy``). ``gains``: ``(3, 2)``, for ``rho_hi``,
    ``rho_lo``, ``rho_omni`` the log gain of one cause ``log(rho / eps_cause)`` and of one
    pass ``log(1 - rho)``; ``priors``: the log prior of each occupied state ``(K + 1, rows,
    cols)`` (normal bins, omni) and of free. ``out``: p ``(rows, cols)`` and the orientation
    posterior ``(K + 1, rows, cols)``.
    """
    p_out, orient_out = out
    occupied_prior, free_prior = priors
    passes, passes_lo, passes_omni = passes
    causes, facing = causes
    k = causes.shape[0] - 1
    by_angle = facing.shape[0] == k
    rows, cols = causes.shape[1], causes.shape[2]
    x = np.empty(k)
    w = np.empty(k)
    lj = np.empty(k + 1)
    for r in range(rows):
        for c in range(cols):
            c_all = 0.0
            p_all = 0.0
            for m in range(k):
                cm, pm, plo = causes[m, r, c], passes[m, r, c], passes_lo[m, r, c]
                c_all += cm
                p_all += plo
                if by_angle:
                    x[m] = facing[m, r, c]
                else:
                    x[m] = cm * (gains[0, 0] - gains[1, 0]) + pm * (gains[0, 1] - gains[1, 1])
                x[m] += (pm - plo) * gains[1, 1]  # exactly 0 where the two passes agree
            _window_sums(x, gamma_bins, w)
            lo = c_all * gains[1, 0] + p_all * gains[1, 1]
            top = float(free_prior)
            for kk in range(k):
                lj[kk] = occupied_prior[kk, r, c] + lo + w[kk]
                top = max(top, float(lj[kk]))
            c_omni, p_omni = causes[k, r, c], passes_omni[k, r, c]
            lj[k] = occupied_prior[k, r, c] + c_omni * gains[2, 0] + p_omni * gains[2, 1]
            top = max(top, float(lj[k]))
            occupied = 0.0
            for kk in range(k + 1):
                lj[kk] = math.exp(lj[kk] - top)
                occupied += lj[kk]
            free = math.exp(free_prior - top)
            p_out[r, c] = occupied / (occupied + free)
            for kk in range(k + 1):
                orient_out[kk, r, c] = lj[kk] / occupied
