"""Baselines the benchmark measures respgrid against, in the same run. Not part of respgrid.

- :func:`numpy_apply`: a vectorised numpy implementation, one reading at a time (each
  cone's bounding box as arrays), the way one would write it without numba. It uses the
  kernels' cell predicate, so its state equals the fast kernel's and the check proves it.
- :func:`adds_only`: the practical ceiling. The cone of every reading is rasterised once,
  outside the timing, into per-row intervals; the timed kernel only adds the fusion deltas
  over them (no geometry at all) with the kernels' own row loop
  (``respgrid.fusion.kernels.bayes_row``), on one thread or with the kernels' row
  ownership.
- :func:`mrpt_build` / :func:`mrpt_run`: MRPT 2.5's ``COccupancyGridMap2D`` sonar
  insertion through the C++ driver in ``benchmarks/mrpt/``, compiled at benchmark time
  into a temporary folder where ``libmrpt-maps-dev`` is installed.

The reference implementation (``respgrid.fusion.reference``) is the fourth baseline; the
benchmark runs it directly.
"""

from __future__ import annotations

import math
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numba
import numpy as np
from numpy.typing import NDArray

from respgrid.core.cone import (
    BLOCK_ROWS,
    GEOM_SIZE,
    ROW_EMPTY,
    ROW_EXACT,
    ROW_FIELDS,
    Cone,
    cone_setup,
    row_block,
    row_spans,
)
from respgrid.core.params import (
    BIN,
    COS_A,
    COS_B,
    D_ARC,
    D_FRONT,
    FRONT_INCLUSIVE,
    R_FRONT,
    R_OUTER,
    RMIN,
    SIN_A,
    SIN_B,
    X,
    Y,
)
from respgrid.fusion import kernels

HERE = Path(__file__).resolve().parent

# -- the numpy baseline -------------------------------------------------------------------


def numpy_apply(
    method: int,
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    state_a: NDArray[np.float32],
    state_b: NDArray[np.float32],
) -> None:
    """Apply readings (rows of ``respgrid.core.params.PARAM_COLUMNS``) with numpy, one cone
    at a time."""
    ox, oy, res = grid
    rows, cols = state_a.shape[1:]
    for p in params:
        sx, sy, rmin, r_front, r_outer = p[X], p[Y], p[RMIN], p[R_FRONT], p[R_OUTER]
        incl, b, d_front, d_arc = p[FRONT_INCLUSIVE], int(p[BIN]), p[D_FRONT], p[D_ARC]
        r0 = max(math.floor((sy - r_outer - oy) / res) - 1, 0)
        r1 = min(math.ceil((sy + r_outer - oy) / res) + 1, rows - 1)
        c0 = max(math.floor((sx - r_outer - ox) / res) - 1, 0)
        c1 = min(math.ceil((sx + r_outer - ox) / res) + 1, cols - 1)
        if r0 > r1 or c0 > c1:
            continue
        dy = (oy + (np.arange(r0, r1 + 1) + 0.5) * res - sy)[:, None]
        dx = (ox + (np.arange(c0, c1 + 1) + 0.5) * res - sx)[None, :]
        d2 = dx * dx + dy * dy
        ca, sa, cb, sb = p[COS_A], p[SIN_A], p[COS_B], p[SIN_B]  # as the kernels take them
        inside = (cb * dy - sb * dx >= 0.0) & (dx * sa - dy * ca >= 0.0) & (d2 <= r_outer**2)
        inside &= ~(d2 < rmin * rmin)
        rf = max(r_front, rmin)
        front = (d2 < rf * rf) | ((incl > 0.5) & (rf == r_front) & (d2 == rf * rf))
        arc = inside & ~front
        front &= inside
        a = state_a[b, r0 : r1 + 1, c0 : c1 + 1]
        if method == kernels.BAYES:
            a[front] += np.float32(d_front)
            a[arc] += np.float32(d_arc)
        elif method == kernels.DEMPSTER_SHAFER:
            a[arc] += np.float32(d_arc)
            state_b[b, r0 : r1 + 1, c0 : c1 + 1][front] += np.float32(d_front)
        else:
            # The kernels' evidence (fusion.kernels._evidence): float32, in column units.
            ir = 1.0 / res
            u = (sx - ox) * ir - 0.5
            ui = math.floor(u)
            dxc = (np.arange(c0, c1 + 1) - ui).astype(np.float32) - np.float32(u - ui)
            dyc = (oy + (np.arange(r0, r1 + 1) + 0.5) * res - sy) * ir
            dyc2 = (dyc * dyc).astype(np.float32)
            s2c = dxc[None, :] * dxc[None, :] + dyc2[:, None]
            ev = np.float32(ir) / np.sqrt(s2c)
            a[arc] = np.maximum(a[arc], ev[arc])
            bb = state_b[b, r0 : r1 + 1, c0 : c1 + 1]
            bb[front] = np.maximum(bb[front], ev[front])


# -- the adds-only ceiling ------------------------------------------------------------------


@numba.njit(cache=True)
def _row_intervals(
    params: NDArray[np.float64], grid: NDArray[np.float64], rows: int, cols: int
) -> NDArray[np.int32]:
    """Every reading's rows as ``(reading, row, lo, hi, f_lo, f_hi, m_lo, m_hi)``, in order
    (the intervals of ``respgrid.core.cone.row_block``: cone, front part, unseen part)."""
    geom = np.empty(GEOM_SIZE, dtype=np.float64)
    spans = np.empty((4, 4), dtype=np.int64)
    blk = np.empty((ROW_FIELDS, BLOCK_ROWS), dtype=np.int32)
    cap = 1024
    out = np.empty((cap, 8), dtype=np.int32)
    n = 0
    for i in range(params.shape[0]):
        cone = Cone(
            params[i, X],
            params[i, Y],
            params[i, COS_A],
            params[i, SIN_A],
            params[i, COS_B],
            params[i, SIN_B],
            params[i, RMIN],
            params[i, R_FRONT],
            params[i, R_OUTER],
            params[i, FRONT_INCLUSIVE],
        )
        r0, r1 = cone_setup(cone, grid, rows, geom)
        for q in range(r0, r1 + 1, BLOCK_ROWS):
            row_block(geom, grid, cols, q, blk)
            for k in range(min(BLOCK_ROWS, r1 - q + 1)):
                row = q + k
                status, lo, hi, f_lo, f_hi, m_lo, m_hi = blk[:, k]
                if status == ROW_EMPTY:
                    continue
                if status == ROW_EXACT:
                    # Rare rows (ends on a cell centre): the exact spans' outer ends; the
                    # ceiling needs the cell count, not the kinds, and spans here have no hole.
                    n_spans = row_spans(row, geom, grid, cols, spans, 0)
                    if n_spans == 0:
                        continue
                    lo, hi = spans[0, 1], spans[n_spans - 1, 2]
                    f_lo, f_hi, m_lo, m_hi = hi + 1, hi, hi + 1, hi
                    for m in range(1, n_spans):
                        if spans[m, 1] != spans[m - 1, 2] + 1:  # a hole: the unseen cells
                            f_lo, f_hi = lo, hi
                            m_lo, m_hi = spans[m - 1, 2] + 1, spans[m, 1] - 1
                if n == cap:
                    bigger = np.empty((2 * cap, 8), dtype=np.int32)
                    bigger[:n] = out[:n]
                    out = bigger
                    cap *= 2
                out[n, 0], out[n, 1], out[n, 2], out[n, 3] = i, row, lo, hi
                out[n, 4], out[n, 5], out[n, 6], out[n, 7] = f_lo, f_hi, m_lo, m_hi
                n += 1
    return out[:n].copy()


@numba.njit(cache=True, inline="always", error_model="numpy")
def _adds(
    ivals: NDArray[np.int32],
    begin: int,
    end: int,
    params: NDArray[np.float64],
    state: NDArray[np.float32],
) -> None:
    rows = state.shape[1]
    cols = state.shape[2]
    flat = state.reshape(state.size)
    cov = kernels.Cover(np.zeros(1, dtype=np.uint8), np.uint64(0), np.uint8(0))  # no coverage
    for j in range(begin, end):
        i, row = int(ivals[j, 0]), int(ivals[j, 1])
        b = int(params[i, BIN])
        base = np.uint64((b * rows + row) * cols)
        lo, hi, f_lo, f_hi = int(ivals[j, 2]), int(ivals[j, 3]), int(ivals[j, 4]), int(ivals[j, 5])
        m_lo, m_hi = int(ivals[j, 6]), int(ivals[j, 7])
        cells = kernels.Cells(lo, hi, f_lo, f_hi, m_lo, m_hi, cols)
        deltas = kernels.Deltas(np.float32(params[i, D_FRONT]), np.float32(params[i, D_ARC]))
        kernels.bayes_row(flat, base, cells, deltas, cov, False)


@numba.njit(cache=True, parallel=True, error_model="numpy")
def _adds_parallel(
    ivals: NDArray[np.int32],
    offsets: NDArray[np.int64],
    params: NDArray[np.float64],
    state: NDArray[np.float32],
) -> None:
    for w in numba.prange(offsets.shape[0] - 1):
        _adds(ivals, offsets[w], offsets[w + 1], params, state)


@numba.njit(cache=True, error_model="numpy")
def _adds_serial(
    ivals: NDArray[np.int32], params: NDArray[np.float64], state: NDArray[np.float32]
) -> None:
    _adds(ivals, 0, ivals.shape[0], params, state)


@dataclass(frozen=True, slots=True)
class Intervals:
    """Precomputed row intervals, whole and split among workers by row ownership."""

    all: NDArray[np.int32]
    by_worker: NDArray[np.int32]
    offsets: NDArray[np.int64]

    @property
    def cells(self) -> int:
        whole = (self.all[:, 3] - self.all[:, 2] + 1).sum(dtype=np.int64)
        holes = np.maximum(self.all[:, 7] - self.all[:, 6] + 1, 0).sum(dtype=np.int64)
        return int(whole - holes)


def precompute_intervals(
    params: NDArray[np.float64],
    grid: NDArray[np.float64],
    shape: tuple[int, int],
    workers: int,
    stripe: int,
) -> Intervals:
    """Rasterise every cone once (untimed) for :func:`adds_only`."""
    ivals = _row_intervals(params, grid, shape[0], shape[1])
    owner = (ivals[:, 1] // stripe) % workers
    order = np.argsort(owner, kind="stable")  # each worker keeps the readings' order
    counts = np.bincount(owner, minlength=workers)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    return Intervals(ivals, np.ascontiguousarray(ivals[order]), offsets)


def adds_only(
    intervals: Intervals, params: NDArray[np.float64], state: NDArray[np.float32], parallel: bool
) -> None:
    """The Bayes adds alone over precomputed intervals (the practical ceiling)."""
    fn = _adds_parallel if parallel else _adds_serial
    if not fn.signatures:  # compiled as the kernels' workers are (kernels.compiling_worker)
        with kernels.compiling_worker():
            _run_adds(intervals, params, state, parallel)
        return
    _run_adds(intervals, params, state, parallel)


def _run_adds(
    intervals: Intervals, params: NDArray[np.float64], state: NDArray[np.float32], parallel: bool
) -> None:
    if parallel:
        _adds_parallel(intervals.by_worker, intervals.offsets, params, state)
    else:
        _adds_serial(intervals.all, params, state)


# -- MRPT -----------------------------------------------------------------------------------

MRPT_LIBS = (
    "mrpt-maps",
    "mrpt-obs",
    "mrpt-poses",
    "mrpt-math",
    "mrpt-core",
    "mrpt-system",
    "mrpt-serialization",
    "mrpt-containers",
    "mrpt-io",
    "mrpt-img",
    "mrpt-config",
    "mrpt-random",
    "mrpt-bayes",
    "mrpt-opengl",
    "mrpt-tfest",
    "mrpt-rtti",
    "mrpt-typemeta",
)


def mrpt_build(workdir: Path) -> tuple[Path | None, str]:
    """Compile the MRPT driver into ``workdir``; ``(binary, "")`` or ``(None, why not)``."""
    header = Path("/usr/include/mrpt/maps/include/mrpt/maps/COccupancyGridMap2D.h")
    if not header.is_file():
        return None, "libmrpt-maps-dev is not installed (apt-get install libmrpt-maps-dev)"
    compiler = shutil.which("g++") or shutil.which("c++")
    if compiler is None:
        return None, "no C++ compiler (g++) on PATH"
    includes = [f"-I{d}" for d in sorted(Path("/usr/include/mrpt").glob("*/include"))]
    libdir = Path("/usr/lib") / f"{_multiarch()}"
    libs = [f"-l{name}" for name in MRPT_LIBS if list(libdir.glob(f"lib{name}.so"))]
    binary = workdir / "sonar_insert"
    cmd = [
        compiler,
        "-O3",
        "-march=native",
        "-std=c++17",
        *includes,
        "-I/usr/include/mrpt",
        "-I/usr/include/eigen3",
        str(HERE / "mrpt" / "sonar_insert.cpp"),
        "-o",
        str(binary),
        *libs,
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        return None, "the MRPT driver did not compile: " + done.stderr.strip()[-300:]
    return binary, ""


def _multiarch() -> str:
    try:
        out = subprocess.run(["gcc", "-print-multiarch"], capture_output=True, text=True)
        return out.stdout.strip() or "x86_64-linux-gnu"
    except OSError:
        return "x86_64-linux-gnu"


@dataclass(frozen=True, slots=True)
class MrptResult:
    seconds: list[float]  # wall clock
    cpu_seconds: list[float]  # processor time of MRPT's one thread
    probability: NDArray[np.float32]  # (rows, cols), row 0 = lowest y
    origin: tuple[float, float]


def mrpt_run(
    binary: Path,
    readings: NDArray[np.float64],
    bounds: tuple[float, float, float, float],
    resolution: float,
    beam_width: float,
    max_range: float,
    repeats: int,
) -> MrptResult:
    """Insert ``readings`` (N x 4: x, y, theta, r) into a fresh MRPT grid ``repeats`` times."""
    with tempfile.TemporaryDirectory(prefix="respgrid-mrpt-") as tmp:
        src = Path(tmp) / "readings.bin"
        dst = Path(tmp) / "map.f32"
        xmin, ymin, xmax, ymax = bounds
        with open(src, "wb") as handle:
            np.array([readings.shape[0]], dtype=np.int64).tofile(handle)
            head = [xmin, xmax, ymin, ymax, resolution, beam_width, max_range]
            np.array(head, dtype=np.float64).tofile(handle)
            np.ascontiguousarray(readings, dtype=np.float64).tofile(handle)
        done = subprocess.run(
            [str(binary), str(src), str(repeats), str(dst)],
            capture_output=True,
            text=True,
            check=True,
        )
        lines = [line.split() for line in done.stdout.splitlines()]
        seconds = [float(words[1]) for words in lines]
        cpu_seconds = [float(words[2]) for words in lines]
        raw = dst.read_bytes()
        size_x, size_y = np.frombuffer(raw[:8], dtype=np.int32)
        x0, y0 = np.frombuffer(raw[8:24], dtype=np.float64)
        prob = np.frombuffer(raw[24:], dtype=np.float32).reshape(size_y, size_x)
    return MrptResult(seconds, cpu_seconds, prob.copy(), (float(x0), float(y0)))
